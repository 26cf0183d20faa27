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
    ttc_v1, ttc_v2 = time_to_collision(states, areas, scene, corners)
    assert ttc_v1.item() <= ttc_v2.item()  # v1 checks every step v2 checks, and nine more
    return no_at_fault_collisions(states, areas, scene, corners).item(), ttc_v2.item()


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


def test_a_track_is_stopped_or_moving_as_first_observed_not_at_the_collision():
    """navsim ``PDMScorer._calculate_no_at_fault_collision`` classifies a collision against
    ``PDMObservation.unique_objects``: each track as it first appears (``update_replay``). The
    side-swipe of a car that was stopped at t = 0 is a stopped-track collision, at fault; one that
    was moving at t = 0 and is stopped when it touches the ego is a lateral one, not at fault."""
    def box(t):
        return [1.46 + 8.0 * t, 2.4 - 0.8 * t, 0.0, 4.5, 2.0]

    pulled_away = _scene([(1, lambda t: t > 0.0, box)])
    came_to_rest = _scene([(1, lambda t: t < 0.5, box)])
    assert _score(_drive(8.0, y=-1.75), pulled_away)[0] == 0.0
    assert _score(_drive(8.0, y=-1.75), came_to_rest)[0] == 1.0


def test_ttc_flags_braking_late_behind_a_stopped_car():
    t = torch.arange(T, dtype=torch.float64) * 0.1
    s = torch.zeros(1, T, 11, dtype=torch.float64)
    s[0, :, 0], s[0, :, 1], s[0, :, 3] = 10 * t - 1.25 * t**2, -1.75, 10 - 2.5 * t  # stops at x = 20 at 4 s
    stopped_car = _scene([(1, False, lambda _: [24.35 + 2.25, -1.75, 0.0, 4.5, 2.0])])  # 0.3 m ahead of the front
    assert _score(s, stopped_car) == (1.0, 0.0)
    beside = _scene([(1, False, lambda _: [30.0, 3.5, 0.0, 4.5, 2.0])])  # parked in the next lane
    assert _score(_drive(10.0), beside) == (1.0, 1.0)


def test_v1_ttc_looks_further_than_v2():
    # at 10 m/s the front (4.05 m ahead of the rear axle) projected 0.9 s ahead reaches the
    # stopped car's rear at x = 48 m only after t = 3.1 s: v1 checks those steps, v2 does not
    car = _scene([(1, False, lambda _: [48.0 + 2.25, -1.75, 0.0, 4.5, 2.0])])
    s = _drive(10.0)
    areas = ego_areas(s, car)
    corners, _ = ego_points(s)
    v1, v2 = time_to_collision(s, areas, car, corners)
    assert (v1.item(), v2.item()) == (0.0, 1.0)
    assert no_at_fault_collisions(s, areas, car, corners).item() == 1.0


def test_broad_phase_keeps_every_agent_that_matters():
    from mapworld.metrics.collisions import nearby_agents
    near = _scene([(1, False, lambda _: [25.0, -1.75, 0.0, 4.5, 2.0]), (1, True, lambda t: [90.0, 40.0, 0.0, 4.5, 2.0])])
    cut = nearby_agents(_drive(10.0), near)
    assert cut["agent_boxes"].shape[2] == 1 and cut["agent_boxes"][0, 0, 0, 0].item() == 25.0
    assert _score(_drive(10.0), cut) == _score(_drive(10.0), near) == (0.0, 0.0)
