"""Progress along the route centerline (EP's raw progress) and lane keeping (LK), batched in torch.

The centerline is ``scene.route`` (P, 3) with ``scene.route_valid``. Following NAVSIM's
``pdm_scorer`` (reference notes, section 3.2):

* raw progress = projection of the ego centre at the last state minus at the first, clipped
  at 0 (metres along the centerline);
* LK (v2) = 0 if the centre stays more than 0.5 m from the centerline for 20 consecutive
  steps (2 s); steps inside a junction are skipped without resetting the count.
"""

from __future__ import annotations

import math

import torch

from .areas import EgoAreas

LANE_KEEPING_LIMIT = 0.5  # m
LANE_KEEPING_STEPS = math.ceil(2.0 / 0.1)


def _segments(route: torch.Tensor, valid: torch.Tensor):
    """Segment starts, directions, lengths and cumulative arclengths of each batch's valid route."""
    pts = route[..., :2]
    a, b = pts[:, :-1], pts[:, 1:]
    seg_valid = valid[:, :-1] & valid[:, 1:]
    d = b - a
    length = torch.linalg.vector_norm(d, dim=-1) * seg_valid
    start = torch.cumsum(length, dim=1) - length
    return a, d, length, start, seg_valid


def project(points: torch.Tensor, route: torch.Tensor, valid: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Arclength of the nearest centerline point and the distance to it, for points (B, T, 2): (B, T) each."""
    along, lateral = project_signed(points, route, valid)
    return along, lateral.abs()


def project_signed(points: torch.Tensor, route: torch.Tensor, valid: torch.Tensor):
    """Arclength along the centerline and signed lateral offset (left positive) of points (B, T, 2)."""
    a, d, length, start, seg_valid = _segments(route.to(points.dtype), valid)
    rel = points[:, :, None, :] - a[:, None]  # (B, T, S, 2)
    denom = (d * d).sum(-1).clamp(min=1e-12)[:, None]
    u = ((rel * d[:, None]).sum(-1) / denom).clamp(0.0, 1.0)
    closest = a[:, None] + u[..., None] * d[:, None]
    dist = torch.linalg.vector_norm(points[:, :, None, :] - closest, dim=-1)
    dist = torch.where(seg_valid[:, None], dist, torch.full_like(dist, float("inf")))
    best = dist.argmin(-1, keepdim=True)
    along = torch.gather(start[:, None].expand_as(dist) + u * length[:, None], -1, best)[..., 0]
    side = torch.sign(d[:, None, :, 0] * rel[..., 1] - d[:, None, :, 1] * rel[..., 0])
    lateral = torch.gather(dist * torch.where(side == 0, torch.ones_like(side), side), -1, best)[..., 0]
    return along, lateral


def raw_progress(areas: EgoAreas, scene: dict) -> torch.Tensor:
    """Metres of centerline progress of the ego centre from the first to the last state, >= 0, (B,)."""
    along, _ = project(areas.centre[:, [0, -1]], scene["route"], scene["route_valid"])
    return (along[:, 1] - along[:, 0]).clamp(min=0.0)


def lane_keeping(areas: EgoAreas, scene: dict) -> torch.Tensor:
    """LK (B,): 0 after 20 consecutive non-junction steps more than 0.5 m from the centerline."""
    _, dist = project(areas.centre, scene["route"], scene["route_valid"])
    exceed = dist > LANE_KEEPING_LIMIT
    count = torch.zeros(dist.shape[0], dtype=torch.long, device=dist.device)
    failed = torch.zeros(dist.shape[0], dtype=torch.bool, device=dist.device)
    for t in range(dist.shape[1]):
        skip = areas.in_intersection[:, t]
        count = torch.where(skip, count, torch.where(exceed[:, t], count + 1, torch.zeros_like(count)))
        failed |= count >= LANE_KEEPING_STEPS
    return (~failed).to(dist.dtype)
