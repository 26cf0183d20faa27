"""NAVSIM's comfort test (``pdm_comfort_metrics.ego_is_comfortable``), reimplemented.

Signals are Savitzky-Golay filtered as NAVSIM does: accelerations smoothed with a
window of min(8, T) and polynomial order 2; jerk is the first derivative of the
smoothed acceleration (window 15, order 2); yaw rate and yaw acceleration are the
first and second derivatives of the unwrapped heading (window 5, orders 2 and 3).
Each value is rounded to 8 decimals and all six bounds must hold strictly at every step.
v1's C takes the rear-axle accelerations; v2's history comfort (HC) prepends 1.5 s of the
logged past and takes the accelerations at the box centre; v2's two-frame extended comfort
(EC) compares the plan with the one made 0.5 s earlier.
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
EC_THRESHOLDS = {"acceleration": 0.7, "jerk": 0.5, "yaw_rate": 0.1, "yaw_accel": 0.1}  # RMS, SI units
EC_OVERLAP_START = 5  # steps: round(0.5 s / 0.1 s)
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


def comfort_signals(heading: np.ndarray, accel_body: np.ndarray, dt: float,
                    accel_magnitude: np.ndarray | None = None, accel_window: int = 8,
                    jerk_window: int = 15) -> dict[str, np.ndarray]:
    """Filtered signals (..., T) from headings (..., T) and body-frame accelerations (..., T, 2).

    ``accel_magnitude`` (..., T) overrides ``|accel_body|`` for the jerk (NAVSIM v2 takes the
    longitudinal and lateral signals at the centre but the magnitude at the rear axle). The
    accelerations checked are smoothed over ``accel_window`` steps; the jerks are the derivatives
    (window ``jerk_window``) of the accelerations smoothed over 8 steps (``_extract_ego_jerk``).
    """
    lon8 = np.round(_smooth(accel_body[..., 0]), 8)
    lon = lon8 if accel_window == 8 else np.round(_smooth(accel_body[..., 0], accel_window), 8)
    lat = np.round(_smooth(accel_body[..., 1], accel_window), 8)
    if accel_magnitude is None:
        accel_magnitude = np.hypot(accel_body[..., 0], accel_body[..., 1])
    mag = np.round(_smooth(accel_magnitude), 8)
    h = np.unwrap(heading, axis=-1)
    return {
        "lon_accel": lon,
        "lat_accel": lat,
        "jerk": np.round(_derivative(mag, dt, 1, 2, jerk_window), 8),
        "lon_jerk": np.round(_derivative(lon8, dt, 1, 2, jerk_window), 8),
        "yaw_accel": np.round(_derivative(h, dt, 2, 3, 5), 8),
        "yaw_rate": np.round(_derivative(h, dt, 1, 2, 5), 8),
    }


def comfort_checks(heading: np.ndarray, accel_body: np.ndarray, dt: float,
                   accel_magnitude: np.ndarray | None = None, accel_window: int = 8,
                   jerk_window: int = 15) -> np.ndarray:
    """(..., 6) booleans in :data:`CHECK_NAMES` order: each bound holds at every step."""
    sig = comfort_signals(heading, accel_body, dt, accel_magnitude, accel_window, jerk_window)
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


def _numpy(states) -> np.ndarray:
    return np.asarray(states.detach().cpu() if hasattr(states, "detach") else states, dtype=np.float64)


def comfort_score(states) -> np.ndarray:
    """NAVSIM v1's C (B,) of simulated states (B, T, 11) (NAVSIM ``StateIndex``; rear-axle accelerations).

    navsim v1.1's ``_compute_lon_acceleration`` / ``_compute_lat_acceleration`` smooth over all T
    steps and ``_compute_jerk_metric`` / ``_compute_lon_jerk_metric`` differentiate over all T
    (``window_length=n_time``); its yaw signals keep the 5-step window (``_extract_ego_yaw_rate``
    does not pass its window on). v2.2 keeps the defaults 8 / 15 / 5 (HC)."""
    x = _numpy(states)
    t = x.shape[-2]
    return comfort_checks(x[..., 2], x[..., 5:7], 0.1, accel_window=t, jerk_window=t).all(-1).astype(np.float64)


def centre_accelerations(states: np.ndarray, rear_axle_to_centre: float | None = None) -> np.ndarray:
    """Body-frame accelerations (..., T, 2) moved from the rear axle to the box centre.

    nuPlan's ``get_acceleration_shifted`` with displacement ``d = (l, 0)``, as NAVSIM v2 uses it:
    ``a_c = a + d * omega^2 + d * alpha`` (component-wise, so only the x part changes).
    """
    if rear_axle_to_centre is None:  # imported here: the world's checks import this module
        from ..core.ego import EGO_CENTER_SHIFT as rear_axle_to_centre
    shift = rear_axle_to_centre * (states[..., 9] ** 2 + states[..., 10])
    return np.stack([states[..., 5] + shift, states[..., 6]], -1)


def history_comfort(states, past_states) -> np.ndarray:
    """NAVSIM v2's HC (B,): the comfort test on the past states (B, 15, 11) at -1.5 ... -0.1 s but the
    last + the 41 simulated states, as if 0.1 s apart.

    navsim's ``PDMScorer._calculate_history_comfort`` samples the past at ``np.arange(start, end, 0.1)[:-1]``,
    which leaves out the state at -0.1 s (``arange`` already stops before t = 0), and pads the simulated
    states right after the one at -0.2 s. Longitudinal and lateral accelerations at the box centre, the
    jerk from the rear-axle acceleration magnitude (``pdm_comfort_metrics`` of NAVSIM v2), 0.1 s steps.
    """
    x = np.concatenate([_numpy(past_states)[..., :-1, :], _numpy(states)], axis=-2)
    magnitude = np.hypot(x[..., 5], x[..., 6])
    return comfort_checks(x[..., 2], centre_accelerations(x), 0.1, magnitude).all(-1).astype(np.float64)


def extended_comfort_features(states: np.ndarray, dt: float = 0.1) -> dict[str, np.ndarray]:
    """NAVSIM v2's ``extract_features``: acceleration magnitude, its jerk, yaw rate and yaw acceleration.

    Unlike the comfort test, the yaw acceleration is a second derivative with order 2 (window 5).
    """
    mag = np.round(_smooth(np.hypot(states[..., 5], states[..., 6])), 8)
    h = np.unwrap(states[..., 2], axis=-1)
    return {
        "acceleration": mag,
        "jerk": np.round(_derivative(mag, dt, 1, 2, 15), 8),
        "yaw_rate": np.round(_derivative(h, dt, 1, 2, 5), 8),
        "yaw_accel": np.round(_derivative(h, dt, 2, 2, 5), 8),
    }


def extended_comfort(states, prev_states, overlap_start: int = EC_OVERLAP_START) -> np.ndarray:
    """NAVSIM v2's EC (B,): this frame's simulated states against those of the plan 0.5 s earlier.

    ``cur[:-5]`` is aligned with ``prev[5:]`` (36 states); the RMS over time of the feature
    differences must not exceed the thresholds in :data:`EC_THRESHOLDS`. All four features are
    invariant to the rigid transform between the two frames, so each plan stays in its own frame.
    """
    cur = extended_comfort_features(_numpy(states)[..., :-overlap_start, :])
    prev = extended_comfort_features(_numpy(prev_states)[..., overlap_start:, :])
    ok = [np.sqrt(np.mean((cur[k] - prev[k]) ** 2, axis=-1)) <= limit for k, limit in EC_THRESHOLDS.items()]
    return np.logical_and.reduce(ok).astype(np.float64)
