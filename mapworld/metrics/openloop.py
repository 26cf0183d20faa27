"""Open-loop planning metrics in both of the field's conventions, batched in torch.

Trajectories are (B, T, >=2) ego-frame poses at 2 Hz (t = 0.5, 1.0, ... s), as
``targets.trajectory``. Two conventions exist and are never mixed here (reference notes,
section 4):

* **at t** (UniAD's default ``planning_evaluation_strategy="uniad"``): the value at the step
  of time t, e.g. ``L2_at(t) = ||p_t - g_t||``;
* **mean to t** (ST-P3 / VAD / SparseDrive / DiffusionDrive-nuScenes): the mean of the
  per-step values over all steps up to t, ``L2_mean_to(t) = (1 / k) sum_{i <= k} ||p_i - g_i||``.

Collisions are box overlaps of the ego (mapworld's Pacifica box, rear-axle poses) with
ground-truth vehicle and pedestrian boxes at the same time (VAD / ST-P3 occupancy classes),
counted only at steps where the logged trajectory itself does not collide (VAD's mask).
The ego heading is the pose's own heading.
"""

from __future__ import annotations

import torch
from torchmetrics import Metric

from ..core.ego import EGO_CENTER_SHIFT, EGO_LENGTH, EGO_WIDTH
from ..core.geometry import box_corners

DT = 0.5  # s between trajectory poses
HORIZONS = (1.0, 2.0, 3.0)  # s
MISS_THRESHOLD = 2.0  # m, final displacement of the best mode
COLLISION_CLASSES = (1, 2)  # scene.agent_class: vehicle, pedestrian


def _step(horizon: float) -> int:
    return int(round(horizon / DT))


def l2_per_step(pred: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """(B, T) Euclidean position error per step."""
    return torch.linalg.vector_norm(pred[..., :2] - gt[..., :2], dim=-1)


def at(per_step: torch.Tensor, horizon: float) -> torch.Tensor:
    """The per-step value at time ``horizon`` (UniAD convention), (B,)."""
    return per_step[:, _step(horizon) - 1]


def mean_to(per_step: torch.Tensor, horizon: float) -> torch.Tensor:
    """Mean of the per-step values up to ``horizon`` (ST-P3 / VAD convention), (B,)."""
    x = per_step[:, : _step(horizon)]
    return (x if x.is_floating_point() else x.float()).mean(dim=1)


def boxes_overlap(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Whether convex quadrilaterals a, b (..., 4, 2) overlap (touching counts).

    Broad phase first: pairs whose circumscribed circles (centre = corner mean) are apart
    cannot overlap; the separating-axis test runs on the remaining pairs only.
    """
    a, b = torch.broadcast_tensors(a, b)
    ca, cb = a.mean(-2), b.mean(-2)
    ra = torch.linalg.vector_norm(a - ca[..., None, :], dim=-1).amax(-1)
    rb = torch.linalg.vector_norm(b - cb[..., None, :], dim=-1).amax(-1)
    close = torch.linalg.vector_norm(ca - cb, dim=-1) <= ra + rb + 1e-9
    out = torch.zeros(close.shape, dtype=torch.bool, device=a.device)
    if close.any():
        out[close] = _separating_axis_overlap(a[close], b[close])
    return out


def _separating_axis_overlap(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Separating-axis test for convex quadrilaterals a, b (..., 4, 2): True where they overlap."""
    def axes(p):
        e = torch.roll(p, -1, dims=-2) - p
        return torch.stack([-e[..., 1], e[..., 0]], dim=-1)  # (..., 4, 2) edge normals

    ax = torch.cat([axes(a), axes(b)], dim=-2)  # (..., 8, 2)
    pa = torch.einsum("...kd,...jd->...kj", ax, a)  # projections (..., 8, 4)
    pb = torch.einsum("...kd,...jd->...kj", ax, b)
    separated = (pa.max(-1).values < pb.min(-1).values) | (pb.max(-1).values < pa.min(-1).values)
    return ~separated.any(-1)


def collisions(poses: torch.Tensor, agent_boxes: torch.Tensor, agent_valid: torch.Tensor,
               agent_class: torch.Tensor) -> torch.Tensor:
    """(B, T) whether the ego box at each pose overlaps a ground-truth vehicle or pedestrian box.

    ``poses`` (B, T, 3) rear-axle poses; ``agent_boxes`` (B, T, A, 5) boxes at the same times,
    ``agent_valid`` (B, T, A), ``agent_class`` (B, A).
    """
    ego = box_corners(poses[..., 0], poses[..., 1], poses[..., 2],
                      torch.full_like(poses[..., 0], EGO_LENGTH), torch.full_like(poses[..., 0], EGO_WIDTH),
                      EGO_CENTER_SHIFT)  # (B, T, 4, 2)
    b = agent_boxes.to(poses.dtype)
    other = box_corners(b[..., 0], b[..., 1], b[..., 2], b[..., 3], b[..., 4])  # (B, T, A, 4, 2)
    relevant = agent_valid & torch.isin(agent_class, torch.tensor(COLLISION_CLASSES, device=b.device))[:, None, :]
    hit = boxes_overlap(ego[:, :, None].expand_as(other), other) & relevant
    return hit.any(-1)


def trajectory_steps_in_scene(num_poses: int = 8) -> list[int]:
    """Indices of the 2 Hz trajectory times (0.5 ... 4 s) in the scene's 10 Hz arrays (0 ... 5 s)."""
    return [int(round((i + 1) * DT / 0.1)) for i in range(num_poses)]


def min_ade_fde(modes: torch.Tensor, gt: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """minADE and minFDE over modes (B, M, T, >=2) against gt (B, T, >=2), each (B,)."""
    err = torch.linalg.vector_norm(modes[..., :2] - gt[:, None, :, :2], dim=-1)  # (B, M, T)
    return err.mean(-1).min(-1).values, err[..., -1].min(-1).values


class OpenLoopMetrics(Metric):
    """L2 and box-collision rate at 1 / 2 / 3 s in both conventions, plus minADE / minFDE / miss rate.

    Sum / count states (correct under DDP); ``compute`` returns a flat dict with keys
    ``ol_l2_at_{h}s``, ``ol_l2_mean_to_{h}s``, ``ol_col_at_{h}s``, ``ol_col_mean_to_{h}s``
    (collision rates over unmasked steps), ``min_ade``, ``min_fde``, ``miss_rate``.
    """

    full_state_update = False
    higher_is_better = False

    def __init__(self, horizons: tuple[float, ...] = HORIZONS, **kwargs):
        super().__init__(**kwargs)
        self.horizons = tuple(horizons)
        for h in self.horizons:
            tag = f"{h:g}".replace(".", "p")
            for name in (f"l2_at_{tag}", f"l2_mean_to_{tag}", f"col_at_{tag}", f"col_mean_to_{tag}",
                         f"col_at_n_{tag}", f"col_mean_to_n_{tag}"):
                self.add_state(name, default=torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")
        for name in ("min_ade", "min_fde", "misses", "count"):
            self.add_state(name, default=torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, pred: torch.Tensor, gt: torch.Tensor, scene: dict | None = None,
               modes: torch.Tensor | None = None) -> None:
        """``pred``, ``gt`` (B, T, 3); ``scene`` the batch's scene group (for collisions);
        ``modes`` (B, M, T, 3) for the multi-modal displacement metrics (default: ``pred`` alone)."""
        pred, gt = pred.double(), gt.double()
        l2 = l2_per_step(pred, gt)
        if scene is not None:
            idx = trajectory_steps_in_scene(pred.shape[1])
            boxes = scene["agent_boxes"][:, idx].double()
            valid, cls = scene["agent_valid"][:, idx], scene["agent_class"]
            col = collisions(pred, boxes, valid, cls).double()
            unmasked = (~collisions(gt, boxes, valid, cls)).double()
        for h in self.horizons:
            tag = f"{h:g}".replace(".", "p")
            k = _step(h)
            getattr(self, f"l2_at_{tag}").add_(at(l2, h).sum())
            getattr(self, f"l2_mean_to_{tag}").add_(mean_to(l2, h).sum())
            if scene is not None:
                getattr(self, f"col_at_{tag}").add_((col[:, k - 1] * unmasked[:, k - 1]).sum())
                getattr(self, f"col_at_n_{tag}").add_(unmasked[:, k - 1].sum())
                # mean to t: per-sample mean over that sample's unmasked steps up to t
                n = unmasked[:, :k].sum(1)
                rate = (col[:, :k] * unmasked[:, :k]).sum(1) / n.clamp(min=1)
                getattr(self, f"col_mean_to_{tag}").add_(rate[n > 0].sum())
                getattr(self, f"col_mean_to_n_{tag}").add_((n > 0).sum())
        m = pred[:, None] if modes is None else modes.double()
        ade, fde = min_ade_fde(m, gt)
        self.min_ade.add_(ade.sum())
        self.min_fde.add_(fde.sum())
        self.misses.add_((fde > MISS_THRESHOLD).sum())
        self.count.add_(pred.shape[0])

    def compute(self) -> dict[str, torch.Tensor]:
        n = self.count.clamp(min=1)
        out = {}
        for h in self.horizons:
            tag = f"{h:g}".replace(".", "p")
            key = f"{h:g}s"
            out[f"ol_l2_at_{key}"] = getattr(self, f"l2_at_{tag}") / n
            out[f"ol_l2_mean_to_{key}"] = getattr(self, f"l2_mean_to_{tag}") / n
            out[f"ol_col_at_{key}"] = getattr(self, f"col_at_{tag}") / getattr(self, f"col_at_n_{tag}").clamp(min=1)
            out[f"ol_col_mean_to_{key}"] = getattr(self, f"col_mean_to_{tag}") / getattr(
                self, f"col_mean_to_n_{tag}").clamp(min=1)
        out["min_ade"] = self.min_ade / n
        out["min_fde"] = self.min_fde / n
        out["miss_rate"] = self.misses / n
        return {k: v.float() for k, v in out.items()}
