"""The multi-mode trajectory decoder of DiffusionDrive, shared by the planners that build on it.

Liao et al., "DiffusionDrive: Truncated Diffusion Model for End-to-End Autonomous Driving"
(CVPR 2025), ``navsim/agents/diffusiondrive/modules/blocks.py`` and
``transfuser_model_v2.py``; MAP-World (section 3.2) follows it for its trajectory decoder.

* :class:`PlanningBEV`: the planning BEV feature, the BEV tokens of F_state upsampled to the
  top-down map and fused with it per pixel (``bev_proj``);
* :class:`WaypointBEVAttention`: cross-attention that reads the BEV at each mode's own
  waypoints by bilinear sampling (``GridSampleCrossBEVAttention``: no learned offsets, pure
  PyTorch), weighted by a per-query softmax over the waypoints; in eval mode its 3x3 value
  projection is evaluated only at the pixels the waypoints touch (:func:`sample_projected`);
* :class:`ModeDecoderLayer`: BEV attention, then attention to the agent queries, then an FFN;
* :class:`ModeRefinement`: per mode a confidence logit and (T, 3) poses.

Waypoints are in the ego frame (x forward, y left, metres); the BEV grids have rows along x
and columns along y over +-``bev_range`` m (the LiDAR histogram's layout, docs/contract.md).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from .heads import bound_heading

BEV_RANGE = 32.0  # half extent of the LiDAR grid, metres: waypoints / BEV_RANGE are grid_sample coordinates


class PlanningBEV(nn.Module):
    """(BEV tokens (B, h*w, d), top-down map (B, C, H4, W4)) -> (B, d, H4, W4): the tokens
    bilinearly upsampled to the map, concatenated with it and projected per pixel (Linear ->
    ReLU -> LayerNorm)."""

    def __init__(self, d_model: int, map_channels: int, grid: tuple[int, int]):
        super().__init__()
        self.grid = grid
        self.proj = nn.Sequential(nn.Linear(d_model + map_channels, d_model), nn.ReLU(inplace=True),
                                  nn.LayerNorm(d_model))

    def forward(self, tokens: torch.Tensor, bev_map: torch.Tensor) -> torch.Tensor:
        b, _, d = tokens.shape
        grid = tokens.transpose(1, 2).reshape(b, d, *self.grid)
        grid = F.interpolate(grid, size=bev_map.shape[2:], mode="bilinear", align_corners=False)
        fused = torch.cat([grid, bev_map], dim=1).permute(0, 2, 3, 1)
        return self.proj(fused).permute(0, 3, 1, 2)


def sample_projected(conv: nn.Conv2d, bev: torch.Tensor, grid: torch.Tensor) -> torch.Tensor:
    """``grid_sample(relu(conv(bev)), grid)`` (bilinear, zero padding, ``align_corners=False``)
    computed at only the pixels the sample points touch: (B, C, H, W), (B, K, P, 2) -> (B, C', K, P).

    A bilinear sample is sum_c w_c v(pixel_c) over its 4 corner pixels (w_c = 0 off the map), so
    the convolution is needed at the distinct corner pixels only: each is one 3x3 patch times the
    flattened kernel. The same function as the dense form; at inference the 8 waypoints of K modes
    touch far fewer pixels than the map has, and no weight reordering is paid.
    """
    b, c, h, w = bev.shape
    kh, kw = conv.kernel_size
    ph, pw = conv.padding
    x = ((grid[..., 0] + 1) * w - 1) / 2  # column, pixel units (align_corners=False)
    y = ((grid[..., 1] + 1) * h - 1) / 2  # row
    x0, y0 = x.floor(), y.floor()
    corners = [(y0 + dy, x0 + dx, (1 - (y - y0 - dy).abs()) * (1 - (x - x0 - dx).abs()))
               for dy in (0, 1) for dx in (0, 1)]
    rows = torch.stack([r for r, _, _ in corners], -1)  # (B, K, P, 4)
    cols = torch.stack([q for _, q, _ in corners], -1)
    weights = torch.stack([wt for _, _, wt in corners], -1)
    inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
    weights = weights * inside
    batch = torch.arange(b, device=bev.device).view(b, 1, 1, 1).expand_as(rows)
    pixel = (batch * h + rows.clamp(0, h - 1).long()) * w + cols.clamp(0, w - 1).long()
    unique, index = torch.unique(pixel, return_inverse=True)
    ub, rest = unique // (h * w), unique % (h * w)
    ur, uc = rest // w, rest % w
    padded = F.pad(bev, (pw, pw, ph, ph))
    dr = torch.arange(kh, device=bev.device).view(1, kh, 1)
    dc = torch.arange(kw, device=bev.device).view(1, 1, kw)
    patches = padded.permute(0, 2, 3, 1)[ub[:, None, None], ur[:, None, None] + dr, uc[:, None, None] + dc]
    patches = patches.permute(0, 3, 1, 2).reshape(len(unique), c * kh * kw)  # (in, kh, kw) order, as the kernel
    values = F.relu(F.linear(patches, conv.weight.reshape(conv.out_channels, -1), conv.bias))  # (U, C')
    sampled = (values[index] * weights[..., None].to(values.dtype)).sum(-2)  # (B, K, P, C')
    return sampled.permute(0, 3, 1, 2)


class WaypointBEVAttention(nn.Module):
    """Mode features (B, K, d) read the BEV (B, d, H, W) at their waypoints (B, K, P, 2):
    value = ReLU(conv3x3(BEV)) sampled at (y, x) / ``bev_range``; weights = softmax over the P
    points of a zero-initialised linear map of the query; residual + dropout. Training runs the
    dense convolution then ``grid_sample``, eval the equal :func:`sample_projected`."""

    def __init__(self, d_model: int, num_points: int, bev_range: float = BEV_RANGE, dropout: float = 0.1):
        super().__init__()
        self.bev_range = bev_range
        self.value_proj = nn.Sequential(nn.Conv2d(d_model, d_model, 3, padding=1), nn.ReLU(inplace=True))
        self.attention_weights = nn.Linear(d_model, num_points)
        self.output_proj = nn.Linear(d_model, d_model)
        self.dropout = nn.Dropout(dropout)
        nn.init.zeros_(self.attention_weights.weight)
        nn.init.zeros_(self.attention_weights.bias)
        nn.init.xavier_uniform_(self.output_proj.weight)
        nn.init.zeros_(self.output_proj.bias)

    def forward(self, queries: torch.Tensor, points: torch.Tensor, bev: torch.Tensor) -> torch.Tensor:
        grid = torch.stack([points[..., 1], points[..., 0]], dim=-1) / self.bev_range  # grid_sample is (col, row)
        grid = grid.to(bev.dtype)
        if self.training:
            sampled = F.grid_sample(self.value_proj(bev), grid, mode="bilinear", padding_mode="zeros",
                                    align_corners=False)  # (B, d, K, P)
        else:
            sampled = sample_projected(self.value_proj[0], bev, grid)
        weights = self.attention_weights(queries).softmax(-1)  # (B, K, P)
        read = torch.einsum("bdkp,bkp->bkd", sampled, weights.to(sampled.dtype))
        return queries + self.dropout(self.output_proj(read))


class ModeDecoderLayer(nn.Module):
    """One decoder layer over K mode features: BEV at the waypoints, cross-attention to the agent
    queries (+ norm), optional cross-attention to extra context tokens (+ norm), FFN (+ norm).

    ``ffn_residual=False`` is DiffusionDrive's layer as published (``norm3(FFN(x))``)."""

    def __init__(self, d_model: int = 256, num_heads: int = 8, d_ffn: int = 1024, num_points: int = 8,
                 bev_range: float = BEV_RANGE, dropout: float = 0.1, context_attention: bool = False,
                 ffn_residual: bool = True):
        super().__init__()
        self.bev_attention = WaypointBEVAttention(d_model, num_points, bev_range, dropout)
        self.agent_attention = nn.MultiheadAttention(d_model, num_heads, batch_first=True)
        self.norm_agent = nn.LayerNorm(d_model)
        self.context_attention = nn.MultiheadAttention(d_model, num_heads, batch_first=True) if context_attention else None
        self.norm_context = nn.LayerNorm(d_model) if context_attention else None
        self.ffn = nn.Sequential(nn.Linear(d_model, d_ffn), nn.ReLU(inplace=True), nn.Linear(d_ffn, d_model))
        self.norm_ffn = nn.LayerNorm(d_model)
        self.dropout = nn.Dropout(dropout)
        self.ffn_residual = ffn_residual

    def forward(self, modes: torch.Tensor, points: torch.Tensor, bev: torch.Tensor, agents: torch.Tensor,
                context: torch.Tensor | None = None) -> torch.Tensor:
        modes = self.bev_attention(modes, points, bev)
        modes = self.norm_agent(modes + self.dropout(self.agent_attention(modes, agents, agents, need_weights=False)[0]))
        if self.context_attention is not None:
            read = self.context_attention(modes, context, context, need_weights=False)[0]
            modes = self.norm_context(modes + self.dropout(read))
        out = self.ffn(modes)
        return self.norm_ffn(modes + out if self.ffn_residual else out)


class ModeRefinement(nn.Module):
    """Mode features (B, K, d) -> confidence logits (B, K) and poses (B, K, T, 3) with heading
    tanh * pi; the classification bias starts at a prior probability of 0.01 (focal-loss init)."""

    def __init__(self, d_model: int = 256, num_poses: int = 8):
        super().__init__()
        self.num_poses = num_poses
        self.cls = nn.Sequential(nn.Linear(d_model, d_model), nn.ReLU(inplace=True), nn.LayerNorm(d_model),
                                 nn.Linear(d_model, d_model), nn.ReLU(inplace=True), nn.LayerNorm(d_model),
                                 nn.Linear(d_model, 1))
        self.reg = nn.Sequential(nn.Linear(d_model, d_model), nn.ReLU(inplace=True),
                                 nn.Linear(d_model, d_model), nn.ReLU(inplace=True),
                                 nn.Linear(d_model, num_poses * 3))
        nn.init.constant_(self.cls[-1].bias, -math.log((1 - 0.01) / 0.01))

    def forward(self, modes: torch.Tensor, detach_confidence: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """``detach_confidence``: the confidence reads the mode features without sending its gradient
        back into them (it ranks the modes; the regression alone shapes them)."""
        b, k, _ = modes.shape
        poses = bound_heading(self.reg(modes).reshape(b, k, self.num_poses, 3))
        return self.cls(modes.detach() if detach_confidence else modes).squeeze(-1), poses
