"""Area sub-scores on real world samples with hand-made plans: DAC, DDC, TLC, multiple lanes."""

import numpy as np
import pytest
import torch

from mapworld.core.scene import SCENE_GRID
from mapworld.data.contract import collate, to_torch
from mapworld.data.world import EmbeddedWorld, WorldConfig
from mapworld.metrics.areas import (
    drivable_area_compliance,
    driving_direction_compliance,
    ego_areas,
    traffic_light_compliance,
)

T = np.arange(41) * 0.1


def _batch(sample):
    return collate([to_torch(sample)])["scene"]


def _states(x, y, heading=None):
    s = torch.zeros(1, len(x), 11, dtype=torch.float64)
    s[0, :, 0], s[0, :, 1] = torch.as_tensor(x), torch.as_tensor(y)
    if heading is not None:
        s[0, :, 2] = torch.as_tensor(heading)
    return s


def _find(scenario, predicate, n=30):
    world = EmbeddedWorld(WorldConfig(scenario_weights={scenario: 1.0}, val_size=n), "tiny")
    for i in range(n):
        s = world.sample("val", i)
        if predicate(s):
            return s
    pytest.fail(f"no {scenario} sample among the first {n} fits this test: the world changed")


def _cell(x, y):
    g = SCENE_GRID
    return int((x - g.x0) / g.res), int((y - g.y0) / g.res)


def _straight_road(s):
    route = s["scene"]["route"][s["scene"]["route_valid"]]
    ahead = route[(route[:, 0] > 0) & (route[:, 0] < 45)]
    return len(ahead) > 30 and np.abs(ahead[:, 1]).max() < 0.3 and np.abs(ahead[:, 2]).max() < 0.02


def _lateral_where(s, raster, value=True, x=20.0):
    ys = np.arange(-12, 12, 0.25)
    hits = [y for y in ys if s["scene"][raster][_cell(x, y)] == value]
    return hits


def test_logged_plan_complies_and_leaving_the_road_does_not():
    s = _find("cruise", _straight_road)
    scene = _batch(s)
    fut = torch.as_tensor(s["scene"]["expert_future"][:41], dtype=torch.float64)
    logged = _states(fut[:, 0], fut[:, 1], fut[:, 2])
    areas = ego_areas(logged, scene)
    assert drivable_area_compliance(areas).item() == 1.0 and driving_direction_compliance(areas).item() == 1.0
    assert traffic_light_compliance(areas).item() == 1.0
    off = _states(fut[:, 0], fut[:, 1] - torch.linspace(0, 25, 41), fut[:, 2])  # drifts 25 m to the right
    assert drivable_area_compliance(ego_areas(off, scene)).item() == 0.0


def test_oncoming_is_everything_outside_the_route_roadblocks_lanes():
    """navsim ``pdm_scorer._calculate_ego_area``: oncoming = the centre in no lane or lane connector of
    the route's roadblocks, so the shoulder and the lane beside the route's, if it belongs to another
    road, count; every lane of the route's own road does not."""
    s = _find("cruise", lambda s: _straight_road(s) and len(_lateral_where(s, "drivable")) > 40)
    on_route_lane = _lateral_where(s, "oncoming", value=False)
    assert on_route_lane and min(abs(y) for y in on_route_lane) < 0.5  # the ego's lane is on the route
    drivable = set(_lateral_where(s, "drivable"))
    assert set(on_route_lane) <= drivable  # route lanes are drivable ...
    assert _lateral_where(s, "oncoming")  # ... and the rest of the corridor counts as oncoming
    assert not set(_lateral_where(s, "drivable", value=False)) - set(_lateral_where(s, "oncoming"))  # off road too


def _oncoming_lane(s):
    """Lateral positions at x = 20 m on drivable cells left of the ego that count as oncoming (the opposite road)."""
    drivable = set(_lateral_where(s, "drivable"))
    return [y for y in _lateral_where(s, "oncoming") if y > 0 and y in drivable]


def test_driving_in_the_oncoming_lane_breaks_ddc():
    s = _find("cruise", lambda s: _straight_road(s) and len(_oncoming_lane(s)) > 4)
    scene = _batch(s)
    y = float(np.median(_oncoming_lane(s)))
    areas = ego_areas(_states(10 * T, np.full(41, y)), scene)
    assert areas.oncoming[0, 5:30].all()
    assert driving_direction_compliance(areas).item() == 0.0  # 10 m of oncoming progress within 1 s
    slow = ego_areas(_states(1.5 * T, np.full(41, y)), scene)
    assert driving_direction_compliance(slow).item() == 1.0  # 1.5 m in any second: compliant
    mid = ego_areas(_states(4.0 * T, np.full(41, y)), scene)
    assert driving_direction_compliance(mid).item() == 0.5  # 4 m a second


def test_straddling_two_lanes_is_multiple_lanes():
    def two_lanes(s):
        ids = [s["scene"]["lane_id"][_cell(20.0, y)] for y in np.arange(-6, 2, 0.25)]
        return _straight_road(s) and len({i for i in ids if i}) >= 2

    s = _find("lane_change", two_lanes)
    scene = _batch(s)
    ys = np.arange(-6, 2, 0.25)
    ids = np.array([s["scene"]["lane_id"][_cell(20.0, y)] for y in ys])
    boundary = ys[np.flatnonzero((ids[1:] != ids[:-1]) & (ids[1:] > 0) & (ids[:-1] > 0))[0] + 1]
    areas = ego_areas(_states(20 + 0 * T, np.full(41, boundary - 0.1)), scene)
    assert areas.multiple_lanes.all()
    own = ego_areas(_states(20 + 0 * T, np.zeros(41)), scene)
    assert not own.multiple_lanes.any()


def test_crossing_a_red_light_breaks_tlc():
    def waiting_at_red(s):
        sc = s["scene"]
        lit = np.unique(sc["light_id"][sc["light_id"] > 0])
        return len(lit) == 1 and sc["light_red"][lit[0] - 1, :41].all()

    s = _find("red_light", waiting_at_red, n=40)
    scene = _batch(s)
    fut = torch.as_tensor(s["scene"]["expert_future"][:41], dtype=torch.float64)
    assert traffic_light_compliance(ego_areas(_states(fut[:, 0], fut[:, 1], fut[:, 2]), scene)).item() == 1.0
    route = s["scene"]["route"][s["scene"]["route_valid"]]
    along = np.clip(8.0 * T, 0, None)  # drive on at 8 m/s along the route
    cum = np.concatenate([[0], np.cumsum(np.hypot(*np.diff(route[:, :2], axis=0).T))])
    start = np.interp(0.0, route[:, 0], cum)
    x = np.interp(start + along, cum, route[:, 0])
    y = np.interp(start + along, cum, route[:, 1])
    h = np.interp(start + along, cum, route[:, 2])
    assert traffic_light_compliance(ego_areas(_states(x, y, h), scene)).item() == 0.0


def test_the_drivable_edge_is_exact_to_the_millimetre_as_navsims_polygon_test():
    """navsim's DAC tests each corner against the polygons (``pdm_scorer._calculate_ego_area``); a corner
    5 mm outside an edge is off-road, 5 mm inside is not, however the edge meets the 0.25 m cells."""
    import shapely

    from mapworld.core import raster
    from mapworld.metrics.areas import lookup, lookup_bilinear

    g, angle = SCENE_GRID, 0.3
    c, s = np.cos(angle), np.sin(angle)
    road = shapely.Polygon([(-30, -1.8), (120, -1.8), (120, 1.8), (-30, 1.8)])
    road = shapely.affinity.rotate(road, angle, origin=(0, 0), use_radians=True)
    origin = np.array([3.0, -2.0, 0.0])  # the grid's frame, the area in the world frame
    coarse = np.zeros((g.height, g.width), np.uint8)
    raster.fill(coarse, [g.pixels(np.asarray(road.exterior.coords)[:, :2] - origin[:2])], 1)
    sd = torch.as_tensor(raster.signed_distance(coarse, g, origin, raster.boundary_index(road)))[None]
    u = np.linspace(0, 60, 400)[:, None]
    left = np.hstack([u * c - 1.8 * s, u * s + 1.8 * c]) - origin[:2]  # the road's y = +1.8 edge, rotated
    normal = np.array([-s, c])  # out of the road there

    def sd_at(points):
        return lookup_bilinear(sd, torch.as_tensor(points)[None], -1.0)[0]

    assert (sd_at(left + 0.005 * normal) <= 0).all() and (sd_at(left - 0.005 * normal) > 0).all()
    right = left - 3.6 * normal  # the y = -1.8 edge
    assert (sd_at(right - 0.005 * normal) <= 0).all() and (sd_at(right + 0.005 * normal) > 0).all()
    assert torch.allclose(sd_at(left - 0.1 * normal), torch.full((400,), 0.1, dtype=torch.float64), atol=1e-3)
    # the cell raster alone cannot tell them apart: the cells under the points are on both sides
    cells = lookup(torch.as_tensor(coarse, dtype=torch.bool)[None], torch.as_tensor(left + 0.005 * normal)[None])
    assert cells.any()
