"""NAVSIM's proposal simulation, batched in torch: interpolate, track with LQR, propagate a bicycle.

Reimplements the pipeline of ``navsim/evaluate/pdm_score.py`` and ``pdm_planner/simulation``
(reference notes, section 3.1) for any batch of proposals:

1. :func:`interpolate_proposals` prepends the initial pose at t = 0 to the 2 Hz poses and
   samples 41 states at 0.1 s (linear in x, y; shortest-arc in heading).
2. :func:`fit_velocity_curvature` recovers velocity and curvature profiles from the poses by
   regularised least squares: displacement ``d_i = (v_0 dt + sum_{j<i} a_j dt^2) [cos h_i, sin h_i]``
   with a jerk penalty ``1e-4 ||D a||^2``, then heading change
   ``dh_i = (kappa_0 + sum_{j<i} kappa'_j dt) v_i dt`` with a curvature-rate penalty ``1e-2``.
3. :class:`LQRTracker` picks acceleration and steering rate each step: a one-step LQR on
   velocity 1 s ahead (q = 10, r = 1) and on the lateral state (lateral error, heading error,
   steering angle; Q = diag(1, 10, 0), R = 1) linearised along the 10-step horizon; below
   0.2 m/s a proportional stopping controller (gain 0.5).
4. :func:`propagate` integrates the rear-axle kinematic bicycle (Euler, wheel base 3.089 m,
   steering limit pi / 3) after first-order lags on acceleration (0.2 s) and steering (0.05 s).

States are NAVSIM's ``StateIndex`` vectors (x, y, heading, vx, vy, ax, ay, steering angle,
steering rate, yaw rate, yaw acceleration).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..core.ego import EGO_WHEEL_BASE

X, Y, HEADING, VX, VY, AX, AY, STEER, STEER_RATE, YAW_RATE, YAW_ACCEL = range(11)
DT = 0.1
NUM_STATES = 41  # 0 ... 4 s
WHEEL_BASE = EGO_WHEEL_BASE  # Pacifica
MAX_STEER = math.pi / 3
ACCEL_TIME_CONSTANT = 0.2
STEER_TIME_CONSTANT = 0.05


def wrap(angle: torch.Tensor) -> torch.Tensor:
    """Angles to [-pi, pi)."""
    return torch.remainder(angle + math.pi, 2 * math.pi) - math.pi


def interpolate_proposals(poses: torch.Tensor, initial_pose: torch.Tensor | None = None,
                          interval: float = 0.5) -> torch.Tensor:
    """(B, N, 3) poses at ``interval`` s (first at ``interval``) -> (B, 41, 3) poses at 0.1 s from t = 0."""
    b, n, _ = poses.shape
    start = torch.zeros(b, 1, 3, dtype=poses.dtype, device=poses.device) if initial_pose is None else initial_pose[:, None]
    knots = torch.cat([start, poses], dim=1)  # (B, N + 1, 3) at t = 0, interval, ...
    heading = torch.cat([knots[:, :1, 2], knots[:, :1, 2] + torch.cumsum(wrap(torch.diff(knots[..., 2], dim=1)), 1)],
                        dim=1)  # unwrapped: shortest arc between knots
    t = torch.arange(NUM_STATES, dtype=poses.dtype, device=poses.device) * DT
    pos = torch.clamp(t / interval, max=float(n))
    lo = torch.clamp(torch.floor(pos).long(), max=n - 1)
    w = (pos - lo)[None, :]
    def lerp(v):
        return v[:, lo] + (v[:, lo + 1] - v[:, lo]) * w
    return torch.stack([lerp(knots[..., 0]), lerp(knots[..., 1]), wrap(lerp(heading))], dim=-1)


def _profile(initial: torch.Tensor, derivatives: torch.Tensor, dt: float) -> torch.Tensor:
    """Integrate derivatives (B, M) from an initial value (B,): (B, M + 1)."""
    return torch.cat([initial[:, None], initial[:, None] + torch.cumsum(derivatives * dt, dim=1)], dim=1)


def _spd_solve(matrix: torch.Tensor, rhs: torch.Tensor) -> torch.Tensor:
    """``matrix^-1 rhs`` for batched symmetric positive definite matrices; pinv where Cholesky fails."""
    factor, info = torch.linalg.cholesky_ex(matrix)
    out = torch.cholesky_solve(rhs, factor)
    bad = info != 0
    if bad.any():
        out[bad] = torch.linalg.pinv(matrix[bad]) @ rhs[bad]
    return out


def penalty_matrix(m: int, dtype=torch.float64, device=None) -> torch.Tensor:
    """The "jerk" regulariser (m - 2, m) of navsim's ``_fit_initial_velocity_and_acceleration_profile`` over
    [v_0, a_0, ..., a_{m-2}], as its code builds it: ``_make_banded_difference_matrix`` writes +I on the
    superdiagonal, then -I over the first columns, which zeroes all but the last +1; so it penalises the
    accelerations a_0 .. a_{m-3} themselves and only the last jerk a_{m-2} - a_{m-3}."""
    D = torch.zeros(m - 2, m, dtype=dtype, device=device)
    idx = torch.arange(m - 2, device=device)
    D[idx, idx + 1] = -1
    D[m - 3, m - 1] = 1
    return D


def fit_velocity_curvature(poses: torch.Tensor, dt: float = DT, jerk_penalty: float = 1e-4,
                           curvature_rate_penalty: float = 1e-2, initial_curvature_penalty: float = 1e-10):
    """Velocity and curvature profiles (B, N - 1) of a pose sequence (B, N, 3) by regularised least squares."""
    b, n, _ = poses.shape
    m = n - 1
    disp = torch.diff(poses, dim=1)
    xy, dh = disp[..., :2], wrap(disp[..., 2])
    h = poses[:, :-1, 2]
    direction = torch.stack([torch.cos(h), torch.sin(h)], dim=-1)  # (B, M, 2)
    # displacement i depends on v0 (column 0) and accelerations a_0 .. a_{i-1} (columns 1 .. i)
    lower = torch.tril(torch.ones(m, m, dtype=poses.dtype, device=poses.device))
    lower[:, 0] = 0
    coef = lower * dt**2
    coef[:, 0] = dt
    A = (direction[:, :, None, :] * coef[None, :, :, None]).permute(0, 1, 3, 2).reshape(b, 2 * m, m)
    D = penalty_matrix(m, poses.dtype, poses.device)
    At = A.transpose(1, 2)
    # NAVSIM applies np.linalg.pinv; the regularised normal matrices are symmetric positive
    # definite (smallest eigenvalue >= the initial-curvature penalty), where pinv equals the
    # inverse, so a Cholesky solve gives the same solution (golden test) at a fraction of the cost
    sol = _spd_solve(At @ A + jerk_penalty * (D.T @ D), At @ xy.reshape(b, 2 * m, 1))
    velocity = _profile(sol[:, 0, 0], sol[:, 1:, 0], dt)  # (B, M)
    # heading change i = (kappa_0 + sum_{j<i} kappa'_j dt) * v_i * dt
    Ac = torch.tril(torch.ones(m, m, dtype=poses.dtype, device=poses.device)).repeat(b, 1, 1)
    Ac[:, :, 0] = velocity * dt
    Ac[:, 1:, 1:] = Ac[:, 1:, 1:] * (velocity[:, 1:, None] * dt**2)
    Q = curvature_rate_penalty * torch.eye(m, dtype=poses.dtype, device=poses.device)
    Q[0, 0] = initial_curvature_penalty
    Act = Ac.transpose(1, 2)
    solc = _spd_solve(Act @ Ac + Q, Act @ dh[..., None])
    curvature = _profile(solc[:, 0, 0], solc[:, 1:, 0], dt)
    return velocity, curvature


@dataclass
class LQRTracker:
    """NAVSIM's BatchLQRTracker gains (reference notes, section 3.1)."""

    q_longitudinal: float = 10.0
    r_longitudinal: float = 1.0
    q_lateral: tuple[float, float, float] = (1.0, 10.0, 0.0)
    r_lateral: float = 1.0
    horizon: int = 10
    dt: float = DT
    stopping_gain: float = 0.5
    stopping_velocity: float = 0.2
    wheel_base: float = WHEEL_BASE

    def commands(self, state: torch.Tensor, reference: torch.Tensor, velocity: torch.Tensor,
                 curvature: torch.Tensor, index: int) -> tuple[torch.Tensor, torch.Tensor]:
        """(acceleration, steering rate) (B,) at step ``index`` for states (B, 11) tracking ``reference`` (B, 41, 3)."""
        ref = reference[:, index]
        dx, dy = state[:, X] - ref[:, 0], state[:, Y] - ref[:, 1]
        lateral = -dx * torch.sin(ref[:, 2]) + dy * torch.cos(ref[:, 2])
        heading_error = wrap(state[:, HEADING] - ref[:, 2])
        v0 = state[:, VX]
        last = velocity.shape[1] - 1
        ref_idx = min(index + self.horizon, last)
        v_ref = velocity[:, ref_idx]
        kappa = curvature[:, index:ref_idx]
        if kappa.shape[1] < self.horizon:
            kappa = torch.cat([kappa, curvature[:, ref_idx:ref_idx + 1].expand(-1, self.horizon - kappa.shape[1])], 1)
        stop = (v_ref <= self.stopping_velocity) & (v0 <= self.stopping_velocity)
        # longitudinal: next = v0 + (horizon dt) a, one-step LQR on v_ref
        b_long = self.horizon * self.dt
        accel_lqr = -(b_long * self.q_longitudinal / (b_long * self.q_longitudinal * b_long + self.r_longitudinal)) * (
            v0 - v_ref)
        accel = torch.where(stop, -self.stopping_gain * (v0 - v_ref), accel_lqr)
        # lateral: linear time-varying dynamics along the velocity the acceleration produces
        v = v0[:, None] + torch.arange(self.horizon, dtype=state.dtype, device=state.device)[None] * (accel * self.dt)[:, None]
        # the step matrices are [[1, v dt, 0], [0, 1, v dt / L], [0, 0, 1]]: propagate the error
        # state (with the curvature drift) and the input response by their scalar recurrences
        e, h, d = lateral, heading_error, state[:, STEER]
        be, bh, bd = (torch.zeros_like(lateral) for _ in range(3))
        for k in range(self.horizon):
            a_k, b_k = v[:, k] * self.dt, v[:, k] * self.dt / self.wheel_base
            e, h = e + a_k * h, h + b_k * d - v[:, k] * kappa[:, k] * self.dt
            be, bh, bd = be + a_k * bh, bh + b_k * bd, bd + self.dt
        err = torch.stack([e, wrap(h), wrap(d)], dim=1)  # heading and steering are angles
        B = torch.stack([be, bh, bd], dim=1)[..., None]  # (B, 3, 1)
        Q = torch.diag(torch.tensor(self.q_lateral, dtype=state.dtype, device=state.device))
        BtQ = B.transpose(1, 2) @ Q  # (B, 1, 3)
        gain = -1.0 / ((BtQ @ B)[:, 0, 0] + self.r_lateral)
        steer_rate = gain * (BtQ @ err[..., None])[:, 0, 0]
        return accel, torch.where(stop, torch.zeros_like(steer_rate), steer_rate)


def propagate(state: torch.Tensor, accel_cmd: torch.Tensor, steer_rate_cmd: torch.Tensor, dt: float = DT,
              wheel_base: float = WHEEL_BASE) -> torch.Tensor:
    """One Euler step of the rear-axle kinematic bicycle with first-order command lags, (B, 11) -> (B, 11)."""
    accel, steer = state[:, AX], state[:, STEER]
    ideal_steer = dt * steer_rate_cmd + steer
    accel_new = dt / (dt + ACCEL_TIME_CONSTANT) * (accel_cmd - accel) + accel
    steer_lagged = dt / (dt + STEER_TIME_CONSTANT) * (ideal_steer - steer) + steer
    steer_rate = (steer_lagged - steer) / dt
    v = state[:, VX]
    out = state.clone()
    out[:, X] = state[:, X] + v * torch.cos(state[:, HEADING]) * dt
    out[:, Y] = state[:, Y] + v * torch.sin(state[:, HEADING]) * dt
    out[:, HEADING] = wrap(state[:, HEADING] + v * torch.tan(steer) / wheel_base * dt)
    out[:, VX] = v + accel_new * dt
    out[:, VY] = 0.0
    out[:, STEER] = torch.clamp(steer + steer_rate * dt, -MAX_STEER, MAX_STEER)
    out[:, YAW_RATE] = out[:, VX] * torch.tan(out[:, STEER]) / wheel_base
    out[:, AX] = accel_new
    out[:, AY] = 0.0
    out[:, YAW_ACCEL] = (out[:, YAW_RATE] - state[:, YAW_RATE]) / dt
    out[:, STEER_RATE] = steer_rate
    return out


def simulate(proposals: torch.Tensor, initial_state: torch.Tensor, tracker: LQRTracker | None = None,
             interval: float = 0.5, start_pose: torch.Tensor | None = None) -> torch.Tensor:
    """Simulated states (B, 41, 11) of proposals (B, N, 3) from initial states (B, 11) in the same frame.

    The reference starts at the initial pose (navsim's ``transform_trajectory`` prepends the ego
    state), or at ``start_pose`` (B, 3) for a trajectory that holds its own t = 0 pose (PDM-Closed's)."""
    tracker = tracker or LQRTracker()
    reference = interpolate_proposals(proposals, initial_state[:, :3] if start_pose is None else start_pose, interval)
    velocity, curvature = fit_velocity_curvature(reference, tracker.dt)
    states = [initial_state]
    for k in range(1, NUM_STATES):
        accel, steer_rate = tracker.commands(states[-1], reference, velocity, curvature, k - 1)
        states.append(propagate(states[-1], accel, steer_rate, tracker.dt, tracker.wheel_base))
    return torch.stack(states, dim=1)
