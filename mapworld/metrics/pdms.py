"""Sub-scores of simulated plans and their two aggregates, PDMS (NAVSIM v1) and EPDMS (v2).

Every sub-score is computed on a plan's simulated states (``simulation.simulate``) against
the sample's ``scene`` context (reference notes, sections 3.2-3.3):

* PDMS (v1.1) ``= NC * DAC * (5 EP + 5 TTC + 2 C) / 12``. EP: with ``m = NC * DAC`` and raw
  centerline progress ``p``, if the best ``p * m`` of {PDM-Closed, the plan} exceeds 5 m then
  ``EP = p * m / best``, else ``EP = 1`` (0 where ``m = 0``). TTC over t = 0 ... 40.
* EPDMS (v2) ``= NC * DAC * DDC * TLC * (5 EP + 5 TTC + 2 LK + 2 HC + 2 EC) / 16``, or ``/ 14``
  without EC when the scene has no earlier frame (NAVSIM's ``compute_final_scores``). EP: with
  ``m = NC * DAC * DDC * TLC``, if the best ``p * m`` exceeds 5 m then ``EP = clip(p / best,
  0, 1)``, else 1. TTC over t = 0 ... 31; HC with the 1.5 s logged past prepended; EC against
  the plan made 0.5 s earlier.
* Human filter (v2, ``human_penalty_filter``): every sub-score on which the logged human
  trajectory itself scores exactly 0 is set to 1 for the plan, and the aggregate recomputed;
  EP keeps the value computed before filtering, as NAVSIM does.
"""

from __future__ import annotations

import math

import torch

from .areas import (
    RASTER_KEYS,
    drivable_area_compliance,
    driving_direction_compliance,
    ego_areas,
    ego_points,
    traffic_light_compliance,
)
from .collisions import nearby_agents, no_at_fault_collisions, time_to_collision
from .comfort import comfort_score, history_comfort
from .progress import lane_keeping, raw_progress

PROGRESS_FLOOR = 5.0  # m
V1_KEYS = ("v1_nc", "v1_dac", "v1_ep", "v1_ttc", "v1_c", "pdms")
V2_KEYS = ("v2_nc", "v2_dac", "v2_ddc", "v2_tlc", "v2_ep", "v2_ttc", "v2_lk", "v2_hc", "v2_ec", "epdms")
V2_WEIGHTS = {"ep": 5.0, "ttc_v2": 5.0, "lk": 2.0, "hc": 2.0, "ec": 2.0}
HUMAN_FILTERED = ("nc", "dac", "ddc", "tlc", "ttc_v2", "lk")  # the human's EP and HC are always 1


def expand(scene: dict, n: int) -> dict:
    """Repeat every scene of a batch ``n`` times (rows of one scene stay together).

    Rasters are not copied: :func:`~mapworld.metrics.areas.lookup` maps n consecutive rows
    onto one raster.
    """
    return {k: v.repeat_interleave(n, dim=0) if isinstance(v, torch.Tensor) and k not in RASTER_KEYS else v
            for k, v in scene.items()}


def sub_scores(states: torch.Tensor, scene: dict, history: torch.Tensor | None = None,
               multiplicative_only: bool = False) -> dict[str, torch.Tensor]:
    """Every sub-score (B,) of simulated states (B, 41, 11); HC needs ``history`` (B, 15, 11).

    Keys: nc, dac, ddc (v2 rule), tlc, ttc_v1, ttc_v2, c (v1), lk, hc, progress (raw, m).
    Without ``history``, HC is 1, as for NAVSIM's human run, which passes no past. ``scene``
    may hold one row per n consecutive state rows (candidates of one scene); it is expanded
    here, after the agent slots are cut to those any of the n rows can meet. ``multiplicative_only``:
    just what an EP normaliser needs (nc, dac, ddc, tlc, progress).
    """
    rows = states.shape[0] // scene["agent_boxes"].shape[0]
    near = nearby_agents(states, scene)
    if rows > 1:
        near = expand(near, rows)
    scene = near
    areas = ego_areas(states, scene)
    corners, _ = ego_points(states)
    if multiplicative_only:
        return {"nc": no_at_fault_collisions(states, areas, near, corners), "dac": drivable_area_compliance(areas),
                "ddc": driving_direction_compliance(areas, version=2), "tlc": traffic_light_compliance(areas),
                "progress": raw_progress(areas, scene)}
    ttc_v1, ttc_v2 = time_to_collision(states, areas, near, corners)

    def as_tensor(x):
        return torch.as_tensor(x, dtype=states.dtype, device=states.device)

    if history is None:
        hc = torch.ones(states.shape[0], dtype=states.dtype, device=states.device)
    else:
        hc = as_tensor(history_comfort(states, history))
    return {
        "nc": no_at_fault_collisions(states, areas, near, corners),
        "dac": drivable_area_compliance(areas),
        "ddc": driving_direction_compliance(areas, version=2),
        "tlc": traffic_light_compliance(areas),
        "ttc_v1": ttc_v1,
        "ttc_v2": ttc_v2,
        "c": as_tensor(comfort_score(states)),
        "lk": lane_keeping(areas, scene),
        "hc": hc,
        "progress": raw_progress(areas, scene),
    }


def v1_multiplier(s: dict[str, torch.Tensor]) -> torch.Tensor:
    return s["nc"] * s["dac"]


def v2_multiplier(s: dict[str, torch.Tensor]) -> torch.Tensor:
    return s["nc"] * s["dac"] * s["ddc"] * s["tlc"]


def v1_aggregate(s: dict[str, torch.Tensor], best_progress: torch.Tensor) -> dict[str, torch.Tensor]:
    """PDMS (v1.1) and its sub-scores; ``best_progress`` is the EP normaliser (see module docstring)."""
    multi = v1_multiplier(s)
    masked = s["progress"] * multi
    ep = torch.where(best_progress > PROGRESS_FLOOR, masked / best_progress.clamp(min=1e-9),
                     torch.where(multi > 0, torch.ones_like(multi), torch.zeros_like(multi)))
    score = multi * (5 * ep + 5 * s["ttc_v1"] + 2 * s["c"]) / 12
    return {"v1_nc": s["nc"], "v1_dac": s["dac"], "v1_ep": ep, "v1_ttc": s["ttc_v1"], "v1_c": s["c"], "pdms": score}


def v2_progress(s: dict[str, torch.Tensor], best_progress: torch.Tensor) -> torch.Tensor:
    ratio = (s["progress"] / best_progress.clamp(min=1e-9)).clamp(0.0, 1.0)
    return torch.where(best_progress > PROGRESS_FLOOR, ratio, torch.ones_like(ratio))


def v2_aggregate(s: dict[str, torch.Tensor], best_progress: torch.Tensor | None = None,
                 ec: torch.Tensor | None = None, ep: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
    """EPDMS (v2) and its sub-scores. ``ec`` (B,) may hold NaN where the scene has no earlier
    frame: its weight is dropped there (denominator 14). ``ep`` overrides EP (human filter)."""
    if ep is None:
        ep = v2_progress(s, best_progress)
    if ec is None:
        ec = torch.full_like(ep, math.nan)
    has_ec = ~torch.isnan(ec)
    w = V2_WEIGHTS
    weighted = w["ep"] * ep + w["ttc_v2"] * s["ttc_v2"] + w["lk"] * s["lk"] + w["hc"] * s["hc"]
    weighted = weighted + torch.where(has_ec, w["ec"] * torch.nan_to_num(ec), torch.zeros_like(ec))
    total = sum(w.values()) - torch.where(has_ec, 0.0, w["ec"])
    score = v2_multiplier(s) * weighted / total
    return {"v2_nc": s["nc"], "v2_dac": s["dac"], "v2_ddc": s["ddc"], "v2_tlc": s["tlc"], "v2_ep": ep,
            "v2_ttc": s["ttc_v2"], "v2_lk": s["lk"], "v2_hc": s["hc"], "v2_ec": ec, "epdms": score}


def human_filter(s: dict[str, torch.Tensor], human: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The plan's sub-scores with 1 wherever the human's own sub-score is exactly 0."""
    out = dict(s)
    for k in HUMAN_FILTERED:
        out[k] = torch.where(human[k] == 0, torch.ones_like(s[k]), s[k])
    return out
