"""PDMS (v1) and EPDMS (v2) end to end on hand-built scenes with known answers."""

import math

import pytest
import torch
from helpers import drive, edges_from_masks, hand_scene

from mapworld.core.scene import SCENE_GRID
from mapworld.metrics.pdm_closed import pdm_closed
from mapworld.metrics.scorer import MissingSceneField, score_plans

G = SCENE_GRID
V1 = ("v1_nc", "v1_dac", "v1_ep", "v1_ttc", "v1_c", "pdms")
V2 = ("v2_nc", "v2_dac", "v2_ddc", "v2_tlc", "v2_ep", "v2_ttc", "v2_lk", "v2_hc", "epdms")


def _poses(x, y=None, t=None):
    t = torch.arange(1, 9, dtype=torch.float64) * 0.5 if t is None else t
    xs = x(t)
    ys = torch.zeros_like(t) if y is None else y(t)
    return torch.stack([xs, ys, torch.atan2(torch.gradient(ys)[0], torch.gradient(xs)[0].clamp(min=1e-6))], -1)[None]


def _scene(agents=(), speed=10.0, human=None):
    """An empty straight road along x (route at y = 0), the ego at 10 m/s; the logged human
    drives on at constant speed unless ``human`` (x of t) is given."""
    scene = hand_scene(list(agents))
    x = torch.arange(200, dtype=torch.float32) - 20.0
    scene["route"] = torch.stack([x, torch.zeros_like(x), torch.zeros_like(x)], -1)[None]
    scene["route_valid"] = torch.ones(1, 200, dtype=torch.bool)
    scene["route_vertex_s"] = torch.cat([torch.arange(200.0), torch.full((56,), 1e6)])[None]  # a vertex a metre
    scene["speed_limit"] = torch.tensor([[speed]])
    state = torch.zeros(1, 11)
    state[0, 3] = speed
    scene["ego_state"] = state
    past = torch.zeros(1, 15, 11)
    past[0, :, 0] = speed * (torch.arange(15) - 15) * 0.1
    past[0, :, 3] = speed
    scene["ego_past_states"] = past
    t = torch.arange(51, dtype=torch.float64) * 0.1
    hx = (lambda t: speed * t) if human is None else human
    scene["expert_future"] = torch.stack([hx(t), torch.zeros_like(t), torch.zeros_like(t)], -1)[None].float()
    scene["prev_scored"] = torch.tensor([[True]])
    return scene


def _plan(speed=10.0):
    return _poses(lambda t: speed * t)


def _round(r, keys):
    return {k: round(float(r[k]), 3) for k in keys}


def _score(plan, scene, **kw):
    return score_plans(plan, edges_from_masks(scene), **kw)


def test_straight_drive_on_an_empty_road_scores_one_everywhere():
    scene = _scene()
    r = _score(_plan(), scene, prev_plan=_plan(), prev_state=scene["ego_state"])
    assert _round(r, V1) == dict.fromkeys(V1, 1.0)
    assert _round(r, V2 + ("v2_ec",)) == dict.fromkeys(V2 + ("v2_ec",), 1.0)
    assert r["reason"] == [""]


def test_leaving_the_road_zeroes_dac():
    scene = _scene()
    scene["drivable"][0, :, int((4.0 - G.y0) / G.res):] = False  # road ends 4 m to the left
    r = _score(_poses(lambda t: 10.0 * t, lambda t: 2.0 * t), scene)
    assert r["v1_dac"].item() == 0.0 and r["pdms"].item() == 0.0
    assert r["v2_dac"].item() == 0.0 and r["epdms"].item() == 0.0


def test_a_harsh_brake_breaks_comfort_and_history_comfort():
    r = _score(_poses(lambda t: torch.clamp(10.0 * t - 3.5 * t**2, max=10.0 / 7 * 5)), _scene())
    assert r["v1_c"].item() == 0.0 and r["v2_hc"].item() == 0.0
    assert r["v1_nc"].item() == 1.0 and r["pdms"].item() < 1.0


def test_driving_in_the_oncoming_lane_breaks_ddc():
    scene = _scene()
    scene["oncoming"][0, :, int((1.75 - G.y0) / G.res):] = True  # the lane left of y = 1.75 runs against us
    plan = _poses(lambda t: 10.0 * t, lambda t: torch.clamp(3.5 * t, max=3.5))
    r = _score(plan, scene)
    assert r["v2_ddc"].item() == 0.0 and r["epdms"].item() == 0.0
    assert r["pdms"].item() > 0.5  # v1 stores DDC with weight 0


def test_crossing_a_red_light_breaks_tlc():
    scene = _scene(human=lambda t: torch.clamp(10 * t - 2.5 * t**2, max=20.0))  # the human stops for it
    scene["light_id"][0, int((30.0 - G.x0) / G.res):int((34.0 - G.x0) / G.res)] = 1
    scene["light_red"][0, 0] = True
    r = _score(_plan(), scene)
    assert r["v2_tlc"].item() == 0.0 and r["epdms"].item() == 0.0
    assert r["pdms"].item() == 1.0  # v1 has no traffic-light rule
    plan = pdm_closed(scene, scene["ego_state"].double())["v2"]["plan"]
    assert plan[0, -1, 0].item() < 30.0 - 4.05  # PDM-Closed stops before the red connector


def test_a_stationary_plan_gets_low_progress():
    r = _score(_plan(0.0), _scene())
    assert r["v1_ep"].item() < 0.35 and r["pdms"].item() < 0.75  # braking from 10 m/s still covers ~11 m
    assert r["v2_ep"].item() < 0.35


def test_a_lateral_offset_of_one_metre_for_two_seconds_breaks_lane_keeping():
    plan = _poses(lambda t: 10.0 * t, lambda t: torch.clamp(1.0 * t, max=1.0))  # at y = 1 m from 1 s on
    r = _score(plan, _scene())
    assert r["v2_lk"].item() == 0.0 and r["epdms"].item() == pytest.approx(12 / 14, abs=0.01)  # LK weight 2 of 14 lost
    brief = _poses(lambda t: 10.0 * t, lambda t: torch.where((t > 0.9) & (t < 2.1), 1.0, 0.0))
    assert _score(brief, _scene())["v2_lk"].item() == 1.0  # under 2 s away from the centerline


def test_extended_comfort_compares_with_the_earlier_plan():
    scene = _scene()
    smooth = _score(_plan(), scene, prev_plan=_plan(), prev_state=scene["ego_state"])
    braking = _poses(lambda t: 10 * t - 1.2 * t**2)
    jolt = _score(_plan(), scene, prev_plan=braking, prev_state=scene["ego_state"])
    alone = _score(_plan(), scene)
    assert smooth["v2_ec"].item() == 1.0 and jolt["v2_ec"].item() == 0.0
    assert jolt["epdms"].item() == pytest.approx(14 / 16)
    assert math.isnan(alone["v2_ec"].item()) and alone["epdms"].item() == 1.0  # weight dropped: / 14


def test_extended_comfort_is_nan_where_the_earlier_frame_is_not_scored():
    """navsim's ``create_scene_aggregators`` computes EC only for tokens that
    ``infer_start_adjacent_mapping`` pairs with a scored earlier frame; the others keep NaN and
    ``compute_final_scores`` drops EC's weight (14 of 16 remain)."""
    scene = _scene()
    scene["prev_scored"] = torch.tensor([[False]])
    braking = _poses(lambda t: 10 * t - 1.2 * t**2)
    unpaired = _score(_plan(), scene, prev_plan=braking, prev_state=scene["ego_state"])
    assert math.isnan(unpaired["v2_ec"].item()) and unpaired["epdms"].item() == 1.0


def test_human_filter_forgives_what_the_human_also_fails():
    scene = _scene()
    scene["drivable"][0, int((30.0 - G.x0) / G.res):] = False  # the road ends at x = 30 m for everyone
    r = _score(_plan(), scene)
    assert r["v1_dac"].item() == 0.0 and r["pdms"].item() == 0.0
    assert r["v2_dac"].item() == 1.0 and r["epdms"].item() > 0.9
    strict = _score(_plan(), scene, human_penalty_filter=False)
    assert strict["v2_dac"].item() == 0.0


def test_pdm_closed_follows_the_route_and_stops_for_a_stopped_car():
    closed = pdm_closed(_scene(), _scene()["ego_state"].double())
    for version in ("v1", "v2"):
        plan = closed[version]["plan"]
        assert abs(plan[0, -1, 1].item()) < 1.01 and plan[0, -1, 0].item() > 30.0
    blocked = _scene([(1, False, lambda t: [30.0, 0.0, 0.0, 4.5, 2.0])])
    closed = pdm_closed(blocked, blocked["ego_state"].double())
    assert closed["v1"]["nc"].item() == 1.0 and closed["v1"]["plan"][0, -1, 0].item() < 30.0 - 2.25 - 4.0
    rammer = _score(_plan(), blocked)
    assert rammer["v1_nc"].item() == 0.0 and rammer["pdms"].item() == 0.0


def test_tlc_intersects_the_footprint_not_a_few_of_its_points():
    """navsim ``_calculate_traffic_light_compliance``: the footprint polygon meets the red connector.
    A red strip under the middle of the ego's left side touches no corner, edge midpoint or centre."""
    from mapworld.metrics.areas import ego_areas, traffic_light_compliance

    scene = _scene()
    rows = slice(int((2.5 - G.x0) / G.res), int((3.5 - G.x0) / G.res))  # x 2.5 .. 3.5 m: behind the front
    scene["light_id"][0, rows, int((1.0 - G.y0) / G.res):int((1.3 - G.y0) / G.res)] = 1  # the left side at 1.15 m
    scene["light_red"][0, 0] = True
    standing = torch.zeros(1, 41, 11, dtype=torch.float64)
    assert traffic_light_compliance(ego_areas(standing, scene)).item() == 0.0
    standing[0, :, 1] = -0.5  # 0.5 m to the right: the side is 0.35 m clear of the strip
    assert traffic_light_compliance(ego_areas(standing, scene)).item() == 1.0


def test_pdm_closed_plans_from_the_t0_observation():
    """navsim's PDM-Closed sees the scene at t = 0 only (``PDMObservation.update``): a light red at
    t = 0 stays red for it even if it turns green after 1 s, and a lead car is forecast at its t = 0
    speed even where the log has it brake."""
    scene = _scene()
    scene["light_id"][0, int((30.0 - G.x0) / G.res):int((34.0 - G.x0) / G.res)] = 1
    scene["light_red"][0, 0, :10] = True  # green from 1 s on
    for version in ("v1", "v2"):
        assert pdm_closed(scene, scene["ego_state"].double())[version]["plan"][0, -1, 0].item() < 30.0 - 4.05
    # a lead car 25 m ahead at 10 m/s that brakes hard after 1 s in the log: PDM-Closed keeps following it
    lead = _scene([(1, True, lambda t: [25.0 + 10.0 * min(t, 1.0) + (0.0 if t < 1 else 0.1 * (t - 1)), 0.0, 0.0,
                                         4.5, 2.0])])
    plan = pdm_closed(lead, lead["ego_state"].double())["v1"]["plan"]
    assert plan[0, -1, 0].item() > 32.0  # seeing the log, it would stop before 35 - 2.25 - 4.05 = 28.7 m


def test_pdm_closed_idm_follows_navsims_batch_idm_policy():
    """``BatchIDMPolicy.propagate`` with explicit Euler steps of 0.1 s; ``PDMGenerator`` searches the
    leading agent at even steps only, so step 1 uses the zero row it starts from (gap clamped to the
    1 m minimum: full braking, -3 m/s^2); then free driving with exponent 10."""
    from mapworld.metrics.pdm_closed import idm_references

    scene = _scene()
    refs = idm_references(scene, scene["ego_state"].double())  # (1, 15, 41, 3)
    x = refs[0, 4, :, 0]  # centerline, target speed 1.0 x the 10 m/s limit
    assert refs[0, 4, 0, 0].item() == pytest.approx(0.0, abs=1e-9)  # the ego's projection on the path
    assert (x[1] - x[0]).item() == pytest.approx(1.0)  # x1 = x0 + 0.1 v0
    assert (x[2] - x[1]).item() == pytest.approx(0.97)  # v1 = v0 - 0.1 * 3
    # free driving: the lead is the path's end (199 m) with half the ego length behind it, at speed 0
    s_star, s_alpha = 1.0 + 9.7 * 1.5 + 9.7 * 9.7 / (2 * math.sqrt(1.5 * 3.0)), 199.0 - 21.0 - 5.176 / 2
    v2 = 9.7 + 0.1 * 1.5 * (1 - 0.97**10 - (s_star / s_alpha) ** 2)
    assert (x[3] - x[2]).item() == pytest.approx(0.1 * v2, abs=1e-9)
    assert torch.allclose(refs[0, 5:10, :, 1], torch.tensor(-1.0, dtype=torch.float64))  # the right parallel


def test_modes_are_weighted_by_their_probabilities():
    scene = _scene()
    scene["drivable"][0, :, int((4.0 - G.y0) / G.res):] = False
    good, off_road = _plan(), _poses(lambda t: 10.0 * t, lambda t: 2.0 * t)
    modes = torch.cat([good, off_road])[None]  # (1, 2, 8, 3)
    r = _score(good, scene, modes=modes, mode_probs=torch.tensor([[0.75, 0.25]]))
    assert r["mm_weighted_pdms"].item() == pytest.approx(0.75)


def test_mode_selection_diagnostics_name_the_selected_the_oracle_and_the_nearest_mode():
    """Three modes: off the road (most probable), the human's path, and a slow one. The selected mode
    scores 0, the oracle 1; the most probable mode is not the one nearest the logged expert; with a
    world model's CE per mode, rho(p, -CE) is Spearman's of the two rankings."""
    scene = _scene()
    scene["drivable"][0, :, int((4.0 - G.y0) / G.res):] = False
    off_road, good, slow = _poses(lambda t: 10.0 * t, lambda t: 2.0 * t), _plan(), _plan(speed=6.0)
    modes = torch.cat([off_road, good, slow])[None]
    probs = torch.tensor([[0.5, 0.3, 0.2]])
    r = _score(off_road, scene, modes=modes, mode_probs=probs, mode_world_ce=torch.tensor([[3.0, 1.0, 2.0]]))
    assert r["mm_selected_pdms"].item() == 0.0 and r["mm_oracle_pdms"].item() == pytest.approx(1.0)
    assert r["mm_argmax_accuracy"].item() == 0.0
    assert r["mm_p_ce_spearman"].item() == pytest.approx(-0.5)  # ranks (3, 2, 1) against (1, 3, 2)
    agree = _score(good, scene, modes=modes[:, [1, 2, 0]], mode_probs=probs,
                   mode_world_ce=torch.tensor([[1.0, 2.0, 3.0]]))
    assert agree["mm_argmax_accuracy"].item() == 1.0 and agree["mm_p_ce_spearman"].item() == pytest.approx(1.0)
    assert agree["mm_selected_pdms"].item() == pytest.approx(1.0)
    assert math.isnan(_score(good, scene, modes=modes, mode_probs=probs)["mm_p_ce_spearman"].item())


def test_single_mode_planners_have_no_mode_diagnostics(tmp_path):
    """n/a, not 0: a planner without modes leaves every mode column out of the CSV and the summary."""
    import csv
    import json

    from mapworld.metrics.scorer import MODE_KEYS, DrivingScore

    metric = DrivingScore()
    metric.update(_plan(), _scene(), {"token": ["a"], "scenario_type": ["cruise"]})
    metric.write(tmp_path)
    summary = json.loads((tmp_path / "summary.json").read_text())
    header = next(csv.reader((tmp_path / "per_scene.csv").open()))
    assert not set(MODE_KEYS) & (set(summary) | set(header))


def _batch(scene, n):
    return {k: torch.cat([v] * n) if isinstance(v, torch.Tensor) else v for k, v in scene.items()}


def test_bad_plans_score_zero_with_a_reason_and_spare_the_others():
    scene = _batch(_scene(), 4)
    plans = _plan().repeat(4, 1, 1)
    plans[1, 3, 0] = math.nan
    plans[2, 5, 2] = math.inf
    r = _score(plans, scene)
    assert r["reason"][0] == "" and r["pdms"][0].item() == 1.0 and r["epdms"][3].item() == 1.0
    assert r["reason"][1] == "plan: non-finite position at pose 3" and r["reason"][2].startswith("plan: non-finite heading")
    for k in V1 + V2:
        assert r[k][1].item() == 0.0 and r[k][2].item() == 0.0
    ragged = _score([_plan()[0], _plan()[0, :6]], _batch(_scene(), 2))
    assert ragged["reason"] == ["", "plan: shape (6, 3), expected (8, 3)"] and ragged["pdms"].tolist() == [1.0, 0.0]


def test_a_scene_without_a_needed_field_names_it():
    scene = _scene()
    del scene["ego_past_states"]
    with pytest.raises(MissingSceneField, match=r"scene\.ego_past_states: missing; EPDMS history comfort"):
        _score(_plan(), scene)
    assert _score(_plan(), scene, epdms=False)["pdms"].item() == 1.0  # PDMS alone does not need it
    del scene["agent_boxes"]
    with pytest.raises(MissingSceneField, match=r"scene\.agent_boxes"):
        _score(_plan(), scene, epdms=False)


def test_history_comfort_leaves_out_the_past_state_at_minus_0p1_s():
    """navsim v2's ``_calculate_history_comfort`` samples the past at ``np.arange(start, end, 0.1)[:-1]``: the
    state 0.1 s before t = 0 is not part of the tested sequence, so a spike there alone cannot break HC,
    while the same spike 0.2 s before t = 0 does."""
    from mapworld.metrics.comfort import history_comfort

    states = drive(10.0)
    past = torch.zeros(1, 15, 11, dtype=torch.float64)
    past[0, :, 0] = 10.0 * (torch.arange(15) - 15) * 0.1
    past[0, :, 3] = 10.0
    assert history_comfort(states, past)[0] == 1.0
    spike_last, spike_before = past.clone(), past.clone()
    spike_last[0, -1, 5] = 30.0  # at -0.1 s
    spike_before[0, -2, 5] = 30.0  # at -0.2 s
    assert history_comfort(states, spike_last)[0] == 1.0
    assert history_comfort(states, spike_before)[0] == 0.0


def test_pdm_closed_forecasts_agents_at_their_logged_velocity():
    """navsim's ``PDMObjectManager`` moves each agent at its annotated t = 0 velocity (``scene.agent_velocity``),
    not at the rate its boxes move in the log: a car logged standing at 30 m but annotated at 10 m/s is
    forecast to drive away, so PDM-Closed passes where it stood; annotated at 0 it is an obstacle."""
    moving = _scene([(1, True, lambda t: [30.0, 0.0, 0.0, 4.5, 2.0])])
    moving["agent_velocity"][0, 0] = torch.tensor([10.0, 0.0])
    standing = _scene([(1, True, lambda t: [30.0, 0.0, 0.0, 4.5, 2.0])])
    assert standing["agent_velocity"][0, 0].abs().max().item() == 0.0  # from the boxes, as drawn
    ahead = pdm_closed(moving, moving["ego_state"].double())["v1"]["plan"][0, -1, 0].item()
    behind = pdm_closed(standing, standing["ego_state"].double())["v1"]["plan"][0, -1, 0].item()
    assert behind < 30.0 - 2.25 - 4.0 < ahead


def test_pdm_closed_corridor_ends_at_the_centerlines_own_vertices():
    """``PDMPath.substring(ego, ego + v_max 5 s)`` keeps the path's vertices in that range, and the corridor is
    that line buffered by half the ego width (square caps): with vertices every 4 m the last one before
    the reach (70 m along the route, 50 m ahead) is at 68 m, so a cone at 70.5 m is outside; with
    vertices every metre it is inside and PDM-Closed brakes for it."""
    cone = [(4, False, lambda t: [50.5, 0.0, 0.0, 0.4, 0.4])]
    every_metre, every_4m = _scene(cone), _scene(cone)
    every_4m["route_vertex_s"] = torch.cat([torch.arange(0.0, 200.0, 4.0), torch.full((206,), 1e6)])[None]
    # v2's kept plan (v1's TTC, which looks 1 s ahead, also ranks down the fastest proposal near the cone)
    metre = pdm_closed(every_metre, every_metre["ego_state"].double())["v2"]["plan"][0, -1, 0].item()
    four = pdm_closed(every_4m, every_4m["ego_state"].double())["v2"]["plan"][0, -1, 0].item()
    assert four > metre + 1.0
    assert four == pytest.approx(pdm_closed(_scene(), _scene()["ego_state"].double())["v2"]["plan"][0, -1, 0].item())


def test_multiple_lanes_counts_overlapping_lane_connectors():
    """navsim's ``_calculate_ego_area``: more than one lane or connector holds a corner and none holds all
    four. Two connectors overlapping along y in (-1, 1): the ego centred at y = 0 has its left corners in
    one only and its right corners in the other only (multiple); at y = 2.5 all four are in one."""
    from mapworld.metrics.areas import ego_areas

    scene = _scene()
    scene["lane_id"][:] = 0  # a junction: connectors only
    bits = scene["connector_bits"]
    bits[0, :, : int((1.0 - G.y0) / G.res)] |= 1  # connector 0: y < 1
    bits[0, :, int((-1.0 - G.y0) / G.res):] |= 2  # connector 1: y > -1
    assert ego_areas(drive(5.0, y=0.0), scene).multiple_lanes[0, :20].all()
    assert not ego_areas(drive(5.0, y=2.5), scene).multiple_lanes.any()
    scene["lane_id"][:] = 1  # one lane under both: it holds all four corners
    assert not ego_areas(drive(5.0, y=0.0), scene).multiple_lanes.any()
