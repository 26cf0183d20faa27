"""Independent checks computed from sample arrays alone (not from the world's internals)."""

from __future__ import annotations

import numpy as np
import shapely

from mapworld.data.world.generator import SCENE_GRID
from mapworld.data.world.geometry import box_corners
from mapworld.data.world.scenarios import EGO_CENTER_SHIFT, EGO_LENGTH, EGO_WIDTH
from mapworld.metrics.comfort import poses_are_comfortable


def ego_boxes(poses: np.ndarray) -> np.ndarray:
    return box_corners(poses[:, 0], poses[:, 1], poses[:, 2], EGO_LENGTH, EGO_WIDTH, EGO_CENTER_SHIFT)


def overlaps_any_agent(poses: np.ndarray, scene: dict) -> bool:
    """Ego poses (51, 3) at 10 Hz over 0..5 s against the scene's agent boxes at the same steps."""
    boxes, valid = scene["agent_boxes"], scene["agent_valid"]
    ego = shapely.polygons(ego_boxes(poses))
    for t in range(len(poses)):
        b = boxes[t, valid[t]]
        if len(b) == 0:
            continue
        polys = shapely.polygons(box_corners(b[:, 0], b[:, 1], b[:, 2], b[:, 3], b[:, 4]))
        if shapely.intersects(ego[t], polys).any():
            return True
    return False


def corners_drivable(poses: np.ndarray, scene: dict, tolerance_cells: int = 1) -> bool:
    """All ego corners on drivable raster cells (allowing ``tolerance_cells`` for the 0.25 m cells)."""
    g = SCENE_GRID
    c = ego_boxes(poses).reshape(-1, 2)
    row = np.floor((c[:, 0] - g.x0) / g.res).astype(int)
    col = np.floor((c[:, 1] - g.y0) / g.res).astype(int)
    if (row < 0).any() or (row >= g.height).any() or (col < 0).any() or (col >= g.width).any():
        return False
    d = scene["drivable"]
    k = tolerance_cells
    ok = np.zeros(len(c), bool)
    for dr in range(-k, k + 1):
        for dc in range(-k, k + 1):
            ok |= d[np.clip(row + dr, 0, g.height - 1), np.clip(col + dc, 0, g.width - 1)]
    return bool(ok.all())


def comfortable(past: np.ndarray, future: np.ndarray) -> bool:
    """NAVSIM comfort over the 10 Hz past (16 poses to t = 0) and the future up to 4 s."""
    return bool(poses_are_comfortable(np.concatenate([past, future[1:41]]), 0.1))


def digest(sample: dict) -> str:
    import hashlib

    h = hashlib.sha256()

    def walk(node, prefix=""):
        for k in sorted(node):
            v = node[k]
            if isinstance(v, dict):
                walk(v, prefix + k + ".")
            else:
                h.update((prefix + k).encode())
                arr = v.numpy() if hasattr(v, "numpy") else v
                h.update(np.ascontiguousarray(arr).tobytes() if isinstance(arr, np.ndarray) else str(arr).encode())

    walk(sample)
    return h.hexdigest()
