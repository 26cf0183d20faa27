"""Map geometry: drivable shoulders, junction corners and stop lines, no parking on bends."""

import numpy as np
import shapely

from mapworld.core.geometry import curvature, headings
from mapworld.data.world import WorldStats, maps
from mapworld.data.world.scenarios import parked_cars


def test_shoulder_beyond_the_outer_lane_is_drivable_but_in_no_lane():
    stats = WorldStats(parked_probability=0.0)
    m = maps.straight_or_curve(np.random.default_rng(0), stats, 2, 1, curved=False)
    outer = next(ln for ln in m.lanes if ln.road == m.lanes[0].road and ln.right is None)
    edge = outer.centerline[75] + np.array([0.0, -outer.width / 2])  # the road runs along +x
    lanes = shapely.union_all(m.lane_polygons)
    inside = edge + np.array([0.0, -(stats.shoulder_width[0] - 0.05)])
    beyond = edge + np.array([0.0, -(stats.shoulder_width[1] + 0.05)])
    assert shapely.contains_xy(m.drivable, *inside) and not shapely.contains_xy(lanes, *inside)
    assert not shapely.contains_xy(m.drivable, *beyond)
    walk = shapely.union_all(m.walkways)
    assert not walk.intersects(shapely.union_all(m.road_strips + m.shoulders).buffer(-0.01))


def test_junction_stop_lines_sit_behind_the_crosswalks_and_right_turns_are_wide():
    stats = WorldStats()
    for seed in range(5):
        m = maps.intersection(np.random.default_rng(seed), stats, 2, 2, (0, 1, 2, 3), signalised=True)
        hull = m.intersections[0]
        for cw in m.crosswalks:
            # every crosswalk lies between the junction's curb returns and a stop line (lane ends)
            assert hull.contains(cw.polygon.centroid)
        for ln in m.lanes:
            if not ln.is_connector:
                continue
            parent = m.lanes[m.parents[ln.id]]
            stop = shapely.Point(parent.centerline[-1])
            assert min(cw.polygon.distance(stop) for cw in m.crosswalks) > 0.9  # the stop line is 1 m behind it
            if ln.turn == "right":
                kappa = np.abs(curvature(ln.centerline))
                # about concentric with the curb return: corner radius + shoulder + half a lane
                assert 1.0 / kappa.max() > 7.0, f"right turn radius {1 / kappa.max():.1f} m"


def test_no_parked_cars_on_a_bend():
    stats = WorldStats(parked_probability=1.0)
    for seed in range(4):
        m = maps.straight_or_curve(np.random.default_rng(seed), stats, 1, 1, curved=True)
        cars = np.array(parked_cars(np.random.default_rng(seed), m, np.zeros(2))).reshape(-1, 6)
        assert len(cars) > 0
        for line in m.parking_lines:
            bent = line[np.abs(curvature(line)) > 1.0 / 400.0]
            for x, y in cars[:, :2]:
                if np.hypot(*(line - (x, y)).T).min() < 0.5:  # a car of this parking lane
                    assert np.hypot(*(bent - (x, y)).T).min() >= 14.0
        assert np.ptp(np.unwrap(headings(m.lanes[0].centerline))) > 0.5  # it is a curve
