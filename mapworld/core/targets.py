"""The NAVSIM-shaped feature and target builders both data sources use (NAVSIM's TransFuser agent).

Agent targets (``transfuser_features.TransfuserTargetBuilder._compute_agent_targets``), the 7-class
BEV semantic map (``_compute_bev_semantic_map``) and the LiDAR histogram feature
(``TransfuserFeatureBuilder._get_lidar_feature``), each on grids of :mod:`.raster`.
"""

from __future__ import annotations

import numpy as np

from . import raster
from .scene import STATIC_CLASSES

NUM_TARGET_AGENTS = 30
AGENT_RANGE = 32.0  # NAVSIM TransFuser: vehicles within +-32 m
SPLIT_HEIGHT = 0.2  # TransFuser lidar_split_height
MAX_HEIGHT = 100.0  # TransFuser max_height_lidar
HIST_MAX_PER_PIXEL = 5  # TransFuser hist_max_per_pixel
HALF_EXTENT = 32.0  # TransFuser lidar_min/max_x/y
# the box classes of the BEV map, painted in this order (later labels overwrite): TransfuserConfig.bev_semantic_classes
BOX_LABELS = ((4, STATIC_CLASSES), (5, ("vehicle",)), (6, ("pedestrian",)))


def nearest_vehicle_targets(vehicles_local: np.ndarray) -> dict[str, np.ndarray]:
    """NAVSIM TransFuser's ``agent_states`` (30, 5) / ``agent_labels`` (30,) from vehicle boxes (N, 5) in the
    ego frame: those within +-32 m on both axes, nearest first, zero-padded."""
    keep = (np.abs(vehicles_local[:, 0]) <= AGENT_RANGE) & (np.abs(vehicles_local[:, 1]) <= AGENT_RANGE)
    near = vehicles_local[keep]
    order = np.argsort(np.hypot(near[:, 0], near[:, 1]), kind="stable")[:NUM_TARGET_AGENTS]
    states = np.zeros((NUM_TARGET_AGENTS, 5), np.float32)
    labels = np.zeros(NUM_TARGET_AGENTS, bool)
    states[: len(order)] = near[order]
    labels[: len(order)] = True
    return {"agent_states": states, "agent_labels": labels}


def bev_map_layers(grid: raster.Grid, road: list[np.ndarray], walkways: list[np.ndarray],
                   centerlines: list[np.ndarray], resolution: float) -> np.ndarray:
    """BEV classes 1-3 (H, W) uint8, the static part: road and walkway rings (pixels of ``grid``), each map
    object filled on its own as NAVSIM's masks are, and the centerlines 0.5 m wide (2 px at 0.25 m)."""
    canvas = grid.canvas()
    raster.fill_each(canvas, road, 1)
    raster.fill_each(canvas, walkways, 2)
    raster.polylines(canvas, centerlines, 3, max(int(round(0.5 / resolution)), 1))
    return grid.raster(canvas)


def bev_semantic(map_layers: np.ndarray, grid: raster.Grid, boxes: np.ndarray, names: np.ndarray) -> np.ndarray:
    """The 7-class BEV map (H, W) int64: ``map_layers`` with the boxes (N, 5) in the grid's frame painted by
    class name in :data:`BOX_LABELS` order."""
    canvas = grid.canvas_of(map_layers)
    for label, classes in BOX_LABELS:
        raster.fill_boxes(canvas, grid, boxes[np.isin(names, classes)], label)
    return grid.raster(canvas).astype(np.int64)


def lidar_histogram(points: np.ndarray, pixels_per_meter: float) -> np.ndarray:
    """TransFuser's LiDAR feature (1, X, Y) float32 from a (6, N) cloud.

    Points with z < 100 m and above the 0.2 m split height are binned over +-32 m on both
    axes (axis 1: x from -32 to 32 m, axis 2: y), counts clipped at 5 and divided by 5.
    Like ``np.histogramdd``, the last bin includes its right edge.
    """
    n = int(round(2 * HALF_EXTENT * pixels_per_meter))
    x, y, z = points[0], points[1], points[2]
    above = (z < MAX_HEIGHT) & (z > SPLIT_HEIGHT)
    # np.histogramdd's binning, to the last bit: searchsorted on the linspace edges
    edges = np.linspace(-HALF_EXTENT, HALF_EXTENT, n + 1)
    ix = np.searchsorted(edges, x, side="right") - 1
    iy = np.searchsorted(edges, y, side="right") - 1
    ix[x == edges[-1]] = n - 1
    iy[y == edges[-1]] = n - 1
    ok = above & (ix >= 0) & (ix < n) & (iy >= 0) & (iy < n)
    counts = np.bincount(ix[ok] * n + iy[ok], minlength=n * n).reshape(n, n)
    return lidar_feature_from_counts(np.minimum(counts, HIST_MAX_PER_PIXEL).astype(np.uint8))


def lidar_feature_from_counts(clipped: np.ndarray) -> np.ndarray:
    """Clipped counts (X, Y) uint8 -> feature (1, X, Y) float32; the cache stores the counts."""
    return (clipped.astype(np.float32) / np.float32(HIST_MAX_PER_PIXEL))[None]
