"""Simulator behaviours and the validity checks, on small hand-built scenes."""

import numpy as np
import pytest
import shapely

from mapworld.core.ego import COMMANDS, EGO_FRONT, driving_command
from mapworld.data.world import WorldStats, checks, maps
from mapworld.data.world.scenarios import draw_driver, ego_vehicle
from mapworld.data.world.traffic import K_NOW, Frozen, Scene, Simulator, build_path, light_states
from mapworld.metrics.comfort import MAX_ABS_YAW_RATE, poses_are_comfortable


def _road(lanes=1):
    return maps.straight_or_curve(np.random.default_rng(0), WorldStats(), lanes, 1, curved=False)


def _ego(m, lane, s0, v0, v_desired=12.0):
    driver, _ = draw_driver(np.random.default_rng(1), WorldStats(), v_desired, ego=True, alpha=0.5)
    return ego_vehicle(build_path(m, [[lane]], []), s0, v0, driver)


def test_ego_stops_behind_an_obstacle_without_touching_it():
    m = _road()
    ego = _ego(m, 0, 100.0, 10.0)
    scene = Scene(m, [ego], [Frozen(lane=0, u=150.0, length=4.0)], [], light_states(m))
    roll = Simulator(scene).run()
    front = roll.s[0] + EGO_FRONT
    assert front.max() < 148.0, "ego front passes the obstacle's rear"
    assert roll.v[0, -1] < 1.0 and np.all(np.diff(roll.v[0, 5:]) <= 1e-9), "ego should brake to a near stop"
    assert roll.a[0].min() > -8.0


def test_ego_stops_at_a_red_light_and_goes_on_green():
    m = maps.intersection(np.random.default_rng(2), WorldStats(), 1, 1, (0, 1, 2, 3), signalised=True)
    conn = next(ln for ln in m.lanes if ln.is_connector and ln.turn == "straight" and ln.arm == 2)
    incoming = m.parents[conn.id]
    plan = m.signals
    phase = plan.light_phase[conn.light]
    start = 0.0 if phase == 0 else plan.green[0] + maps.AMBER_S + maps.ALL_RED_S
    plan.offset = (start - 4.0) % plan.cycle  # red until t = 4 s
    driver, _ = draw_driver(np.random.default_rng(1), WorldStats(), 10.0, ego=True, alpha=0.5)
    path = build_path(m, [[incoming, conn.id, conn.successors[0]]], [])
    stop_line = m.lanes[incoming].length
    ego = ego_vehicle(path, stop_line - 60.0, 8.0, driver)
    lights = light_states(m)
    roll = Simulator(Scene(m, [ego], [], [], lights)).run()
    red = lights[conn.light] == 2
    front = roll.s[0] + EGO_FRONT
    assert (front[red] <= stop_line + 0.01).all(), "ego crossed the stop line on red"
    assert roll.v[0, -1] > 1.0, "ego should start once the light is green"


def test_follower_keeps_a_gap_to_a_braking_leader():
    m = _road()
    ego = _ego(m, 0, 100.0, 10.0)
    lead = _ego(m, 0, 130.0, 10.0)
    lead.scripted_stops = [(160.0, -10.0, 10.0)]
    lead.front = lead.rear = 2.5
    roll = Simulator(Scene(m, [ego, lead], [], [], light_states(m))).run()
    gap = (roll.s[1] - 2.5) - (roll.s[0] + EGO_FRONT)
    assert gap.min() > 0.5 and roll.v[1, -1] < 0.3


def test_checks_detect_violations():
    m = _road()
    t = np.arange(51) * 0.1
    straight = np.stack([100 + 10 * t, np.full_like(t, -1.7), np.zeros_like(t)], 1)
    drivable = m.drivable
    assert not checks.off_drivable(straight, drivable)
    assert checks.off_drivable(straight + [0.0, -12.0, 0.0], drivable)
    boxes = np.zeros((51, 1, 5))
    boxes[:, 0] = [130.0, -1.7, 0.0, 4.5, 1.9]
    valid = np.ones((51, 1), bool)
    assert checks.collides(straight, boxes, valid)
    assert not checks.collides(straight, boxes, np.zeros_like(valid))
    assert checks.comfortable(straight, 0.1)
    harsh = np.stack([100 + 10 * t - 2.5 * t**2, np.full_like(t, -1.7), np.zeros_like(t)], 1)
    assert not checks.comfortable(harsh, 0.1)
    spin = straight.copy()
    spin[:, 2] = 1.2 * MAX_ABS_YAW_RATE * t
    assert not poses_are_comfortable(spin, 0.1)


@pytest.mark.parametrize("lateral, command", [(5.0, "left"), (-5.0, "right"), (1.0, "forward")])
def test_driving_command_looks_20m_ahead(lateral, command):
    x = np.arange(0.0, 60.0)
    line = np.stack([x, np.where(x > 10, lateral * np.clip((x - 10) / 10, 0, 1), 0.0)], 1)
    onehot = driving_command(line, np.array([0.0, 0.0, 0.0]))
    assert COMMANDS[int(onehot.argmax())] == command and onehot.sum() == 1
    assert driving_command(None, np.zeros(3))[3] == 1


def test_lane_change_path_blends_between_lanes():
    m = _road(lanes=2)
    path = build_path(m, [[0], [1]], [(150.0, 40.0)])
    left, right = shapely.LineString(m.lanes[0].centerline), shapely.LineString(m.lanes[1].centerline)
    before = shapely.Point(path.points[int(np.searchsorted(path.s, 140))])
    after = shapely.Point(path.points[int(np.searchsorted(path.s, 200))])
    assert left.distance(before) < 0.05 and right.distance(after) < 0.05
    assert np.abs(np.diff(path.heading)).max() < 0.05
    assert K_NOW == 30


@pytest.mark.parametrize("arms", [(0, 1, 2, 3), (0, 1, 2), (0, 2, 3)])
def test_connector_turn_labels_match_their_geometry(arms):
    m = maps.intersection(np.random.default_rng(3), WorldStats(), 2, 1, arms, signalised=False)
    connectors = [ln for ln in m.lanes if ln.is_connector]
    assert connectors
    for ln in connectors:
        h = np.unwrap(np.arctan2(*np.diff(ln.centerline, axis=0).T[::-1]))
        turn = h[-1] - h[0]
        expected = {"left": np.pi / 2, "right": -np.pi / 2, "straight": 0.0}[ln.turn]
        assert abs(turn - expected) < 0.2, f"connector {ln.id} labelled {ln.turn} turns {np.degrees(turn):.0f} deg"
        parent = m.lanes[m.parents[ln.id]]
        group = [x for x in m.lanes if x.road == parent.road]
        position = group.index(parent)  # 0 = innermost lane
        if ln.turn == "left":
            assert position == 0
        if ln.turn == "right":
            assert position == len(group) - 1
