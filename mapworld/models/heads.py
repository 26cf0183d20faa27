"""Output heads shared by the zoo's planners (NAVSIM TransFuser's ``transfuser_model.py``).

* :class:`TrajectoryHead`: a query -> (8, 3) poses, heading bounded to (-pi, pi);
* :class:`AgentHead`: agent queries -> boxes (x, y, heading, length, width), xy bounded to
  +-``xy_range`` m (the LiDAR range), and one validity logit each;
* :class:`BEVSemanticHead`: the top-down BEV feature -> class logits at the target size.
"""

from __future__ import annotations

import math

import torch
from torch import nn


def bound_heading(poses: torch.Tensor, index: int = 2) -> torch.Tensor:
    """tanh(h) * pi on channel ``index`` of the last axis (NAVSIM's heading bound)."""
    heading = torch.tanh(poses[..., index: index + 1]) * math.pi
    return torch.cat([poses[..., :index], heading, poses[..., index + 1:]], dim=-1)


class TrajectoryHead(nn.Module):
    def __init__(self, num_poses: int = 8, d_model: int = 256, d_ffn: int = 1024):
        super().__init__()
        self.num_poses = num_poses
        self.mlp = nn.Sequential(nn.Linear(d_model, d_ffn), nn.ReLU(), nn.Linear(d_ffn, num_poses * 3))

    def forward(self, query: torch.Tensor) -> torch.Tensor:
        """(B, d) -> (B, num_poses, 3)."""
        return bound_heading(self.mlp(query).reshape(-1, self.num_poses, 3))


class AgentHead(nn.Module):
    def __init__(self, d_model: int = 256, d_ffn: int = 1024, xy_range: float = 32.0):
        super().__init__()
        self.xy_range = xy_range
        self.mlp_states = nn.Sequential(nn.Linear(d_model, d_ffn), nn.ReLU(), nn.Linear(d_ffn, 5))
        self.mlp_label = nn.Linear(d_model, 1)

    def forward(self, queries: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(B, N, d) -> states (B, N, 5), validity logits (B, N)."""
        states = self.mlp_states(queries)
        xy = torch.tanh(states[..., :2]) * self.xy_range
        states = bound_heading(torch.cat([xy, states[..., 2:]], dim=-1))
        return states, self.mlp_label(queries).squeeze(-1)


class BEVSemanticHead(nn.Module):
    def __init__(self, in_channels: int, num_classes: int, out_size: tuple[int, int]):
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(in_channels, in_channels, 3, padding=1), nn.ReLU(inplace=True),
            nn.Conv2d(in_channels, num_classes, 1),
            nn.Upsample(size=tuple(out_size), mode="bilinear", align_corners=False))

    def forward(self, bev_feature: torch.Tensor) -> torch.Tensor:
        """(B, C, h, w) -> (B, num_classes, H, W)."""
        return self.net(bev_feature)
