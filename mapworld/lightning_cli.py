"""The LightningCLI over the zoo, built in one place: ``mapworld fit|validate|test|predict``, the
benchmarks and the leaderboard construct their runs here. Importing this module is light (Lightning
and the zoo load when a CLI is built)."""

from __future__ import annotations

import os
import sys

LIGHTNING_COMMANDS = ("fit", "validate", "test", "predict")


def resolve_model_from_data(config) -> str | None:
    """Model arguments left at null that describe the data take the data source's values: ``profile``
    (the sensor profile) and ``future_bev_horizons`` (the horizons of targets.future_bev_semantic).
    Returns a message when both sides set a profile and they differ (the input sizes would not match)."""
    model_args = config.get("model.init_args")
    source = config.get("data.init_args.source")
    if model_args is None or not hasattr(source, "get"):
        return None
    if "future_bev_horizons" in model_args and model_args.future_bev_horizons is None:
        world = source.get("init_args.world")
        horizons = world.get("future_bev_horizons") if hasattr(world, "get") else \
            source.get("init_args.future_bev_horizons")  # a source without a world (NAVSIM) names them itself
        if horizons is not None:
            model_args.future_bev_horizons = list(horizons)
    if "profile" not in model_args:
        return None
    data_profile = source.get("init_args.profile")
    if model_args.profile is None:
        model_args.profile = data_profile
    elif data_profile is not None and model_args.profile != data_profile:
        return (f"model.init_args.profile={model_args.profile!r} but data.init_args.source.init_args.profile="
                f"{data_profile!r}: the model's input sizes follow its profile; set both to one profile or leave "
                "the model's at null to follow the data")
    return None


USER_ERRORS = (ValueError, OSError, KeyError)  # bad input the messages name; anything else is a bug: traceback


class CommandError(Exception):
    """A run stopped by bad input (its message is one line); ``lightning_cli(one_line_errors=True)``
    raises it in place of the parser's usage page or the traceback."""


def _one_line(text: str) -> str:
    """jsonargparse's multi-line messages (a union's every subtype) as the line that says what is wrong."""
    lines = [ln.strip(" -") for ln in str(text).splitlines() if ln.strip(" -")]
    reasons = [ln for ln in lines if "not accepted" in ln or "Expected" in ln or "does not" in ln.lower()]
    head = lines[0] if lines else str(text)
    return head if not reasons or reasons[-1] == head else f"{head}: {reasons[-1]}"


def lightning_cli(args: list[str], run: bool = True, one_line_errors: bool = False):
    """LightningCLI over the zoo: any PlannerModule, the shared data module, omegaconf configs.
    ``one_line_errors``: a parser error or bad input met while building or running raises
    :class:`CommandError` with one line (no usage page, no traceback), and a run folder the failed
    run created and left without a checkpoint is removed."""
    if not one_line_errors:
        return _build(args, run)
    from jsonargparse import ArgumentError

    try:
        return _build(args, run, exit_on_error=False)
    except ArgumentError as err:
        raise CommandError(_one_line(err)) from err
    except USER_ERRORS as err:
        raise CommandError(f"{_one_line(err)} (--debug shows the traceback)") from err


def _build(args: list[str], run: bool, exit_on_error: bool = True):
    import shlex
    import shutil
    from pathlib import Path

    from lightning.pytorch.cli import LightningCLI, SaveConfigCallback
    from lightning.pytorch.loggers import WandbLogger

    from .data.datamodule import DrivingDataModule
    from .models import PlannerModule

    command_name = argv_name()

    class RunConfig(SaveConfigCallback):
        """The resolved config beside the run, with ``run.json`` (the command and the commit, which a
        release's model card quotes); with wandb also in the run's synced files and its config."""

        log_dir = None

        def setup(self, trainer, pl_module, stage: str) -> None:
            # trainer.log_dir is a collective under DDP: asked by every rank here, not in save_config,
            # which only rank 0 runs (a rank-0-only broadcast would wait for the others forever)
            if not self.already_saved:
                self.log_dir = trainer.log_dir
            super().setup(trainer, pl_module, stage)

        def save_config(self, trainer, pl_module, stage: str) -> None:
            import json
            import shlex

            from ._version import __version__
            from .hub.release import RUN_INFO, source_commit

            if self.log_dir:
                info = {"command": f"{command_name} " + shlex.join(args),
                        "commit": source_commit(), "mapworld": __version__, "stage": stage}
                os.makedirs(self.log_dir, exist_ok=True)
                with open(os.path.join(self.log_dir, RUN_INFO), "w") as f:
                    json.dump(info, f, indent=1)
            if isinstance(trainer.logger, WandbLogger):
                run = trainer.logger.experiment
                self.parser.save(self.config, os.path.join(run.dir, self.config_filename), skip_none=False,
                                 overwrite=True, multifile=False)
                run.config.update(self.config.as_dict(), allow_val_change=True)

    class ZooCLI(LightningCLI):
        release = None  # (release, its config, its weights) of --init_from / --ckpt_path pretrained:NAME

        def subcommands(self) -> dict[str, set[str]]:
            # the parser of the one subcommand being run: jsonargparse builds each from every class
            # signature, about 0.1 s apiece on 2 cores, paid by every command
            every = LightningCLI.subcommands()
            return {args[0]: every[args[0]]} if args and args[0] in every else every

        def add_arguments_to_parser(self, parser) -> None:
            parser.set_defaults({"data": {"class_path": "mapworld.data.datamodule.DrivingDataModule"}})
            parser.add_argument("--recipe", choices=["zoo", "published"], default="zoo",
                                help="zoo: the config's own schedule; published: the model's paper recipe "
                                     "(optimiser, epochs, backbones, batch from the devices; mapworld.models.recipes)")
            parser.add_argument("--save_every_n_steps", type=int, default=25,
                                help="fit: a checkpoint of the newest state (checkpoints/resume.ckpt) every N steps and at the end, "
                                     "and on SIGINT / SIGTERM (0: on a signal only); resume with --ckpt_path last")
            parser.add_argument("--progress_every_n_steps", type=int, default=10,
                                help="fit: where the output is not a terminal, a progress line every N steps")
            parser.add_argument("--init_from", type=str | None, default=None,
                                help="pretrained:NAME (or a release folder): start from a release's weights; in "
                                     "fit the optimiser and the loop start afresh (fine-tuning). validate / test / "
                                     "predict also take --ckpt_path pretrained:NAME (docs/pretrained.md)")

        def before_instantiate_classes(self) -> None:
            from .models.recipes import RecipeError, apply_published

            config = self.config[self.subcommand] if self.subcommand else self.config
            problem = resolve_model_from_data(config)
            if problem:
                self.parser.error(problem)
            if self.subcommand == "fit" and config.get("ckpt_path") == "last":
                self._resume_last(config)
            if config.get("recipe") == "published":
                try:
                    summary = apply_published(config)
                except RecipeError as err:
                    self.parser.error(str(err))
                print(summary or f"recipe: published: {config.get('model.class_path')} has no published recipe; "
                      "the config's settings stay")
            self.release = self._resolve_release(config)

        def _resume_last(self, config) -> None:
            """``fit --ckpt_path last``: the newest checkpoint of the latest run of this config's logger
            folder, continued in that run's own folder (the logger's version is set to it)."""
            from .runs import find_resumable

            logger = config.get("trainer.logger")
            init = logger.get("init_args") if hasattr(logger, "get") else None
            if init is None or "version" not in init:
                self.parser.error("--ckpt_path last: this config's logger has no version folder to resume into; "
                                  "give the checkpoint's path")
            save_dir, name = init.get("save_dir") or ".", init.get("name")
            found = find_resumable(save_dir, name)
            if found is None:
                self.parser.error(f"--ckpt_path last: no run under {Path(save_dir) / (name or '')} has a checkpoint "
                                  "(resume.ckpt or last.ckpt) to resume")
            run_dir, ckpt = found
            init["version"] = run_dir.name
            config["ckpt_path"] = str(ckpt)
            print(f"resuming {ckpt} in {run_dir}")

        def instantiate_trainer(self, **kwargs):
            from lightning.pytorch.callbacks import ProgressBar, RichProgressBar

            from .runs import ProgressLines, RunSummary, SafeStop

            config = self.config_init[self.subcommand] if self.subcommand else self.config_init
            trainer_config = config.get("trainer") or {}
            callbacks = list(kwargs.pop("callbacks", None) or trainer_config.get("callbacks") or [])
            self.safe_stop = SafeStop(config.get("save_every_n_steps", 25))
            self.summary = RunSummary()
            callbacks += [self.safe_stop, self.summary]
            bar = trainer_config.get("enable_progress_bar") is not False
            if bar and not any(isinstance(c, ProgressBar) for c in callbacks):
                if sys.stdout.isatty():
                    callbacks.append(RichProgressBar())
                else:
                    callbacks.append(ProgressLines(config.get("progress_every_n_steps", 10)))
            return super().instantiate_trainer(callbacks=callbacks, **kwargs)

        def _resolve_release(self, config):
            """The release named by ``--init_from`` or ``--ckpt_path pretrained:NAME``, fetched and verified
            before anything is built; a release of another model class stops the run here."""
            from .hub import HubError
            from .hub.load import PREFIX, argument_differences, release_config, release_weights, resolve

            ckpt = config.get("ckpt_path")
            if isinstance(ckpt, str) and ckpt.startswith(PREFIX):
                if self.subcommand == "fit":
                    self.parser.error(f"fit --ckpt_path {ckpt}: ckpt_path resumes the optimiser and loop state, which "
                                      f"a release (weights only) does not have; use --init_from {ckpt}")
                if config.get("init_from"):
                    self.parser.error("give either --ckpt_path pretrained:NAME or --init_from, not both")
                config["ckpt_path"], config["init_from"] = None, ckpt
            spec = config.get("init_from")
            if not spec:
                return None
            try:
                release = resolve(spec)
                release_cfg = release_config(release)
                tensors = release_weights(release)
            except HubError as err:
                self.parser.error(str(err))
            if release_cfg["model"]["class_path"] != config.get("model.class_path"):
                self.parser.error(f"release {release.name} is a {release_cfg['model']['class_path']} (zoo entry "
                                  f"{release.model}); this run's model is {config.get('model.class_path')}: use "
                                  f"--config zoo/{release.model}.yaml")
            run_args = config.get("model.init_args")
            differences = argument_differences(release_cfg["model"].get("init_args") or {},
                                               run_args.as_dict() if hasattr(run_args, "as_dict") else dict(run_args))
            if differences:
                print(f"release {release.name}: this run sets model.init_args differently (release, run): "
                      + ", ".join(f"{k}={a!r} vs {b!r}" for k, (a, b) in differences.items()), file=sys.stderr)
            return release, release_cfg, tensors

        def _apply_release(self) -> None:
            if self.release is None:
                return
            from .hub import HubError
            from .hub.load import fit_weights

            release, release_cfg, tensors = self.release
            try:
                fit_weights(self.model, tensors, release.name, release_cfg)
            except HubError as err:
                print(f"mapworld {self.subcommand}: error: {err}", file=sys.stderr)
                raise SystemExit(2) from None
            print(f"weights: release {release.name} (verified sha256 {release.file('model.safetensors').sha256[:12]})")

        def before_validate(self) -> None:
            self._apply_release()

        def before_test(self) -> None:
            self._apply_release()

        def before_predict(self) -> None:
            self._apply_release()

        def _run_subcommand(self, subcommand: str) -> None:
            # a run stopped by bad input leaves no empty version folder behind
            logger = self.trainer.logger
            folder = Path(logger.log_dir) if logger is not None and getattr(logger, "log_dir", None) else None
            new = [] if folder is None else [p for p in (folder, *folder.parents) if not p.exists()]
            try:
                super()._run_subcommand(subcommand)
                self._finish(subcommand)
            except USER_ERRORS:
                if new and folder.is_dir() and not any(folder.rglob("*.ckpt")) and self.trainer.is_global_zero:
                    shutil.rmtree(folder, ignore_errors=True)
                    for parent in new[1:]:  # the folders this run made above it, where nothing else was put
                        if parent.is_dir() and not any(parent.iterdir()):
                            parent.rmdir()
                raise

        def _finish(self, subcommand: str) -> None:
            """The summary as the last lines; after a signal, the command that resumes and its exit code."""
            from .runs import SIGNAL_EXIT

            stopped = self.safe_stop.signal if subcommand == "fit" else None
            hint = None
            if stopped is not None:
                hint = f"{command_name} {shlex.join(self._resume_args())}"
            self.summary.summarise(self.trainer, subcommand, stopped, hint)
            if stopped is not None:
                raise SystemExit(SIGNAL_EXIT[stopped])

        def _resume_args(self) -> list[str]:
            kept, skip = [], False
            for a in args:
                if skip:
                    skip = False
                    continue
                if a.startswith("--ckpt_path"):
                    skip = "=" not in a
                    continue
                kept.append(a)
            return [*kept, "--ckpt_path", "last"]

        def before_fit(self) -> None:
            if not getattr(self.model, "trainable", True):
                print(f"{type(self.model).__name__} has nothing to train; use validate, test or predict")
                raise SystemExit(0)
            self._apply_release()

    # the command line goes in as sys.argv (LightningCLI warns when given args while sys.argv has any)
    argv, sys.argv = sys.argv, [argv_name(), *args]
    try:
        return ZooCLI(PlannerModule, DrivingDataModule, subclass_mode_model=True, subclass_mode_data=True,
                      parser_kwargs={"parser_mode": "omegaconf", "exit_on_error": exit_on_error},
                      seed_everything_default=0, save_config_callback=RunConfig, save_config_kwargs={"overwrite": True},
                      args=None, run=run)
    finally:
        sys.argv = argv


def argv_name() -> str:
    """The command as the user typed it (``mapworld`` or ``lightning``), for usage lines and run.json."""
    name = os.path.basename(sys.argv[0]) if sys.argv else "mapworld"
    return name if name in ("mapworld", "lightning") else "mapworld"


def data_from_configs(paths: list[str]):
    """The data module that ``lightning fit --config P1 --config P2 ...`` would build (the ``data``
    sections of the configs merged, later ones overriding; the default data module where none has
    one), without building the model."""
    from jsonargparse import ArgumentParser
    from lightning.pytorch import LightningDataModule
    from omegaconf import OmegaConf

    sections = [OmegaConf.load(p).get("data") for p in paths]
    parser = ArgumentParser(exit_on_error=False)
    parser.add_subclass_arguments(LightningDataModule, "data", required=True)
    # layered one by one as the CLI layers --config files (a later class_path keeps only the
    # earlier init_args the new class accepts)
    config = parser.parse_object({"data": {"class_path": "mapworld.data.datamodule.DrivingDataModule"}})
    for section in sections:
        if section is not None:
            config = parser.parse_object({"data": OmegaConf.to_container(section)}, config)
    return parser.instantiate(config).data
