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


def lightning_cli(args: list[str], run: bool = True):
    """LightningCLI over the zoo: any PlannerModule, the shared data module, omegaconf configs."""
    from lightning.pytorch.cli import LightningCLI, SaveConfigCallback
    from lightning.pytorch.loggers import WandbLogger

    from .data.datamodule import DrivingDataModule
    from .models import PlannerModule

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
                info = {"command": "mapworld " + shlex.join(sys.argv[1:] if args is None else args),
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

        def add_arguments_to_parser(self, parser) -> None:
            parser.set_defaults({"data": {"class_path": "mapworld.data.datamodule.DrivingDataModule"}})
            parser.add_argument("--recipe", choices=["zoo", "published"], default="zoo",
                                help="zoo: the config's own schedule; published: the model's paper recipe "
                                     "(optimiser, epochs, backbones, batch from the devices; mapworld.models.recipes)")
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
            if config.get("recipe") == "published":
                try:
                    summary = apply_published(config)
                except RecipeError as err:
                    self.parser.error(str(err))
                print(summary or f"recipe: published: {config.get('model.class_path')} has no published recipe; "
                      "the config's settings stay")
            self.release = self._resolve_release(config)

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

        def before_fit(self) -> None:
            if not getattr(self.model, "trainable", True):
                print(f"{type(self.model).__name__} has nothing to train; use validate, test or predict")
                raise SystemExit(0)
            self._apply_release()

    return ZooCLI(PlannerModule, DrivingDataModule, subclass_mode_model=True, subclass_mode_data=True,
                  parser_kwargs={"parser_mode": "omegaconf"}, seed_everything_default=0,
                  save_config_callback=RunConfig, save_config_kwargs={"overwrite": True}, args=args, run=run)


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
