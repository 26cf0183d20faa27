"""Multi-modal planning metrics against the true distribution of expert futures.

The embedded world gives every evaluation sample a set of true futures: the logged one
(``targets.trajectory``) and ``K_gt`` alternatives (``targets.alt_trajectories``) drawn from
the same hidden-parameter distribution with the same past. With predicted modes
``P_m`` (m = 1..M) and probabilities ``p_m`` (uniform when not given), per scene and over
its true futures ``G_g`` (g = 1..K+1):

* ``mm_coverage``: share of true futures with a mode ending within 2 m,
  ``mean_g [min_m ||P_m(T) - G_g(T)|| <= 2]``;
* ``mm_min_ade_true``: ``mean_g min_m ADE(P_m, G_g)``, minADE averaged over the true futures;
* ``mm_nll``: ``mean_g -log p_{m*(g)}``, with ``m*(g)`` the mode nearest (ADE) to ``G_g``;
* ``mm_brier``: ``mean_g sum_m (p_m - [m = m*(g)])^2``;
* ``mm_diversity``: mean pairwise distance of the modes' end points;
* ``mm_collapse``: share of scenes whose mode end points all lie within 1 m of each other.

Scene values are averaged over scenes. When the world found fewer than ``K_gt`` valid
alternatives they repeat (docs/world.md), so repeated futures weigh more; that is the
empirical distribution the world provides.
"""

from __future__ import annotations

import torch
from torchmetrics import Metric

COVERAGE_RADIUS = 2.0  # m
COLLAPSE_RADIUS = 1.0  # m


def true_futures(trajectory: torch.Tensor, alternatives: torch.Tensor) -> torch.Tensor:
    """(B, K + 1, T, 3): the logged future first, then the alternatives."""
    return torch.cat([trajectory[:, None], alternatives], dim=1)


def scene_metrics(modes: torch.Tensor, futures: torch.Tensor, probs: torch.Tensor | None = None,
                  eps: float = 1e-6) -> dict[str, torch.Tensor]:
    """Per-scene values (B,) of each metric; ``modes`` (B, M, T, >=2), ``futures`` (B, G, T, >=2)."""
    b, m = modes.shape[:2]
    if probs is None:
        probs = torch.full((b, m), 1.0 / m, dtype=modes.dtype, device=modes.device)
    diff = modes[:, :, None, :, :2] - futures[:, None, :, :, :2]  # (B, M, G, T, 2)
    dist = torch.linalg.vector_norm(diff, dim=-1)  # (B, M, G, T)
    ade, fde = dist.mean(-1), dist[..., -1]  # (B, M, G)
    nearest = ade.argmin(dim=1)  # (B, G)
    p_near = torch.gather(probs, 1, nearest)
    one_hot = torch.nn.functional.one_hot(nearest, m).to(probs.dtype)  # (B, G, M)
    ends = modes[:, :, -1, :2]
    pair = torch.cdist(ends, ends)  # (B, M, M)
    iu = torch.triu_indices(m, m, offset=1, device=modes.device)
    pairwise = pair[:, iu[0], iu[1]]
    return {
        "mm_coverage": (fde.min(dim=1).values <= COVERAGE_RADIUS).to(modes.dtype).mean(-1),
        "mm_min_ade_true": ade.min(dim=1).values.mean(-1),
        "mm_nll": -torch.log(p_near.clamp(min=eps)).mean(-1),
        "mm_brier": ((probs[:, None, :] - one_hot) ** 2).sum(-1).mean(-1),
        "mm_diversity": pairwise.mean(-1) if pairwise.shape[1] else torch.zeros(b, dtype=modes.dtype),
        "mm_collapse": (pair.amax(dim=(1, 2)) < COLLAPSE_RADIUS).to(modes.dtype),
    }


class MultiModalMetrics(Metric):
    """Scene-averaged multi-modal metrics (see module docstring); sum / count states, DDP-safe."""

    full_state_update = False
    KEYS = ("mm_coverage", "mm_min_ade_true", "mm_nll", "mm_brier", "mm_diversity", "mm_collapse")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for key in self.KEYS:
            self.add_state(f"sum_{key}", default=torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")
        self.add_state("scenes", default=torch.zeros((), dtype=torch.float64), dist_reduce_fx="sum")

    def update(self, modes: torch.Tensor, trajectory: torch.Tensor, alternatives: torch.Tensor,
               probs: torch.Tensor | None = None) -> None:
        values = scene_metrics(modes.double(), true_futures(trajectory, alternatives).double(),
                               None if probs is None else probs.double())
        for key, v in values.items():
            getattr(self, f"sum_{key}").add_(v.sum())
        self.scenes.add_(modes.shape[0])

    def compute(self) -> dict[str, torch.Tensor]:
        n = self.scenes.clamp(min=1)
        return {key: (getattr(self, f"sum_{key}") / n).float() for key in self.KEYS}
