"""The ood split draws from the documented shifted statistics (docs/world.md)."""

import numpy as np

from mapworld.data.world import EmbeddedWorld, WorldConfig


def _stats(world, split, n=40):
    out = {"speed_limit": [], "lane_width": [], "vehicles": [], "pedestrians": [], "lanes": [], "radius": []}
    for i in range(n):
        plan = world.draw(split, i)[0]
        m = plan.scene.roadmap
        ego_lane = m.lanes[plan.intent.legs[0][0]]
        out["speed_limit"].append(ego_lane.speed_limit)
        out["lane_width"].append(ego_lane.width)
        out["vehicles"].append(len(plan.scene.vehicles) / max(len([ln for ln in m.lanes if not ln.is_connector]), 1))
        out["pedestrians"].append(len(plan.scene.pedestrians))
        out["lanes"].append(len([ln for ln in m.lanes if ln.road == ego_lane.road]))
        if np.isfinite(m.curve_radius):
            out["radius"].append(m.curve_radius)
    return {k: float(np.mean(v)) for k, v in out.items()}


def test_ood_statistics_are_shifted():
    world = EmbeddedWorld(WorldConfig(), "tiny")
    val, ood = _stats(world, "val"), _stats(world, "ood")
    assert ood["speed_limit"] > val["speed_limit"] + 2.0
    assert ood["lane_width"] < val["lane_width"] - 0.2
    assert ood["vehicles"] > val["vehicles"]
    assert ood["pedestrians"] > val["pedestrians"]
    assert ood["lanes"] > val["lanes"]
    assert ood["radius"] < val["radius"]
    sample = world.sample("ood", 0)
    assert sample["meta"]["split"] == "ood" and "alt_trajectories" in sample["targets"]
