"""Small pure geometry helpers on numpy arrays (poses are (..., 3) = x, y, heading)."""

from __future__ import annotations

import numpy as np
import torch


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Wrap angles to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def cumulative_length(points: np.ndarray) -> np.ndarray:
    """Arclength at each vertex of a (P, 2) polyline, starting at 0."""
    seg = np.hypot(*np.diff(points, axis=0).T)
    return np.concatenate([[0.0], np.cumsum(seg)])


def resample(points: np.ndarray, step: float) -> np.ndarray:
    """Resample a (P, 2) polyline at a uniform arclength step (the end point is kept)."""
    s = cumulative_length(points)
    n = max(int(np.ceil(s[-1] / step)), 1)
    t = np.linspace(0.0, s[-1], n + 1)
    return np.stack([np.interp(t, s, points[:, 0]), np.interp(t, s, points[:, 1])], axis=1)


def _central_difference(y: np.ndarray) -> np.ndarray:
    """Differences along axis 0: central inside, one-sided at the ends (np.gradient's direction)."""
    d = np.empty_like(y)
    d[1:-1] = y[2:] - y[:-2]
    d[0] = y[1] - y[0]
    d[-1] = y[-1] - y[-2]
    return d


def headings(points: np.ndarray) -> np.ndarray:
    """Tangent heading at each vertex of a (P, 2) polyline."""
    d = _central_difference(points)
    return np.arctan2(d[:, 1], d[:, 0])


def baseline_headings(points: np.ndarray) -> np.ndarray:
    """Heading of each vertex of concatenated lane baselines (P, 2) toward its successor, as nuPlan's
    ``compute_linestring_heading`` gives each baseline's ``discrete_path``: a vertex that coincides with
    its successor (a lane's end, beside the next lane's start) and the last vertex take the heading of
    the segment before them (PDM-Closed's ``_get_discrete_centerline`` concatenates the baselines)."""
    d = np.diff(points, axis=0)
    forward = np.arctan2(d[:, 1], d[:, 0])
    h = np.append(forward, forward[-1])
    joint = np.flatnonzero(np.hypot(d[:, 0], d[:, 1]) == 0.0)
    h[joint] = np.where(joint > 0, h[np.maximum(joint - 1, 0)], h[joint])
    return h


def curvature(points: np.ndarray) -> np.ndarray:
    """Signed curvature (1/m) at each vertex of a uniformly sampled (P, 2) polyline."""
    h = np.unwrap(headings(points))
    s = cumulative_length(points)
    return np.gradient(h, s, edge_order=1) if len(points) > 2 else np.zeros(len(points))


def offset(points: np.ndarray, distance: float) -> np.ndarray:
    """Shift a polyline sideways by ``distance`` (positive = to the left of travel)."""
    h = headings(points)
    return points + distance * np.stack([-np.sin(h), np.cos(h)], axis=1)


def bezier(p0, d0, p3, d3, step: float = 1.0) -> np.ndarray:
    """Cubic Bezier from p0 leaving along unit d0 to p3 arriving along unit d3, resampled."""
    p0, d0, p3, d3 = (np.asarray(v, dtype=float) for v in (p0, d0, p3, d3))
    k = 0.42 * np.hypot(*(p3 - p0))
    p1, p2 = p0 + k * d0, p3 - k * d3
    t = np.linspace(0, 1, 60)[:, None]
    pts = (1 - t) ** 3 * p0 + 3 * (1 - t) ** 2 * t * p1 + 3 * (1 - t) * t**2 * p2 + t**3 * p3
    return resample(pts, step)


def to_local(xy: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Express global points (..., 2) in the frame of pose ``origin`` = (x, y, heading)."""
    c, s = np.cos(origin[2]), np.sin(origin[2])
    d = xy - origin[:2]
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def poses_to_local(poses: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Express global poses (..., 3) in the frame of pose ``origin``."""
    xy = to_local(poses[..., :2], origin)
    return np.concatenate([xy, wrap_angle(poses[..., 2:3] - origin[2])], axis=-1)


def rigid_poses(poses: np.ndarray, motion: tuple[float, float, float]) -> np.ndarray:
    """Poses (..., 3) moved by the rigid motion (rotation rad, x, y): rotate about the origin, then shift."""
    theta, tx, ty = motion
    c, s = np.cos(theta), np.sin(theta)
    x, y = poses[..., 0], poses[..., 1]
    return np.stack([c * x - s * y + tx, s * x + c * y + ty, wrap_angle(poses[..., 2] + theta)], axis=-1)


def box_corners(x, y, heading, length, width, forward_shift=0.0):
    """Corners (..., 4, 2) of oriented boxes: front-left, rear-left, rear-right, front-right.

    Counter-clockwise. ``forward_shift`` moves the box centre forward of (x, y) along the
    heading, for rear-axle references (NAVSIM's ego pose is the rear axle). numpy arrays in,
    numpy out; torch tensors in (``x`` decides), torch out, so the scorer shares this.
    """
    if isinstance(x, torch.Tensor):
        x, y, heading, length, width = torch.broadcast_tensors(
            *(torch.as_tensor(v, dtype=x.dtype, device=x.device) for v in (x, y, heading, length, width)))
        xp, signs = torch, torch.tensor([[1.0, -1.0, -1.0, 1.0], [1.0, 1.0, -1.0, -1.0]], dtype=x.dtype,
                                        device=x.device)
    else:
        x, y, heading, length, width = np.broadcast_arrays(
            *(np.asarray(v, float) for v in (x, y, heading, length, width)))
        xp, signs = np, np.array([[1.0, -1.0, -1.0, 1.0], [1.0, 1.0, -1.0, -1.0]])
    c, s = xp.cos(heading), xp.sin(heading)
    cx, cy = x + forward_shift * c, y + forward_shift * s
    dx = signs[0] * (length / 2)[..., None]
    dy = signs[1] * (width / 2)[..., None]
    return xp.stack([cx[..., None] + c[..., None] * dx - s[..., None] * dy,
                     cy[..., None] + s[..., None] * dx + c[..., None] * dy], -1)
