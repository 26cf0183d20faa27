"""NC and TTC on hand-built scenes with known answers."""

import torch
from helpers import drive as _drive
from helpers import hand_scene as _scene

from mapworld.metrics.areas import ego_areas, ego_points
from mapworld.metrics.collisions import no_at_fault_collisions, time_to_collision

T = 41


def _score(states, scene):
    areas = ego_areas(states, scene)
    corners, _ = ego_points(states)
    return no_at_fault_collisions(states, areas, scene, corners).item(), time_to_collision(
        states, areas, scene, corners).item()


def test_empty_road_scores_one():
    assert _score(_drive(10.0), _scene([])) == (1.0, 1.0)


def test_ramming_a_stopped_vehicle_ahead():
    scene = _scene([(1, False, lambda t: [25.0, -1.75, 0.0, 4.5, 2.0])])
    assert _score(_drive(10.0), scene) == (0.0, 0.0)


def test_hitting_a_static_object_scores_half():
    scene = _scene([(4, False, lambda t: [25.0, -1.75, 0.0, 0.5, 0.5])])
    nc, ttc = _score(_drive(10.0), scene)
    assert nc == 0.5 and ttc == 0.0


def test_rear_end_by_a_faster_car_is_not_at_fault():
    scene = _scene([(1, True, lambda t: [-12.0 + 12.0 * t, -1.75, 0.0, 4.5, 2.0])])  # 12 m/s from behind
    nc, ttc = _score(_drive(2.0), scene)
    assert nc == 1.0 and ttc == 1.0


def test_side_swipe_depends_on_lane_keeping():
    # a car driving alongside the ego (same speed, centres level) drifts into its left side
    def box(t):
        return [1.46 + 8.0 * t, 2.4 - 0.8 * t, 0.0, 4.5, 2.0]

    in_lane = _scene([(1, True, box)])
    straddling = _scene([(1, True, box)], lanes_split=True)
    assert _score(_drive(8.0, y=-1.75), in_lane)[0] == 1.0
    assert _score(_drive(8.0, y=-0.2), straddling)[0] == 0.0


def test_ttc_flags_braking_late_behind_a_stopped_car():
    t = torch.arange(T, dtype=torch.float64) * 0.1
    s = torch.zeros(1, T, 11, dtype=torch.float64)
    s[0, :, 0], s[0, :, 1], s[0, :, 3] = 10 * t - 1.25 * t**2, -1.75, 10 - 2.5 * t  # stops at x = 20 at 4 s
    stopped_car = _scene([(1, False, lambda _: [24.35 + 2.25, -1.75, 0.0, 4.5, 2.0])])  # 0.3 m ahead of the front
    assert _score(s, stopped_car) == (1.0, 0.0)
    beside = _scene([(1, False, lambda _: [30.0, 3.5, 0.0, 4.5, 2.0])])  # parked in the next lane
    assert _score(_drive(10.0), beside) == (1.0, 1.0)
