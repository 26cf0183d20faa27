"""No-at-fault-collision (NC) and time-to-collision (TTC) of simulated plans, batched in torch.

Follows NAVSIM's ``pdm_scorer`` and nuPlan's collision rules (reference notes, section 3.2),
against the ``scene`` agent boxes (10 Hz, t = 0 ... 5 s; tokens are agent slots):

NC: at every simulated step, each agent whose box overlaps the ego box (and is not on the
proposal's ignore list) is classified, in this order: ego stopped (speed <= 0.05 m/s), track
stopped (``scene.agent_moving`` false, i.e. speed <= 0.05 m/s, or a static object), track
behind the ego (bearing from the rear axle over 150 deg off the heading), ego front edge
(front-left to front-right corner) touching the track, otherwise lateral. Stopped-track and front collisions are at fault, and lateral ones
while the ego is in several lanes or off the drivable area; at fault scores 0 for vehicles,
pedestrians and bicycles and 0.5 for static objects (the minimum over steps); a collision not
at fault puts the agent on the ignore list.

TTC (v2 steps): for t = 0 ... 31 the ego box is projected at constant speed and heading by
0, 0.3, 0.6 and 0.9 s and checked against the agents at t + 0, 3, 6, 9; skipped below
5e-3 m/s and for ignored agents. A hit is an infraction if the agent is ahead (bearing within
30 deg) or, with the ego in several lanes, off-road or in a junction, not behind; otherwise
the agent joins the ignore list. TTC is 0 after any infraction.
"""

from __future__ import annotations

import math

import torch

from ..data.world.geometry import box_corners
from .areas import EgoAreas, lookup
from .openloop import boxes_overlap
from .simulation import HEADING, VX, VY, X, Y

EGO_STOPPED = 5e-2  # m/s, collision classification
TTC_STOPPED = 5e-3  # m/s
TTC_STEPS = (0, 3, 6, 9)  # projections, in 0.1 s steps
AHEAD_DEG, BEHIND_DEG = 30.0, 150.0
AGENT_CLASSES = (1, 2, 3)  # vehicle, pedestrian, bicycle: at-fault collisions with them score 0


def _bearing(states: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
    """|angle| between the ego heading and the direction from its rear axle to each agent centre, (B, A)."""
    d = centres - states[:, None, [X, Y]]
    ang = torch.atan2(d[..., 1], d[..., 0]) - states[:, None, HEADING]
    return torch.abs(torch.remainder(ang + math.pi, 2 * math.pi) - math.pi)


def _segments_cross(p1, p2, q1, q2) -> torch.Tensor:
    """Whether segments p1-p2 and q1-q2 (broadcast, (..., 2)) intersect, touching included."""
    def orient(a, b, c):
        return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])
    o1, o2, o3, o4 = orient(p1, p2, q1), orient(p1, p2, q2), orient(q1, q2, p1), orient(q1, q2, p2)
    return (o1 * o2 <= 0) & (o3 * o4 <= 0)


def _point_in_quad(p, quad) -> torch.Tensor:
    """Point p (..., 2) inside the counter-clockwise quadrilateral (..., 4, 2)."""
    nxt = torch.roll(quad, -1, dims=-2)
    cross = (nxt[..., 0] - quad[..., 0]) * (p[..., None, 1] - quad[..., 1]) - (nxt[..., 1] - quad[..., 1]) * (
        p[..., None, 0] - quad[..., 0])
    return (cross >= 0).all(-1)


def front_edge_touches(ego: torch.Tensor, others: torch.Tensor) -> torch.Tensor:
    """Ego front edge (corners 0 and 3: front-left, front-right) meets each box, (B, A)."""
    a, b = ego[:, None, 0], ego[:, None, 3]  # (B, 1, 2)
    edges = torch.stack([others, torch.roll(others, -1, dims=-2)], dim=-2)  # (B, A, 4, 2, 2)
    crosses = _segments_cross(a[..., None, :], b[..., None, :], edges[..., 0, :], edges[..., 1, :]).any(-1)
    return crosses | _point_in_quad(a, others) | _point_in_quad(b, others)


def _agent_corners(scene: dict, t: int, dtype) -> torch.Tensor:
    b = scene["agent_boxes"][:, t].to(dtype)
    return box_corners(b[..., 0], b[..., 1], b[..., 2], b[..., 3], b[..., 4])


def no_at_fault_collisions(states: torch.Tensor, areas: EgoAreas, scene: dict, ego: torch.Tensor) -> torch.Tensor:
    """NC (B,) for simulated states (B, T, 11) with their areas and ego corners (B, T, 4, 2)."""
    bsz, steps = states.shape[:2]
    score = torch.ones(bsz, dtype=states.dtype, device=states.device)
    ignored = torch.zeros_like(scene["agent_valid"][:, 0])
    is_agent = torch.isin(scene["agent_class"], torch.tensor(AGENT_CLASSES, device=states.device))
    for t in range(steps):
        others = _agent_corners(scene, t, states.dtype)  # (B, A, 4, 2)
        hit = boxes_overlap(ego[:, t, None].expand_as(others), others) & scene["agent_valid"][:, t] & ~ignored
        if not hit.any():
            continue
        st = states[:, t]
        ego_stopped = torch.hypot(st[:, VX], st[:, VY]) <= EGO_STOPPED
        track_stopped = ~scene["agent_moving"][:, t] | ~is_agent
        centres = scene["agent_boxes"][:, t, :, :2].to(states.dtype)
        behind = _bearing(st, centres) > math.radians(BEHIND_DEG)
        front = front_edge_touches(ego[:, t], others)
        lateral_at_fault = (areas.multiple_lanes[:, t] | areas.non_drivable[:, t])[:, None]
        e = ego_stopped[:, None]
        at_fault = ~e & (track_stopped | (~behind & (front | lateral_at_fault)))
        penalty = torch.where(is_agent, torch.zeros_like(score[:, None]), torch.full_like(score[:, None], 0.5))
        score = torch.minimum(score, torch.where(hit & at_fault, penalty, torch.ones_like(penalty)).amin(-1))
        ignored = ignored | (hit & ~at_fault)
    return score


def time_to_collision(states: torch.Tensor, areas: EgoAreas, scene: dict, ego: torch.Tensor) -> torch.Tensor:
    """TTC (B,) with NAVSIM v2's projection steps."""
    bsz, steps = states.shape[:2]
    score = torch.ones(bsz, dtype=states.dtype, device=states.device)
    ignored = torch.zeros_like(scene["agent_valid"][:, 0])
    speed = torch.hypot(states[..., VX], states[..., VY])  # (B, T)
    velocity = torch.stack([torch.cos(states[..., HEADING]), torch.sin(states[..., HEADING])], -1) * speed[..., None]
    in_junction = lookup(scene["intersection"], states[..., [X, Y]], outside=False)  # rear axle, as NAVSIM
    last = steps - 1 - max(TTC_STEPS)
    for t in range(last + 1):
        st = states[:, t]
        risky = (areas.multiple_lanes[:, t] | areas.non_drivable[:, t] | in_junction[:, t])[:, None]
        moving = (speed[:, t] >= TTC_STOPPED)[:, None]
        for f in TTC_STEPS:
            projected = ego[:, t] + velocity[:, t, None, :] * (f * 0.1)
            others = _agent_corners(scene, t + f, states.dtype)
            hit = boxes_overlap(projected[:, None].expand_as(others), others) & scene["agent_valid"][:, t + f]
            hit = hit & ~ignored & moving
            if not hit.any():
                continue
            bearing = _bearing(st, scene["agent_boxes"][:, t + f, :, :2].to(states.dtype))
            infraction = (bearing < math.radians(AHEAD_DEG)) | (risky & (bearing <= math.radians(BEHIND_DEG)))
            score = torch.where((hit & infraction).any(-1), torch.zeros_like(score), score)
            ignored = ignored | (hit & ~infraction)
    return score
