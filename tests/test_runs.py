"""A fit as a user runs it (a subprocess, its output redirected to a file): progress lines, the summary
as the last lines, no warnings; interrupted by SIGINT / SIGTERM between interval checkpoints and resumed
with ``--ckpt_path last`` in its own folder (that fit in the test's process), it ends with the
uninterrupted run's weights."""

import os
import pathlib
import signal
import subprocess
import sys

import helpers
import pytest
import torch

ROOT = pathlib.Path(__file__).parents[1]
TINY = str(ROOT / "configs" / "data" / "world_tiny.yaml")
STEPS = 12  # 32 train scenes, 8 batches an epoch: the run crosses an epoch end (and its validation)
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("runs")]  # five fits (three processes), one worker: first


def _command(save_dir, *extra):
    return [sys.executable, "-m", "mapworld", "fit", "--config", str(ROOT / "zoo" / "ego_mlp.yaml"), "--config", TINY,
            "--data.init_args.source.init_args.world.train_size=32", "--trainer.max_epochs=-1", f"--trainer.max_steps={STEPS}",
            f"--trainer.logger.init_args.save_dir={save_dir}", "--save_every_n_steps=5", "--progress_every_n_steps=2",
            *extra]


def _weights(path):
    return torch.load(path, map_location="cpu", weights_only=False)["state_dict"]


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    """The uninterrupted run, its output in a file (not a terminal)."""
    folder = tmp_path_factory.mktemp("straight")
    with open(folder / "out.log", "w") as log:
        done = subprocess.run(_command(folder), stdout=log, stderr=subprocess.STDOUT, text=True, cwd=folder, timeout=600)
    assert done.returncode == 0, (folder / "out.log").read_text()[-3000:]
    return folder


def test_a_logged_fit_prints_progress_lines_and_ends_with_its_summary(straight):
    lines = (straight / "out.log").read_text().splitlines()
    progress = [ln for ln in lines if ln.startswith("fit: step ")]
    assert [ln.split(",")[0] for ln in progress] == [f"fit: step {s}/{STEPS} ({100 * s / STEPS:.0f} %)"
                                                     for s in range(2, STEPS + 1, 2)]
    assert all(" it/s" in ln and "ETA" in ln and "loss " in ln for ln in progress[:-1])
    assert not any("warn" in ln.lower() or "Tip:" in ln for ln in lines), "quiet without -v"
    start = max(i for i, ln in enumerate(lines) if ln == "fit: finished")
    summary = lines[start:]
    run = straight / "ego_mlp" / "version_0"
    assert summary[1].startswith("  val (last validation): pdms ")
    assert summary[2] == f"  run folder: {run}"
    assert summary[3].startswith(f"  checkpoints: {run / 'checkpoints'} (") and "last.ckpt" in summary[3]
    assert summary[4] == f"  val_scores: {run / 'val_scores'}"
    # the validation scores are the validation's (after step 8), never the sanity check's
    assert (run / "val_scores" / "summary.json").is_file()
    assert [ln for ln in lines if ln.startswith("val: step")] == [ln for ln in lines if ln.startswith("val: step 8,")]


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupted_fit_saves_and_resumes_to_the_uninterrupted_weights(straight, tmp_path, signum, capsys):
    proc = subprocess.Popen(_command(tmp_path), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            cwd=tmp_path, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    seen = []
    for line in proc.stdout:
        seen.append(line)
        if line.startswith("fit: step 6/"):  # between the interval checkpoints at 5 and 10
            proc.send_signal(signum)
    assert proc.wait(timeout=600) == {signal.SIGINT: 130, signal.SIGTERM: 143}[signum], "".join(seen)[-3000:]
    out = "".join(seen)
    run = tmp_path / "ego_mlp" / "version_0"
    stopped = next(ln for ln in seen if ln.startswith(f"fit: stopped by {signum.name} at step "))
    step = int(stopped.rsplit(" ", 1)[1])
    assert 6 < step < 10, out[-3000:]
    assert "resume: " in out and "--ckpt_path last" in out
    assert torch.load(run / "checkpoints" / "resume.ckpt", map_location="cpu", weights_only=False)["global_step"] == step
    # the resumed fit needs no signal: run in this process (no second interpreter start), as mapworld runs it
    resumed = helpers.run_cli(capsys, *_command(tmp_path, "--ckpt_path", "last")[3:])
    assert resumed.returncode == 0, resumed.stdout[-3000:] + resumed.stderr[-3000:]
    assert f"resuming {run / 'checkpoints' / 'resume.ckpt'} in {run}" in resumed.stdout
    assert sorted(p.name for p in (tmp_path / "ego_mlp").iterdir()) == ["version_0"], "it continues in its own folder"
    first = [ln for ln in resumed.stdout.splitlines() if ln.startswith("fit: step ")][0]
    assert first.startswith(f"fit: step {step + (step % 2 or 2)}/"), first
    # resume.ckpt holds the newest state: at the end of a run, the final weights
    want = _weights(straight / "ego_mlp" / "version_0" / "checkpoints" / "resume.ckpt")
    got = _weights(run / "checkpoints" / "resume.ckpt")
    assert max((want[k] - got[k]).abs().max().item() for k in want) <= 1e-6
