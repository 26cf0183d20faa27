"""The 3D scene the sensors see: every object as a vertical prism (box footprint, bottom, top).

Agents come from the simulation at one step; roadside structures (building fronts, street
lights) are drawn once per sample from its own random stream; traffic-light heads stand at
the stop lines of signalised approaches and show the current state of their light.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ...core.geometry import box_corners, cumulative_length, headings, to_local, wrap_angle

if TYPE_CHECKING:  # the sensors render any map with the world's RoadMap fields
    from ..world.maps import RoadMap

# prism kinds (for intensities, colours and tests)
VEHICLE, PEDESTRIAN, CONE, BARRIER, SIGN, GENERIC, BUILDING, POLE, LIGHT_HOUSING, LAMP = range(10)
# agent class (mapworld.core.scene.AGENT_CLASSES) -> prism kind
_AGENT_KIND = {1: VEHICLE, 2: PEDESTRIAN, 3: VEHICLE, 4: CONE, 5: BARRIER, 6: SIGN, 7: GENERIC}
_HEIGHT = {PEDESTRIAN: 1.75, CONE: 0.7, BARRIER: 1.0, SIGN: 1.6, GENERIC: 1.0}
INTENSITY = np.array([0.5, 0.3, 0.9, 0.6, 0.8, 0.3, 0.2, 0.4, 0.5, 0.9], np.float32)
_VEHICLE_COLOURS = np.array([(190, 30, 30), (30, 60, 170), (225, 225, 225), (35, 35, 40), (120, 120, 130),
                             (200, 170, 40), (30, 110, 60), (150, 80, 30), (90, 20, 90)], np.uint8)
_BUILDING_COLOURS = np.array([(190, 170, 140), (150, 90, 70), (170, 170, 175), (120, 110, 100), (210, 200, 180)],
                             np.uint8)
_KIND_COLOURS = {PEDESTRIAN: (70, 60, 150), CONE: (255, 120, 0), BARRIER: (235, 200, 30), SIGN: (240, 240, 240),
                 GENERIC: (110, 90, 70), POLE: (95, 95, 100), LIGHT_HOUSING: (25, 25, 25)}
LAMP_COLOURS = {0: (20, 255, 80), 1: (255, 180, 0), 2: (255, 20, 20)}  # green, amber, red


@dataclass
class Prisms:
    """Vertical prisms in the sensor (ego) frame."""

    corners: np.ndarray  # (M, 4, 2) footprint corners, counter-clockwise
    z0: np.ndarray  # (M,) bottom
    z1: np.ndarray  # (M,) top
    colour: np.ndarray  # (M, 3) uint8 RGB
    kind: np.ndarray  # (M,) prism kind

    def __len__(self) -> int:
        return len(self.z0)

    @staticmethod
    def concat(parts: list[Prisms]) -> Prisms:
        return Prisms(*(np.concatenate([getattr(p, f) for p in parts]) for f in ("corners", "z0", "z1", "colour",
                                                                                   "kind")))

    @staticmethod
    def boxes(b: np.ndarray, z0, z1, colour, kind) -> Prisms:
        """From (M, 5) boxes x, y, heading, length, width."""
        m = len(b)
        c = box_corners(b[:, 0], b[:, 1], b[:, 2], b[:, 3], b[:, 4]).reshape(m, 4, 2)
        # box_corners runs front-left, rear-left, rear-right, front-right: counter-clockwise
        return Prisms(c, np.broadcast_to(z0, (m,)).astype(float), np.broadcast_to(z1, (m,)).astype(float),
                      np.broadcast_to(np.asarray(colour, np.uint8), (m, 3)).copy(),
                      np.broadcast_to(np.asarray(kind), (m,)).astype(np.int64))


@dataclass
class Structures:
    """Static roadside objects of one sample, map frame: boxes (N, 5), bottoms, tops, colours, kinds."""

    boxes: np.ndarray
    z0: np.ndarray
    z1: np.ndarray
    colour: np.ndarray
    kind: np.ndarray
    lights: list[tuple[np.ndarray, float, int]]  # (position, facing heading, light id) of light heads


def roadside_structures(rng: np.random.Generator, m: RoadMap, centre: np.ndarray, radius: float = 90.0) -> Structures:
    """Building fronts behind the walkways and street lights along them, near ``centre``."""
    boxes, z1, colour, kind = [], [], [], []
    for line in m.roadside_lines:
        cum = cumulative_length(line)
        h = headings(line)
        near = np.hypot(*(line - centre).T) < radius
        if not near.any():
            continue
        s, end = float(cum[np.argmax(near)]), float(cum[len(near) - 1 - np.argmax(near[::-1])])
        s += float(rng.uniform(0, 6))
        while s < end:
            length = float(rng.uniform(8, 28))
            i = min(int(np.searchsorted(cum, s + length / 2)), len(line) - 1)
            j0, j1 = int(np.searchsorted(cum, s)), min(int(np.searchsorted(cum, s + length)), len(line) - 1)
            bend = abs(float(wrap_angle(h[j1] - h[min(j0, len(h) - 1)])))
            if bend > 0.05:  # keep a straight front from bowing into the walkway on curves
                length = min(length, 6.0)
            setback, depth = float(rng.uniform(0.6, 3.0)), float(rng.uniform(4, 12))
            hh = h[i]
            left = np.array([-np.sin(hh), np.cos(hh)])
            p = line[i] + left * (setback + depth / 2)
            boxes.append([p[0], p[1], hh, length, depth])
            z1.append(float(rng.uniform(4, 14)))
            colour.append(_BUILDING_COLOURS[int(rng.integers(len(_BUILDING_COLOURS)))])
            kind.append(BUILDING)
            s += length + float(rng.uniform(1, 8))
        s = float(cum[np.argmax(near)]) + float(rng.uniform(0, 20))
        while s < end:  # street lights just outside the walkway
            i = min(int(np.searchsorted(cum, s)), len(line) - 1)
            left = np.array([-np.sin(h[i]), np.cos(h[i])])
            p = line[i] + left * 0.25
            boxes.append([p[0], p[1], h[i], 0.25, 0.25])
            z1.append(6.0)
            colour.append(_KIND_COLOURS[POLE])
            kind.append(POLE)
            s += float(rng.uniform(25, 40))
    lights = []
    for light in m.light_ids():
        ends = [(m.lanes[m.parents[c.id]]) for c in m.lanes if c.is_connector and c.light == light]
        if not ends:
            continue
        best = None
        for lane in ends:
            p, hh = lane.centerline[-1], headings(lane.centerline)[-1]
            right = np.array([np.sin(hh), -np.cos(hh)])
            score = float(p @ right)
            if best is None or score > best[0]:
                best = (score, p + right * (lane.width / 2 + 1.2), hh)
        _, p, hh = best
        lights.append((p, float(hh + np.pi), light))
        boxes.append([p[0], p[1], hh, 0.25, 0.25])
        z1.append(3.0)
        colour.append(_KIND_COLOURS[POLE])
        kind.append(POLE)
    b = np.array(boxes, float).reshape(-1, 5)
    return Structures(b, np.zeros(len(b)), np.array(z1, float), np.array(colour, np.uint8).reshape(-1, 3),
                      np.array(kind, np.int64), lights)


def _local(b: np.ndarray, origin: np.ndarray) -> np.ndarray:
    if len(b) == 0:
        return b.reshape(0, 5)
    return np.concatenate([to_local(b[:, :2], origin), wrap_angle(b[:, 2:3] - origin[2]), b[:, 3:5]], -1)


def scene_prisms(agent_boxes: np.ndarray, agent_cls: np.ndarray, agent_valid: np.ndarray, structures: Structures,
                 light_state: np.ndarray, origin: np.ndarray, max_range: float = 100.0) -> Prisms:
    """Prisms of one frame in the frame of ``origin`` (agents at their poses, lights in ``light_state``)."""
    parts = []
    sel = agent_valid & (agent_cls > 0)
    b = _local(agent_boxes[sel], origin)
    cls = agent_cls[sel]
    idx = np.flatnonzero(sel)
    near = np.hypot(b[:, 0], b[:, 1]) < max_range
    b, cls, idx = b[near], cls[near], idx[near]
    kinds = np.array([_AGENT_KIND[int(c)] for c in cls], np.int64)
    if len(b):
        top = np.array([_HEIGHT.get(int(k), 0.0) for k in kinds])
        veh = kinds == VEHICLE
        # cars 1.45-1.8 m, long vehicles 3.0-3.5 m; a stable per-agent look from its index
        frac = (idx * 0.6180339887) % 1.0
        top[veh] = np.where(b[veh, 3] > 6.5, 3.0 + 0.5 * frac[veh], 1.45 + 0.35 * frac[veh])
        col = np.array([_KIND_COLOURS.get(int(k), (0, 0, 0)) for k in kinds], np.uint8).reshape(-1, 3)
        col[veh] = _VEHICLE_COLOURS[(idx[veh] * 7919) % len(_VEHICLE_COLOURS)]
        p = Prisms.boxes(b, 0.0, top, col, kinds)
        parts.append(p)
    s = _local(structures.boxes, origin)
    near = np.hypot(s[:, 0], s[:, 1]) < max_range + 20 if len(s) else np.zeros(0, bool)
    if near.any():
        parts.append(Prisms(
            box_corners(s[near, 0], s[near, 1], s[near, 2], s[near, 3], s[near, 4]).reshape(-1, 4, 2),
            structures.z0[near], structures.z1[near], structures.colour[near], structures.kind[near]))
    heads = []
    for pos, facing, light in structures.lights:
        q = to_local(pos, origin)
        f = float(wrap_angle(facing - origin[2]))
        d = np.array([np.cos(f), np.sin(f)])
        housing = [q[0], q[1], f, 0.35, 0.4]
        lamp = [q[0] + d[0] * 0.2, q[1] + d[1] * 0.2, f, 0.06, 0.3]
        state = int(light_state[light]) if light < len(light_state) else 0
        heads.append((housing, 2.4, 3.3, _KIND_COLOURS[LIGHT_HOUSING], LIGHT_HOUSING))
        z_lamp = {2: (3.0, 3.25), 1: (2.72, 2.97), 0: (2.45, 2.7)}[state]
        heads.append((lamp, z_lamp[0], z_lamp[1], LAMP_COLOURS[state], LAMP))
    for box, z0, z1, col, kind in heads:
        parts.append(Prisms.boxes(np.array([box]), z0, z1, col, kind))
    if not parts:
        return Prisms(np.zeros((0, 4, 2)), np.zeros(0), np.zeros(0), np.zeros((0, 3), np.uint8),
                      np.zeros(0, np.int64))
    return Prisms.concat(parts)
