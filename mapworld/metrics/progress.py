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
COARSE_STRIDE = 4  # vertices
PROJECTION_CHUNK = 1 << 22  # entries of the point-to-vertex distance table per call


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


def _nearest_vertex(points: torch.Tensor, vertices: torch.Tensor, stride: int = COARSE_STRIDE) -> torch.Tensor:
    """Index (B, T) of the vertex (B, P, 2) nearest each point (B, T, 2), coarse to fine.

    The nearest of every ``stride``-th vertex first, then the nearest within ``stride`` of
    it: the same vertex wherever the polyline does not curve back within a few metres.
    """
    p = vertices.shape[1]
    coarse = torch.cdist(points, vertices[:, ::stride], compute_mode="use_mm_for_euclid_dist").argmin(-1) * stride
    cand = (coarse[..., None] + torch.arange(-stride, stride + 1, device=points.device)).clamp(0, p - 1)
    flat = cand.reshape(cand.shape[0], -1)
    near = torch.gather(vertices, 1, flat[..., None].expand(-1, -1, 2)).reshape(*cand.shape, 2)
    best = torch.linalg.vector_norm(near - points[..., None, :], dim=-1).argmin(-1, keepdim=True)
    return torch.gather(cand, -1, best)[..., 0]


def project_signed(points: torch.Tensor, route: torch.Tensor, valid: torch.Tensor, window: int = 2):
    """Arclength along the centerline and signed lateral offset (left positive) of points (B, T, 2).

    The nearest valid vertex is found first; the point is then projected onto the ``window``
    segments on either side of it and the closest foot kept. With the route's 1 m spacing
    this is the global nearest segment wherever the centerline does not fold back on itself
    within a few metres of the point (tests compare it with the all-segments projection).
    """
    per_row = points.shape[1] * route.shape[1]
    chunk = max(1, PROJECTION_CHUNK // max(per_row, 1))
    if points.shape[0] > chunk:  # bound the (B, T, P) distance table
        parts = [project_signed(points[i:i + chunk], route[i:i + chunk], valid[i:i + chunk], window)
                 for i in range(0, points.shape[0], chunk)]
        return torch.cat([p[0] for p in parts]), torch.cat([p[1] for p in parts])
    a, d, length, start, seg_valid = _segments(route.to(points.dtype), valid)
    # invalid vertices are moved far away rather than masked in the (B, T, P) table; matrix-
    # product distances are exact enough to pick the nearest vertex, and the foot is exact
    pts = torch.where(valid[..., None], route[..., :2].to(points.dtype), torch.full_like(route[..., :2], 1e7))
    nearest = _nearest_vertex(points, pts)
    offsets = torch.arange(-window, window, device=points.device)
    seg = (nearest[..., None] + offsets).clamp(0, a.shape[1] - 1)  # (B, T, 2 window)
    flat = seg.reshape(seg.shape[0], -1)

    def pick(x):  # gather per-segment values (B, S, ...) at seg
        if x.ndim == 2:
            return torch.gather(x, 1, flat).reshape(seg.shape)
        return torch.gather(x, 1, flat[..., None].expand(-1, -1, x.shape[-1])).reshape(*seg.shape, x.shape[-1])

    a_s, d_s, len_s, start_s, ok_s = pick(a), pick(d), pick(length), pick(start), pick(seg_valid)
    rel = points[:, :, None, :] - a_s
    denom = (d_s * d_s).sum(-1).clamp(min=1e-12)
    u = ((rel * d_s).sum(-1) / denom).clamp(0.0, 1.0)
    dist = torch.linalg.vector_norm(rel - u[..., None] * d_s, dim=-1)
    dist = torch.where(ok_s, dist, torch.full_like(dist, float("inf")))
    best = dist.argmin(-1, keepdim=True)
    along = torch.gather(start_s + u * len_s, -1, best)[..., 0]
    side = torch.sign(d_s[..., 0] * rel[..., 1] - d_s[..., 1] * rel[..., 0])
    lateral = torch.gather(dist * torch.where(side == 0, torch.ones_like(side), side), -1, best)[..., 0]
    return along, lateral


def raw_progress(areas: EgoAreas, scene: dict) -> torch.Tensor:
    """Metres of centerline progress of the ego centre from the first to the last state, >= 0, (B,)."""
    along, _ = project(areas.centre[:, [0, -1]], scene["route"], scene["route_valid"])
    return (along[:, 1] - along[:, 0]).clamp(min=0.0)


def lane_keeping(areas: EgoAreas, scene: dict) -> torch.Tensor:
    """LK (B,): 0 after 20 consecutive non-junction steps more than 0.5 m from the centerline."""
    _, dist = project(areas.centre, scene["route"], scene["route_valid"])
    return (~lane_keeping_fails(dist > LANE_KEEPING_LIMIT, areas.in_intersection)).to(dist.dtype)


def lane_keeping_fails(exceed: torch.Tensor, junction: torch.Tensor) -> torch.Tensor:
    """(B,) whether NAVSIM's LK count (+1 per step off the centerline, reset on it, junction steps
    neither) reaches 20, for masks (B, T): the count since the last reset from cumulative sums."""
    counted = exceed & ~junction
    reset = ~exceed & ~junction
    csum = torch.cumsum(counted.long(), dim=1)
    steps = torch.arange(exceed.shape[1], device=exceed.device).expand_as(csum)
    last_reset = torch.cummax(torch.where(reset, steps, torch.full_like(steps, -1)), dim=1).values
    base = torch.where(last_reset >= 0, torch.gather(csum, 1, last_reset.clamp(min=0)), torch.zeros_like(csum))
    return ((csum - base) >= LANE_KEEPING_STEPS).any(-1)
