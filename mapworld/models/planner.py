"""``PlannerModule``: the LightningModule every zoo entry shares.

A planner maps a batch to a :data:`PlannerOutput` dict:

* ``trajectory`` (B, 8, 3): the final plan, rear-axle poses at 0.5 ... 4 s in the ego frame;
* ``modes`` (B, K, 8, 3) and ``mode_probs`` (B, K), optional: multi-modal output;
* further keys (BEV or agent predictions) as a model documents them; a privileged planner
  that ran PDM-Closed may return its result as ``pdm_closed`` so scoring does not run it again.

Validation and test run the metric suite once per epoch (docs/metrics.md): PDMS and EPDMS with
EC (the planner is also run on the frame 0.5 s earlier, ``features.prev``), open-loop and
multi-modal metrics, logged under ``val/`` or ``test/`` and written as ``per_scene.csv`` and
``summary.json`` in ``<log_dir>/<stage>_scores/``. ``predict`` returns tokens with trajectories.
Learned planners implement :meth:`PlannerModule.loss`; planners with nothing to learn set
``trainable = False``.

Optimiser recipe (shared, so every planner's YAML sets it the same way): Adam (AdamW when
``weight_decay`` > 0) at ``lr``; ``lr_schedule`` ``constant`` (NAVSIM's recipe) or ``cosine``
(decay to 0 over the run's optimiser steps, ``trainer.estimated_stepping_batches``), both after
``warmup_steps`` (plus ``warmup_epochs`` epochs) of linear warm-up, stepped every batch;
``schedule_epochs`` sets the cosine's horizon in epochs when it differs from the run's length
(WoTE's schedule spans 100 epochs of a 30-epoch run). LightningCLI's own ``optimizer:`` /
``lr_scheduler:`` config keys replace this recipe entirely when given. The optimiser runs PyTorch's
fused kernel where it can (the same update in one pass over the parameters: on 2 CPU cores the
per-tensor loop was 44 % of a MAP-World training step at the tiny profile), and the per-tensor loop
where Lightning forbids the fused one (gradient clipping under mixed precision) or the device has none.
"""

from __future__ import annotations

import functools
import math
import shutil
from pathlib import Path

import lightning as L
import torch
from lightning.pytorch.loggers import WandbLogger

from ..data.contract import Dims, validate_keys
from ..metrics.suite import MetricSuite

PlannerOutput = dict[str, torch.Tensor]
LR_SCHEDULES = ("constant", "cosine")
FUSED_DEVICES = ("cpu", "cuda")  # devices whose fused Adam kernels PyTorch ships on every platform


def lr_factor(step: int, total_steps: int, warmup_steps: int, schedule: str) -> float:
    """The multiplier on the base lr at optimiser step ``step``: linear warm-up over
    ``warmup_steps``, then 1 (``constant``) or 0.5 (1 + cos(pi p)) with p the fraction of the
    remaining steps done (``cosine``)."""
    if step < warmup_steps:
        return (step + 1) / warmup_steps
    if schedule == "constant":
        return 1.0
    p = min(1.0, (step - warmup_steps) / max(1, total_steps - warmup_steps))
    return 0.5 * (1.0 + math.cos(math.pi * p))


class PlannerModule(L.LightningModule):
    """Shared steps of every planner; subclasses implement :meth:`plan` (and :meth:`loss`)."""

    trainable = True
    inputs: tuple[str, ...] = ()  # contract keys plan() reads, checked before every step
    targets: tuple[str, ...] = ()  # contract keys loss() reads, checked before every training step

    def __init__(self, human_penalty_filter: bool = True, max_scored_modes: int = 6, bev_images: int = 4,
                 lr: float = 1e-4, weight_decay: float = 0.0, lr_schedule: str = "constant", warmup_steps: int = 0,
                 warmup_epochs: float = 0.0, schedule_epochs: float | None = None):
        super().__init__()
        if lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"lr_schedule: unknown schedule {lr_schedule!r}; choose from {', '.join(LR_SCHEDULES)}")
        if warmup_epochs < 0 or (schedule_epochs is not None and schedule_epochs <= 0):
            raise ValueError(f"warmup_epochs={warmup_epochs}, schedule_epochs={schedule_epochs}: expected >= 0 and > 0")
        self.lr, self.weight_decay, self.lr_schedule, self.warmup_steps = lr, weight_decay, lr_schedule, warmup_steps
        self.warmup_epochs, self.schedule_epochs = warmup_epochs, schedule_epochs
        self.bev_images = bev_images
        # validation scores PDMS alone: it chooses the checkpoint and draws the validation curve, and EPDMS would
        # plan every scene a second time (the earlier frame, for EC); the test scores both
        self.metrics = torch.nn.ModuleDict({stage: MetricSuite(human_penalty_filter, max_scored_modes,
                                                               epdms=stage == "test") for stage in ("val", "test")})

    # -- what a planner provides ----------------------------------------------------------------
    def plan(self, batch: dict) -> PlannerOutput:
        """The planner's output for a collated batch (see the module docstring)."""
        raise NotImplementedError

    def plan_earlier(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor] | None:
        """(plan, initial state) on the frame 0.5 s earlier, for EC; None where it cannot plan there.

        Sensor planners read only ``features``, so by default the planner is run on
        ``features.prev`` (which has the same feature keys) in that frame.
        """
        prev = batch["features"].get("prev")
        if prev is None:
            return None
        return self.plan({"features": prev})["trajectory"], prev["ego_state"]

    def loss(self, output: PlannerOutput, batch: dict) -> dict[str, torch.Tensor]:
        """Loss terms; ``loss`` is the total that is optimised."""
        raise NotImplementedError(f"{type(self).__name__} has nothing to learn")

    @property
    def input_dims(self) -> Dims:
        """Sizes of the profile-dependent keys this planner was built for (fixed-size keys need none)."""
        return Dims(H=0, W=0)

    def check_batch(self, batch: dict, training: bool = False) -> None:
        """The contract validator on the keys this planner reads, so a bad batch fails with the key's
        name rather than a shape error inside a layer."""
        paths = self.inputs + (self.targets if training else ())
        profile = getattr(self, "profile", None)
        validate_keys(batch, paths, self.input_dims, context=f" (model built for profile {profile!r})" if profile else "")

    def on_fit_start(self) -> None:
        """Check the first training sample for every key :meth:`loss` and :meth:`plan` read before the first
        step, so that data without a target (a cache written before the key existed, a source that cannot
        build it) stops the run naming the key, not after the sanity check or mid-epoch."""
        datamodule = getattr(self.trainer, "datamodule", None)
        if not self.trainable or not hasattr(datamodule, "dataset"):
            return
        from ..data.contract import collate

        sample = datamodule.dataset("train")[0]
        hint = (" — the training data does not provide what this model learns from; a feature cache written "
                "before the key existed must be rebuilt (`mapworld data cache ...`, docs/sensors.md)")
        validate_keys(collate([sample]), self.inputs + self.targets, self.input_dims, context=hint)

    def configure_optimizers(self):
        """The shared recipe (see the module docstring)."""
        cls = torch.optim.AdamW if self.weight_decay > 0 else torch.optim.Adam
        optimizer = cls(self.parameters(), lr=self.lr, weight_decay=self.weight_decay, fused=self._fused_optimizer())
        if self.lr_schedule == "constant" and self.warmup_steps == 0 and self.warmup_epochs == 0:
            return optimizer
        estimate = self.trainer.estimated_stepping_batches
        # that sets the training loader up now, before a resumed fit restores its loop state, and the fit loop
        # then never loads the loader's position: a mid-epoch resume would start the epoch's order again. Dropped,
        # the loader is set up again after the restore (tests/test_leaderboard.py, the interrupted run).
        self.trainer.fit_loop._combined_loader = None
        if not math.isfinite(estimate):  # max_epochs=-1 and no max_steps: only a step-based warm-up is defined
            if self.lr_schedule == "cosine" or self.warmup_epochs or self.schedule_epochs is not None:
                raise ValueError(f"lr_schedule={self.lr_schedule!r}, warmup_epochs={self.warmup_epochs}, "
                                 f"schedule_epochs={self.schedule_epochs} need a run of known length: set "
                                 "trainer.max_steps or trainer.max_epochs (or lr_schedule: constant)")
            estimate = self.warmup_steps
        total = int(estimate)
        per_epoch = total / max(self.trainer.max_epochs or 1, 1) if self.trainer.max_epochs not in (None, -1) else total
        warmup = self.warmup_steps + int(round(self.warmup_epochs * per_epoch))
        horizon = int(round(self.schedule_epochs * per_epoch)) if self.schedule_epochs is not None else total
        factor = functools.partial(lr_factor, total_steps=horizon, warmup_steps=warmup, schedule=self.lr_schedule)
        scheduler = torch.optim.lr_scheduler.LambdaLR(optimizer, factor)
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step"}}

    def _fused_optimizer(self) -> bool:
        """Whether Adam may run fused: every parameter on a device with the fused kernel, and no gradient
        clipping under mixed precision (Lightning refuses to clip gradients that a fused optimiser unscales)."""
        from lightning.pytorch.plugins.precision import MixedPrecision

        if any(p.device.type not in FUSED_DEVICES for p in self.parameters()):
            return False
        trainer = self._trainer
        return not (trainer is not None and isinstance(trainer.precision_plugin, MixedPrecision)
                    and (trainer.gradient_clip_val or 0) > 0)

    # -- Lightning steps --------------------------------------------------------------------------
    def forward(self, batch: dict) -> PlannerOutput:
        return self.plan(batch)

    def training_step(self, batch: dict, batch_idx: int) -> torch.Tensor:
        self.check_batch(batch, training=True)
        terms = self.loss(self.plan(batch), batch)
        total = terms["loss"]
        if not torch.isfinite(total):
            parts = ", ".join(f"{k}={float(v):.4g}" for k, v in terms.items())
            raise FloatingPointError(f"non-finite loss at step {self.global_step}: {parts}")
        self.log_dict({f"train/{k}": v.detach() for k, v in terms.items()}, prog_bar=True,
                      batch_size=len(batch["meta"]["token"]))
        return total

    def evaluation_plan(self, batch: dict) -> PlannerOutput:
        """What validation and test score: :meth:`plan`, plus any per-scene diagnostics the metric suite
        reads (never at inference; MAP-World adds ``mode_world_ce``, its world model's CE per mode)."""
        return self.plan(batch)

    def _evaluate(self, batch: dict, stage: str) -> PlannerOutput:
        self.check_batch(batch)
        out = self.evaluation_plan(batch)
        # a privileged planner that ran PDM-Closed hands its result over (key "pdm_closed")
        earlier = self.plan_earlier(batch) if self.metrics[stage].scores.with_epdms else None
        self.metrics[stage].update(batch, out, earlier, closed=out.get("pdm_closed"))
        return out

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        out = self._evaluate(batch, "val")
        if batch_idx == 0 and self.bev_images and not self.trainer.sanity_checking:
            # drawn at the end of the evaluation, when the scenes' PDMS is known
            n = self.bev_images
            self._bev_pending = ({k: v[:n].detach().cpu() for k, v in batch["scene"].items()},
                                 {k: list(v[:n]) for k, v in batch["meta"].items() if k in ("token", "scenario_type")},
                                 {k: out[k][:n].detach().float().cpu() for k in ("trajectory", "modes", "mode_probs")
                                  if k in out})  # float: bf16 runs

    def _write_bev_images(self, directory: Path, pdms: dict[str, float]) -> None:
        """The first ``bev_images`` scenes of the first val batch with the plan, modes and truth, titled
        with scenario type, token and the plan's PDMS, a legend below, as
        ``<log_dir>/bev/epoch_NNN/<scenario type>_<token>.png``; to the logger when it takes images (wandb)."""
        import cv2

        from ..viz import plan_figure

        scene, meta, out = self._bev_pending
        self._bev_pending = None
        directory.mkdir(parents=True, exist_ok=True)
        modes, probs = out.get("modes"), out.get("mode_probs")
        images, captions = [], []
        for i, token in enumerate(meta["token"]):
            kind = meta.get("scenario_type", ["scene"] * len(meta["token"]))[i] or "scene"
            caption = f"{kind} {token}: PDMS {pdms[token]:.3f}" if token in pdms else f"{kind} {token}"
            img = plan_figure({"scene": {k: v[i].numpy() for k, v in scene.items()}}, out["trajectory"][i].numpy(),
                              None if modes is None else modes[i].numpy(), None if probs is None else probs[i].numpy(),
                              caption)
            cv2.imwrite(str(directory / f"{kind}_{token}.png"), img)  # the panels are BGR, as OpenCV writes
            images.append(img[..., ::-1].copy())
            captions.append(caption)
        if hasattr(self.logger, "log_image"):
            self.logger.log_image(key="val/bev", images=images, step=self.global_step, caption=captions)

    def test_step(self, batch: dict, batch_idx: int) -> None:
        self._evaluate(batch, "test")

    def run_dir(self) -> Path:
        """Where this run's files go: the logger's version directory (CSV / TensorBoard) or, with
        wandb, the run's files directory (synced with the run). Call on every rank: under DDP
        ``trainer.log_dir`` is a collective."""
        directory = Path(self.trainer.log_dir or self.trainer.default_root_dir)  # no logger: the run root
        if self.trainer.is_global_zero and isinstance(self.logger, WandbLogger):
            directory = Path(self.logger.experiment.dir)
        return directory

    def _end(self, stage: str) -> dict[str, float]:
        suite = self.metrics[stage]
        if self.trainer.sanity_checking:  # the untrained model's scores are no validation result
            suite.reset()
            return {}
        run = self.run_dir()
        directory = run / f"{stage}_scores"
        values = suite.write(directory, {"stage": stage, "model": type(self).__name__},
                             on_this_rank=self.trainer.is_global_zero)
        if stage == "val" and self.trainer.is_global_zero:  # every evaluation's scenes: the validation curve
            shutil.copyfile(directory / "per_scene.csv", directory / f"per_scene_step_{self.global_step:07d}.csv")
        if stage == "val" and getattr(self, "_bev_pending", None) is not None and self.trainer.is_global_zero:
            self._write_bev_images(run / "bev" / f"epoch_{self.current_epoch:03d}",
                                   {r["token"]: float(r["pdms"]) for r in suite.last_rows})
        # values are already gathered over processes (metric states); the mean of equal values is a no-op
        self.log_dict({f"{stage}/{k}": v for k, v in values.items() if v == v}, sync_dist=True)
        suite.reset()
        return values

    def on_validation_epoch_end(self) -> None:
        self._end("val")

    def on_test_epoch_end(self) -> None:
        self._end("test")

    def predict_step(self, batch: dict, batch_idx: int) -> dict:
        self.check_batch(batch)
        out = self.plan(batch)
        return {"token": list(batch["meta"]["token"]),
                **{k: v.detach().cpu() for k, v in out.items() if isinstance(v, torch.Tensor)}}
