"""PDMS (NAVSIM v1) of plans, and PDM-Closed, batched in torch over scenes.

``PDMS = NC * DAC * (5 EP + 5 TTC + 2 C) / 12`` (reference notes, section 3.3), every
sub-score computed on the plan's simulated states (``simulation.simulate``) against the
sample's ``scene`` context. EP (v1): with ``m = NC * DAC`` and raw centerline progress ``p``,
if the best ``p * m`` of {PDM-Closed, the plan} exceeds 5 m then ``EP = p * m / best``,
otherwise ``EP = 1`` (0 where ``m = 0``).

PDM-Closed (NAVSIM's metric-cache planner): IDM along the route centerline shifted by
{0, -1, +1} m at {0.2, 0.4, 0.6, 0.8, 1.0} of the speed limit (headway 1.5 s, minimum gap
1.0 m, a_max 1.5 m/s^2, comfortable deceleration 3.0 m/s^2), stopping for the nearest agent
in its corridor and for red lights on the route; each of the 15 candidates is simulated and
scored, and the best PDMS (progress normalised among the candidates) is kept.
"""

from __future__ import annotations

import math

import torch

from ..data.world.scenarios import EGO_FRONT, EGO_WIDTH
from .areas import drivable_area_compliance, ego_areas, ego_points, lookup
from .collisions import no_at_fault_collisions, time_to_collision
from .comfort import comfort_score
from .progress import project_signed, raw_progress
from .simulation import simulate

PROGRESS_FLOOR = 5.0  # m
SPEED_FRACTIONS = (0.2, 0.4, 0.6, 0.8, 1.0)
LATERAL_OFFSETS = (0.0, -1.0, 1.0)
IDM = {"headway": 1.5, "min_gap": 1.0, "a_max": 1.5, "b": 3.0}
EGO_HALF_WIDTH = EGO_WIDTH / 2
V1_KEYS = ("v1_nc", "v1_dac", "v1_ep", "v1_ttc", "v1_c", "pdms")


def _expand(scene: dict, n: int) -> dict:
    """Repeat every scene of a batch ``n`` times (candidates of one scene stay together)."""
    return {k: v.repeat_interleave(n, dim=0) if isinstance(v, torch.Tensor) else v for k, v in scene.items()}


def sub_scores(states: torch.Tensor, scene: dict) -> dict[str, torch.Tensor]:
    """NC, DAC, TTC, C and raw progress (B,) of simulated states (B, 41, 11)."""
    areas = ego_areas(states, scene)
    corners, _ = ego_points(states)
    return {
        "nc": no_at_fault_collisions(states, areas, scene, corners),
        "dac": drivable_area_compliance(areas),
        "ttc": time_to_collision(states, areas, scene, corners),
        "c": torch.as_tensor(comfort_score(states), dtype=states.dtype, device=states.device),
        "progress": raw_progress(areas, scene),
    }


def _combine(s: dict[str, torch.Tensor], best_progress: torch.Tensor) -> dict[str, torch.Tensor]:
    multi = s["nc"] * s["dac"]
    masked = s["progress"] * multi
    ep = torch.where(best_progress > PROGRESS_FLOOR, masked / best_progress.clamp(min=1e-9),
                     torch.where(multi > 0, torch.ones_like(multi), torch.zeros_like(multi)))
    score = multi * (5 * ep + 5 * s["ttc"] + 2 * s["c"]) / 12
    return {"v1_nc": s["nc"], "v1_dac": s["dac"], "v1_ep": ep, "v1_ttc": s["ttc"], "v1_c": s["c"], "pdms": score}


def idm_candidates(scene: dict, initial_state: torch.Tensor) -> torch.Tensor:
    """PDM-Closed's 15 candidate plans (B, 15, 8, 3) at 2 Hz from the route and the agents."""
    route, valid = scene["route"].to(initial_state.dtype), scene["route_valid"]
    b = route.shape[0]
    n = len(SPEED_FRACTIONS) * len(LATERAL_OFFSETS)
    frac = torch.tensor([f for _ in LATERAL_OFFSETS for f in SPEED_FRACTIONS], dtype=route.dtype)
    offs = torch.tensor([o for o in LATERAL_OFFSETS for _ in SPEED_FRACTIONS], dtype=route.dtype)
    limit = scene["speed_limit"].to(route.dtype).reshape(b, 1)
    v0 = (limit * frac[None]).clamp(min=0.5)  # (B, 15)
    s_ego, _ = project_signed(initial_state[:, None, :2], route, valid)
    s = s_ego.repeat(1, n)  # rear axle along the centerline
    v = initial_state[:, 3:4].repeat(1, n).clamp(min=0.0)
    # red lights on the route: centerline points on a red connector cell
    cum = torch.cat([torch.zeros(b, 1, dtype=route.dtype), torch.cumsum(
        torch.linalg.vector_norm(torch.diff(route[..., :2], dim=1), dim=-1) * (valid[:, 1:] & valid[:, :-1]), 1)], 1)
    light = lookup(scene["light_id"].long(), route[..., :2], outside=0)  # (B, P)
    cls_static = ~torch.isin(scene["agent_class"], torch.tensor((1, 2, 3)))
    sqrt_ab = 2 * math.sqrt(IDM["a_max"] * IDM["b"])
    samples = []
    prev_along = None
    for k in range(41):
        boxes = scene["agent_boxes"][:, k].to(route.dtype)
        along, lateral = project_signed(boxes[..., :2], route, valid)  # (B, A)
        speed_along = torch.zeros_like(along) if prev_along is None else (along - prev_along) / 0.1
        prev_along = along
        speed_along = torch.where(cls_static, torch.zeros_like(speed_along), speed_along.clamp(min=0.0))
        half = boxes[..., 4] / 2 + EGO_HALF_WIDTH + 0.3
        present = scene["agent_valid"][:, k]
        in_corridor = present[:, None] & ((lateral[:, None] - offs[None, :, None]).abs() < half[:, None])  # (B,15,A)
        gap = along[:, None] - boxes[..., 3][:, None] / 2 - (s[..., None] + EGO_FRONT)
        ahead = in_corridor & (gap > -1.0)
        gap = torch.where(ahead, gap, torch.full_like(gap, 1e6))
        lead_gap, lead_idx = gap.min(-1)
        lead_v = torch.gather(speed_along, 1, lead_idx)
        red = (light > 0) & torch.gather(scene["light_red"][:, :, min(k, 50)], 1, (light - 1).clamp(min=0))
        stop = torch.where(red, cum, torch.full_like(cum, 1e6))[:, None] - (s[..., None] + EGO_FRONT)
        stop = torch.where(stop > -0.5, stop, torch.full_like(stop, 1e6)).min(-1).values
        use_stop = stop < lead_gap
        gap_k = torch.where(use_stop, stop, lead_gap).clamp(min=0.1)
        dv = v - torch.where(use_stop, torch.zeros_like(lead_v), lead_v)
        s_star = IDM["min_gap"] + (v * IDM["headway"] + v * dv / sqrt_ab).clamp(min=0.0)
        a = IDM["a_max"] * (1 - (v / v0) ** 4 - torch.where(gap_k < 1e5, (s_star / gap_k) ** 2, torch.zeros_like(gap_k)))
        if k % 5 == 0 and k > 0:
            samples.append(s.clone())
        v_new = (v + a.clamp(min=-IDM["b"] * 3) * 0.1).clamp(min=0.0)
        s = s + 0.5 * (v + v_new) * 0.1
        v = v_new
    along = torch.stack(samples, -1)  # (B, 15, 8) rear axle along the centerline
    # poses on the offset centerline
    pts, head = route[..., :2], route[..., 2]
    normal = torch.stack([-torch.sin(head), torch.cos(head)], -1)
    out = []
    for j in range(n):
        line = pts + offs[j] * normal
        idx = torch.searchsorted(cum.contiguous(), along[:, j].contiguous()).clamp(1, route.shape[1] - 1)
        c0, c1 = torch.gather(cum, 1, idx - 1), torch.gather(cum, 1, idx)
        w = ((along[:, j] - c0) / (c1 - c0).clamp(min=1e-9)).clamp(0, 1)
        p0 = torch.gather(line, 1, (idx - 1)[..., None].expand(-1, -1, 2))
        p1 = torch.gather(line, 1, idx[..., None].expand(-1, -1, 2))
        h0, h1 = torch.gather(head, 1, idx - 1), torch.gather(head, 1, idx)
        out.append(torch.cat([p0 + w[..., None] * (p1 - p0), (h0 + w * (h1 - h0))[..., None]], -1))
    return torch.stack(out, 1)


def pdm_closed(scene: dict, initial_state: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """PDM-Closed's plan (B, 8, 3) and its sub-scores, choosing among the IDM candidates by PDMS."""
    b = initial_state.shape[0]
    cand = idm_candidates(scene, initial_state)  # (B, 15, 8, 3)
    n = cand.shape[1]
    states = simulate(cand.reshape(b * n, 8, 3), initial_state.repeat_interleave(n, 0))
    s = sub_scores(states, _expand(scene, n))
    multi = (s["nc"] * s["dac"]).reshape(b, n)
    best = (s["progress"].reshape(b, n) * multi).max(1).values.repeat_interleave(n)
    score = _combine(s, best)["pdms"].reshape(b, n)
    pick = score.argmax(1)
    chosen = {k: v.reshape(b, n)[torch.arange(b), pick] for k, v in s.items()}
    return cand[torch.arange(b), pick], chosen


def pdms(plan: torch.Tensor, scene: dict) -> dict[str, torch.Tensor]:
    """PDMS (v1) and its sub-scores (B,) for plans (B, 8, 3) in the frame of each sample."""
    initial = scene["ego_state"].to(torch.float64)
    _, closed = pdm_closed(scene, initial)
    s = sub_scores(simulate(plan.to(torch.float64), initial), scene)
    best = torch.maximum(s["progress"] * s["nc"] * s["dac"], closed["progress"] * closed["nc"] * closed["dac"])
    return _combine(s, best)
