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

from .geometry import cumulative_length, poses_to_local, to_local
from .maps import RoadMap
from .scenarios import LANE_CHANGE_S, OVERTAKE_S, EgoIntent, Plan, draw_driver, ego_vehicle
from .traffic import DT, K_NOW, Rollout, Simulator, build_path

COMMAND_LOOKAHEAD = 20.0  # m, NAVSIM helpers/driving_command.py
COMMAND_LATERAL = 2.0  # m
COMMANDS = ("left", "forward", "right", "unknown")


def route_centerline(m: RoadMap, plan: Plan, ego_s: float) -> np.ndarray:
    """Global centerline (P, 2) of the route leg the ego is on at path coordinate ``ego_s``: its lanes'
    centerlines concatenated as PDM-Closed's ``_get_discrete_centerline`` joins baselines, each lane's last
    vertex kept beside the next lane's first."""
    path = plan.scene.vehicles[0].path
    return np.concatenate([m.lanes[i].centerline for i in path.legs[path.leg_at(ego_s)]])


def driving_command(centerline: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """NAVSIM's command: one-hot (left, forward, right, unknown) from the route 20 m ahead.

    The ego projects onto the route centerline; the point 20 m further along it, in the
    ego frame, is 'left' if its lateral offset is >= +2 m, 'right' if <= -2 m, else 'forward'.
    """
    out = np.zeros(4, dtype=np.float32)
    if centerline is None or len(centerline) < 2:
        out[3] = 1
        return out
    cum = cumulative_length(centerline)
    i = int(np.argmin(np.sum((centerline - pose[:2]) ** 2, axis=1)))
    target_s = min(cum[i] + COMMAND_LOOKAHEAD, cum[-1])
    target = np.array([np.interp(target_s, cum, centerline[:, 0]), np.interp(target_s, cum, centerline[:, 1])])
    lateral = to_local(target, pose)[1]
    out[0 if lateral >= COMMAND_LATERAL else 2 if lateral <= -COMMAND_LATERAL else 1] = 1
    return out


def ego_state(poses: np.ndarray, speed: np.ndarray, accel: np.ndarray, k: int) -> np.ndarray:
    """NAVSIM ``StateIndex`` vector (11,) at step ``k`` in the ego's own frame at k."""
    return ego_states(poses, speed, accel, [k], poses[k])[0]


def ego_states(poses: np.ndarray, speed: np.ndarray, accel: np.ndarray, ks, origin: np.ndarray) -> np.ndarray:
    """NAVSIM ``StateIndex`` vectors (len(ks), 11) at steps ``ks``, poses in the frame of ``origin``.

    (x, y, heading, vx, vy, ax, ay, steering angle, steering rate, yaw rate, yaw acceleration);
    velocities and accelerations are body-frame at the rear axle, which moves along its
    heading, so vy = 0 and ay = v * yaw rate. Steering angle and rate, yaw rate and yaw
    acceleration are 0, as in the state the devkit simulates from: navsim's
    ``ego_status_to_ego_state`` (``navsim/planning/scenario_builder/navsim_scenario_utils.py``)
    builds it with ``tire_steering_angle=0`` and nuPlan's ``EgoState.build_from_rear_axle``
    defaults (angular velocity, angular acceleration and steering rate 0).
    """
    ks = np.asarray(ks)
    yaw_rate = np.gradient(np.unwrap(poses[:, 2]), DT)
    out = np.zeros((len(ks), 11), np.float32)
    out[:, :3] = poses_to_local(poses[ks], origin)
    out[:, 3], out[:, 5], out[:, 6] = speed[ks], accel[ks], speed[ks] * yaw_rate[ks]
    return out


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
