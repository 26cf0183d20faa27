"""PDMS v1 end to end on hand-built scenes: known answers for the plan and for PDM-Closed."""

import torch
from helpers import hand_scene

from mapworld.metrics.pdms import pdm_closed, pdms


def _scene(agents=()):
    scene = hand_scene(list(agents))
    x = torch.arange(200, dtype=torch.float32) - 20.0
    scene["route"] = torch.stack([x, torch.zeros_like(x), torch.zeros_like(x)], -1)[None]
    scene["route_valid"] = torch.ones(1, 200, dtype=torch.bool)
    scene["speed_limit"] = torch.tensor([[10.0]])
    state = torch.zeros(1, 11)
    state[0, 3] = 10.0
    scene["ego_state"] = state
    return scene


def _plan(speed):
    t = torch.arange(1, 9, dtype=torch.float64) * 0.5
    return torch.stack([speed * t, torch.zeros_like(t), torch.zeros_like(t)], -1)[None]


def test_straight_drive_on_an_empty_road_scores_one():
    r = pdms(_plan(10.0), _scene())
    assert {k: round(float(v), 3) for k, v in r.items()} == {
        "v1_nc": 1.0, "v1_dac": 1.0, "v1_ep": 1.0, "v1_ttc": 1.0, "v1_c": 1.0, "pdms": 1.0}


def test_a_stationary_plan_gets_low_progress():
    r = pdms(_plan(0.0), _scene())
    assert r["v1_ep"].item() < 0.35 and r["pdms"].item() < 0.75  # braking from 10 m/s still covers ~11 m


def test_pdm_closed_follows_the_route_and_stops_for_a_stopped_car():
    plan, sub = pdm_closed(_scene(), _scene()["ego_state"].double())
    assert abs(plan[0, -1, 1].item()) < 1.01 and plan[0, -1, 0].item() > 30.0
    blocked = _scene([(1, False, lambda t: [30.0, 0.0, 0.0, 4.5, 2.0])])
    plan, sub = pdm_closed(blocked, blocked["ego_state"].double())
    assert sub["nc"].item() == 1.0 and plan[0, -1, 0].item() < 30.0 - 2.25 - 4.0
    rammer = pdms(_plan(10.0), blocked)
    assert rammer["v1_nc"].item() == 0.0 and rammer["pdms"].item() == 0.0
