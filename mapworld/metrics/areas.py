"""Where the ego is, step by step, read from the scene rasters; and the area-based PDM sub-scores.

Per simulated state the ego's four corners and centre (mapworld's ego box on the rear-axle
pose) are looked up in the ``scene`` rasters (0.25 m cells; outside the raster counts as
off-road). Following NAVSIM's ``pdm_scorer`` (reference notes, section 3.2):

* non-drivable: a corner outside the drivable polygons, read from the signed distance to their edge
  (``scene.drivable_sd``, bilinear), exact on straight edges;
* multiple lanes: the corners touch two or more lanes or lane connectors and no one of them holds all
  four (``scene.lane_id``, one lane per cell, and ``scene.connector_bits``, overlapping connectors);
* oncoming: the centre is in no lane or connector of the route's roadblocks (``scene.route_area_sd``);
* red light: the footprint's outline (points at most a cell apart) or its centre is on a cell of
  a route connector whose light is red at that step (NAVSIM intersects the footprint polygon).

DAC = 0 if non-drivable at any step, else 1. TLC (v2) = 0 if on a red light at any step.
DDC: the centre's per-step displacement while oncoming (v2: not counted inside junctions),
summed over the current and the 10 previous steps (NAVSIM's ``progress[t - 10 : t + 1]``);
its maximum m over t gives 1 if m < 2 m, 0.5 if m < 6 m, else 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..core.ego import EGO_CENTER_SHIFT, EGO_LENGTH, EGO_WIDTH
from ..core.geometry import box_corners
from ..core.scene import SCENE_GRID
from .simulation import HEADING, X, Y

RASTER_KEYS = ("drivable", "drivable_sd", "lane_id", "connector_bits", "intersection", "oncoming", "route_area_sd",
               "light_id")  # shared by expanded rows
PROBE_SPACING = 0.25  # m, the scene rasters' cell
DDC_WINDOW = 10  # steps (1 s at 10 Hz)
DDC_COMPLIANT, DDC_TOLERATED = 2.0, 6.0  # m


@dataclass
class EgoAreas:
    """(B, T) boolean masks of where the ego is at each simulated step."""

    non_drivable: torch.Tensor
    multiple_lanes: torch.Tensor
    oncoming: torch.Tensor
    in_intersection: torch.Tensor
    on_red_light: torch.Tensor
    centre: torch.Tensor  # (B, T, 2)


def ego_points(states: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Corners (B, T, 4, 2) and centre (B, T, 2) of the ego box for states (B, T, >=3) at the rear axle."""
    x, y, h = states[..., X], states[..., Y], states[..., HEADING]
    corners = box_corners(x, y, h, torch.full_like(x, EGO_LENGTH), torch.full_like(x, EGO_WIDTH), EGO_CENTER_SHIFT)
    centre = torch.stack([x + EGO_CENTER_SHIFT * torch.cos(h), y + EGO_CENTER_SHIFT * torch.sin(h)], -1)
    return corners, centre


def footprint_probe(corners: torch.Tensor, centre: torch.Tensor, spacing: float = PROBE_SPACING) -> torch.Tensor:
    """Points (B, T, K, 2) on the footprint's outline, at most ``spacing`` apart, and its centre.

    navsim's TLC intersects the footprint polygon with the red connectors (``pdm_scorer.
    _calculate_traffic_light_compliance``): a connector meets the footprint where it crosses the
    outline or holds the footprint, so on a raster of ``spacing`` cells the outline and the centre
    find every such connector."""
    nxt = torch.roll(corners, -1, dims=-2)
    n = [math.ceil(length / spacing) for length in (EGO_LENGTH, EGO_WIDTH, EGO_LENGTH, EGO_WIDTH)]  # FL-RL first
    points = [corners[..., i:i + 1, :] + torch.linspace(0, 1, k + 1, dtype=corners.dtype)[:-1, None]
              * (nxt - corners)[..., i:i + 1, :] for i, k in enumerate(n)]
    return torch.cat([*points, centre[..., None, :]], dim=-2)


def _raster_base(raster: torch.Tensor, points: torch.Tensor, raster_of_row: torch.Tensor | None, who: str
                 ) -> torch.Tensor:
    """Offset (B, 1, ...) of each row's raster in ``raster.reshape(-1)``, broadcastable over ``points[..., 0]``:
    rows share rasters as ``repeat_interleave`` lays them out, or as ``raster_of_row`` (B,) names them."""
    b, scenes = points.shape[0], raster.shape[0]
    if raster_of_row is None:
        if b % scenes:
            raise ValueError(f"{who}: {b} rows of points for {scenes} rasters")
        raster_of_row = torch.arange(b, device=points.device) // (b // scenes)
    return raster_of_row.reshape(b, *[1] * (points.ndim - 2)) * (raster.shape[1] * raster.shape[2])


def lookup(raster: torch.Tensor, points: torch.Tensor, outside=0, raster_of_row: torch.Tensor | None = None
           ) -> torch.Tensor:
    """Values of per-scene rasters (S, H, W) at ego-frame points (B, ..., 2); ``outside`` off the grid.

    ``B`` may be a multiple n of ``S``: rows then share rasters as ``repeat_interleave(n)``
    would lay them out (see :func:`mapworld.metrics.pdms.expand`), without copying them;
    ``raster_of_row`` (B,) names each row's raster instead.
    """
    g = SCENE_GRID
    row = torch.floor((points[..., 0] - g.x0) / g.res).long()
    col = torch.floor((points[..., 1] - g.y0) / g.res).long()
    inside = (row >= 0) & (row < g.height) & (col >= 0) & (col < g.width)
    cell = row.clamp(0, g.height - 1) * g.width + col.clamp(0, g.width - 1)
    idx = (_raster_base(raster, points, raster_of_row, "lookup") + cell).reshape(-1)
    values = raster.reshape(-1)[idx].reshape(points.shape[:-1])
    return torch.where(inside, values, torch.as_tensor(outside, dtype=values.dtype, device=values.device))


def lookup_bilinear(raster: torch.Tensor, points: torch.Tensor, outside: float) -> torch.Tensor:
    """Per-scene rasters (S, H, W) of values at cell centres, interpolated bilinearly at ego-frame points
    (B, ..., 2) (float64); ``outside`` beyond the grid's cell centres. Rows as in :func:`lookup`."""
    g = SCENE_GRID
    u = (points[..., 0] - g.x0) / g.res - 0.5
    v = (points[..., 1] - g.y0) / g.res - 0.5
    r0, c0 = torch.floor(u), torch.floor(v)
    fr, fc = u - r0, v - c0
    r0, c0 = r0.long(), c0.long()
    inside = (r0 >= 0) & (r0 < g.height - 1) & (c0 >= 0) & (c0 < g.width - 1)
    cell = (_raster_base(raster, points, None, "lookup_bilinear") + r0.clamp(0, g.height - 2) * g.width
            + c0.clamp(0, g.width - 2))
    step = torch.tensor([0, 1, g.width, g.width + 1], device=points.device)
    corners = raster.reshape(-1)[(cell[..., None] + step).reshape(-1)].reshape(*cell.shape, 4).to(points.dtype)
    value = ((1 - fr) * ((1 - fc) * corners[..., 0] + fc * corners[..., 1])
             + fr * ((1 - fc) * corners[..., 2] + fc * corners[..., 3]))
    return torch.where(inside, value, torch.full_like(value, outside))


def ego_areas(states: torch.Tensor, scene: dict) -> EgoAreas:
    """Masks for simulated states (B, T, 11) (T <= 51, step k at k * 0.1 s) of a batch's ``scene``."""
    corners, centre = ego_points(states)
    drivable = lookup_bilinear(scene["drivable_sd"], corners, outside=-1.0) > 0  # inside a polygon, as NAVSIM
    lanes = lookup(scene["lane_id"], corners, outside=0).long()  # (B, T, 4)
    distinct = torch.zeros(lanes.shape[:-1], dtype=torch.long, device=lanes.device)
    for i in range(4):  # number of distinct non-zero ids among the four corners
        new = lanes[..., i] != 0
        for j in range(i):
            new &= lanes[..., i] != lanes[..., j]
        distinct += new.long()
    # NAVSIM also counts the lane connectors, which overlap: their bits per corner
    bits = lookup(scene["connector_bits"], corners, outside=0)
    touched = bits[..., 0] | bits[..., 1] | bits[..., 2] | bits[..., 3]
    held = bits[..., 0] & bits[..., 1] & bits[..., 2] & bits[..., 3]
    one_lane_holds_all = (lanes[..., 0] != 0) & (lanes == lanes[..., :1]).all(-1)
    two_or_more = (distinct >= 2) | ((distinct == 1) & (touched != 0)) | ((touched & (touched - 1)) != 0)
    t = states.shape[1]
    red_table = scene["light_red"][:, :, :t]  # (B, L, T)
    on_red = torch.zeros(states.shape[:2], dtype=torch.bool, device=states.device)
    rows = torch.nonzero(red_table.flatten(1).any(-1))[:, 0]  # only where a light is red at all (the probe's cost)
    if len(rows):
        probe = footprint_probe(corners[rows], centre[rows])
        per_raster = states.shape[0] // scene["light_id"].shape[0]
        light = lookup(scene["light_id"], probe, outside=0, raster_of_row=rows // per_raster).long()  # (R, T, K)
        red_at = torch.gather(red_table[rows].transpose(1, 2), 2, (light - 1).clamp(min=0))  # (R, T, K)
        on_red[rows] = ((light > 0) & red_at).any(-1)
    return EgoAreas(
        non_drivable=~drivable.all(-1),
        multiple_lanes=two_or_more & ~one_lane_holds_all & (held == 0),
        oncoming=lookup_bilinear(scene["route_area_sd"], centre, outside=-1.0) <= 0,
        in_intersection=lookup(scene["intersection"], centre, outside=False),
        on_red_light=on_red,
        centre=centre,
    )


def drivable_area_compliance(areas: EgoAreas) -> torch.Tensor:
    """DAC (B,): 0 if any corner leaves the drivable area at any step."""
    return (~areas.non_drivable.any(-1)).to(areas.centre.dtype)


def traffic_light_compliance(areas: EgoAreas) -> torch.Tensor:
    """TLC (B,), v2: 0 if the ego box meets a red on-route connector at any step."""
    return (~areas.on_red_light.any(-1)).to(areas.centre.dtype)


def driving_direction_compliance(areas: EgoAreas, version: int = 2) -> torch.Tensor:
    """DDC (B,) from the oncoming progress over a 1 s sliding window (v1 stores it with weight 0)."""
    step = torch.linalg.vector_norm(torch.diff(areas.centre, dim=1), dim=-1)  # (B, T - 1)
    counted = areas.oncoming[:, 1:]
    if version >= 2:
        counted = counted & ~areas.in_intersection[:, 1:]
    progress = torch.cat([torch.zeros_like(step[:, :1]), step * counted], dim=1)  # (B, T)
    csum = torch.cumsum(progress, dim=1)
    # NAVSIM sums progress[t - 10 : t + 1], i.e. the last 11 per-step displacements
    span = DDC_WINDOW + 1
    window = csum - torch.cat([torch.zeros_like(csum[:, :span]), csum[:, :-span]], dim=1)[:, : csum.shape[1]]
    worst = window.max(dim=1).values
    one = torch.ones_like(worst)
    return torch.where(worst < DDC_COMPLIANT, one, torch.where(worst < DDC_TOLERATED, 0.5 * one, 0 * one))
