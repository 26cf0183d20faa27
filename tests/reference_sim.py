"""A plain, unbatched reference of NAVSIM's proposal simulation (one proposal, explicit loops).

Written from the equations (reference notes 3.1), independently of mapworld.metrics.simulation,
so that the batched implementation is checked against it (golden test).
"""

import math

import numpy as np

DT, WB = 0.1, 3.089


def wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def interpolate(poses, start, interval=0.5):
    t_knots = [0.0] + [interval * (i + 1) for i in range(len(poses))]
    knots = [tuple(start)] + [tuple(p) for p in poses]
    heading = [knots[0][2]]
    for i in range(1, len(knots)):
        heading.append(heading[-1] + wrap(knots[i][2] - knots[i - 1][2]))
    out = []
    for k in range(41):
        t = min(k * DT, t_knots[-1])
        out.append([np.interp(t, t_knots, [p[0] for p in knots]), np.interp(t, t_knots, [p[1] for p in knots]),
                    wrap(np.interp(t, t_knots, heading))])
    return np.array(out)


def fit(poses, jerk=1e-4, curv=1e-2):
    n = len(poses)
    m = n - 1
    A = np.zeros((2 * m, m))
    y = np.zeros(2 * m)
    for i in range(m):
        c, s = math.cos(poses[i, 2]), math.sin(poses[i, 2])
        y[2 * i], y[2 * i + 1] = poses[i + 1, 0] - poses[i, 0], poses[i + 1, 1] - poses[i, 1]
        A[2 * i, 0], A[2 * i + 1, 0] = c * DT, s * DT
        for j in range(1, i + 1):
            A[2 * i, j], A[2 * i + 1, j] = c * DT * DT, s * DT * DT
    # navsim's _make_banded_difference_matrix(n): B[:, 1:] = I, then B[:, :-1] = -I, which overwrites all
    # of the first assignment but its last column; R = [0 | B]
    n = m - 2
    banded = np.zeros((n, n + 1))
    banded[:, 1:] = np.eye(n)
    banded[:, :-1] = -np.eye(n)
    R = np.hstack([np.zeros((n, 1)), banded])
    x = np.linalg.pinv(A.T @ A + jerk * R.T @ R) @ A.T @ y
    v = [x[0]]
    for a in x[1:]:
        v.append(v[-1] + a * DT)
    v = np.array(v)
    C = np.zeros((m, m))
    dh = np.array([wrap(poses[i + 1, 2] - poses[i, 2]) for i in range(m)])
    for i in range(m):
        C[i, 0] = v[i] * DT
        for j in range(1, i + 1):
            C[i, j] = v[i] * DT * DT
    Q = curv * np.eye(m)
    Q[0, 0] = 1e-10
    z = np.linalg.pinv(C.T @ C + Q) @ C.T @ dh
    kappa = [z[0]]
    for r in z[1:]:
        kappa.append(kappa[-1] + r * DT)
    return v, np.array(kappa)


def track(state, ref, v_prof, k_prof, idx, horizon=10):
    r = ref[idx]
    ex, ey = state[0] - r[0], state[1] - r[1]
    lat = -ex * math.sin(r[2]) + ey * math.cos(r[2])
    he = wrap(state[2] - r[2])
    v0 = state[3]
    ref_idx = min(idx + horizon, len(v_prof) - 1)
    v_ref = v_prof[ref_idx]
    kap = [k_prof[min(idx + i, ref_idx)] for i in range(horizon)]
    if v_ref <= 0.2 and v0 <= 0.2:
        return -0.5 * (v0 - v_ref), 0.0
    b = horizon * DT
    a = -1.0 / (b * 10.0 * b + 1.0) * b * 10.0 * (v0 - v_ref)
    A, B, g = np.eye(3), np.zeros(3), np.zeros(3)
    for i in range(horizon):
        vi = v0 + a * DT * i
        Ai = np.eye(3)
        Ai[0, 1], Ai[1, 2] = vi * DT, vi * DT / WB
        A, B, g = Ai @ A, Ai @ B + np.array([0, 0, DT]), Ai @ g + np.array([0, -vi * kap[i] * DT, 0])
    e = A @ np.array([lat, he, state[7]]) + g
    e[1], e[2] = wrap(e[1]), wrap(e[2])
    Q = np.diag([1.0, 10.0, 0.0])
    u = -1.0 / (B @ Q @ B + 1.0) * (B @ Q @ e)
    return a, u


def step(s, a_cmd, sr_cmd):
    n = s.copy()
    steer_lag = DT / (DT + 0.05) * (DT * sr_cmd) + s[7]
    a_new = DT / (DT + 0.2) * (a_cmd - s[5]) + s[5]
    rate = (steer_lag - s[7]) / DT
    n[0] = s[0] + s[3] * math.cos(s[2]) * DT
    n[1] = s[1] + s[3] * math.sin(s[2]) * DT
    n[2] = wrap(s[2] + s[3] * math.tan(s[7]) / WB * DT)
    n[3] = s[3] + a_new * DT
    n[4] = 0.0
    n[7] = min(max(s[7] + rate * DT, -math.pi / 3), math.pi / 3)
    n[9] = n[3] * math.tan(n[7]) / WB
    n[5], n[6] = a_new, 0.0
    n[10] = (n[9] - s[9]) / DT
    n[8] = rate
    return n


def simulate_one(poses, initial):
    ref = interpolate(poses, initial[:3])
    v, k = fit(ref)
    states = [np.array(initial, float)]
    for i in range(1, 41):
        a, u = track(states[-1], ref, v, k, i - 1)
        states.append(step(states[-1], a, u))
    return np.array(states)
