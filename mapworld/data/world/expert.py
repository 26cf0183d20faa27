"""The expert ego: driving command, kinematic state, and alternative futures for one past.

:func:`alternative_futures` is the world's multi-modal ground truth: it re-draws only
the ego's hidden parameters for the future (aggressiveness and the IDM parameters it
drives, gap acceptance, amber behaviour, the timing and duration of a lane change
that has not started, whether to make a discretionary lane change at all) and
re-simulates the ego from its exact state at t = 0. The past is never re-drawn, so
every alternative shares the observed history bit for bit. Other agents replay the
logged rollout: they do not react to the re-drawn ego within the 4 s horizon.
"""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np

from .maps import RoadMap
from .scenarios import LANE_CHANGE_S, OVERTAKE_S, EgoIntent, Plan, draw_driver, ego_vehicle
from .traffic import K_NOW, Rollout, Simulator, build_path


def route_centerline(m: RoadMap, plan: Plan, ego_s: float) -> np.ndarray:
    """Global centerline (P, 2) of the route leg the ego is on at path coordinate ``ego_s``: its lanes'
    centerlines concatenated as PDM-Closed's ``_get_discrete_centerline`` joins baselines, each lane's last
    vertex kept beside the next lane's first."""
    path = plan.scene.vehicles[0].path
    return np.concatenate([m.lanes[i].centerline for i in path.legs[path.leg_at(ego_s)]])


def redraw_intent(rng: np.random.Generator, plan: Plan, stats, s_now: float, v_now: float) -> EgoIntent:
    """Hidden parameters for the future: new trait, and a lane change retimed if not yet begun."""
    intent = plan.intent
    alpha = float(rng.uniform(*stats.aggressiveness))
    legs, changes = [list(leg) for leg in intent.legs], list(intent.changes)
    if changes and changes[0][0] > s_now + 3.0:
        if intent.change_optional and rng.random() < 0.3:
            legs, changes = legs[:1], []
        else:
            evasive = np.isfinite(intent.change_deadline)  # around an obstacle
            length = max(v_now, 5.0) * float(rng.uniform(*(OVERTAKE_S if evasive else LANE_CHANGE_S)))
            lo = s_now + 3.0  # keeps the path up to the present identical (see build_path)
            hi = min(s_now + max(v_now, 3.0) * 2.5, intent.change_deadline - length)
            if hi >= lo:
                changes = [(float(rng.uniform(lo, hi)), length)]
    return replace(intent, legs=legs, changes=changes, alpha=alpha)


def alternative_futures(rng: np.random.Generator, plan: Plan, log: Rollout, stats,
                        count: int, is_valid) -> list[np.ndarray]:
    """Up to ``count`` alternative ego pose sequences (T, 3) sharing the logged past.

    Candidates are simulated ``count`` at a time in one batched run (the alternative egos do
    not see each other; other agents replay ``log``); ``is_valid(poses)`` applies the same
    collision / drivable-area / comfort checks as the logged expert; at most ``4 * count``
    candidates are drawn.
    """
    s_now, v_now = float(log.s[0, K_NOW]), float(log.v[0, K_NOW])
    m = plan.scene.roadmap
    old = plan.scene.vehicles[0]
    out = []
    for _ in range(4):
        egos = []
        for _ in range(count):
            intent = redraw_intent(rng, plan, stats, s_now, v_now)
            driver, _ = draw_driver(rng, stats, intent.speed_limit, ego=True, alpha=intent.alpha)
            path = old.path if intent.changes == plan.intent.changes else build_path(m, intent.legs, intent.changes)
            egos.append(ego_vehicle(path, old.s0, old.v0, driver))
        scene = copy.copy(plan.scene)
        scene.vehicles = egos + plan.scene.vehicles[1:]
        batch_sim = Simulator(scene)
        roll = batch_sim.run(log=log, start=K_NOW, egos=count)
        poses = batch_sim.vehicle_poses(roll.s[:count])
        out += [p for p in poses if is_valid(p)]
        if len(out) >= count:
            break
    return out[:count]
