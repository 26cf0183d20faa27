"""No-at-fault-collision (NC) and time-to-collision (TTC) of simulated plans, batched in torch.

Follows NAVSIM's ``pdm_scorer`` and nuPlan's collision rules (reference notes, section 3.2),
against the ``scene`` agent boxes (10 Hz, t = 0 ... 5 s; tokens are agent slots):

NC: at every simulated step, each agent whose box overlaps the ego box (and is not on the
proposal's ignore list) is classified, in this order: ego stopped (speed <= 0.05 m/s), track
stopped (a static object, or ``scene.agent_moving`` false at the agent's *first observed* step:
navsim's ``PDMScorer._calculate_no_at_fault_collision`` classifies against
``PDMObservation.unique_objects``, which ``update_replay`` fills with each track as it first
appears in the horizon, so a car that pulls away is a stopped track throughout), track
behind the ego (bearing from the rear axle over 150 deg off the heading), ego front edge
(front-left to front-right corner) touching the track, otherwise lateral. Stopped-track and front collisions are at fault, and lateral ones
while the ego is in several lanes or off the drivable area; at fault scores 0 for vehicles,
pedestrians and bicycles and 0.5 for static objects (the minimum over steps); a collision not
at fault puts the agent on the ignore list.

TTC: for t = 0 ... 40 (v1, agents to 4.9 s) or t = 0 ... 31 (v2) the ego box is projected at constant speed and heading by
0, 0.3, 0.6 and 0.9 s and checked against the agents at t + 0, 3, 6, 9; skipped below
5e-3 m/s and for ignored agents. A hit is an infraction if the agent is ahead (bearing within
30 deg) or, with the ego in several lanes, off-road or in a junction, not behind; otherwise
the agent joins the ignore list. TTC is 0 after any infraction.
"""

from __future__ import annotations

import math

import torch

from ..core.ego import EGO_LENGTH, EGO_WIDTH
from ..core.geometry import box_corners
from .areas import EgoAreas, ego_points, lookup
from .openloop import _separating_axis_overlap
from .simulation import HEADING, VX, VY, X, Y

EGO_STOPPED = 5e-2  # m/s, collision classification
TTC_STOPPED = 5e-3  # m/s
TTC_STEPS = (0, 3, 6, 9)  # projections, in 0.1 s steps
AHEAD_DEG, BEHIND_DEG = 30.0, 150.0
AGENT_CLASSES = (1, 2, 3)  # vehicle, pedestrian, bicycle: at-fault collisions with them score 0


AGENT_FIELDS = ("agent_boxes", "agent_valid", "agent_moving", "agent_class")
EGO_HALF_DIAGONAL = 0.5 * math.hypot(EGO_LENGTH, EGO_WIDTH)


def nearby_agents(states: torch.Tensor, scene: dict) -> dict:
    """``scene`` with its agent slots cut to those that could meet the ego box (broad phase).

    An agent is kept if at some step t one of the ego centres NC and TTC test (the centre at
    t, moved at constant velocity by 0, 0.3, 0.6 and 0.9 s) comes within the sum of the two
    half diagonals of the agent's centre at t + 0, 3, 6, 9: two boxes farther apart cannot
    overlap, so results do not change, only the work (tests compare against the full scene).
    Slots keep their original order. ``states`` may hold n rows per scene (as
    :func:`~mapworld.metrics.pdms.expand` lays them out): a slot is kept for all n if any needs it.
    """
    boxes, valid = scene["agent_boxes"].to(states.dtype), scene["agent_valid"]
    scenes = boxes.shape[0]
    rows = states.shape[0] // scenes
    steps, n = states.shape[1], boxes.shape[1]
    _, centre = ego_points(states)  # (B, T, 2)
    speed = torch.hypot(states[..., VX], states[..., VY])
    direction = torch.stack([torch.cos(states[..., HEADING]), torch.sin(states[..., HEADING])], -1)
    r_agent = 0.5 * torch.hypot(boxes[..., 3], boxes[..., 4]).amax(1)  # (S, A)
    closest = torch.full_like(r_agent, math.inf)
    for f in TTC_STEPS:
        t = torch.arange(min(steps, n - f))
        projected = centre[:, t] + direction[:, t] * (speed[:, t, None] * f * 0.1)  # (B, t, 2)
        projected = projected.reshape(scenes, rows, len(t), 1, 2)
        dist = torch.linalg.vector_norm(boxes[:, None, t + f, :, :2] - projected, dim=-1)  # (S, n, t, A)
        dist = torch.where(valid[:, None, t + f], dist, math.inf).amin(dim=(1, 2))
        closest = torch.minimum(closest, dist)
    keep = closest <= EGO_HALF_DIAGONAL + r_agent + 1e-6
    k = max(int(keep.sum(1).max()), 1)
    order = torch.sort((~keep).to(torch.int8), dim=1, stable=True).indices[:, :k]  # kept slots first
    kept = torch.gather(keep, 1, order)
    out = dict(scene)
    idx_t = order[:, None, :].expand(-1, n, -1)
    out["agent_boxes"] = torch.gather(scene["agent_boxes"], 2, idx_t[..., None].expand(-1, -1, -1, 5))
    out["agent_valid"] = torch.gather(scene["agent_valid"], 2, idx_t) & kept[:, None]
    out["agent_moving"] = torch.gather(scene["agent_moving"], 2, idx_t)
    out["agent_class"] = torch.gather(scene["agent_class"], 1, order)
    return out


def _bearing(states: torch.Tensor, centres: torch.Tensor) -> torch.Tensor:
    """|angle| between the ego heading and the direction from its rear axle to agent centres.

    ``states`` (..., 11) and ``centres`` (..., 2) broadcast against each other.
    """
    d = centres - states[..., [X, Y]]
    ang = torch.atan2(d[..., 1], d[..., 0]) - states[..., HEADING]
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
    """Ego front edge (corners 0 and 3: front-left, front-right) meets each box; (..., 4, 2) both."""
    a, b = ego[..., 0, :], ego[..., 3, :]  # (..., 2)
    edges = torch.stack([others, torch.roll(others, -1, dims=-2)], dim=-2)  # (B, A, 4, 2, 2)
    crosses = _segments_cross(a[..., None, :], b[..., None, :], edges[..., 0, :], edges[..., 1, :]).any(-1)
    return crosses | _point_in_quad(a, others) | _point_in_quad(b, others)


def _agent_corners(boxes: torch.Tensor) -> torch.Tensor:
    return box_corners(boxes[..., 0], boxes[..., 1], boxes[..., 2], boxes[..., 3], boxes[..., 4])


def _ego_hits(ego: torch.Tensor, boxes: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Whether ego boxes (..., 4, 2) overlap agent boxes (..., A, 5) that are valid (..., A).

    Pairs farther apart than their half diagonals are settled from the centres alone; corners
    and the separating-axis test are computed for the remaining pairs only.
    """
    ego_centre = ego.mean(-2)[..., None, :]  # (..., 1, 2)
    reach = EGO_HALF_DIAGONAL + 0.5 * torch.hypot(boxes[..., 3], boxes[..., 4]) + 1e-9
    close = valid & (torch.linalg.vector_norm(boxes[..., :2] - ego_centre, dim=-1) <= reach)
    out = torch.zeros_like(close)
    if close.any():
        idx = close.nonzero(as_tuple=True)
        e = ego[idx[:-1]]  # the ego box of each close pair
        out[close] = _separating_axis_overlap(e, _agent_corners(boxes[idx]))
    return out


def _first(mask: torch.Tensor, dim: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Whether ``mask`` is ever true along ``dim``, and the index of its first true entry."""
    any_ = mask.any(dim)
    return any_, mask.to(torch.int8).argmax(dim)


def no_at_fault_collisions(states: torch.Tensor, areas: EgoAreas, scene: dict, ego: torch.Tensor) -> torch.Tensor:
    """NC (B,) for simulated states (B, T, 11) with their areas and ego corners (B, T, 4, 2).

    An agent leaves the game at its first collision if that one is not at fault (ignore
    list) and keeps scoring its penalty if it is, so NC is the minimum over agents of the
    penalty of each agent's first collision: the step loop of NAVSIM, evaluated at once.
    """
    steps = states.shape[1]
    boxes = scene["agent_boxes"][:, :steps].to(states.dtype)  # (B, T, A, 5)
    hit = _ego_hits(ego, boxes, scene["agent_valid"][:, :steps])  # (B, T, A)
    is_agent = torch.isin(scene["agent_class"], torch.tensor(AGENT_CLASSES, device=states.device))  # (B, A)
    ever, first = _first(hit, 1)  # (B, A)
    rows = torch.arange(states.shape[0])[:, None]
    st = states[rows, first]  # (B, A, 11) the ego at each agent's first collision
    ego_stopped = torch.hypot(st[..., VX], st[..., VY]) <= EGO_STOPPED
    _, seen = _first(scene["agent_valid"][:, :steps], 1)  # (B, A) the step each agent is first observed
    track_stopped = ~torch.gather(scene["agent_moving"][:, :steps], 1, seen[:, None])[:, 0] | ~is_agent
    centres = boxes[rows, first, torch.arange(boxes.shape[2])[None], :2]  # (B, A, 2)
    behind = _bearing(st, centres) > math.radians(BEHIND_DEG)
    front = front_edge_touches(ego[rows, first], _agent_corners(boxes[rows, first, torch.arange(boxes.shape[2])[None]]))
    lateral_at_fault = (areas.multiple_lanes | areas.non_drivable)[rows, first]
    at_fault = ever & ~ego_stopped & (track_stopped | (~behind & (front | lateral_at_fault)))
    penalty = torch.where(is_agent, 0.0, 0.5).to(states.dtype)
    one = torch.ones((), dtype=states.dtype, device=states.device)
    return torch.where(at_fault, penalty, one).amin(-1) if at_fault.shape[-1] else one.expand(states.shape[0])


def time_to_collision(states: torch.Tensor, areas: EgoAreas, scene: dict,
                      ego: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """TTC (B,) of NAVSIM v1 (t up to 40) and v2 (t up to 31).

    NAVSIM loops t, then the projections f, ignoring an agent after a hit that is no
    infraction; so each agent's first hit in (t, f) order decides: TTC is 0 if any agent's
    first hit is an infraction. v1 needs agent boxes to step 49; with fewer, its last steps
    are skipped like v2's.
    """
    steps = states.shape[1]
    n_boxes = scene["agent_boxes"].shape[1]
    f_max = max(TTC_STEPS)
    last = {1: min(steps - 1, n_boxes - 1 - f_max), 2: steps - 1 - f_max}
    t = torch.arange(last[1] + 1)
    st = states[:, t]  # (B, t, 11)
    speed = torch.hypot(st[..., VX], st[..., VY])
    velocity = torch.stack([torch.cos(st[..., HEADING]), torch.sin(st[..., HEADING])], -1) * speed[..., None]
    in_junction = lookup(scene["intersection"], st[..., [X, Y]], outside=False)  # rear axle, as NAVSIM
    risky = (areas.multiple_lanes[:, t] | areas.non_drivable[:, t] | in_junction)[:, :, None, None]  # (B,t,1,1)
    f = torch.tensor(TTC_STEPS)
    shift = velocity[:, :, None, :] * (f[None, None, :, None] * 0.1)  # (B, t, F, 2)
    projected = ego[:, t, None] + shift[..., None, :]  # (B, t, F, 4, 2)
    idx = t[:, None] + f[None]  # (t, F) agent step of each check
    boxes = scene["agent_boxes"][:, idx].to(states.dtype)  # (B, t, F, A, 5)
    hit = _ego_hits(projected, boxes, scene["agent_valid"][:, idx])
    hit &= (speed >= TTC_STOPPED)[:, :, None, None]
    bearing = _bearing(st[:, :, None, None], boxes[..., :2])  # (B, t, F, A)
    infraction = (bearing < math.radians(AHEAD_DEG)) | (risky & (bearing <= math.radians(BEHIND_DEG)))
    scores = []
    for version in (1, 2):
        h = hit[:, : last[version] + 1].flatten(1, 2)  # (B, t * F, A) in (t, f) order
        ever, first = _first(h, 1)
        inf = torch.gather(infraction[:, : last[version] + 1].flatten(1, 2), 1, first[:, None])[:, 0]
        scores.append((~(ever & inf).any(-1)).to(states.dtype))
    return scores[0], scores[1]
