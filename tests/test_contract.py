"""Contract shapes and dtypes, the validator's errors, collation, and the docs table."""

import copy
import pathlib

import numpy as np
import pytest
import torch

from mapworld.data.contract import (
    SPEC,
    ContractError,
    Dims,
    collate,
    keys_for,
    render_table,
    to_torch,
    validate,
)


def _dims(world):
    p = world.profile
    return Dims(H=p.bev_height, W=p.bev_width)


@pytest.mark.parametrize("split", ["train", "val", "ood"])
def test_samples_match_the_contract(tiny_world, split):
    sample = tiny_world.sample(split, 1)
    evaluation = split != "train"
    validate(sample, _dims(tiny_world), evaluation=evaluation)
    assert ("prev" in sample["features"]) == evaluation
    assert ("alt_trajectories" in sample["targets"]) == evaluation
    assert sample["meta"]["split"] == split
    f, t = sample["features"], sample["targets"]
    assert np.allclose(f["history"][-1], 0.0) and f["ego_status"][:4].sum() == 1
    assert set(np.unique(t["bev_semantic"])) <= set(range(7))
    assert t["future_bev_semantic"].shape == t["future_frame_bev_semantic"].shape == (2, 32, 64)
    assert set(np.unique(t["future_frame_bev_semantic"])) <= set(range(7))
    assert t["agent_labels"].sum() == np.abs(t["agent_states"]).sum(1).astype(bool).sum()


def test_the_future_frame_target_is_drawn_where_the_expert_is_at_that_time(tiny_world):
    """targets.future_frame_bev_semantic (MAP-World's B_semantic^(T_f)) is the BEV map of the frame
    at each horizon in the ego frame of the expert's pose then: drawn again around that pose, it is
    the same map; the current-frame target (WoTE's) differs from it wherever the ego has moved."""
    from mapworld.data.world.generator import K_NOW
    from mapworld.data.world.traffic import DT

    plan, _sim, _roll, agents, ego, _ = tiny_world.draw("val", 3)
    sample = tiny_world.sample("val", 3)
    for i, horizon in enumerate(tiny_world.config.future_bev_horizons):
        k = K_NOW + int(round(horizon / DT))
        redrawn = tiny_world.bev_semantic(tiny_world.bev_map_layers(plan, ego[k]), agents, k, ego[k])
        assert np.array_equal(sample["targets"]["future_frame_bev_semantic"][i], redrawn)
        moved = float(np.hypot(*(ego[k, :2] - ego[K_NOW, :2])))
        if moved > 5.0:
            assert np.mean(sample["targets"]["future_frame_bev_semantic"][i]
                           != sample["targets"]["future_bev_semantic"][i]) > 0.02, (horizon, moved)


def test_validator_names_the_offending_key(tiny_world):
    base = tiny_world.sample("val", 0)
    dims = _dims(tiny_world)
    cases = [
        (("targets", "trajectory"), np.zeros((7, 3), np.float32), "targets.trajectory: expected shape"),
        (("targets", "trajectory"), np.zeros((8, 3), np.float64), "targets.trajectory: expected dtype float32"),
        (("features", "ego_status"), np.full(8, np.nan, np.float32), "features.ego_status: contains NaN"),
        (("scene", "agent_boxes"), np.full((51, 64, 5), np.inf, np.float32), "scene.agent_boxes: contains NaN or inf"),
        (("scene", "drivable"), np.zeros((512, 448), np.uint8), "scene.drivable: expected dtype bool"),
        (("meta", "token"), 5, "meta.token: expected str"),
    ]
    for (group, key), value, message in cases:
        bad = copy.deepcopy(base)
        bad[group][key] = value
        with pytest.raises(ContractError, match=message.replace("(", r"\(")):
            validate(bad, dims, evaluation=True)
    bad = copy.deepcopy(base)
    del bad["features"]["prev"]["pose"]
    with pytest.raises(ContractError, match="features.prev.pose: missing"):
        validate(bad, dims, evaluation=True)


def test_collate_batches_and_validates(tiny_world):
    samples = [to_torch(tiny_world.sample("val", i)) for i in range(3)]
    batch = collate(samples)
    validate(batch, _dims(tiny_world), evaluation=True, batched=True)
    assert batch["targets"]["trajectory"].shape == (3, 8, 3)
    assert batch["features"]["prev"]["pose"].dtype == torch.float32
    assert batch["meta"]["split"] == ["val"] * 3
    assert torch.equal(batch["scene"]["drivable"][1], samples[1]["scene"]["drivable"])


def test_docs_table_is_the_spec():
    doc = (pathlib.Path(__file__).parents[1] / "docs" / "contract.md").read_text()
    table = doc.split("<!-- contract-table:start -->")[1].split("<!-- contract-table:end -->")[0].strip()
    assert table == render_table()
    assert len({k.path for k in SPEC}) == len(SPEC)
    assert {k.path for k in keys_for(evaluation=False)} < {k.path for k in keys_for(evaluation=True)}
