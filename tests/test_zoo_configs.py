"""Every zoo entry and every overlay in configs/ runs through the CLI (parametrised over the files),
layered on the tiny world."""

import json
import pathlib
import subprocess
import sys

import pytest

from mapworld.cli import main
from mapworld.leaderboard import trains

ROOT = pathlib.Path(__file__).parents[1]
ZOO = sorted((ROOT / "zoo").glob("*.yaml"))
TINY = str(ROOT / "configs" / "data" / "world_tiny.yaml")
OVERLAYS = sorted(p for p in (ROOT / "configs").rglob("*.yaml")
                  if "entries:" not in p.read_text()  # leaderboard configs list runs, they are not Lightning configs
                  and p.parent.name != "protocols"  # benchmark protocols are specs (tests/test_leaderboard.py)
                  and "NavsimSource" not in p.read_text()  # NAVSIM data: tests/test_navsim.py runs it on its fixture
                  and str(p) != TINY)  # every run below layers it: its own run is the ego_mlp zoo entry's test
# a CPU test machine runs GPU recipes on the CPU in full precision
ON_THIS_MACHINE = ("--trainer.accelerator=cpu", "--trainer.devices=1", "--trainer.strategy=auto",
                   "--trainer.precision=32-true")


def _zoo_entry_of(overlay: pathlib.Path) -> pathlib.Path:
    """The zoo entry an overlay's header names (``# zoo: zoo/<model>.yaml``)."""
    for line in overlay.read_text().splitlines():
        if line.startswith("# zoo:"):
            return ROOT / line.split(":", 1)[1].strip()
    raise AssertionError(f"{overlay.relative_to(ROOT)}: no '# zoo: zoo/<model>.yaml' line names the entry it layers on")


def _run(command, configs, tmp_path, *extra):
    layers = [a for c in configs for a in ("--config", str(c))]
    # resume.ckpt only on a signal: one checkpoint less per fit (MAP-World's is 570 MB)
    main([command, *layers, "--config", TINY, f"--trainer.default_root_dir={tmp_path}",
          f"--trainer.logger.init_args.save_dir={tmp_path}", "--trainer.enable_progress_bar=false",
          *(["--save_every_n_steps=0"] if command == "fit" else []), *extra])


def _fit_validate_test_predict(configs, tmp_path, capsys, *extra, commands=("test", "predict"), checkpoints=True):
    """fit (one optimiser step, a 1-batch epoch validated on the whole 8-scene tiny val split; no sanity check, which
    would score 2 val batches of the same untrained model), then ``commands``; an entry with nothing to train runs
    ``validate`` instead of fit. ``checkpoints=False``: fit without ModelCheckpoint (an overlay that changes neither
    the callbacks nor the logger writes the files its zoo entry's test writes: MAP-World's are 0.57 GB each).
    Returns nothing: the outputs are checked."""
    if trains(configs[:1]):
        no_checkpoints = () if checkpoints else ("--trainer.callbacks=[]", "--trainer.enable_checkpointing=false")
        _run("fit", configs, tmp_path, "--trainer.max_steps=1", "--trainer.limit_train_batches=1",
             "--trainer.val_check_interval=1.0", "--trainer.limit_val_batches=null", "--trainer.num_sanity_val_steps=0",
             *no_checkpoints, *extra)
        assert bool(list(tmp_path.rglob("*.ckpt"))) == checkpoints, "fit writes its checkpoints"
    else:
        with pytest.raises(SystemExit) as done:  # nothing to train: say so, exit 0
            _run("fit", configs, tmp_path, "--trainer.max_steps=2", *extra)
        assert done.value.code == 0 and "nothing to train" in capsys.readouterr().out
        commands = ("validate", *commands)
    for command in commands:
        _run(command, configs, tmp_path, "--trainer.limit_val_batches=null", "--trainer.limit_test_batches=null", *extra)
    _check_outputs(tmp_path, stages={"val_scores"} | ({"test_scores"} if "test" in commands else set()))


def _check_outputs(tmp_path, stages):
    summaries = sorted(tmp_path.rglob("summary.json"))
    assert {s.parent.name for s in summaries} == set(stages)
    scenes = {(s.parent.name, json.loads(s.read_text())["scenes"]) for s in summaries}
    assert all((stage, 8) in scenes for stage in stages)  # validation and test see whole splits
    assert list(tmp_path.rglob("config.yaml")), "the resolved config is saved with the run"


@pytest.mark.parametrize("config", ZOO, ids=[p.stem for p in ZOO])
def test_zoo_entry_fits_validates_tests_and_predicts(config, tmp_path, capsys):
    _fit_validate_test_predict([config], tmp_path, capsys)


@pytest.mark.parametrize("overlay", [pytest.param(p, marks=pytest.mark.slow) if p.parent.name == "recipes" else p
                                     for p in OVERLAYS], ids=[str(p.relative_to(ROOT / "configs")) for p in OVERLAYS])
def test_overlay_on_its_zoo_entry_fits_validates_tests_and_predicts(overlay, tmp_path, capsys):
    # an ablation changes the model only: fit (and validate) it; its zoo entry runs test, predict and checkpoints
    ablation = overlay.parent.name == "ablations"
    text = overlay.read_text()
    checkpoints = any(word in text for word in ("callbacks", "checkpoint", "logger"))  # else as its zoo entry's
    # a recipe's published batch (MAP-World: 256) would take the whole 64-scene tiny train split: 8 scenes do
    fewer = ("--data.init_args.source.init_args.world.train_size=8",) if overlay.parent.name == "recipes" else ()
    _fit_validate_test_predict([_zoo_entry_of(overlay), overlay], tmp_path, capsys, *ON_THIS_MACHINE, *fewer,
                               commands=() if ablation else ("test", "predict"), checkpoints=checkpoints)
    if "WandbLogger" in text:
        runs = list((tmp_path / "wandb").glob("offline-run-*"))
        assert runs, "wandb logs offline unless the user opts in"
        assert list(tmp_path.rglob("files/val_scores/summary.json")), "scores are written into the wandb run"
        assert list(tmp_path.rglob("files/config.yaml")), "the resolved config goes with the wandb run"


def test_without_a_logger_scores_go_under_default_root_dir(tmp_path, monkeypatch):
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    root = tmp_path / "root"
    main(["fit", "--config", str(ROOT / "zoo" / "ego_mlp.yaml"), "--config", TINY, "--trainer.fast_dev_run=true",
          f"--trainer.default_root_dir={root}", "--trainer.enable_progress_bar=false"])
    assert list(root.rglob("val_scores/summary.json")), "fast_dev_run has no logger: the scores go under default_root_dir"
    assert not list(cwd.iterdir()), "nothing in the current directory"


def test_unknown_config_key_fails_before_running(tmp_path, capsys):
    with pytest.raises(SystemExit) as err:
        main(["validate", "--config", str(ZOO[0]), "--config", TINY, "--model.init_args.no_such_key=1"])
    assert err.value.code != 0 and "no_such_key" in capsys.readouterr().err


def test_lightning_alias_in_a_subprocess(tmp_path):
    # the console script as pip writes it: sys.argv[0] ends in "lightning"
    script = tmp_path / "lightning"
    script.write_text("from mapworld.cli import lightning_main\nlightning_main()\n")
    cmd = [sys.executable, str(script)]
    ok = subprocess.run([*cmd, "validate", "--config", str(ROOT / "zoo" / "constant_velocity.yaml"), "--config", TINY,
                         f"--trainer.logger.init_args.save_dir={tmp_path}", "-v"], capture_output=True, text=True,
                        cwd=tmp_path, timeout=300)
    assert ok.returncode == 0, ok.stderr[-2000:]
    assert "val/pdms" in ok.stdout
    assert "💡 Tip:" in ok.stdout + ok.stderr, "-v shows what is filtered by default"
    [info] = list(tmp_path.rglob("run.json"))
    assert json.loads(info.read_text())["command"].startswith("lightning validate --config "), "the command as typed"
    other = subprocess.run([*cmd, "login"], capture_output=True, text=True, timeout=120)
    assert other.returncode == 2 and "lightning-sdk" in other.stderr


@pytest.mark.slow
def test_two_process_ddp_fit_and_unrepeated_evaluation(tmp_path):
    """A real 2-process gloo DDP run of the CLI; 7 val scenes over 2 ranks are scored once each."""
    cmd = [sys.executable, "-m", "mapworld", "fit", "--config", str(ROOT / "zoo" / "ego_mlp.yaml"), "--config", TINY,
           "--data.init_args.source.init_args.world.val_size=7", "--trainer.strategy=ddp", "--trainer.devices=2",
           "--trainer.max_epochs=1", "--trainer.enable_progress_bar=false",
           f"--trainer.logger.init_args.save_dir={tmp_path}"]
    run = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    [summary] = list(tmp_path.rglob("val_scores/summary.json"))
    assert json.loads(summary.read_text())["scenes"] == 7
    rows = (summary.parent / "per_scene.csv").read_text().splitlines()[1:]
    assert len({r.split(",")[0] for r in rows}) == 7 == len(rows)
    info = json.loads((summary.parents[1] / "run.json").read_text())  # written by rank 0 without a collective
    assert info["command"].startswith("mapworld fit --config") and info["stage"] == "fit"


def test_model_profile_follows_the_data_and_a_mismatch_stops_before_running(capsys):
    from mapworld.lightning_cli import lightning_cli

    cli = lightning_cli(["--config", str(ROOT / "zoo" / "transfuser.yaml"), "--config", TINY], run=False)
    assert cli.model.profile == "tiny" and cli.model.hparams.profile == "tiny"
    with pytest.raises(SystemExit) as err:
        main(["validate", "--config", str(ROOT / "zoo" / "transfuser.yaml"), "--config", TINY,
              "--model.init_args.profile=default"])
    message = capsys.readouterr().err
    assert err.value.code != 0
    assert "model.init_args.profile='default' but data.init_args.source.init_args.profile='tiny'" in message
