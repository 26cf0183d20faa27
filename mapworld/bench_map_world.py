"""MAP-World's diagnostics as benchmarks (the last printed line is JSON; docs/models.md quotes them).

* :func:`bench_confidence`: does the confidence head learn? A short run of a zoo config, probing
  the positive label's stability on a fixed batch of training samples, the classification
  gradient at initialisation, and the confidences on validation scenes (NLL of the mode nearest
  the logged expert against ln K, argmax accuracy against 1 / K).
* :func:`bench_world_model_target`: can the path integral prefer a mode? A short run of MAP-World,
  then on held-out scenes the world model's cross-entropy for a candidate ending at the expert's
  pose and one ending 5 m to its side (:func:`candidate_sensitivity`).
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

from .models.losses import closest_mode, path_cross_entropy

SIDE_SHIFT = 5.0  # m: the far candidate ends this far to the side of the expert's pose


def mean_interval(values: np.ndarray, seed: int = 0, draws: int = 10_000) -> tuple[float, float, float]:
    """(mean, 2.5 %, 97.5 %) of ``values`` (N,) by the percentile bootstrap over its entries."""
    values = np.asarray(values, np.float64)
    rng = np.random.default_rng(seed)
    means = values[rng.integers(0, len(values), (draws, len(values)))].mean(1)
    lo, hi = np.percentile(means, [2.5, 97.5])
    return float(values.mean()), float(lo), float(hi)


def side_candidate(trajectory: torch.Tensor, shift: float, sign: torch.Tensor) -> torch.Tensor:
    """The poses (B, T, 3) moved sideways, perpendicular to each pose's heading, by ``shift`` * t / T
    to the left (``sign`` +1) or right (-1): a path from the ego that ends ``shift`` metres beside
    the last pose, with the same headings."""
    t = trajectory.shape[1]
    ramp = torch.arange(1, t + 1, dtype=trajectory.dtype, device=trajectory.device) / t
    heading = trajectory[..., 2]
    normal = torch.stack([-heading.sin(), heading.cos()], -1)  # left of the heading
    offset = (shift * sign.to(trajectory.dtype))[:, None, None] * ramp[None, :, None] * normal
    return torch.cat([trajectory[..., :2] + offset, trajectory[..., 2:]], -1)


@torch.no_grad()
def candidate_sensitivity(model, batch: dict, shift: float = SIDE_SHIFT) -> dict[str, torch.Tensor]:
    """Per scene (B,) the world model's CE against its target (``model.world_model_key`` at
    ``world_model_horizons``) for the expert trajectory (``ce_near``) and for the expert moved
    ``shift`` m to the side at T_f (``ce_far``; left on even scenes of the batch, right on odd)."""
    model.eval()
    perception = model.perceive(batch)
    tokens = perception.keyval[:, :-1]
    expert = batch["targets"]["trajectory"].float()
    sign = 1.0 - 2.0 * (torch.arange(len(expert)) % 2)
    paths = torch.stack([expert, side_candidate(expert, shift, sign)], 1)  # (B, 2, T, 3)
    equal = torch.zeros(paths.shape[:2])  # logits of the path weights, which the CE does not use
    future = model.imagine(tokens, perception.bev_map, equal, paths, all_modes=True)["future_bev_semantic"]
    ce = path_cross_entropy(future, batch["targets"][model.world_model_key][:, model.horizon_index])
    return {"ce_near": ce[:, 0], "ce_far": ce[:, 1]}


def _built(configs: list[str], overrides: list[str]):
    from .lightning_cli import lightning_cli

    args = [a for c in configs for a in ("--config", c)] + [f"--{o}" for o in overrides]
    cli = lightning_cli(args, run=False)
    return cli.model, cli.datamodule


def _load(model, ckpt: str) -> None:
    """The weights of a Lightning checkpoint of the same config (a fit's ``last.ckpt``)."""
    model.load_state_dict(torch.load(ckpt, map_location="cpu", weights_only=False)["state_dict"])


def _train(model, data, steps: int, callbacks=()) -> None:
    import lightning as L

    trainer = L.Trainer(accelerator="cpu", devices=1, max_steps=steps, max_epochs=-1, logger=False,
                        enable_checkpointing=False, limit_val_batches=0, enable_progress_bar=False,
                        enable_model_summary=False, num_sanity_val_steps=0, callbacks=list(callbacks))
    trainer.fit(model, datamodule=data)


def _val_batches(data, n: int):
    """The first ``n`` validation scenes in order, batch by batch."""
    seen = 0
    for batch in data.val_dataloader():
        if seen >= n:
            return
        yield batch
        seen += len(batch["meta"]["token"])


def confidence_at_init(model, batch: dict) -> dict[str, float]:
    """Mean |d L_cls / d logit| over positives and over negatives (the last decoder layer, weighted as
    the loss weighs it), at the model's current weights (train mode)."""
    from .models.losses import multimodal_trajectory_loss

    model.train()
    out = model.plan(batch)
    logits, modes = out["layer_logits"][-1], out["layer_modes"][-1]
    logits.retain_grad()
    expert = batch["targets"]["trajectory"].float()
    positive = closest_mode(modes, expert)
    h = model.hparams
    cls, _ = multimodal_trajectory_loss(logits, modes, expert, positive, h.confidence_loss)
    (h.trajectory_weight * h.trajectory_cls_weight * cls).backward()
    grad = logits.grad.abs()
    is_pos = F.one_hot(positive, logits.shape[1]).bool()
    model.zero_grad()
    return {"grad_positive": float(grad[is_pos].mean()), "grad_negative": float(grad[~is_pos].mean())}


class LabelProbe:
    """Every ``every`` steps: the positive mode (nearest the expert, last decoder layer, eval mode)
    of each probe sample; ``changed`` holds the share that moved since the previous probe."""

    def __init__(self, batch: dict, every: int):
        import lightning as L

        probe = self

        class Callback(L.Callback):
            def on_train_batch_end(self, trainer, model, *_):
                if trainer.global_step % every == 0:
                    probe.record(model, trainer.global_step)

        self.batch, self.callback = batch, Callback()
        self.previous: torch.Tensor | None = None
        self.changed: list[tuple[int, float]] = []

    @torch.no_grad()
    def record(self, model, step: int) -> None:
        was = model.training
        model.eval()
        modes = model.plan(self.batch)["modes"]
        model.train(was)
        positive = closest_mode(modes, self.batch["targets"]["trajectory"].float())
        if self.previous is not None:
            self.changed.append((step, float((positive != self.previous).float().mean())))
        self.previous = positive


@torch.no_grad()
def confidence_quality(model, batches) -> dict[str, float]:
    """On the scenes of ``batches`` (eval mode): NLL of the mode nearest the logged expert under
    ``mode_probs``, argmax accuracy (the most probable mode is that mode) with its 95 % interval, K,
    and the modes' spread over the world's true futures (diversity, collapse, coverage, min ADE)."""
    from .metrics.multimodal import scene_metrics, true_futures

    model.eval()
    nll, hit, spread = [], [], []
    for batch in batches:
        out = model.plan(batch)
        t = batch["targets"]
        nearest = closest_mode(out["modes"], t["trajectory"].float())
        p = out["mode_probs"].double()
        nll.append(-p.gather(1, nearest[:, None]).squeeze(1).clamp(min=1e-6).log())
        hit.append((p.argmax(-1) == nearest).double())
        spread.append(scene_metrics(out["modes"].double(), true_futures(t["trajectory"], t["alt_trajectories"]).double(), p))
    k = p.shape[1]
    acc = mean_interval(torch.cat(hit).numpy())
    modes = {key: float(torch.cat([m[key] for m in spread]).mean())
             for key in ("mm_diversity", "mm_collapse", "mm_coverage", "mm_min_ade_true")}
    return {"modes": k, "ln_k": math.log(k), "nll": float(torch.cat(nll).mean()), "argmax_accuracy": acc[0],
            "argmax_accuracy_95": [acc[1], acc[2]], "chance": 1.0 / k, "scenes": len(torch.cat(hit)), **modes}


def bench_confidence(configs: list[str], overrides: list[str] = (), steps: int = 300, val_scenes: int = 256,
                     probe_every: int = 25, ckpt: str | None = None) -> dict:
    """A ``steps``-step run of the config, probed as :class:`LabelProbe`, then
    :func:`confidence_quality` on ``val_scenes`` validation scenes. With ``ckpt``, the trained
    checkpoint of that config is evaluated instead (no training, no probe)."""
    model, data = _built(configs, list(overrides))
    data.setup("fit")
    init, probe = None, None
    if ckpt:
        _load(model, ckpt)
        steps = 0
    else:
        probe_batch = next(iter(data.train_dataloader()))
        init = confidence_at_init(model, probe_batch)
        probe = LabelProbe(probe_batch, probe_every)
        _train(model, data, steps, [probe.callback])
    quality = confidence_quality(model, _val_batches(data, val_scenes))
    changed = [c for _, c in probe.changed] if probe else []
    return {"benchmark": "confidence", "configs": list(configs), "overrides": list(overrides), "ckpt": ckpt,
            "steps": steps,
            "batch_size": data.batch_size, "confidence_loss": model.hparams.confidence_loss,
            "resample_noise": model.hparams.resample_noise, "at_init": init,
            "positive_changed_per_probe": [round(c, 3) for c in changed],
            "positive_changed_mean_last_half": round(float(np.mean(changed[len(changed) // 2:])), 3) if changed else None,
            **quality}


def bench_world_model_target(configs: list[str], overrides: list[str] = (), steps: int = 300,
                             val_scenes: int = 64, shift: float = SIDE_SHIFT, ckpt: str | None = None) -> dict:
    """A ``steps``-step run of a MAP-World config with its real loss (or the trained ``ckpt`` of
    that config), then :func:`candidate_sensitivity` on the first ``val_scenes`` validation scenes:
    the share with CE near < CE far and the mean gap (far - near) with its 95 % bootstrap interval."""
    model, data = _built(configs, list(overrides))
    if model.world_model is None:
        raise ValueError("bench world-model-target: the config builds no world model (world_model: false)")
    data.setup("fit")
    if ckpt:
        _load(model, ckpt)
        steps = 0
    else:
        _train(model, data, steps)
    near, far = [], []
    for batch in _val_batches(data, val_scenes):
        ce = candidate_sensitivity(model, batch, shift)
        near.append(ce["ce_near"])
        far.append(ce["ce_far"])
    near, far = torch.cat(near).numpy(), torch.cat(far).numpy()
    gap = mean_interval(far - near)
    return {"benchmark": "world-model-target", "configs": list(configs), "overrides": list(overrides),
            "world_model_target": model.hparams.world_model_target, "ckpt": ckpt, "steps": steps, "scenes": len(near),
            "shift_m": shift, "near_better_share": float((near < far).mean()), "mean_gap": gap[0],
            "mean_gap_95": [gap[1], gap[2]], "ce_near": float(near.mean()), "ce_far": float(far.mean())}
