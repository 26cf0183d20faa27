"""Rasters in the ego frame with OpenCV: NAVSIM's BEV semantic map and the scoring-context layers.

Layout (NAVSIM TransFuser, ``bev_semantic_map``): row index grows with x (forward), column index
with y (left), cell (i, j) covers x in [x0 + i r, x0 + (i + 1) r) and y in [y0 + j r, y0 + (j + 1) r).

One painting convention per grid, the one its consumer reads:

* ``Grid(truncate=True)``, the BEV targets: NAVSIM's own (``transfuser_features._coords_to_pixel``
  and its masks): index coordinates ``(x - x0) / r`` truncated to integers (``astype(np.int32)``),
  polygons and lines painted by OpenCV in NAVSIM's orientation (rows = y, then transposed), so our
  targets equal navsim's ``TransfuserTargetBuilder`` pixel for pixel;
* ``Grid()``, the scoring rasters (and the camera textures): vertices placed relative to the cell
  centres (index coordinate - 0.5, quarter pixels), so a cell is set where its centre is covered, up
  to OpenCV's outline pixels (half a cell). A floor lookup of a point then errs only within
  0.125 + 0.177 m (half a cell plus half its diagonal) of an edge; NAVSIM tests the polygons exactly,
  so the areas it tests per point (DAC, DDC) also carry :func:`signed_distance` rasters, exact there.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import shapely

from .geometry import box_corners, to_local

# Our rasters and renders are small, so OpenCV's thread pool only adds contention with data-loader
# workers; and a pool started before a fork deadlocks cv2.setNumThreads in the child. One thread.
cv2.setNumThreads(1)

BEV_CLASSES = ("background", "road", "walkways", "centerline", "static_objects", "vehicles", "pedestrians")
_SHIFT = 2  # sub-pixel bits for cv2 drawing


@dataclass(frozen=True)
class Grid:
    x0: float
    y0: float
    height: int
    width: int
    res: float
    truncate: bool = False  # NAVSIM's TransFuser convention (module docstring)

    def canvas(self, dtype=np.uint8) -> np.ndarray:
        """An empty canvas for :meth:`pixels` points; :meth:`raster` turns it into the (H, W) raster."""
        return np.zeros((self.width, self.height) if self.truncate else (self.height, self.width), dtype)

    def raster(self, canvas: np.ndarray) -> np.ndarray:
        """The (H, W) raster of a canvas painted with :meth:`pixels` points."""
        return np.ascontiguousarray(canvas.T) if self.truncate else canvas

    def canvas_of(self, raster: np.ndarray) -> np.ndarray:
        """A copy of an (H, W) raster to paint more on (the inverse of :meth:`raster`)."""
        return np.ascontiguousarray(raster.T) if self.truncate else raster.copy()

    def pixels(self, local_xy: np.ndarray) -> np.ndarray:
        """cv2 points with _SHIFT fractional bits on this grid's :meth:`canvas` for ego-frame points (..., 2)."""
        row = (local_xy[..., 0] - self.x0) / self.res
        col = (local_xy[..., 1] - self.y0) / self.res
        if self.truncate:  # NAVSIM paints (x index, y index) into a (W, H) mask, then transposes
            pts = np.stack([np.trunc(row), np.trunc(col)], axis=-1)
        else:
            pts = np.stack([col, row], axis=-1) - 0.5
        return np.clip(np.round(pts * (1 << _SHIFT)), -(2**28), 2**28).astype(np.int32)


def bev_grid(profile) -> Grid:
    """The BEV semantic target's grid of a sensor profile (forward half, ego at row 0, column W / 2)."""
    x0, _, y0, _ = profile.bev_extent
    return Grid(x0=x0, y0=y0, height=profile.bev_height, width=profile.bev_width, res=profile.bev_resolution,
                truncate=True)


def polygon_rings(polys) -> list[np.ndarray]:
    """Exterior rings (N, 2) of polygons / multipolygons."""
    out = []
    for p in polys:
        for part in getattr(p, "geoms", [p]):
            if not part.is_empty:
                out.append(shapely.get_coordinates(part.exterior))
    return out


class RingSet:
    """Named groups of rings / polylines of one map in one array, so one transform serves all."""

    def __init__(self, layers: dict[str, list[np.ndarray]]):
        parts, self.slices = [], {}
        n = 0
        for name, rings in layers.items():
            self.slices[name] = []
            for r in rings:
                parts.append(r)
                self.slices[name].append((n, n + len(r)))
                n += len(r)
        self.points = np.concatenate(parts) if parts else np.zeros((0, 2))

    def pixels(self, grid: Grid, origin: np.ndarray) -> np.ndarray:
        return grid.pixels(to_local(self.points, origin))

    def select(self, pixels: np.ndarray, name: str, which=None) -> list[np.ndarray]:
        sl = self.slices[name]
        return [pixels[a:b] for a, b in (sl if which is None else (sl[i] for i in which))]


def fill(canvas: np.ndarray, polys: list[np.ndarray], value) -> None:
    """Fill polygons given in cv2 pixel coordinates (from :meth:`Grid.pixels`)."""
    if polys:
        cv2.fillPoly(canvas, polys, value, lineType=cv2.LINE_8, shift=_SHIFT)


def fill_each(canvas: np.ndarray, polys: list[np.ndarray], value) -> None:
    """Fill polygons one by one. One ``cv2.fillPoly`` call over several contours leaves their overlaps
    unfilled (its scanline fill is even-odd), so overlapping map objects are painted separately, as
    NAVSIM paints each map object."""
    for poly in polys:
        cv2.fillPoly(canvas, [poly], value, lineType=cv2.LINE_8, shift=_SHIFT)


def nuplan_box_corners(boxes: np.ndarray) -> np.ndarray:
    """Corners (N, 4, 2) FL, RL, RR, FR of boxes (N, 5) = x, y, heading, length, width computed as nuPlan's
    ``OrientedBox.all_corners`` does (``translate_longitudinally_and_laterally``: the lateral offset along
    heading + pi / 2), to the last bit: NAVSIM truncates them to pixels."""
    x, y, h = boxes[:, 0:1], boxes[:, 1:2], boxes[:, 2:3]
    lon = np.array([1.0, -1.0, -1.0, 1.0]) * boxes[:, 3:4] / 2
    lat = np.array([1.0, 1.0, -1.0, -1.0]) * boxes[:, 4:5] / 2
    half_pi = np.pi / 2.0
    return np.stack([x + (lat * np.cos(h + half_pi) + lon * np.cos(h)),
                     y + (lat * np.sin(h + half_pi) + lon * np.sin(h))], -1)


def fill_boxes(canvas: np.ndarray, grid: Grid, boxes_local: np.ndarray, value) -> None:
    """Boxes (N, 5) = x, y, heading, length, width already in the ego frame (corners as nuPlan's on
    NAVSIM's grids)."""
    if len(boxes_local) == 0:
        return
    if grid.truncate:
        c = nuplan_box_corners(np.asarray(boxes_local, np.float64))
    else:
        c = box_corners(boxes_local[:, 0], boxes_local[:, 1], boxes_local[:, 2], boxes_local[:, 3], boxes_local[:, 4])
    fill_each(canvas, list(grid.pixels(c)), value)  # overlapping boxes must not cancel (even-odd)


def polylines(canvas: np.ndarray, lines: list[np.ndarray], value, thickness: int) -> None:
    if lines:
        cv2.polylines(canvas, lines, False, value, thickness=thickness, lineType=cv2.LINE_8, shift=_SHIFT)


SD_CLIP = 0.5  # m: signed distances are exact up to this far from an edge (two cells), clipped beyond


def boundary_index(area) -> tuple[np.ndarray, object]:
    """What :func:`signed_distance` needs of a shapely area (global frame): its boundary's segments (N, 2, 2),
    cut to at most 2 m, and the prepared area; build it once per map object and reuse it."""
    area = shapely.make_valid(area) if not area.is_valid else area
    rings = [np.asarray(ring.coords)[:, :2] for poly in getattr(area, "geoms", [area]) if poly.geom_type == "Polygon"
             for ring in (poly.exterior, *poly.interiors)]
    pieces = []
    for ring in rings:
        start, end = ring[:-1], ring[1:]
        n = np.maximum(np.ceil(np.hypot(*(end - start).T) / 2.0), 1).astype(int)
        seg = np.repeat(np.arange(len(start)), n)
        k = np.arange(len(seg)) - np.repeat(np.cumsum(n) - n, n)
        f0, f1 = (k / n[seg])[:, None], ((k + 1) / n[seg])[:, None]
        d = end[seg] - start[seg]
        pieces.append(np.stack([start[seg] + f0 * d, start[seg] + f1 * d], 1))
    shapely.prepare(area)
    return (np.concatenate(pieces) if pieces else np.zeros((0, 2, 2))), area


def signed_distance(coarse: np.ndarray, grid: Grid, origin: np.ndarray, index: tuple, clip: float = SD_CLIP
                    ) -> np.ndarray:
    """float16 (H, W) signed distance (m) from each cell centre of ``grid`` (frame of ``origin``) to the
    boundary of an area, positive inside, clipped to +-``clip``.

    Cells within ``clip`` of a boundary segment get the exact distance and the exact side
    (``shapely.contains_xy``); the others +-``clip`` from ``coarse``, the area painted by :func:`fill`
    (right farther than a cell from an edge). Interpolated bilinearly (``metrics.areas.lookup_bilinear``)
    the sign is exact on straight edges, where NAVSIM's polygon tests and a 0.25 m raster disagree."""
    segments, area = index
    out = np.array([-clip, clip], np.float16)[(coarse != 0).view(np.uint8)]  # a lookup: float16 casts are slow
    if not len(segments):
        return out
    c, s = np.cos(origin[2]), np.sin(origin[2])
    rel = segments - origin[:2]
    local = np.stack([c * rel[..., 0] + s * rel[..., 1], -s * rel[..., 0] + c * rel[..., 1]], -1)
    idx = np.stack([(local[..., 0] - grid.x0) / grid.res - 0.5, (local[..., 1] - grid.y0) / grid.res - 0.5], -1)
    reach = clip / grid.res
    lo = np.floor(idx.min(1) - reach).astype(int)
    hi = np.ceil(idx.max(1) + reach).astype(int)
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, [grid.height - 1, grid.width - 1])
    keep = (hi >= lo).all(1)
    idx, lo, hi = idx[keep], lo[keep], hi[keep]
    if not len(idx):
        return out
    nr, nc = hi[:, 0] - lo[:, 0] + 1, hi[:, 1] - lo[:, 1] + 1
    seg = np.repeat(np.arange(len(idx)), nr * nc)
    k = np.arange(len(seg)) - np.repeat(np.cumsum(nr * nc) - nr * nc, nr * nc)
    rows, cols = lo[seg, 0] + k // nc[seg], lo[seg, 1] + k % nc[seg]
    a, d = idx[:, 0][seg], (idx[:, 1] - idx[:, 0])[seg]
    p = np.stack([rows, cols], -1) - a
    t = np.clip((p[:, 0] * d[:, 0] + p[:, 1] * d[:, 1]) / np.maximum(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1], 1e-12),
                0.0, 1.0)
    dist = np.hypot(*(p - t[:, None] * d).T) * grid.res
    near = dist < clip
    flat = rows[near] * grid.width + cols[near]
    best = np.full(grid.height * grid.width, np.inf)
    np.minimum.at(best, flat, dist[near])
    cells = np.flatnonzero(np.isfinite(best))
    r, q = cells // grid.width, cells % grid.width
    x, y = grid.x0 + (r + 0.5) * grid.res, grid.y0 + (q + 0.5) * grid.res
    inside = shapely.contains_xy(area, origin[0] + c * x - s * y, origin[1] + s * x + c * y)
    out[r, q] = np.where(inside, 1.0, -1.0) * best[cells]
    return out


MAX_CONNECTOR_BITS = 63  # int64 bit planes, the sign bit unused


def nearest_first(polys, origin: np.ndarray) -> list[int]:
    """Indices of shapely ``polys`` (global frame) by distance to ``origin``'s position, nearest first
    (ties by index), at most :data:`MAX_CONNECTOR_BITS`."""
    if not len(polys):
        return []
    distance = shapely.distance(np.asarray(polys, dtype=object), shapely.Point(float(origin[0]), float(origin[1])))
    return list(np.argsort(distance, kind="stable")[:MAX_CONNECTOR_BITS])


def bit_planes(shape: tuple[int, int], polys: list[np.ndarray]) -> np.ndarray:
    """int64 raster with bit j set on the cells :func:`fill` paints for polygon j (cv2 pixel points from
    :meth:`Grid.pixels`, at most :data:`MAX_CONNECTOR_BITS`): membership of overlapping polygons, which one
    id per cell cannot hold."""
    out = np.zeros(shape, np.int64)
    mask = np.zeros(shape, np.uint8)
    for j, poly in enumerate(polys[:MAX_CONNECTOR_BITS]):
        mask[:] = 0
        cv2.fillPoly(mask, [poly], 1, lineType=cv2.LINE_8, shift=_SHIFT)
        out[mask.view(bool)] |= np.int64(1) << j
    return out
