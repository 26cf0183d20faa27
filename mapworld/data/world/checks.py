"""Validity checks for expert trajectories: no box overlap, all corners drivable, comfortable."""

from __future__ import annotations

import numpy as np
import shapely

from ...core.ego import EGO_CENTER_SHIFT, EGO_LENGTH, EGO_WIDTH
from ...core.geometry import box_corners
from ...metrics.comfort import poses_are_comfortable


def ego_corners(poses: np.ndarray) -> np.ndarray:
    """(T, 4, 2) corners of the ego box for rear-axle poses (T, 3)."""
    return box_corners(poses[:, 0], poses[:, 1], poses[:, 2], EGO_LENGTH, EGO_WIDTH, EGO_CENTER_SHIFT)


def collides(ego_poses: np.ndarray, boxes: np.ndarray, valid: np.ndarray) -> bool:
    """Whether the ego box overlaps any valid agent box at any step.

    ``boxes`` is (T, A, 5) = x, y, heading, length, width (centres), ``valid`` (T, A).
    A cheap circle test selects the candidate pairs; shapely decides them.
    """
    centre = ego_poses[:, :2] + EGO_CENTER_SHIFT * np.stack([np.cos(ego_poses[:, 2]), np.sin(ego_poses[:, 2])], 1)
    reach = 0.5 * np.hypot(EGO_LENGTH, EGO_WIDTH) + 0.5 * np.hypot(boxes[..., 3], boxes[..., 4])
    dist = np.hypot(boxes[..., 0] - centre[:, None, 0], boxes[..., 1] - centre[:, None, 1])
    t, a = np.nonzero(valid & (dist < reach))
    if t.size == 0:
        return False
    ego = shapely.polygons(ego_corners(ego_poses[t]))
    b = boxes[t, a]
    other = shapely.polygons(box_corners(b[:, 0], b[:, 1], b[:, 2], b[:, 3], b[:, 4]))
    return bool(shapely.intersects(ego, other).any())


def off_drivable(ego_poses: np.ndarray, drivable) -> bool:
    """Whether any ego corner leaves the drivable area at any step (NAVSIM's DAC needs all four inside)."""
    c = ego_corners(ego_poses).reshape(-1, 2)
    return not bool(shapely.contains_xy(drivable, c[:, 0], c[:, 1]).all())


def comfortable(ego_poses: np.ndarray, dt: float) -> bool:
    return bool(poses_are_comfortable(ego_poses, dt))
