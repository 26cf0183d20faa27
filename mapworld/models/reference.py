"""Reference planners with nothing to learn: the logged human, constant velocity, PDM-Closed.

They share :class:`~mapworld.models.planner.PlannerModule`, so leaderboards list them like
any model. The human and PDM-Closed are privileged (they read ``targets`` / ``scene``).
"""

from __future__ import annotations

import torch

from ..metrics import reference
from .planner import PlannerModule, PlannerOutput
from .registry import register_model


class ReferencePlanner(PlannerModule):
    trainable = False
    planner = ""

    def plan(self, batch: dict) -> PlannerOutput:
        trajectory, _, closed = reference.reference_plan(self.planner, batch)
        out = {"trajectory": trajectory.float()}
        if closed is not None:
            out["pdm_closed"] = closed
        return out

    def plan_earlier(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor] | None:
        earlier = reference.earlier_plan(self.planner, batch)
        if earlier is None:
            return None
        return earlier, batch["features"]["prev"]["ego_state"]

    def configure_optimizers(self):
        return None


@register_model("human")
class HumanLog(ReferencePlanner):
    """The logged expert trajectory (``targets.trajectory``); on the earlier frame, the log from there."""

    planner = "human"


@register_model("constant_velocity")
class ConstantVelocity(ReferencePlanner):
    """Straight ahead at the current speed (``features.ego_status``), NAVSIM's constant-velocity agent."""

    planner = "constant_velocity"


@register_model("pdm_closed")
class PDMClosed(ReferencePlanner):
    """PDM-Closed on the scene context (mapworld.metrics.pdm_closed); no EC (no earlier scene)."""

    planner = "pdm_closed"
