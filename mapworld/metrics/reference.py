"""The reference planners' plans on a batch: the human log, constant velocity and PDM-Closed.

Each planner is run on the sample's frame and, for EC, on the frame 0.5 s earlier
(``features.prev``): the human replays the log from there, constant velocity reads the
earlier ``ego_status``. PDM-Closed needs the scene context of the frame it plans on, which
samples carry only for t = 0, so its EC is missing (NaN) and its EPDMS divides by 14.
"""

from __future__ import annotations

import math

import torch

from .pdm_closed import pdm_closed

PLANNERS = ("human", "constant_velocity", "pdm_closed")


def poses_in_frame(poses: torch.Tensor, origin: torch.Tensor) -> torch.Tensor:
    """Poses (B, N, 3) expressed in the frame of ``origin`` (B, 3), both in a common frame."""
    d = poses[..., :2] - origin[:, None, :2]
    c, s = torch.cos(origin[:, 2])[:, None], torch.sin(origin[:, 2])[:, None]
    h = torch.remainder(poses[..., 2] - origin[:, None, 2] + math.pi, 2 * math.pi) - math.pi
    return torch.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1], h], -1)


def constant_velocity(ego_status: torch.Tensor) -> torch.Tensor:
    v = ego_status[:, 4].double()
    t = torch.arange(1, 9, dtype=torch.float64) * 0.5
    zeros = torch.zeros(len(v), 8, dtype=torch.float64)
    return torch.stack([v[:, None] * t[None], zeros, zeros], -1)


def reference_plan(name: str, batch: dict) -> tuple[torch.Tensor, torch.Tensor | None, dict | None]:
    """(plan (B, 8, 3), plan on the earlier frame or None, PDM-Closed result or None) of a planner."""
    if name == "human":
        return batch["targets"]["trajectory"].double(), earlier_plan(name, batch), None
    if name == "constant_velocity":
        return constant_velocity(batch["features"]["ego_status"]), earlier_plan(name, batch), None
    if name == "pdm_closed":
        closed = pdm_closed(batch["scene"], batch["scene"]["ego_state"].double())
        return closed["v1"]["plan"], None, closed
    raise ValueError(f"--planner {name!r}: expected one of {', '.join(PLANNERS)}")


def earlier_plan(name: str, batch: dict) -> torch.Tensor | None:
    """A reference planner's plan on the frame 0.5 s earlier, in that frame (None: it cannot plan there)."""
    prev = batch["features"].get("prev")
    if prev is None or name == "pdm_closed":  # PDM-Closed needs that frame's scene, which samples lack
        return None
    if name == "human":  # the log from t = -0.5 s: t = 0, 0.5, ..., 3.5 s of the expert future
        return poses_in_frame(batch["scene"]["expert_future"][:, 0:36:5].double(), prev["pose"].double())
    return constant_velocity(prev["ego_status"])
