"""NAVSIM's ego-status MLP: the plan from speed, acceleration and driving command alone.

``features.ego_status`` (8: command one-hot, velocity xy, acceleration xy; NAVSIM orders the
same values velocity, acceleration, command) -> 3 hidden ReLU layers of ``hidden_dim`` (512)
-> 8 poses x (x, y, heading). Loss: L1 to ``targets.trajectory``; Adam, lr 1e-4
(NAVSIM's ``ego_status_mlp_agent.py`` and its config).
"""

from __future__ import annotations

import torch
from torch import nn

from .planner import PlannerModule, PlannerOutput
from .recipes import Recipe
from .registry import register_model

NUM_POSES = 8


@register_model("ego_mlp")
class EgoStatusMLP(PlannerModule):
    published_recipe = Recipe("navsim@0a380a9 ego_status_mlp_agent.yaml (Adam 1e-4) and default_training.yaml "
                              "(batch 64 per GPU, 100 epochs)", lr=1e-4, weight_decay=0.0, lr_schedule="constant",
                              epochs=100, batch_per_device=64, backbone=None)
    inputs = ("features.ego_status",)
    targets = ("targets.trajectory",)

    def __init__(self, hidden_dim: int = 512, lr: float = 1e-4, **kwargs):
        super().__init__(lr=lr, **kwargs)
        self.save_hyperparameters()
        self.mlp = nn.Sequential(
            nn.Linear(8, hidden_dim), nn.ReLU(),
            nn.Linear(hidden_dim, hidden_dim), nn.ReLU(),
            nn.Linear(hidden_dim, hidden_dim), nn.ReLU(),
            nn.Linear(hidden_dim, NUM_POSES * 3),
        )

    def plan(self, batch: dict) -> PlannerOutput:
        status = batch["features"]["ego_status"].float()
        return {"trajectory": self.mlp(status).reshape(-1, NUM_POSES, 3)}

    def loss(self, output: PlannerOutput, batch: dict) -> dict[str, torch.Tensor]:
        l1 = nn.functional.l1_loss(output["trajectory"], batch["targets"]["trajectory"].float())
        return {"loss": l1, "trajectory_l1": l1.detach()}
