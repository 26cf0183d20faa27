"""What every ``fit|validate|test|predict`` run gets from the zoo's CLI, whatever its config says:

* :class:`SafeStop`: a checkpoint of the newest state every ``save_every_n_steps`` steps, at the
  end of the run and on SIGINT / SIGTERM (taken after the step in progress, so the state is whole), then a clean stop
  whose message says how to resume (``--ckpt_path last``); the RNG states go with it, so a resumed
  run continues as the uninterrupted one would.
* :class:`ProgressLines`: where the output is not a terminal (a log file, CI, nohup), plain lines
  at a fixed interval of steps (step, rate, ETA, loss) instead of a redrawn bar.
* :class:`RunSummary`: the last lines a person reads: the key metrics and where the run wrote its
  checkpoints, scores and images.
* :func:`find_resumable`: the run folder and checkpoint ``--ckpt_path last`` resumes, so the run
  continues in its own folder.
"""

from __future__ import annotations

import os
import random
import signal
import sys
import time
from pathlib import Path

import lightning as L
import numpy as np
import torch

from .progress import duration

RESUME_NAME = "resume.ckpt"  # the newest state: every save_every_n_steps steps and at a signal
SUMMARY_KEYS = ("pdms", "epdms", "nc", "dac", "ep", "ttc", "comfort", "l2_avg", "mm_coverage")
SIGNAL_EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}


def checkpoint_dir(trainer: L.Trainer) -> Path:
    callback = trainer.checkpoint_callback
    if callback is not None and getattr(callback, "dirpath", None):
        return Path(callback.dirpath)
    return Path(trainer.log_dir or trainer.default_root_dir) / "checkpoints"


class SafeStop(L.Callback):
    """Interval and signal checkpoints (module docstring). ``every``: steps between checkpoints (0: on
    a signal only, not at the end either)."""

    def __init__(self, every: int = 25):
        if every < 0:
            raise ValueError(f"save_every_n_steps={every}: expected >= 0 (0 saves on a signal only)")
        self.every = every
        self.signal: int | None = None
        self.saved: Path | None = None
        self._saved_step = -1
        self._previous: dict = {}
        self._rng: dict | None = None

    def _handler(self, signum, frame) -> None:
        if self.signal is not None:  # a second signal: stop now, as the user asks
            raise KeyboardInterrupt
        self.signal = signum
        print(f"\n{signal.Signals(signum).name}: saving a checkpoint after this step, then stopping "
              "(send it again to stop at once)", file=sys.stderr, flush=True)

    def on_train_start(self, trainer, pl_module) -> None:
        if self._rng is not None:  # resumed: continue the random streams where the checkpoint left them
            set_rng_states(self._rng)
            self._rng = None
        for signum in SIGNAL_EXIT:
            try:
                self._previous[signum] = signal.signal(signum, self._handler)
            except ValueError:  # not the main thread: the signals stay with their owner
                pass

    def _restore_handlers(self) -> None:
        for signum, previous in self._previous.items():
            signal.signal(signum, previous)
        self._previous = {}

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        interval = self.every and trainer.global_step % self.every == 0
        signalled = self.signal is not None
        if trainer.world_size > 1:  # every rank saves and stops at the same step, whichever got the signal
            signalled = trainer.strategy.reduce_boolean_decision(signalled, all=False)
            if signalled and self.signal is None:
                self.signal = signal.SIGTERM
        if not signalled and not interval:
            return
        self.save(trainer)
        if signalled:
            trainer.should_stop = True

    def save(self, trainer) -> None:
        folder = checkpoint_dir(trainer)
        if trainer.is_global_zero:
            folder.mkdir(parents=True, exist_ok=True)
        tmp = folder / (RESUME_NAME + ".tmp")
        trainer.save_checkpoint(tmp, weights_only=False)  # the whole state: a resume needs it
        if trainer.is_global_zero:
            os.replace(tmp, folder / RESUME_NAME)
        self.saved, self._saved_step = folder / RESUME_NAME, trainer.global_step

    def on_train_end(self, trainer, pl_module) -> None:
        self._restore_handlers()
        if self.every and self._saved_step != trainer.global_step:  # the end of the run is the newest state too
            self.save(trainer)

    def on_exception(self, trainer, pl_module, exception) -> None:
        self._restore_handlers()

    def state_dict(self) -> dict:
        return {"rng": rng_states()}

    def load_state_dict(self, state_dict: dict) -> None:
        self._rng = state_dict.get("rng")


def rng_states() -> dict:
    """torch's, numpy's and Python's global random states as tensors and numbers (a checkpoint then
    still loads with ``weights_only=True``)."""
    name, keys, pos, has_gauss, gauss = np.random.get_state()
    version, internal, py_gauss = random.getstate()
    return {"torch": torch.get_rng_state(),
            "numpy": {"name": name, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                      "has_gauss": int(has_gauss), "gauss": float(gauss)},
            "python": {"version": version, "state": torch.tensor(internal, dtype=torch.int64),
                       "gauss": py_gauss}}


def set_rng_states(states: dict) -> None:
    torch.set_rng_state(states["torch"])
    n = states["numpy"]
    np.random.set_state((n["name"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["gauss"]))
    p = states["python"]
    random.setstate((p["version"], tuple(int(v) for v in p["state"].tolist()), p["gauss"]))


class ProgressLines(L.Callback):
    """Plain progress lines every ``every`` training steps, and one per evaluation at its end, for
    output that is not a terminal (a log file, CI, nohup)."""

    def __init__(self, every: int = 10, stream=None):
        if every < 1:
            raise ValueError(f"progress_every_n_steps={every}: expected >= 1")
        self.every = every
        self.stream = stream
        self._t0 = self._step0 = None

    def _print(self, text: str) -> None:
        print(text, file=self.stream or sys.stdout, flush=True)

    def setup(self, trainer, pl_module, stage: str) -> None:
        bar = trainer.progress_bar_callback  # Lightning's default bar would redraw itself into the log
        if bar is not None:
            bar.disable()

    def on_train_start(self, trainer, pl_module) -> None:
        self._t0, self._step0 = time.perf_counter(), trainer.global_step

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        step = trainer.global_step
        if step % self.every or not trainer.is_global_zero:
            return
        elapsed = time.perf_counter() - self._t0
        rate = (step - self._step0) / elapsed if elapsed > 0 else 0.0
        total = total_steps(trainer)
        loss = outputs.get("loss") if isinstance(outputs, dict) else outputs
        parts = [f"fit: step {step}" + (f"/{total} ({100 * step / total:.0f} %)" if total else ""),
                 f"{rate:.2f} it/s"]
        if total and rate > 0:
            parts.append(f"ETA {duration((total - step) / rate)}")
        if isinstance(loss, torch.Tensor):
            parts.append(f"loss {float(loss):.4g}")
        self._print(", ".join(parts))

    def _evaluation_end(self, trainer, stage: str) -> None:
        if trainer.sanity_checking or not trainer.is_global_zero:
            return
        metrics = {k.split("/", 1)[1]: float(v) for k, v in trainer.callback_metrics.items()
                   if k.startswith(f"{stage}/") and k.split("/", 1)[1] in SUMMARY_KEYS}
        shown = ", ".join(f"{k} {v:.3f}" for k, v in metrics.items())
        self._print(f"{stage}: step {trainer.global_step}, {shown or 'done'}")

    def on_validation_end(self, trainer, pl_module) -> None:
        self._evaluation_end(trainer, "val")

    def on_test_end(self, trainer, pl_module) -> None:
        self._evaluation_end(trainer, "test")


def total_steps(trainer) -> int | None:
    total = trainer.estimated_stepping_batches
    return int(total) if total not in (None, float("inf")) and total == total else None


class RunSummary(L.Callback):
    """The end-of-run summary: the stage's key metrics and the paths of what it wrote."""

    def __init__(self, stream=None):
        self.stream = stream
        self.lines: list[str] = []

    def summarise(self, trainer, stage: str, stopped_by: int | None = None, resume_hint: str | None = None) -> list[str]:
        log_dir = trainer.log_dir  # a collective under DDP: every rank asks, rank 0 prints
        if not trainer.is_global_zero:
            return []
        run_dir = Path(log_dir) if log_dir else None
        lines = [f"{stage}: finished" if stopped_by is None else
                 f"{stage}: stopped by {signal.Signals(stopped_by).name} at step {trainer.global_step}"]
        scores_stage = {"fit": "val", "validate": "val", "test": "test"}.get(stage)
        metrics = {k.split("/", 1)[1]: float(v) for k, v in trainer.callback_metrics.items()
                   if scores_stage and k.startswith(f"{scores_stage}/") and k.split("/", 1)[1] in SUMMARY_KEYS}
        if metrics:
            lines.append(f"  {scores_stage} ({'last validation' if stage == 'fit' else 'whole split'}): "
                         + ", ".join(f"{k} {v:.4f}" for k, v in metrics.items()))
        if run_dir is not None:
            lines.append(f"  run folder: {run_dir}")
            if stage == "fit":
                folder = checkpoint_dir(trainer)
                found = sorted(p.name for p in folder.glob("*.ckpt")) if folder.is_dir() else []
                best = getattr(trainer.checkpoint_callback, "best_model_path", "") or ""
                lines.append(f"  checkpoints: {folder} ({', '.join(found) or 'none'})"
                             + (f"; best: {Path(best).name}" if best else ""))
            for sub in ("val_scores", "test_scores", "bev"):
                if (run_dir / sub).is_dir():
                    lines.append(f"  {sub}: {run_dir / sub}")
        if resume_hint:
            lines.append(f"  resume: {resume_hint}")
        self.lines = lines
        for line in lines:
            print(line, file=self.stream or sys.stdout, flush=True)
        return lines


def find_resumable(save_dir: str | Path, name: str | None) -> tuple[Path, Path] | None:
    """(the run folder, its newest checkpoint) of the latest ``version_*`` under ``save_dir/name``
    holding one: of ``resume.ckpt`` and ``last*.ckpt`` the one at the highest step (``resume.ckpt``
    on a tie: it is taken inside the loop, where the epoch's position is exact); None if there is none."""
    base = Path(save_dir) / (name or "")
    versions = sorted((p for p in base.glob("version_*") if p.is_dir() and p.name[8:].isdigit()),
                      key=lambda p: int(p.name[8:]), reverse=True)
    for run in versions:
        found = [p for p in (run / "checkpoints").glob("*.ckpt") if p.name == RESUME_NAME or p.name.startswith("last")]
        if found:
            return run, max(found, key=lambda p: (checkpoint_step(p), p.name == RESUME_NAME))
    return None


def checkpoint_step(path: Path) -> int:
    """The ``global_step`` a Lightning checkpoint holds (memory-mapped: the weights are not read)."""
    try:
        return int(torch.load(path, map_location="cpu", mmap=True, weights_only=True).get("global_step", -1))
    except Exception:  # noqa: BLE001 - an unreadable file is never the one to resume
        return -1
