"""Vectorised 10 Hz traffic: IDM vehicles on lane paths, pedestrians, lights, yielding.

Each moving vehicle follows a fixed :class:`Path` (a lane sequence, possibly with
lane changes) and is simulated in its path coordinate ``s`` (metres along the
path). Interactions are precomputed per scene as flat record arrays, so that a
10 Hz step is a few dozen numpy operations over all vehicles at once:

* follow records: vehicle ``j`` occupies a lane that ``i``'s path traverses; ``j``'s
  position maps into ``i``'s path coordinate by a constant shift;
* conflict records: paths crossing inside a junction; ``i`` yields to ``j`` when
  ``T_j < T_i + bias`` (times of arrival, ``bias`` > 0 when ``j`` has right of way),
  with ``bias_ij = -bias_ji`` so that exactly one of two vehicles yields;
* stop records: stop lines of signalised connectors (stop on red; on amber stop
  only if the needed deceleration is below the driver's amber threshold);
* crosswalk records: stop before a crosswalk while a pedestrian is on it.

Longitudinal control is the Intelligent Driver Model (Treiber et al. 2000),
``a = a_max [1 - (v/v0)^4 - (s*/gap)^2]`` with ``s* = s0 + v T + v dv / (2 sqrt(a_max b))``,
taking the most restrictive of all constraints, with a per-driver jerk limit.
The desired speed ``v0(s)`` is the driver's speed capped by the path curvature
(lateral acceleration limit) and made brake-feasible ahead of curves.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import LineString

from ...core.geometry import _central_difference, cumulative_length, headings, resample
from ...core.timegrid import DT
from .maps import RoadMap

T_START = -3.0  # simulation start (s); 1 s of warm-up before the earliest observation
T_END = 5.0
N_STEPS = int(round((T_END - T_START) / DT)) + 1  # 81 states
K_NOW = int(round(-T_START / DT))  # index of t = 0
VIRTUAL_SPAN = 12.0  # metres of a connector that are shared with its siblings (diverge / merge)


def step_index(t: float) -> int:
    return K_NOW + int(round(t / DT))


@dataclass
class Path:
    """A drivable path: lane legs joined by lane changes, sampled every metre."""

    points: np.ndarray  # (P, 2)
    s: np.ndarray  # (P,) path coordinate on the integer grid 0, 1, 2, ... m (lane arclength, changes blended)
    heading: np.ndarray  # (P,) unwrapped
    curvature: np.ndarray  # (P,)
    intervals: list[tuple[int, float, float, float]]  # (lane, a, b, k): s in [a, b] is lane coord s + k
    legs: list[list[int]]
    changes: list[tuple[float, float]]  # (s0, length) of each lane change

    def leg_at(self, s: float) -> int:
        """Index of the leg (lane sequence) the vehicle counts as being on at ``s``."""
        return sum(1 for s0, length in self.changes if s >= s0 + length / 2)

    def leg_centerline(self, m: RoadMap, leg: int) -> np.ndarray:
        """Concatenated centerline (P, 2) of one leg's lanes, computed once per map."""
        key = ("leg", tuple(self.legs[leg]))
        if key not in m.derived:
            m.derived[key] = _concat(m, self.legs[leg])
        return m.derived[key]


def _concat(m: RoadMap, lanes: list[int]) -> np.ndarray:
    parts = [m.lanes[lanes[0]].centerline] + [m.lanes[i].centerline[1:] for i in lanes[1:]]
    return np.concatenate(parts)


def _project(points: np.ndarray, p: np.ndarray) -> float:
    """Arclength along the polyline ``points`` of the point nearest to ``p``."""
    return float(LineString(points).project(shapely.Point(p)))


def smoothstep5(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (10 - 15 * x + 6 * x * x)


def build_path(m: RoadMap, legs: list[list[int]], changes: list[tuple[float, float]]) -> Path:
    """Path along ``legs[0]``, changing to ``legs[n+1]`` at ``changes[n] = (s0, length)``.

    During a change the lateral position blends between the two legs with a quintic
    smoothstep (zero lateral velocity and acceleration at both ends).
    """
    assert len(changes) == len(legs) - 1
    key = (tuple(tuple(leg) for leg in legs), tuple(changes))
    if key not in m.derived:  # vehicles in one lane often share a route; paths are read-only
        m.derived[key] = _build_path(m, legs, changes)
    return m.derived[key]


def _build_path(m: RoadMap, legs: list[list[int]], changes: list[tuple[float, float]]) -> Path:
    q = _concat(m, legs[0])
    qs = cumulative_length(q)
    intervals: list[tuple[int, float, float, float]] = []
    start = 0.0
    for lane in legs[0]:
        length = m.lanes[lane].length
        intervals.append((lane, start, start + length, -start))
        start += length
    for n, (s0, length) in enumerate(changes):
        r = _concat(m, legs[n + 1])
        rs = cumulative_length(r)
        p0 = np.array([np.interp(s0, qs, q[:, 0]), np.interp(s0, qs, q[:, 1])])
        u0 = _project(r, p0)
        grid = np.arange(0.0, max(qs[-1], s0 + rs[-1] - u0) + 1e-9, 1.0)
        before = np.stack([np.interp(grid, qs, q[:, 0]), np.interp(grid, qs, q[:, 1])], 1)
        u = grid - s0 + u0
        after = np.stack([np.interp(u, rs, r[:, 0]), np.interp(u, rs, r[:, 1])], 1)
        w = smoothstep5((grid - s0) / length)[:, None]
        keep = grid <= s0 + rs[-1] - u0
        q = ((1 - w) * before + w * after)[keep]
        qs = grid[keep]
        end = s0 + length
        intervals = [(ln, a, min(b, end), k) for ln, a, b, k in intervals if a < end]
        c = 0.0
        for lane in legs[n + 1]:
            length_l = m.lanes[lane].length
            a = c - u0 + s0
            if a + length_l > s0 - 5.0:
                intervals.append((lane, max(a, s0 - 5.0), a + length_l, -a))
            c += length_l
    if not changes:  # the same integer grid as a path with lane changes, so shared prefixes are identical
        grid = np.arange(0.0, qs[-1] + 1e-9, 1.0)
        q = np.stack([np.interp(grid, qs, q[:, 0]), np.interp(grid, qs, q[:, 1])], 1)
        qs = grid
    h = np.unwrap(headings(q))
    kappa = _central_difference(h) / np.maximum(_central_difference(qs), 1e-6) if len(q) > 2 else np.zeros(len(q))
    kappa = np.convolve(np.pad(kappa, 3, mode="edge"), np.ones(7) / 7, mode="valid")
    return Path(points=q, s=qs, heading=h, curvature=kappa, intervals=intervals, legs=legs, changes=list(changes))


@dataclass
class Driver:
    """IDM parameters and hidden traits of one driver."""

    v_desired: float
    headway: float
    min_gap: float
    a_max: float
    b_comf: float
    jerk: float
    lateral_accel: float
    amber_decel: float  # stops on amber only if the needed deceleration is below this
    gap_bias: float = 1.0  # scales right-of-way biases (gap acceptance)


@dataclass
class Vehicle:
    path: Path
    s0: float
    v0: float
    driver: Driver
    length: float
    width: float
    front: float  # reference point to front bumper (m)
    rear: float  # reference point to rear bumper
    scripted_stops: list[tuple[float, float, float]] = field(default_factory=list)  # (s, t_from, t_to)


@dataclass
class Frozen:
    """A stationary object standing in a lane (obstacle to overtake, broken-down car)."""

    lane: int
    u: float  # lane coordinate of its centre
    length: float


@dataclass
class Pedestrian:
    line: np.ndarray  # (P, 2) walking line
    s0: float
    speed: float
    crosswalk: int = -1  # index into RoadMap.crosswalks when this pedestrian crosses
    gap_time: float = 4.0  # needs approaching vehicles at least this far away in time
    t_start: float = -1e9  # earliest time (s) a crossing pedestrian leaves the curb


@dataclass
class Scene:
    """Everything the simulator needs; index 0 of ``vehicles`` is the ego."""

    roadmap: RoadMap
    vehicles: list[Vehicle]
    frozen: list[Frozen]
    pedestrians: list[Pedestrian]
    light_states: np.ndarray  # (n_lights + 1, N_STEPS) 0 green / 1 amber / 2 red; row 0 = no light


@dataclass
class Rollout:
    s: np.ndarray  # (N, T) path coordinate of moving vehicles
    v: np.ndarray  # (N, T)
    a: np.ndarray  # (N, T)
    ped_s: np.ndarray  # (M, T)
    ped_v: np.ndarray  # (M, T)


class Records:
    """Flat interaction records for a scene (see module docstring)."""

    def __init__(self, scene: Scene, replay_egos: int = 0):
        """``replay_egos`` > 0: records only for the first ``replay_egos`` vehicles (alternative egos,
        independent of each other) against the others, which replay a log."""
        m = scene.roadmap
        e = replay_egos
        veh = scene.vehicles
        n = len(veh)
        occ = []  # (lane, vehicle, a, b, k): vehicle's path s in [a, b] is on lane at coordinate s + k
        for i, v in enumerate(veh):
            occ += [(lane, i, a, b, k) for lane, a, b, k in v.path.intervals]
            occ += [(vl, i, a, b, k) for vl, a, b, k in _virtual_intervals(m, v.path)]
        occ += [(f.lane, n + f_idx, -1e9, 1e9, 0.0) for f_idx, f in enumerate(scene.frozen)]
        o = np.array(occ, dtype=float).reshape(-1, 5)
        lane, who = o[:, 0], o[:, 1].astype(np.int64)
        follower = who < n if not e else who < e
        leader = np.ones_like(follower) if not e else who >= e  # ego copies never see each other
        pi, pj = np.nonzero((lane[:, None] == lane[None, :]) & (who[:, None] != who[None, :]) & follower[:, None]
                            & leader[None, :])
        self.f_i, self.f_j = who[pi], who[pj]
        self.f_aj, self.f_bj = o[pj, 2], o[pj, 3]
        self.f_dk = o[pj, 4] - o[pi, 4]
        self.f_ai, self.f_bi = o[pi, 2], o[pi, 3]

        # stop lines (signalised connectors) and crosswalk spans, from lane features
        si, ss, sl = [], [], []
        xi, xk, xin, xout = [], [], [], []
        cw_spans = _crosswalk_spans(m)
        for i, v in enumerate(veh):
            if e and i >= e:
                continue
            for lane, a, _b, k in v.path.intervals:
                ln = m.lanes[lane]
                if ln.is_connector and ln.light:
                    si.append(i), ss.append(-k), sl.append(ln.light)
                for cw, u_in, u_out in cw_spans.get(lane, ()):
                    if a <= u_in - k:
                        xi.append(i), xk.append(cw), xin.append(u_in - k), xout.append(u_out - k)
        # a stop line whose light stays green over the whole window can never stop anyone
        never_stops = ~(scene.light_states != 0).any(axis=1)
        keep = [i for i, light in enumerate(sl) if not never_stops[light]]
        si, ss, sl = [si[i] for i in keep], [ss[i] for i in keep], [sl[i] for i in keep]
        self.s_i, self.s_s, self.s_light = np.array(si, np.int64), np.array(ss), np.array(sl, np.int64)
        # one crosswalk may be listed twice for a path (lane and its connector): keep unique
        crossed = {p.crosswalk for p in scene.pedestrians if p.crosswalk >= 0}
        keep = [i for i, k in enumerate(xk) if k in crossed]  # nobody ever crosses the others
        xi, xk, xin, xout = ([arr[i] for i in keep] for arr in (xi, xk, xin, xout))
        if xi:
            uniq = np.unique(np.stack([xi, xk, np.round(xin, 1)], 1), axis=0, return_index=True)[1]
            xi, xk, xin, xout = (np.asarray(arr)[uniq] for arr in (xi, xk, xin, xout))
        self.x_i, self.x_k = np.array(xi, np.int64), np.array(xk, np.int64)
        self.x_in, self.x_out = np.array(xin, float), np.array(xout, float)

        # crossing conflicts between connectors used by two different vehicles
        ci, cj, csi, csj, cb, cjl, cjstop = [], [], [], [], [], [], []
        conn_use: dict[int, list[tuple[int, float]]] = {}
        for i, v in enumerate(veh):
            for lane, _a, _b, k in v.path.intervals:
                if m.lanes[lane].is_connector:
                    conn_use.setdefault(lane, []).append((i, k))
        conns = sorted(conn_use)
        for x, la in enumerate(conns):
            for lb in conns[x + 1:]:
                for ua, ub in _crossings(m, la, lb):
                    bias = _right_of_way(m.lanes[la], m.lanes[lb])
                    for i, k_i in conn_use[la]:
                        for j, k_j in conn_use[lb]:
                            if i == j:
                                continue
                            ego = i if i < max(e, 1) else j if j < max(e, 1) else None
                            scale = veh[ego].driver.gap_bias if ego is not None else 1.0
                            for (p, kp, up, q, kq, uq, bb, lq) in (
                                (i, k_i, ua, j, k_j, ub, bias * scale, lb),
                                (j, k_j, ub, i, k_i, ua, -bias * scale, la),
                            ):
                                if e and (p >= e or q < e):
                                    continue
                                ci.append(p), cj.append(q), csi.append(up - kp), csj.append(uq - kq)
                                cb.append(bb), cjl.append(m.lanes[lq].light), cjstop.append(-kq)
        self.c_i, self.c_j = np.array(ci, np.int64), np.array(cj, np.int64)
        self.c_si, self.c_sj, self.c_bias = np.array(csi), np.array(csj), np.array(cb)
        self.c_jlight, self.c_jstop = np.array(cjl, np.int64), np.array(cjstop)


def _virtual_intervals(m: RoadMap, path: Path):
    """Connectors leaving one lane share their first metres, those entering one lane their last."""
    for lane, a, b, k in path.intervals:
        ln = m.lanes[lane]
        if not ln.is_connector:
            continue
        parent = _parent(m, lane)
        length = ln.length
        if parent is not None:
            yield (100_000 + parent, a, min(b, a + VIRTUAL_SPAN), k)
        if ln.successors:
            # coordinate measured so that all connectors into the lane end at u = 0
            yield (200_000 + ln.successors[0], max(a, b - VIRTUAL_SPAN), b, k - length)


def _crosswalk_spans(m: RoadMap) -> dict[int, list[tuple[int, float, float]]]:
    """Lane coordinates (u_in, u_out) where each lane crosses each crosswalk, computed once per map."""
    if "crosswalk_spans" in m.derived:
        return m.derived["crosswalk_spans"]
    spans: dict[int, list] = {}
    if m.crosswalks:
        polys = [c.polygon for c in m.crosswalks]
        lines = [LineString(ln.centerline) for ln in m.lanes]
        tree = shapely.STRtree(polys)
        li, ci = tree.query(lines, predicate="intersects")
        for lane, cw in zip(li.tolist(), ci.tolist(), strict=True):
            inter = lines[lane].intersection(polys[cw])
            if inter.is_empty:
                continue
            pts = shapely.get_coordinates(inter)
            u = [lines[lane].project(shapely.Point(p)) for p in pts]
            spans.setdefault(lane, []).append((cw, min(u) - 0.5, max(u) + 0.5))
    m.derived["crosswalk_spans"] = spans
    return spans


def _crossings(m: RoadMap, la: int, lb: int) -> list[tuple[float, float]]:
    """Lane coordinates of crossing points of two connectors (shared ends excluded), cached per map."""
    key = ("crossing", la, lb)
    if key not in m.derived:
        m.derived[key] = _find_crossings(m, la, lb)
    return m.derived[key]


def _find_crossings(m: RoadMap, la: int, lb: int) -> list[tuple[float, float]]:
    a, b = m.lanes[la], m.lanes[lb]
    if a.successors == b.successors or _parent(m, la) == _parent(m, lb):
        return []  # merging or diverging: handled as following on a virtual shared lane
    la_line, lb_line = LineString(a.centerline), LineString(b.centerline)
    inter = la_line.intersection(lb_line)
    if inter.is_empty:
        return []
    out = []
    for p in shapely.get_coordinates(inter):
        point = shapely.Point(p)
        out.append((la_line.project(point), lb_line.project(point)))
    return out


def _parent(m: RoadMap, lane: int) -> int | None:
    return m.parents.get(lane)


_TURN_RANK = {"straight": 0, "right": 1, "left": 2}


def _right_of_way(a, b) -> float:
    """Bias (s) for ``a`` yielding to ``b``: positive when ``b`` has right of way."""
    if a.priority != b.priority:
        return 3.0 if b.priority else -3.0
    return 1.5 * float(np.sign(_TURN_RANK[a.turn] - _TURN_RANK[b.turn]))


class Simulator:
    """Runs a :class:`Scene` at 10 Hz; the ego can be re-simulated against a logged rollout."""

    def __init__(self, scene: Scene):
        self.scene = scene
        veh = scene.vehicles
        self.n = len(veh)
        n_all = self.n + len(scene.frozen)
        # concatenate all paths so one gather serves every vehicle (see _on_paths)
        self.npts = np.array([len(v.path.s) for v in veh], dtype=np.int64)
        self.base = np.concatenate([[0], np.cumsum(self.npts)[:-1]]).astype(np.int64)  # first vertex per path
        self.px = np.concatenate([v.path.points[:, 0] for v in veh])
        self.py = np.concatenate([v.path.points[:, 1] for v in veh])
        self.ph = np.concatenate([v.path.heading for v in veh])
        self.vlim = np.concatenate([speed_profile(v.path, v.driver) for v in veh])
        self.path_end = np.array([v.path.s[-1] for v in veh])
        d = [v.driver for v in veh]
        self.a_max = np.array([x.a_max for x in d])
        self.b = np.array([x.b_comf for x in d])
        self.T = np.array([x.headway for x in d])
        self.gap0 = np.array([x.min_gap for x in d])
        self.jerk = np.array([x.jerk for x in d])
        self.amber = np.array([x.amber_decel for x in d])
        self.front = np.array([v.front for v in veh] + [f.length / 2 for f in scene.frozen])
        self.rear = np.array([v.rear for v in veh] + [f.length / 2 for f in scene.frozen])
        self.frozen_s = np.array([f.u for f in scene.frozen])
        self.n_all = n_all
        self.lights = scene.light_states
        peds = scene.pedestrians
        self.ped_len = np.array([cumulative_length(p.line)[-1] for p in peds])
        self.ped_speed = np.array([p.speed for p in peds])
        self.ped_cw = np.array([p.crosswalk for p in peds], dtype=np.int64)
        self.ped_gap = np.array([p.gap_time for p in peds])
        self.ped_t_start = np.array([p.t_start for p in peds])
        self.n_cw = len(scene.roadmap.crosswalks)
        self.cw_light = np.array([c.light for c in scene.roadmap.crosswalks] + [0], dtype=np.int64)
        self.scripted = [(i, s, t0, t1) for i, v in enumerate(veh) for s, t0, t1 in v.scripted_stops]

    # -- one IDM evaluation over all constraints ------------------------------------------
    def _prepare(self, rec: Records) -> dict:
        """Per-record constants gathered once per run (the loop then only indexes state)."""
        f, r = self.front, self.rear
        return {
            "f_off": r[rec.f_j] + f[rec.f_i],
            "s_off": f[rec.s_i] + 0.5, "s_amber": self.amber[rec.s_i],
            "x_off": f[rec.x_i] + 1.0,
            "c_fi": f[rec.c_i], "c_fj": f[rec.c_j], "c_clear": -(f[rec.c_j] + r[rec.c_j] + 1.0),
            "c_stop": rec.c_jstop - f[rec.c_j],
            "sqrt_ab": 2.0 * np.sqrt(self.a_max * self.b),
        }

    def _accel(self, k: int, s_all: np.ndarray, v_all: np.ndarray, ped_crossing: np.ndarray,
               rec: Records, pre: dict, movers: np.ndarray) -> np.ndarray:
        n = self.n
        s, v = s_all[:n], v_all[:n]
        v0 = np.maximum(self._on_paths(self.vlim, s[:, None])[:, 0], 0.1)
        a_free = self.a_max * (1.0 - (v / v0) ** 4)
        idx, gaps, leads = [], [], []
        # follow records: j ahead on a lane i's path traverses
        if rec.f_i.size:
            sj = s_all[rec.f_j]
            S = sj + rec.f_dk
            si = s[rec.f_i]
            ok = (sj >= rec.f_aj) & (sj <= rec.f_bj) & (S >= rec.f_ai) & (S <= rec.f_bi) & (S > si)
            idx.append(rec.f_i[ok])
            gaps.append((S - si - pre["f_off"])[ok])
            leads.append(v_all[rec.f_j[ok]])
        # stop lines: red, or amber while stopping needs less than the driver's threshold;
        # a vehicle that can no longer stop (over 5 m/s^2 needed) goes through
        if rec.s_i.size:
            state = self.lights[rec.s_light, k]
            dist = rec.s_s - s[rec.s_i] - pre["s_off"]
            need = v[rec.s_i] ** 2 / (2 * np.maximum(dist, 0.1))
            stop = (dist > -0.5) & ((state == 2) | ((state == 1) & (need < pre["s_amber"]))) & (need < 5.0)
            idx.append(rec.s_i[stop])
            gaps.append(dist[stop])
        # crosswalks with a pedestrian on them
        if rec.x_i.size:
            dist = rec.x_in - s[rec.x_i] - pre["x_off"]
            need = v[rec.x_i] ** 2 / (2 * np.maximum(dist, 0.1))
            stop = ped_crossing[rec.x_k] & (dist > -0.5) & (need < 6.0)
            idx.append(rec.x_i[stop])
            gaps.append(dist[stop])
        # crossing conflicts: i yields when j arrives first (bias: right of way)
        if rec.c_i.size:
            sj = s_all[rec.c_j]
            vi, vj = v[rec.c_i], v_all[rec.c_j]
            d_i = rec.c_si - s[rec.c_i] - pre["c_fi"]
            d_j = rec.c_sj - sj - pre["c_fj"]
            j_held = (self.lights[rec.c_jlight, k] == 2) & (sj < pre["c_stop"])
            t_i = np.maximum(d_i, 0.0) / np.maximum(vi, 1.0)
            t_j = np.maximum(d_j, 0.0) / np.maximum(vj, 1.0)
            yld = ((d_j >= pre["c_clear"]) & ~j_held & (d_j < 50.0) & (d_i >= vi * vi / 8.0 + 0.5)
                   & (t_j < t_i + rec.c_bias))
            idx.append(rec.c_i[yld])
            gaps.append(d_i[yld] - 2.0)
        # scripted stops (a driver stopping for a pick-up, a parking manoeuvre, ...)
        t = T_START + k * DT
        for i, s_stop, t0, t1 in self.scripted:
            if t0 <= t < t1 and movers[i]:
                idx.append(np.array([i]))
                gaps.append(np.array([s_stop - s[i] - self.front[i]]))
        if not idx:
            return a_free
        ids = np.concatenate(idx)
        if ids.size == 0:
            return a_free
        gap = np.concatenate(gaps)
        v_lead = np.zeros(ids.size)
        if leads:
            v_lead[: leads[0].size] = leads[0]
        vi = v[ids]
        s_star = self.gap0[ids] + np.maximum(0.0, vi * self.T[ids] + vi * (vi - v_lead) / pre["sqrt_ab"][ids])
        worst = np.zeros(n)
        np.minimum.at(worst, ids, -self.a_max[ids] * (s_star / np.maximum(gap, 0.05)) ** 2)
        return a_free + worst

    def run(self, log: Rollout | None = None, start: int = 0, egos: int = 1) -> Rollout:
        """Simulate all vehicles; or, with ``log``, only the first ``egos`` vehicles (alternative egos that
        all start from the logged ego's state at step ``start``) while the others replay the log."""
        n, steps = self.n, N_STEPS
        rec = Records(self.scene, replay_egos=egos if log is not None else 0)
        pre = self._prepare(rec)
        S = np.zeros((n, steps))
        V = np.zeros((n, steps))
        A = np.zeros((n, steps))
        n_p = len(self.scene.pedestrians)
        PS = np.zeros((n_p, steps))
        PV = np.zeros((n_p, steps))
        if log is None:
            S[:, 0] = [v.s0 for v in self.scene.vehicles]
            V[:, 0] = [v.v0 for v in self.scene.vehicles]
            PS[:, 0] = [p.s0 for p in self.scene.pedestrians]
            k0 = 0
        else:
            for mine, logged in ((S, log.s), (V, log.v), (A, log.a)):
                mine[:egos], mine[egos:] = logged[0], logged[1:]
            PS[:], PV[:] = log.ped_s, log.ped_v
            k0 = start
        movers = np.ones(n, dtype=bool) if log is None else np.arange(n) < egos
        crossers = self.ped_cw >= 0
        crossing_state = crossers & (PS[:, k0] > 0.0)  # already on the crosswalk: crossing
        s_all = np.concatenate([S[:, 0], self.frozen_s])
        v_all = np.zeros(self.n_all)
        up_lo, up_hi = self.jerk * 1.6 * DT, self.jerk * DT
        for k in range(k0, steps - 1):
            s_all[:n] = S[:, k]
            v_all[:n] = V[:, k]
            ped_on = np.zeros(self.n_cw, dtype=bool)
            if n_p:
                on = crossers & (crossing_state | (PS[:, k] > 0.0)) & (PS[:, k] < self.ped_len)
                ped_on[self.ped_cw[on]] = True
            acc = self._accel(k, s_all, v_all, ped_on, rec, pre, movers)
            a_prev = A[:, k]
            acc = np.minimum(np.maximum(acc, -8.0), self.a_max)
            acc = np.minimum(np.maximum(acc, a_prev - up_lo), a_prev + up_hi)
            v_new = np.maximum(V[:, k] + acc * DT, 0.0)
            acc = (v_new - V[:, k]) / DT
            s_new = S[:, k] + 0.5 * (V[:, k] + v_new) * DT
            if log is None:
                S[:, k + 1], V[:, k + 1], A[:, k + 1] = s_new, v_new, acc
                if n_p:
                    self._step_pedestrians(k, PS, PV, crossing_state, S[:, k], V[:, k], rec)
            else:
                S[:egos, k + 1], V[:egos, k + 1], A[:egos, k + 1] = s_new[:egos], v_new[:egos], acc[:egos]
        return Rollout(S, V, A, PS, PV)

    def _step_pedestrians(self, k, PS, PV, crossing_state, s, v, rec: Records) -> None:
        walking = self.ped_cw < 0
        # pedestrians at a curb start crossing when their signal allows and no approaching
        # vehicle would be unable to stop comfortably (2.5 m/s^2) before the crosswalk
        waiting = ~walking & ~crossing_state & (self.ped_t_start <= T_START + k * DT)
        if waiting.any():
            light = self.cw_light[self.ped_cw[waiting]]
            allowed = (light == 0) | (self.lights[light, k] == 2)
            if rec.x_i.size:
                i = rec.x_i
                d = rec.x_in - s[i] - self.front[i]
                beyond = rec.x_out - s[i] + self.rear[i] + 1.0
                reach = v[i] ** 2 / 5.0 + 3.0
                gap_t = self.ped_gap[waiting]
                # (waiting pedestrian, record): record on the pedestrian's crosswalk and dangerous
                danger = ((rec.x_k[None, :] == self.ped_cw[waiting][:, None]) & (beyond > 0)[None, :]
                          & (d[None, :] < reach[None, :] + v[i][None, :] * gap_t[:, None]))
                allowed &= ~danger.any(axis=1)
            crossing_state[np.flatnonzero(waiting)[allowed]] = True
        moving = walking | (crossing_state & (PS[:, k] < self.ped_len))
        PV[:, k + 1] = np.where(moving, self.ped_speed, 0.0)
        PS[:, k + 1] = np.minimum(PS[:, k] + PV[:, k + 1] * DT, self.ped_len)

    # -- geometry of a rollout ------------------------------------------------------------
    def vehicle_poses(self, S: np.ndarray, first: int = 0) -> np.ndarray:
        """(n, T, 3) poses of vehicles ``first .. first + n - 1`` (ego: rear axle; others: centre).

        Paths are sampled on the integer grid s = 0, 1, 2, ... m, so interpolation indexes each
        path in its own coordinate (np.interp's formula, slope * (s - j) + f[j]) and a position
        never depends on where the path sits in the concatenation: equal paths give equal poses
        bit for bit, which keeps every alternative future's past identical to the logged one.
        """
        return np.stack([self._on_paths(arr, S, first) for arr in (self.px, self.py, self.ph)], -1)

    def _on_paths(self, values: np.ndarray, S: np.ndarray, first: int = 0) -> np.ndarray:
        """Per-vertex ``values`` of the concatenated paths interpolated at path coordinates S (n, T)."""
        rows = slice(first, first + len(S))
        s = np.clip(S, 0.0, self.path_end[rows, None])
        j = np.minimum(np.floor(s).astype(np.int64), self.npts[rows, None] - 2)
        frac = s - j
        g = self.base[rows, None] + j
        return (values[g + 1] - values[g]) / 1.0 * frac + values[g]

    def pedestrian_poses(self, PS: np.ndarray) -> np.ndarray:
        out = np.zeros(PS.shape + (3,))
        for p, ped in enumerate(self.scene.pedestrians):
            cum = cumulative_length(ped.line)
            h = np.arctan2(*np.diff(ped.line, axis=0).T[::-1])
            out[p, :, 0] = np.interp(PS[p], cum, ped.line[:, 0])
            out[p, :, 1] = np.interp(PS[p], cum, ped.line[:, 1])
            out[p, :, 2] = h[np.clip(np.searchsorted(cum, PS[p]) - 1, 0, len(h) - 1)]
        return out


def speed_profile(path: Path, driver: Driver) -> np.ndarray:
    """Desired speed along a path: capped by curvature, and reachable at b_comf before curves.

    The backward pass v_i^2 = min_{j >= i} (v_j^2 + 2 b (s_j - s_i)) is a reversed running minimum.
    """
    cap = np.sqrt(driver.lateral_accel / np.maximum(np.abs(path.curvature), 1e-6))
    v = np.minimum(driver.v_desired, cap)
    b = 0.8 * driver.b_comf
    w = v**2 + 2 * b * path.s
    w = np.minimum.accumulate(w[::-1])[::-1]
    return np.sqrt(np.maximum(w - 2 * b * path.s, 0.0))


def light_states(m: RoadMap) -> np.ndarray:
    """(n_lights + 1, N_STEPS) light states over the simulated window; row 0 is 'no light' (green)."""
    ids = m.light_ids()
    n = (max(ids) if ids else 0) + 1
    out = np.zeros((n, N_STEPS), dtype=np.int8)
    t = T_START + DT * np.arange(N_STEPS)
    for light in ids:
        out[light] = m.signals.state(light, t)
    return out


def walking_line(line: np.ndarray, reverse: bool) -> np.ndarray:
    pts = resample(line, 1.0)
    return pts[::-1].copy() if reverse else pts
