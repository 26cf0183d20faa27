"""Centerline progress, lane keeping and v1 comfort on hand-made plans."""

import torch
from helpers import drive as _drive
from helpers import hand_scene as _scene

from mapworld.metrics.areas import ego_areas
from mapworld.metrics.comfort import comfort_score
from mapworld.metrics.progress import lane_keeping, project, raw_progress
from mapworld.metrics.simulation import simulate


def _with_route(scene, y=-1.75):
    x = torch.arange(200, dtype=torch.float32) - 20.0
    scene["route"] = torch.stack([x, torch.full_like(x, y), torch.zeros_like(x)], -1)[None]
    scene["route_valid"] = torch.ones(1, 200, dtype=torch.bool)
    scene["route_vertex_s"] = torch.cat([torch.arange(200.0), torch.full((56,), 1e6)])[None]  # a vertex a metre
    return scene


def test_projection_and_progress():
    scene = _with_route(_scene([]))
    pts = torch.tensor([[[0.0, -1.75], [10.0, 0.25]]], dtype=torch.float64)
    along, dist = project(pts, scene["route"], scene["route_valid"])
    assert torch.allclose(along, torch.tensor([[20.0, 30.0]], dtype=torch.float64))
    assert torch.allclose(dist, torch.tensor([[0.0, 2.0]], dtype=torch.float64))
    areas = ego_areas(_drive(10.0), scene)
    assert abs(raw_progress(areas, scene).item() - 40.0) < 1e-6
    backwards = ego_areas(_drive(-2.0), scene)
    assert raw_progress(backwards, scene).item() == 0.0


def test_lane_keeping_breaks_after_two_seconds_off_the_centerline():
    scene = _with_route(_scene([]))
    assert lane_keeping(ego_areas(_drive(10.0), scene), scene).item() == 1.0
    assert lane_keeping(ego_areas(_drive(10.0, y=-0.75), scene), scene).item() == 0.0  # 1 m off for 4 s
    brief = _drive(10.0)
    brief[0, 10:25, 1] += 1.0  # 1 m off for 1.5 s only
    assert lane_keeping(ego_areas(brief, scene), scene).item() == 1.0
    scene["intersection"][:] = True  # junction steps never count
    assert lane_keeping(ego_areas(_drive(10.0, y=-0.75), scene), scene).item() == 1.0


def test_harsh_brake_breaks_comfort():
    t = torch.arange(1, 9, dtype=torch.float64) * 0.5
    init = torch.zeros(2, 11, dtype=torch.float64)
    init[:, 3] = 10.0
    cruise = torch.stack([10 * t, torch.zeros_like(t), torch.zeros_like(t)], -1)
    brake = torch.stack([torch.clamp(10 * t - 5 * t**2, max=5.0), torch.zeros_like(t), torch.zeros_like(t)], -1)
    states = simulate(torch.stack([cruise, brake]), init)
    assert comfort_score(states).tolist() == [1.0, 0.0]


def test_projection_equals_the_all_segments_projection():
    """The nearest-vertex shortcut against a plain projection onto every segment."""
    import numpy as np

    from mapworld.data.contract import collate, to_torch
    from mapworld.data.world import EmbeddedWorld, WorldConfig
    from mapworld.metrics.progress import project_signed

    world = EmbeddedWorld(WorldConfig(), "tiny")
    b = collate([to_torch(world.sample("val", i)) for i in range(12)])
    sc = b["scene"]
    rng = np.random.default_rng(0)
    pts = sc["expert_future"][..., :2].double() + torch.tensor(rng.normal(0, 3, (12, 51, 2)))
    along, lateral = project_signed(pts, sc["route"], sc["route_valid"])
    for i in range(12):
        r = sc["route"][i, sc["route_valid"][i], :2].double().numpy()
        seg_a, seg_d = r[:-1], np.diff(r, axis=0)
        start = np.concatenate([[0.0], np.cumsum(np.hypot(*seg_d.T))[:-1]])
        for t in range(0, 51, 5):
            p = pts[i, t].numpy()
            u = np.clip(((p - seg_a) * seg_d).sum(1) / (seg_d**2).sum(1), 0, 1)
            dist = np.hypot(*(seg_a + u[:, None] * seg_d - p).T)
            k = int(dist.argmin())
            assert abs(along[i, t].item() - (start[k] + u[k] * np.hypot(*seg_d[k]))) < 1e-9
            assert abs(abs(lateral[i, t].item()) - dist[k]) < 1e-9


def test_v1_comfort_smooths_over_the_whole_horizon_as_navsim_v1():
    """navsim v1.1's ``_compute_lon_acceleration`` / ``_compute_lon_jerk_metric`` pass
    ``window_length=n_time``: a stop from 4.8 m/s (the LQR brakes at about -3.3 m/s^2 within 0.4 s)
    has a longitudinal jerk over 4.13 m/s^3 with v2's 15-step window but not over all 41 steps."""
    from mapworld.metrics.comfort import CHECK_NAMES, comfort_checks
    from mapworld.metrics.simulation import simulate

    initial = torch.zeros(1, 11, dtype=torch.float64)
    initial[0, 3], initial[0, 5] = 4.7799, -0.8827
    states = simulate(torch.zeros(1, 8, 3, dtype=torch.float64), initial).numpy()
    assert comfort_score(states).tolist() == [1.0]
    v2_windows = dict(zip(CHECK_NAMES, comfort_checks(states[..., 2], states[..., 5:7], 0.1)[0], strict=True))
    assert not v2_windows["lon_jerk"] and all(v for k, v in v2_windows.items() if k != "lon_jerk")


def test_lane_keeping_count_equals_navsims_step_loop():
    """navsim v2's ``_calculate_lane_keeping`` counts step by step: +1 off the centerline, reset on it,
    junction steps skipped; the cumulative-sum form gives the same verdict on random sequences."""
    from mapworld.metrics.progress import LANE_KEEPING_STEPS, lane_keeping_fails

    gen = torch.Generator().manual_seed(0)
    for p_off in (0.5, 0.8, 0.95):
        exceed = torch.rand(3000, 41, generator=gen) < p_off
        junction = torch.rand(3000, 41, generator=gen) < 0.3
        count = torch.zeros(3000, dtype=torch.long)
        failed = torch.zeros(3000, dtype=torch.bool)
        for t in range(41):
            count = torch.where(junction[:, t], count, torch.where(exceed[:, t], count + 1, torch.zeros_like(count)))
            failed |= count >= LANE_KEEPING_STEPS
        assert torch.equal(lane_keeping_fails(exceed, junction), failed)
        assert 0 < failed.sum() or p_off < 0.9


def test_route_headings_are_nuplans_baseline_headings():
    """nuPlan's ``compute_linestring_heading`` gives each baseline vertex the heading toward its successor
    (the last one its predecessor's); PDM-Closed concatenates baselines, so a lane's last vertex beside the
    next lane's first keeps the heading of the segment before it."""
    import numpy as np

    from mapworld.core.geometry import baseline_headings

    lane_a, lane_b = np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([[1.0, 0.0], [1.0, 1.0], [0.0, 2.0]])
    got = baseline_headings(np.concatenate([lane_a, lane_b]))
    np.testing.assert_allclose(got, [0.0, 0.0, np.pi / 2, np.arctan2(1.0, -1.0), np.arctan2(1.0, -1.0)])
