"""NAVSIM's comfort test (``pdm_comfort_metrics.ego_is_comfortable``), reimplemented.

Signals are Savitzky-Golay filtered as NAVSIM does: accelerations smoothed with a
window of min(8, T) and polynomial order 2; jerk is the first derivative of the
smoothed acceleration (window 15, order 2); yaw rate and yaw acceleration are the
first and second derivatives of the unwrapped heading (window 5, orders 2 and 3).
Each value is rounded to 8 decimals and all six bounds must hold strictly at every step.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.signal import savgol_filter

MIN_LON_ACCEL, MAX_LON_ACCEL = -4.05, 2.40  # m/s^2
MAX_ABS_LAT_ACCEL = 4.89  # m/s^2
MAX_ABS_MAG_JERK = 8.37  # m/s^3
MAX_ABS_LON_JERK = 4.13  # m/s^3
MAX_ABS_YAW_ACCEL = 1.93  # rad/s^2
MAX_ABS_YAW_RATE = 0.95  # rad/s
CHECK_NAMES = ("lon_accel", "lat_accel", "jerk", "lon_jerk", "yaw_accel", "yaw_rate")


@lru_cache(maxsize=64)
def _savgol_operator(n: int, window: int, poly: int, deriv: int, delta: float) -> np.ndarray:
    """scipy's ``savgol_filter(mode='interp')`` along a length-n axis as an (n, n) matrix.

    The filter is linear in its input, so filtering the identity gives its operator once;
    applying it is then one small matrix product instead of a least-squares fit per call.
    """
    return savgol_filter(np.eye(n), polyorder=poly, window_length=window, deriv=deriv, delta=delta, axis=0)


def _savgol(y: np.ndarray, window: int, poly: int, deriv: int = 0, delta: float = 1.0) -> np.ndarray:
    return y @ _savgol_operator(y.shape[-1], window, poly, deriv, float(delta)).T


def _derivative(y: np.ndarray, dt: float, deriv: int, poly: int, window: int) -> np.ndarray:
    window = min(window, y.shape[-1])
    if poly >= window:
        raise ValueError(f"comfort: polynomial order {poly} needs a window over {poly}, got {window} steps")
    return _savgol(y, window, poly, deriv, dt)


def _smooth(y: np.ndarray, window: int = 8, poly: int = 2) -> np.ndarray:
    window = min(window, y.shape[-1])
    return _savgol(y, window, min(poly, window - 1))


def comfort_signals(heading: np.ndarray, accel_body: np.ndarray, dt: float) -> dict[str, np.ndarray]:
    """Filtered signals (..., T) from headings (..., T) and body-frame accelerations (..., T, 2)."""
    lon = np.round(_smooth(accel_body[..., 0]), 8)
    lat = np.round(_smooth(accel_body[..., 1]), 8)
    mag = np.round(_smooth(np.hypot(accel_body[..., 0], accel_body[..., 1])), 8)
    h = np.unwrap(heading, axis=-1)
    return {
        "lon_accel": lon,
        "lat_accel": lat,
        "jerk": np.round(_derivative(mag, dt, 1, 2, 15), 8),
        "lon_jerk": np.round(_derivative(lon, dt, 1, 2, 15), 8),
        "yaw_accel": np.round(_derivative(h, dt, 2, 3, 5), 8),
        "yaw_rate": np.round(_derivative(h, dt, 1, 2, 5), 8),
    }


def comfort_checks(heading: np.ndarray, accel_body: np.ndarray, dt: float) -> np.ndarray:
    """(..., 6) booleans in :data:`CHECK_NAMES` order: each bound holds at every step."""
    sig = comfort_signals(heading, accel_body, dt)
    ok = [
        ((sig["lon_accel"] > MIN_LON_ACCEL) & (sig["lon_accel"] < MAX_LON_ACCEL)).all(-1),
        (np.abs(sig["lat_accel"]) < MAX_ABS_LAT_ACCEL).all(-1),
        (np.abs(sig["jerk"]) < MAX_ABS_MAG_JERK).all(-1),
        (np.abs(sig["lon_jerk"]) < MAX_ABS_LON_JERK).all(-1),
        (np.abs(sig["yaw_accel"]) < MAX_ABS_YAW_ACCEL).all(-1),
        (np.abs(sig["yaw_rate"]) < MAX_ABS_YAW_RATE).all(-1),
    ]
    return np.stack(ok, axis=-1)


def body_kinematics(poses: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Body-frame velocity and acceleration (..., T, 2) of poses (..., T, 3) by central differences."""
    vel = np.gradient(poses[..., :2], dt, axis=-2)
    acc = np.gradient(vel, dt, axis=-2)
    c, s = np.cos(poses[..., 2]), np.sin(poses[..., 2])

    def rotate(v):
        return np.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1]], axis=-1)

    return rotate(vel), rotate(acc)


def poses_are_comfortable(poses: np.ndarray, dt: float) -> np.ndarray:
    """NAVSIM's comfort test on a pose sequence (..., T, 3) sampled every ``dt`` seconds."""
    _, acc = body_kinematics(poses, dt)
    return comfort_checks(poses[..., 2], acc, dt).all(-1)


def comfort_score(states) -> np.ndarray:
    """NAVSIM v1's C (B,) of simulated states (B, T, 11) (NAVSIM ``StateIndex``; rear-axle accelerations)."""
    x = np.asarray(states.detach().cpu() if hasattr(states, "detach") else states, dtype=np.float64)
    return comfort_checks(x[..., 2], x[..., 5:7], 0.1).all(-1).astype(np.float64)
