"""Procedural road networks: straight and curved roads, 4-way and T intersections.

A :class:`RoadMap` holds lanes (centerlines with direction, widths, successors,
neighbours), their polygons, intersections, walkways, crosswalks, parking lanes,
traffic lights and static objects, all in one map frame (metres). Polygons are
built with shapely (flat-capped buffers of centerlines, convex hulls).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import shapely
from shapely.geometry import LineString, MultiPoint, Polygon

from ...core.geometry import bezier, cumulative_length, headings, offset, resample

AMBER_S = 3.0
STEP = 2.0  # m between centerline vertices of roads (junction connectors: 1 m)
ROAD_START = 150.0  # m of road before the map origin
ALL_RED_S = 1.0
STOP_SETBACK = 4.5  # m from the end of a curb return to the stop line: 0.5 m, a 3 m crosswalk, 1 m


@dataclass
class Lane:
    id: int
    centerline: np.ndarray  # (P, 2) in travel direction, STEP apart (connectors 1 m)
    width: float
    road: int  # lane group (NAVSIM roadblock): same road, same direction
    speed_limit: float
    is_connector: bool = False
    successors: list[int] = field(default_factory=list)
    left: int | None = None  # same-direction neighbour on the left
    right: int | None = None
    light: int = 0  # id of the traffic light controlling this connector, 0 = none
    turn: str = "straight"  # connectors: left / straight / right
    arm: int = -1  # intersection arm of this lane (connectors: the incoming arm)
    priority: bool = True  # unsignalised junctions: False for the yielding approach

    length: float = 0.0  # set from the centerline

    def __post_init__(self) -> None:
        self.length = float(cumulative_length(self.centerline)[-1])


@dataclass
class Crosswalk:
    polygon: Polygon
    path: np.ndarray  # (2, 2): curb to curb, pedestrians walk along it
    light: int = 0  # pedestrians may cross while this vehicle light is red (0 = unsignalised)


@dataclass
class SignalPlan:
    """Two-phase fixed-time plan: phase 0 arms green, then phase 1 arms (amber and all-red between)."""

    green: tuple[float, float]
    offset: float
    light_phase: dict[int, int]  # light id -> phase index

    @property
    def cycle(self) -> float:
        return self.green[0] + self.green[1] + 2 * (AMBER_S + ALL_RED_S)

    def state(self, light: int, t: np.ndarray) -> np.ndarray:
        """0 green, 1 amber, 2 red for light ``light`` at times ``t`` (s)."""
        g0, g1 = self.green
        tau = np.mod(np.asarray(t, float) + self.offset, self.cycle)
        start = 0.0 if self.light_phase[light] == 0 else g0 + AMBER_S + ALL_RED_S
        g = g0 if self.light_phase[light] == 0 else g1
        rel = np.mod(tau - start, self.cycle)
        return np.where(rel < g, 0, np.where(rel < g + AMBER_S, 1, 2)).astype(np.int8)


@dataclass
class RoadMap:
    family: str
    lanes: list[Lane] = field(default_factory=list)
    lane_polygons: list[Polygon] = field(default_factory=list)
    intersections: list[Polygon] = field(default_factory=list)
    walkways: list[Polygon] = field(default_factory=list)
    crosswalks: list[Crosswalk] = field(default_factory=list)
    parking: list[Polygon] = field(default_factory=list)
    parking_lines: list[np.ndarray] = field(default_factory=list)
    walk_lines: list[np.ndarray] = field(default_factory=list)  # walkway centrelines for pedestrians
    roadside_lines: list[np.ndarray] = field(default_factory=list)  # outer walkway edges, road on their right
    road_strips: list[Polygon] = field(default_factory=list)  # carriageway of each road: lanes and shoulders
    shoulders: list[Polygon] = field(default_factory=list)  # paved strips beyond the outer lanes (in road_strips)
    opposite_road: dict[int, int] = field(default_factory=dict)
    signals: SignalPlan | None = None
    statics: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))  # x, y, h, l, w, class idx
    drivable: shapely.Geometry | None = None
    curve_radius: float = float("inf")
    parents: dict[int, int] = field(default_factory=dict)  # connector -> the lane it leaves
    derived: dict = field(default_factory=dict, repr=False)  # geometry computed from the map, once
    _next_road: int = 0

    def new_road(self) -> int:
        self._next_road += 1
        return self._next_road

    def add_lane(self, lane_kwargs: dict) -> Lane:
        lane = Lane(id=len(self.lanes), **lane_kwargs)
        self.lanes.append(lane)
        return lane

    def finalize(self) -> RoadMap:
        self.parents = {c: ln.id for ln in self.lanes if not ln.is_connector for c in ln.successors}
        lines = np.array([LineString(ln.centerline) for ln in self.lanes], dtype=object)
        widths = np.array([ln.width for ln in self.lanes])
        self.lane_polygons = list(shapely.buffer(lines, widths / 2, quad_segs=2, cap_style="flat"))
        # carriageways already cover their lanes and shoulders; connectors lie inside the junction area
        self.drivable = shapely.union_all(self.road_strips + self.intersections + self.parking)
        shapely.prepare(self.drivable)
        return self

    def light_ids(self) -> list[int]:
        return sorted(self.signals.light_phase) if self.signals else []


def _add_road(m: RoadMap, reference: np.ndarray, n_fwd: int, n_bwd: int, width: float,
              speed_limit: float, arm: int = -1) -> tuple[list[Lane], list[Lane]]:
    """Lanes of a two-way road around a reference line (right-hand traffic).

    Forward lanes lie right of the reference and run along it, backward lanes lie
    left of it and run against it; index 0 is the innermost (leftmost for its driver).
    """
    fwd_road, bwd_road = m.new_road(), m.new_road()
    m.opposite_road[fwd_road], m.opposite_road[bwd_road] = bwd_road, fwd_road
    fwd, bwd = [], []
    for k in range(n_fwd):
        fwd.append(m.add_lane(dict(centerline=offset(reference, -(k + 0.5) * width), width=width,
                                   road=fwd_road, speed_limit=speed_limit, arm=arm)))
    for k in range(n_bwd):
        bwd.append(m.add_lane(dict(centerline=offset(reference, (k + 0.5) * width)[::-1].copy(), width=width,
                                   road=bwd_road, speed_limit=speed_limit, arm=arm)))
    m.road_strips.append(_strip(reference, -n_fwd * width, n_bwd * width))
    for group in (fwd, bwd):
        for a, b in zip(group[:-1], group[1:], strict=True):
            a.right, b.left = b.id, a.id
    return fwd, bwd


def _strip(reference: np.ndarray, d0: float, d1: float) -> Polygon:
    """Polygon between lateral offsets d0 and d1 of a reference polyline."""
    a, b = offset(reference, d0), offset(reference, d1)
    return Polygon(np.concatenate([a, b[::-1]]))


def _road_sides(m: RoadMap, rng: np.random.Generator, reference: np.ndarray, half_right: float,
                half_left: float, parked_probability: float, shoulder: float) -> None:
    """Parking lanes (with probability) or else paved shoulders, then walkways and walk lines, on both
    sides of the road just added by :func:`_add_road` along ``reference``. Shoulders are drivable but
    belong to no lane, like the part of a nuPlan roadblock between the outermost lane and the curb;
    the road's strip is widened over them (one polygon per road keeps the drivable union cheap)."""
    paved = {}
    for side in (-1, 1):
        edge = half_right if side < 0 else half_left
        paved[side] = edge
        if rng.random() < parked_probability:
            line = offset(reference, side * (edge + 1.25))
            m.parking.append(_strip(reference, side * edge, side * (edge + 2.5)))
            m.parking_lines.append(line if side < 0 else line[::-1].copy())
            edge += 2.5
        elif shoulder > 0:
            m.shoulders.append(_strip(reference, side * edge, side * (edge + shoulder)))
            edge += shoulder
            paved[side] = edge
        w = float(rng.uniform(2.0, 3.5))
        m.walkways.append(_strip(reference, side * (edge + 0.3), side * (edge + 0.3 + w)))
        m.walk_lines.append(offset(reference, side * (edge + 0.3 + w / 2)))
        outer = offset(reference, side * (edge + 0.3 + w))
        m.roadside_lines.append(outer[::-1].copy() if side < 0 else outer)
    m.road_strips[-1] = _strip(reference, -paved[-1], paved[1])


def _midblock_crosswalk(m: RoadMap, reference: np.ndarray, at: float, half_right: float, half_left: float) -> None:
    s = cumulative_length(reference)
    i = int(np.searchsorted(s, at))
    p, h = reference[i], headings(reference)[i]
    t, n = np.array([np.cos(h), np.sin(h)]), np.array([-np.sin(h), np.cos(h)])
    a, b = p - n * (half_right + 3.0), p + n * (half_left + 3.0)
    poly = Polygon([a - 1.5 * t, a + 1.5 * t, b + 1.5 * t, b - 1.5 * t])
    m.crosswalks.append(Crosswalk(polygon=poly, path=np.stack([a, b])))


def straight_or_curve(rng: np.random.Generator, stats, lanes_fwd: int, lanes_bwd: int, curved: bool,
                      crosswalk_at: float | None = None) -> RoadMap:
    """A long road (350 m of straight line, or straight-arc-straight) through the map origin.

    The reference runs from x = -ROAD_START; the arc (if any) starts at the origin.
    """
    m = RoadMap(family="curve" if curved else "straight")
    width = float(rng.uniform(*stats.lane_width))
    speed = float(rng.uniform(*stats.speed_limit))
    shoulder = float(rng.uniform(*stats.shoulder_width))
    if curved:
        radius = float(rng.uniform(*stats.curve_radius))
        angle = float(rng.uniform(np.pi / 3, np.pi * 2 / 3)) * rng.choice([-1, 1])
        arc_t = np.linspace(0, abs(angle), max(int(radius * abs(angle) / STEP), 8))
        sign = np.sign(angle)
        arc = np.stack([radius * np.sin(arc_t), sign * radius * (1 - np.cos(arc_t))], axis=1)
        end_h = angle
        tail = arc[-1] + np.arange(STEP, 160.0 + 1e-9, STEP)[:, None] * np.array([np.cos(end_h), np.sin(end_h)])
        head = np.stack([np.arange(-ROAD_START, 0.0, STEP), np.zeros(int(ROAD_START / STEP))], 1)
        reference = np.concatenate([head, arc, tail])
        m.curve_radius = radius
        # inner lanes of a tight curve need the radius to exceed the road half width
        speed = min(speed, float(np.sqrt(2.0 * radius)))
    else:
        x = np.arange(-ROAD_START, 200.0 + 1e-9, STEP)
        reference = np.stack([x, np.zeros_like(x)], axis=1)
    reference = resample(reference, STEP)
    fwd, bwd = _add_road(m, reference, lanes_fwd, lanes_bwd, width, speed)
    half_r, half_l = lanes_fwd * width, lanes_bwd * width
    _road_sides(m, rng, reference, half_r, half_l, stats.parked_probability, shoulder)
    if crosswalk_at is not None:  # metres past the map origin along the road
        _midblock_crosswalk(m, reference, ROAD_START + crosswalk_at, half_r, half_l)
    return m.finalize()


def intersection(rng: np.random.Generator, stats, n_main: int, n_cross: int, arms: tuple[int, ...],
                 signalised: bool, arm_length: float = 130.0) -> RoadMap:
    """A 4-way (arms 0..3) or T (three of them) intersection centred on the map origin.

    Arm k points along angle k * 90 deg. Each incoming lane gets connectors: left from
    the innermost lane, right from the outermost, straight lane-by-lane. Arms 0/2 are
    the main road; unsignalised T junctions give the side arm the yielding role.
    """
    m = RoadMap(family="intersection4" if len(arms) == 4 else "intersection_t")
    width = float(rng.uniform(*stats.lane_width))
    speed = float(rng.uniform(*stats.speed_limit))
    shoulder = float(rng.uniform(*stats.shoulder_width))
    corner = float(rng.uniform(*stats.corner_radius))
    lanes_of = {k: (n_main if k % 2 == 0 else n_cross) for k in arms}
    half = {k: lanes_of[k] * width for k in arms}
    # an arm's straight part begins where the curb return (radius ``corner``) from the crossing
    # road's curb ends; the right turn from the outermost lane is then about concentric with it
    r0 = {k: max(half.get((k + 1) % 4, 0.0), half.get((k + 3) % 4, 0.0), 3.0) + shoulder + corner for k in arms}
    incoming, outgoing, hull, mouths = {}, {}, [], []
    margin = max(shoulder, 0.5)
    for k in arms:
        u = np.array([np.cos(k * np.pi / 2), np.sin(k * np.pi / 2)])
        n = np.array([-u[1], u[0]])
        # lanes begin at the stop line, STOP_SETBACK behind the curb return; the crosswalk lies between
        stop = r0[k] + STOP_SETBACK
        ref = stop * u + np.arange(0.0, arm_length + 1e-9, STEP)[:, None] * u
        outgoing[k], incoming[k] = _add_road(m, ref, lanes_of[k], lanes_of[k], width, speed, arm=k)
        hull += [r0[k] * u + (half[k] + margin) * n, r0[k] * u - (half[k] + margin) * n]
        mouths.append(Polygon([r0[k] * u + (half[k] + margin) * n, stop * u + (half[k] + margin) * n,
                               stop * u - (half[k] + margin) * n, r0[k] * u - (half[k] + margin) * n]))
        _road_sides(m, rng, ref, half[k], half[k], 0.0, shoulder)
        # the crosswalk 1 m in front of the stop line, and walkway corner pieces beside it
        at = (stop - 2.5) * u
        a, b = at - (half[k] + 3.0) * n, at + (half[k] + 3.0) * n
        m.crosswalks.append(Crosswalk(
            polygon=Polygon([a - 1.5 * u, a + 1.5 * u, b + 1.5 * u, b - 1.5 * u]),
            path=np.stack([a, b]), light=(k + 1) if signalised else 0))
        for side in (-1, 1):
            c = at + side * (half[k] + shoulder + 2.3) * n  # behind the curb, as the walkways
            m.walkways.append(shapely.box(c[0] - 2.0, c[1] - 2.0, c[0] + 2.0, c[1] + 2.0))
    m.intersections.append(shapely.union_all([MultiPoint(hull).convex_hull] + mouths))
    for a in arms:
        for b in arms:
            if a == b:
                continue
            turn = {2: "straight", 1: "right", 3: "left"}[(b - a) % 4]  # from arm a, arm a + 1 is on the right
            n_in, n_out = len(incoming[a]), len(outgoing[b])
            if turn == "straight":
                pairs = [(i, i) for i in range(min(n_in, n_out))]
            elif turn == "left":
                pairs = [(0, 0)]
            else:
                pairs = [(n_in - 1, n_out - 1)]
            for i, j in pairs:
                lin, lout = incoming[a][i], outgoing[b][j]
                h0, h3 = headings(lin.centerline)[-1], headings(lout.centerline)[0]
                d0, d3 = np.array([np.cos(h0), np.sin(h0)]), np.array([np.cos(h3), np.sin(h3)])
                # straight across the crosswalks, the turn between the curb returns
                p0 = lin.centerline[-1] + STOP_SETBACK * d0
                p3 = lout.centerline[0] - STOP_SETBACK * d3
                pts = resample(np.concatenate([lin.centerline[-1:], bezier(p0, d0, p3, d3), lout.centerline[:1]]), 1.0)
                main = a % 2 == 0
                conn = m.add_lane(dict(
                    centerline=pts, width=width, road=1000 + 10 * a + b, speed_limit=speed,
                    is_connector=True, successors=[lout.id], light=(a + 1) if signalised else 0,
                    turn=turn, arm=a, priority=signalised or main or len(arms) == 4))
                lin.successors.append(conn.id)
    if signalised:
        m.signals = SignalPlan(green=(float(rng.uniform(12, 24)), float(rng.uniform(12, 24))),
                               offset=float(rng.uniform(0, 60)),
                               light_phase={k + 1: k % 2 for k in arms})
    return m.finalize()
