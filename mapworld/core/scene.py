"""Conventions of the ``scene`` scoring context both sources fill (docs/contract.md, group ``scene``)."""

from __future__ import annotations

import numpy as np

from .geometry import baseline_headings, cumulative_length, poses_to_local
from .raster import Grid

STATIC_CLASSES = ("traffic_cone", "barrier", "czone_sign", "generic_object")  # NAVSIM's static object names
# agent classes in scene arrays (0 = padding), NAVSIM's annotation names
AGENT_CLASSES = ("none", "vehicle", "pedestrian", "bicycle") + STATIC_CLASSES
MAX_LIGHTS = 8
ROUTE_POINTS = 200  # route centerline at 1 m, from 20 m behind the ego
ROUTE_VERTICES = 256  # arclengths of the centerline's own vertices kept (PDM-Closed's corridor ends at them)
NO_VERTEX = 1e6  # padding of scene.route_vertex_s
SCENE_GRID = Grid(x0=-24.0, y0=-56.0, height=512, width=448, res=0.25)  # the scene rasters, ego frame


def route_points(line: np.ndarray, origin: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``scene.route`` / ``route_valid``: a global centerline (N, 2) of concatenated lane baselines resampled
    every 1 m from 20 m behind its point nearest the ego, as poses in the frame of ``origin``; headings
    interpolated linearly between the vertices' :func:`~.geometry.baseline_headings`, as PDM-Closed's
    ``PDMPath`` interpolates its discrete centerline. Also ``scene.route_vertex_s``: the arclengths along
    ``scene.route`` of the line's vertices (:data:`NO_VERTEX` padded), where ``PDMPath.substring`` cuts."""
    cum = cumulative_length(line)
    i = int(np.argmin(np.sum((line - origin[:2]) ** 2, axis=1)))
    s = cum[i] - 20.0 + np.arange(ROUTE_POINTS, dtype=float)
    valid = (s >= 0) & (s <= cum[-1])
    sc = np.clip(s, 0, cum[-1])
    pts = np.stack([np.interp(sc, cum, line[:, 0]), np.interp(sc, cum, line[:, 1])], 1)
    h = np.interp(sc, cum, np.unwrap(baseline_headings(line)))
    local = poses_to_local(np.concatenate([pts, h[:, None]], 1), origin).astype(np.float32)
    local[~valid] = 0
    at = np.unique(cum - s[0])
    at = at[(at >= 0) & (at <= ROUTE_POINTS - 1)][:ROUTE_VERTICES]
    vertex_s = np.full(ROUTE_VERTICES, NO_VERTEX, np.float32)
    vertex_s[:len(at)] = at
    return local, valid, vertex_s
