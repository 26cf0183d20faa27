"""Three pinhole cameras rendered with numpy and OpenCV, stitched as NAVSIM TransFuser does.

The ground is a top-down texture of the map (asphalt, lane markings, crosswalk stripes,
walkways, grass) drawn in the ego frame and warped into each camera by the ground-plane
homography ``K [r1 r2 t]``; objects are shaded vertical prisms drawn far to near (painter's
algorithm) with back faces culled and faces clipped at the near plane; the sky is a
gradient above the horizon. Traffic-light lamps are emissive (unshaded).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from ...core.geometry import cumulative_length, offset
from ...core.profiles import CROP_ROWS, NATIVE_H, CameraConfig, SensorProfile
from ...core.raster import Grid, RingSet, fill, polygon_rings, polylines
from .scene3d import LAMP, Prisms

if TYPE_CHECKING:  # the sensors render any map with the world's RoadMap fields
    from ..world import maps

NEAR = 0.3  # m
GRASS, WALKWAY, ASPHALT, PARKING = (70, 105, 50), (165, 165, 160), (68, 68, 72), (82, 82, 86)
WHITE, YELLOW = (235, 235, 235), (230, 190, 40)
SKY_TOP, SKY_HORIZON = np.array([120, 165, 225], float), np.array([205, 220, 240], float)
_SUN = np.array([0.35, 0.45, 0.82]) / np.linalg.norm([0.35, 0.45, 0.82])
TEXTURE_EXTENT = (-10.0, 90.0, -75.0, 75.0)  # x_min, x_max, y_min, y_max of the ground texture (m)


@dataclass(frozen=True)
class View:
    """One camera rendered at its share of the stitched image."""

    config: CameraConfig
    width: int
    height: int
    K: np.ndarray  # (3, 3) at this resolution
    R: np.ndarray  # (3, 3) rows: right, down, forward (ego frame)
    t: np.ndarray  # (3,) camera centre in the ego frame

    def to_camera(self, p: np.ndarray) -> np.ndarray:
        return (p - self.t) @ self.R.T

    def project(self, pc: np.ndarray) -> np.ndarray:
        """Camera coordinates (..., 3), Z > 0 -> pixel (u, v)."""
        uvw = pc @ self.K.T
        return uvw[..., :2] / uvw[..., 2:3]

    @property
    def horizon_row(self) -> float:
        return float(self.K[1, 2] - self.K[1, 1] * np.tan(self.config.pitch))


def views(profile: SensorProfile) -> list[View]:
    """Cameras in stitching order with intrinsics scaled to the profile and shifted by the crop."""
    total = sum(c.cropped_width for c in profile.cameras)
    widths = [int(round(c.cropped_width * profile.camera_width / total)) for c in profile.cameras]
    widths[len(widths) // 2] += profile.camera_width - sum(widths)
    out = []
    for cam, w in zip(profile.cameras, widths, strict=True):
        sx, sy = w / cam.cropped_width, profile.camera_height / (NATIVE_H - 2 * CROP_ROWS)
        K = np.array([[cam.fx * sx, 0, (cam.cx - cam.crop_cols) * sx],
                      [0, cam.fy * sy, (cam.cy - CROP_ROWS) * sy], [0, 0, 1.0]])
        cy, sy_, cp, sp = np.cos(cam.yaw), np.sin(cam.yaw), np.cos(cam.pitch), np.sin(cam.pitch)
        forward = np.array([cp * cy, cp * sy_, -sp])
        right = np.array([sy_, -cy, 0.0])
        down = np.cross(forward, right)
        out.append(View(cam, w, profile.camera_height, K, np.stack([right, down, forward]),
                        np.array([cam.x, cam.y, cam.z])))
    return out


# -- ground texture ------------------------------------------------------------------------

def _dashes(line: np.ndarray, on: float = 3.0, off: float = 6.0) -> list[np.ndarray]:
    """A dashed line as short 3-point polylines: ``on`` metres drawn, ``off`` metres gap."""
    cum = cumulative_length(line)
    start = np.arange(0.0, cum[-1], on + off)
    s = np.minimum(start[:, None] + np.array([0.0, on / 2, on])[None, :], cum[-1])
    pts = np.stack([np.interp(s, cum, line[:, 0]), np.interp(s, cum, line[:, 1])], -1)
    return list(pts)


def map_markings(m: maps.RoadMap) -> RingSet:
    """Lane markings, crosswalk stripes and parking lanes of a map (global frame), built once per map."""
    key = ("markings",)
    if key in m.derived:
        return m.derived[key]
    dashed, solid, centre, stripes = [], [], [], []
    roads: dict[int, list[maps.Lane]] = {}
    for ln in m.lanes:
        if not ln.is_connector:
            roads.setdefault(ln.road, []).append(ln)
    for road, lanes in roads.items():
        by_id = {ln.id: ln for ln in lanes}
        inner = next(ln for ln in lanes if ln.left is None)
        seq = [inner]
        while seq[-1].right is not None and seq[-1].right in by_id:
            seq.append(by_id[seq[-1].right])
        for a, b in zip(seq[:-1], seq[1:], strict=True):
            dashed += _dashes((a.centerline + b.centerline) / 2)
        solid.append(offset(seq[-1].centerline, -seq[-1].width / 2))
        other = m.opposite_road.get(road)
        if other in roads and road < other:
            opp = next(ln for ln in roads[other] if ln.left is None)
            if len(opp.centerline) == len(inner.centerline):
                centre.append((inner.centerline + opp.centerline[::-1]) / 2)
    for cw in m.crosswalks:
        a, b = cw.path
        along = (b - a) / np.linalg.norm(b - a)
        across = np.array([-along[1], along[0]])
        for i in range(int(np.linalg.norm(b - a) / 1.0)):
            p = a + along * (i + 0.5)
            stripes.append(np.array([p - along * 0.25 - across * 1.4, p + along * 0.25 - across * 1.4,
                                     p + along * 0.25 + across * 1.4, p - along * 0.25 + across * 1.4]))
    out = RingSet({"dashed": dashed, "solid": solid, "centre": centre, "stripes": stripes,
                   "parking": polygon_rings(m.parking)})
    m.derived[key] = out
    return out


def ground_texture(m: maps.RoadMap, rings: RingSet, origin: np.ndarray, res: float) -> tuple[np.ndarray, np.ndarray]:
    """RGB texture of the ground in the ego frame and the (3, 3) map from ego (x, y, 1) to texture pixels.

    ``rings`` is the map's ring set (drivable area, walkways, ...). Texture column grows to the
    ego's right and row towards the ego's rear, so the image looks like a map seen from above.
    """
    x0, x1, y0, y1 = TEXTURE_EXTENT
    h, w = int((x1 - x0) / res), int((y1 - y0) / res)
    tex = np.empty((h, w, 3), np.uint8)
    tex[:] = GRASS
    A = np.array([[0.0, -1.0 / res, y1 / res], [-1.0 / res, 0.0, x1 / res], [0, 0, 1.0]])
    grid = Grid(x0=x1, y0=y1, height=h, width=w, res=-res)  # negative steps: flipped axes, as A
    pix = rings.pixels(grid, origin)
    mk = map_markings(m)
    mpix = mk.pixels(grid, origin)
    fill(tex, rings.select(pix, "walkways"), WALKWAY)
    fill(tex, rings.select(pix, "drivable"), ASPHALT)
    fill(tex, mk.select(mpix, "parking"), PARKING)
    fill(tex, mk.select(mpix, "stripes"), WHITE)
    thick = max(1, int(round(0.15 / res)))
    for name, colour in (("dashed", WHITE), ("solid", WHITE), ("centre", YELLOW)):
        polylines(tex, mk.select(mpix, name), colour, thick)
    return tex, A


# -- rendering -----------------------------------------------------------------------------

def _sky(height: int, width: int, horizon: float) -> np.ndarray:
    rows = np.clip(np.arange(height, dtype=float) / max(horizon, 1.0), 0, 1)[:, None]
    col = SKY_TOP[None, :] * (1 - rows) + SKY_HORIZON[None, :] * rows
    return np.repeat(col[:, None, :], width, axis=1).astype(np.uint8)


def _clip_near(poly: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman clip of a camera-frame polygon (N, 3) against Z >= NEAR."""
    out = []
    n = len(poly)
    for i in range(n):
        a, b = poly[i], poly[(i + 1) % n]
        ina, inb = a[2] >= NEAR, b[2] >= NEAR
        if ina:
            out.append(a)
        if ina != inb:
            t = (NEAR - a[2]) / (b[2] - a[2])
            out.append(a + t * (b - a))
    return np.array(out)


_FACES = np.array([[0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7], [4, 5, 6, 7]])  # sides, then top


def render_view(view: View, ground: np.ndarray, A: np.ndarray, prisms: Prisms) -> np.ndarray:
    """One camera image (H, W, 3) uint8 RGB."""
    H, W = view.height, view.width
    horizon = view.horizon_row
    img = _sky(H, W, horizon)
    # ground plane z = 0: image ~ K [r1 r2 -R t] (x, y, 1); the texture maps (x, y, 1) by A
    M = np.column_stack([view.R[:, 0], view.R[:, 1], -view.R @ view.t])
    H_img = view.K @ M @ np.linalg.inv(A)
    warped = cv2.warpPerspective(ground, H_img, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                 borderValue=GRASS)
    first = int(np.clip(np.floor(horizon) + 1, 0, H))
    img[first:] = warped[first:]
    if len(prisms) == 0:
        return img
    c = prisms.corners  # (M, 4, 2) counter-clockwise
    n = len(c)
    verts = np.concatenate([np.concatenate([c, np.repeat(prisms.z0[:, None, None], 4, 1)], -1),
                            np.concatenate([c, np.repeat(prisms.z1[:, None, None], 4, 1)], -1)], 1)  # (M, 8, 3)
    cam = view.to_camera(verts)
    # outward face normals: sides to the right of each counter-clockwise edge, then the top
    edge = np.roll(c, -1, axis=1) - c
    side_n = np.stack([edge[..., 1], -edge[..., 0], np.zeros((n, 4))], -1)
    side_n /= np.maximum(np.linalg.norm(side_n, axis=-1, keepdims=True), 1e-9)
    normals = np.concatenate([side_n, np.broadcast_to([0.0, 0.0, 1.0], (n, 1, 3))], 1)  # (M, 5, 3)
    centres = verts[:, _FACES].mean(2)  # (M, 5, 3)
    visible = ((view.t - centres) * normals).sum(-1) > 0
    shade = np.where((prisms.kind == LAMP)[:, None], 1.0, 0.55 + 0.45 * np.maximum(normals @ _SUN, 0.0))
    colours = np.clip(prisms.colour[:, None, :] * shade[..., None], 0, 255).astype(np.int64)
    zf = cam[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = (cam[..., :2] / zf[..., None]) * np.array([view.K[0, 0], view.K[1, 1]]) + view.K[:2, 2]
    in_front = (zf > NEAR).all(1)
    # far to near; skip prisms behind the camera or far outside the image sideways
    keep = (zf.max(1) > NEAR) & ~(in_front & ((uv[..., 0].max(1) < 0) | (uv[..., 0].min(1) > W)
                                             | (uv[..., 1].max(1) < 0) | (uv[..., 1].min(1) > H)))
    dist = np.linalg.norm(verts.mean(1) - view.t, axis=1)
    for i in np.argsort(-dist, kind="stable"):
        if not keep[i]:
            continue
        for f in np.flatnonzero(visible[i]):
            face = _FACES[f]
            if in_front[i]:
                poly = uv[i, face]
            else:
                clipped = _clip_near(cam[i, face])
                if len(clipped) < 3:
                    continue
                poly = view.project(clipped)
            cv2.fillConvexPoly(img, np.round(poly * 16).astype(np.int32), tuple(colours[i, f].tolist()),
                               cv2.LINE_AA, 4)
    return img


def render_cameras(profile: SensorProfile, m: maps.RoadMap, rings, origin: np.ndarray, prisms: Prisms,
                   texture_res: float) -> np.ndarray:
    """The stitched L0 | F0 | R0 image (H, W, 3) uint8 RGB at the profile's size."""
    ground, A = ground_texture(m, rings, origin, texture_res)
    return np.concatenate([render_view(v, ground, A, prisms) for v in views(profile)], axis=1)


def camera_feature(image_u8: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 -> TransFuser's (3, H, W) float32 in [0, 1] (no mean / std normalisation)."""
    return np.ascontiguousarray(image_u8.transpose(2, 0, 1)).astype(np.float32) / np.float32(255.0)
