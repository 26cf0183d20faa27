"""The ego vehicle (nuPlan's Chrysler Pacifica, NAVSIM's ego), its state vector and NAVSIM's driving command."""

from __future__ import annotations

import numpy as np

from .geometry import cumulative_length, poses_to_local, to_local
from .timegrid import DT

# get_pacifica_parameters (nuplan-devkit); the rear axle is the reference point
EGO_LENGTH, EGO_WIDTH, EGO_FRONT, EGO_REAR = 5.176, 2.297, 4.049, 1.127
EGO_WHEEL_BASE = 3.089
EGO_CENTER_SHIFT = EGO_FRONT - EGO_LENGTH / 2  # rear axle -> box centre, 1.4605 m

COMMAND_LOOKAHEAD = 20.0  # m, NAVSIM helpers/driving_command.py
COMMAND_LATERAL = 2.0  # m
COMMANDS = ("left", "forward", "right", "unknown")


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
