"""Open-loop metrics: both L2 conventions, masked box collisions, minADE / minFDE / miss rate."""

import numpy as np
import pytest
import torch

from mapworld.metrics.openloop import (
    OpenLoopMetrics,
    at,
    box_corners,
    boxes_overlap,
    collisions,
    l2_per_step,
    mean_to,
)


def _straight(b=1, speed=10.0):
    t = torch.arange(1, 9, dtype=torch.float64) * 0.5
    traj = torch.stack([speed * t, torch.zeros_like(t), torch.zeros_like(t)], -1)
    return traj[None].repeat(b, 1, 1)


def _empty_scene(b=1, a=4):
    return {"agent_boxes": torch.zeros(b, 51, a, 5), "agent_valid": torch.zeros(b, 51, a, dtype=torch.bool),
            "agent_class": torch.ones(b, a, dtype=torch.int64)}


def test_both_l2_conventions():
    gt = _straight()
    pred = gt.clone()
    pred[0, :, 1] = torch.arange(1, 9) * 0.5  # lateral error 0.5 m per step: 0.5, 1.0, ... 4.0
    l2 = l2_per_step(pred, gt)
    assert torch.allclose(at(l2, 1.0), torch.tensor([1.0], dtype=torch.float64))
    assert torch.allclose(mean_to(l2, 1.0), torch.tensor([0.75], dtype=torch.float64))
    assert torch.allclose(at(l2, 3.0), torch.tensor([3.0], dtype=torch.float64))
    assert torch.allclose(mean_to(l2, 3.0), torch.tensor([1.75], dtype=torch.float64))
    m = OpenLoopMetrics()
    m.update(pred, gt, _empty_scene())
    out = m.compute()
    assert out["ol_l2_at_3s"].item() == pytest.approx(3.0) and out["ol_l2_mean_to_3s"].item() == pytest.approx(1.75)
    assert out["ol_col_at_2s"].item() == 0.0 and out["min_fde"].item() == pytest.approx(4.0)
    assert out["miss_rate"].item() == 1.0


def test_collision_at_a_step_and_the_gt_mask():
    gt = _straight()
    scene = _empty_scene()
    # a parked car 20 m ahead on the path: the prediction (which drives 10 m/s) reaches it at t = 2 s
    scene["agent_boxes"][0, :, 0] = torch.tensor([23.0, 0.0, 0.0, 4.5, 2.0])
    scene["agent_valid"][0, :, 0] = True
    pred = gt.clone()
    gt_stop = gt.clone()
    gt_stop[0, :, 0] = torch.tensor([5.0, 8.0, 10.0, 11.0, 11.5, 11.8, 12.0, 12.0])  # the logged car stops
    m = OpenLoopMetrics()
    m.update(pred, gt_stop, scene)
    col = collisions(pred, scene["agent_boxes"][:, [5, 10, 15, 20, 25, 30, 35, 40]],
                     scene["agent_valid"][:, [5, 10, 15, 20, 25, 30, 35, 40]], scene["agent_class"])
    first = int(torch.nonzero(col[0])[0])
    assert first in (2, 3)  # ego front reaches 20.7 m when the rear axle is at ~16 m: t = 1.5-2 s
    out = m.compute()
    assert out["ol_col_at_1s"].item() == 0.0 and out["ol_col_at_2s"].item() == 1.0  # it has passed by 3 s
    assert out["ol_col_at_3s"].item() == 0.0
    assert 0.0 < out["ol_col_mean_to_2s"].item() < 1.0
    # when the logged trajectory itself collides at a step, that step is not counted
    m2 = OpenLoopMetrics()
    m2.update(pred, pred.clone(), scene)
    assert m2.compute()["ol_col_at_2s"].item() == 0.0
    # pedestrians count, static objects (class 4: cone) do not
    scene["agent_class"][0, 0] = 4
    assert not collisions(pred, scene["agent_boxes"][:, [5, 10, 15, 20, 25, 30, 35, 40]],
                          scene["agent_valid"][:, [5, 10, 15, 20, 25, 30, 35, 40]], scene["agent_class"]).any()


def test_separating_axis_overlap_matches_shapely():
    import shapely

    rng = np.random.default_rng(0)
    b = torch.tensor(rng.uniform([-5, -5, -3, 1, 1], [5, 5, 3, 6, 3], (400, 5)))
    a = torch.tensor(rng.uniform([-5, -5, -3, 1, 1], [5, 5, 3, 6, 3], (400, 5)))
    ca = box_corners(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4])
    cb = box_corners(b[:, 0], b[:, 1], b[:, 2], b[:, 3], b[:, 4])
    ours = boxes_overlap(ca, cb).numpy()
    ref = shapely.intersects(shapely.polygons(ca.numpy()), shapely.polygons(cb.numpy()))
    assert (ours == ref).all() and ours.any() and not ours.all()


def test_multimodal_displacements_and_state_merging():
    gt = _straight(b=2)
    modes = gt[:, None].repeat(1, 3, 1, 1).clone()
    modes[:, 0, :, 1] += 3.0
    modes[:, 1, :, 1] += 2.0
    modes[:, 2, :, 1] -= 1.0  # best mode: 1 m off everywhere
    a, b = OpenLoopMetrics(), OpenLoopMetrics()
    a.update(gt[:1], gt[:1], modes=modes[:1])
    b.update(gt[1:], gt[1:], modes=modes[1:])
    whole = OpenLoopMetrics()
    whole.update(gt, gt, modes=modes)
    a.merge_state(b)  # what DDP's sum reduction does
    for key, value in whole.compute().items():
        assert torch.allclose(value, a.compute()[key]), key
    out = whole.compute()
    assert out["min_ade"].item() == pytest.approx(1.0) and out["min_fde"].item() == pytest.approx(1.0)
    assert out["miss_rate"].item() == 0.0
