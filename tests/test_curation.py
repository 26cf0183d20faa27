"""The curated splits (mapworld/data/world/curation.py): decision points meet their definition, the
filter drops what a non-learned extrapolation solves, and the splits are deterministic, disjoint and
identified by their rules."""

import dataclasses

import numpy as np
import pytest
import shapely
import torch

from mapworld.core.geometry import poses_to_local, to_local
from mapworld.data.world import EmbeddedWorld, WorldConfig, curation, split_identity
from mapworld.data.world.config import CurationRules
from mapworld.data.world.generator import FUTURE_K
from mapworld.data.world.traffic import DT, K_NOW
from mapworld.metrics.reference import constant_velocity

CONFIG = WorldConfig(val_curated_size=12, test_curated_size=4)


@pytest.fixture(scope="module")
def world():
    return EmbeddedWorld(CONFIG, "tiny")


def _scores(world, plan, roll, ego, sim, agents) -> tuple[np.ndarray, float]:
    """PDMS of the two extrapolations and of the expert, as a test recomputes them from the draw."""
    origin = ego[K_NOW]
    scene = world.scene_context(plan, sim, roll, agents, ego, origin)
    plans = np.concatenate([curation.extrapolations(world.ego_status(plan, roll, ego, K_NOW)),
                            poses_to_local(ego[FUTURE_K], origin)[None]])
    pdms = curation.plan_pdms(plans, scene)
    return pdms[:2], float(pdms[2])


def test_a_scene_that_constant_velocity_solves_is_filtered():
    cruising = EmbeddedWorld(WorldConfig(scenario_weights={"cruise": 1.0}), "tiny")
    for i in range(10):
        plan, sim, roll, agents, ego, _ = cruising.draw("val", i)
        sample = cruising.sample("val", i, (plan, sim, roll, agents, ego, _))
        cv = constant_velocity(torch.as_tensor(sample["features"]["ego_status"])[None])[0].numpy()
        np.testing.assert_allclose(curation.extrapolations(sample["features"]["ego_status"])[0], cv, atol=1e-6)
        cv_pdms = curation.plan_pdms(cv[None], sample["scene"])[0]
        if cv_pdms >= CONFIG.curation.solved_pdms:
            assert cruising.curate(plan, sim, roll, agents, ego, decision=False) is None
            assert curation.filter_verdict(np.array([cv_pdms, 0.0]), 1.0, 0.8, 0.8) == "solved_by_extrapolation"
            break
    else:
        pytest.fail("no cruise scene among 10 that constant velocity solves")
    assert curation.filter_verdict(np.array([0.5, 0.6]), 0.7, 0.8, 0.8) == "expert_low"
    assert curation.filter_verdict(np.array([0.5, 0.6]), 0.9, 0.8, 0.8) is None


def test_constant_acceleration_and_yaw_rate_extrapolation():
    status = np.array([0, 1, 0, 0, 10.0, 0, -2.0, 10.0 * 0.1], np.float32)  # 10 m/s, -2 m/s^2, 0.1 rad/s
    cv, ca = curation.extrapolations(status)
    np.testing.assert_allclose(cv[:, 0], 10.0 * np.arange(1, 9) * 0.5)
    np.testing.assert_allclose(ca[:, 2], 0.1 * np.arange(1, 9) * 0.5, atol=1e-6)
    # travelled distance: the integral of max(10 - 2 t, 0) -> 25 m once stopped at 5 s (4 s: 24 m)
    path = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(np.vstack([[0, 0], ca[:, :2]]), axis=0).T))])
    assert path[-1] == pytest.approx(24.0, abs=0.3)


def test_kept_scenes_pass_the_filter_and_decision_points_meet_the_definition(world):
    slots = [world.decision_slot("val_curated", i) for i in range(CONFIG.val_curated_size)]
    assert 0 < sum(slots) < len(slots)  # both kinds of slot among 12 (share 0.5)
    rules = CONFIG.curation
    seen_decision = 0
    ordinary, decision = [i for i, d in enumerate(slots) if not d], [i for i, d in enumerate(slots) if d]
    for i in ordinary[:1] + decision[:2]:
        plan, sim, roll, agents, ego, _ = world.draw("val_curated", i)
        info = plan.info["curation"]
        assert info["decision_slot"] == slots[i] and info["candidates"] >= 1
        extrapolated, expert_pdms = _scores(world, plan, roll, ego, sim, agents)
        assert extrapolated.max() < rules.solved_pdms and expert_pdms >= rules.expert_min_pdms
        if not slots[i]:
            assert info["cause"] == ""
            continue
        seen_decision += 1
        assert info["cause"] in curation.CAUSES
        # the definition, recomputed from the rollout: calm at t = 0 ...
        heading = np.unwrap(ego[:, 2])
        assert abs(roll.a[0, K_NOW]) < 0.3 and abs((heading[K_NOW + 1] - heading[K_NOW - 1]) / (2 * DT)) < 0.02
        # ... then within 4 s a brake of 2 m/s^2, a turn or a lane change ...
        window = slice(K_NOW + 1, K_NOW + 41)
        brakes = roll.a[0, window].min() <= -2.0
        turns = np.abs(heading[K_NOW:K_NOW + 41] - heading[K_NOW]).max() > np.radians(30)
        s0, s4 = roll.s[0, K_NOW], roll.s[0, K_NOW + 40]
        changes = any(s0 <= c <= s4 for c, _ in plan.scene.vehicles[0].path.changes)
        assert brakes or turns or changes
        # ... and its cause within the rule's range at t = 0
        if info["cause"] == "junction":
            assert min(j.distance(shapely.Point(*ego[K_NOW, :2])) for j in plan.scene.roadmap.intersections) <= rules.cause_range
        elif info["cause"] == "red_light":
            lights = [plan.scene.roadmap.lanes[lane].light for lane, *_ in plan.scene.vehicles[0].path.intervals]
            assert any(light and plan.scene.light_states[light, K_NOW] != 0 for light in lights)
        else:  # a vehicle or an obstacle ahead in the ego's lane
            local = to_local(agents.boxes[K_NOW, :, :2], ego[K_NOW])
            ahead = (local[:, 0] > 0) & (np.abs(local[:, 1]) < 2.5) & (np.hypot(*local.T) <= rules.cause_range)
            assert (ahead & agents.valid[K_NOW]).any()
    assert seen_decision >= 1


def test_curated_splits_are_deterministic_disjoint_and_identified(world):
    again = EmbeddedWorld(CONFIG, "tiny")
    a, b = world.sample("test_curated", 1), again.sample("test_curated", 1)
    assert a["meta"]["token"] == b["meta"]["token"] and a["meta"]["split"] == "test_curated"
    np.testing.assert_array_equal(a["scene"]["expert_future"], b["scene"]["expert_future"])
    np.testing.assert_array_equal(a["targets"]["trajectory"], b["targets"]["trajectory"])
    tokens = {s: {world.token(s, i) for i in range(4)}
              for s in ("train", "val", "test", "train_curated", "val_curated", "test_curated")}
    names = list(tokens)
    for i, x in enumerate(names):
        for y in names[i + 1:]:
            assert not tokens[x] & tokens[y], (x, y)
    uncurated = {world.sample("test", i)["scene"]["expert_future"].tobytes() for i in range(4)}
    assert a["scene"]["expert_future"].tobytes() not in uncurated
    # the rules are the curated splits' identity, and only theirs
    stricter = dataclasses.replace(CONFIG, curation=CurationRules(solved_pdms=0.7))
    assert split_identity(CONFIG, "test_curated", "tiny") != split_identity(stricter, "test_curated", "tiny")
    assert split_identity(CONFIG, "test", "tiny") == split_identity(stricter, "test", "tiny")
    assert split_identity(CONFIG, "test_curated", "tiny") != split_identity(CONFIG, "test", "tiny")
    # a training split carries no evaluation keys, curated or not
    assert "prev" not in EmbeddedWorld(WorldConfig(train_curated_size=1), "tiny").sample("train_curated", 0)["features"]


def test_bad_curation_rules_name_the_field():
    with pytest.raises(ValueError, match=r"curation\.decision_share=1\.5"):
        WorldConfig(curation=CurationRules(decision_share=1.5))
    with pytest.raises(ValueError, match=r"curation\.max_candidates"):
        WorldConfig(curation={"max_candidates": 0})
    impossible = EmbeddedWorld(WorldConfig(curation=CurationRules(solved_pdms=0.0, max_candidates=2)), "tiny")
    with pytest.raises(RuntimeError, match=r"split='val_curated' index=0 .*curation\.max_candidates"):
        impossible.sample("val_curated", 0)


def test_a_manifest_gives_the_scenes_curation_gives_and_a_stale_one_is_ignored(tmp_path, capsys, monkeypatch):
    """``mapworld data curate`` writes each slot's kept candidate; a world reading the manifest draws the
    same scenes without redrawing candidates; one written for other rules is not used; a manifest whose
    slot names an invalid candidate fails, naming the file and the command that rebuilds it."""
    from helpers import run_cli

    done = run_cli(capsys, "data", "curate", "--split", "test_curated", "--n", "3", "--to", str(tmp_path), "--workers", "1", "--quiet")
    assert done.returncode == 0 and '"slots": 3' in done.stdout
    computed = EmbeddedWorld(CONFIG, "tiny", curation_manifests=False)
    rows = curation.manifest_entries(CONFIG, "test_curated", tmp_path)
    assert rows == [computed.curated_slot("test_curated", i) for i in range(3)]
    reader = EmbeddedWorld(CONFIG, "tiny", curation_manifests=tmp_path)
    monkeypatch.setattr(reader, "curate", lambda *a: pytest.fail("a manifest's slot was curated again"))
    a, b = reader.sample("test_curated", 2), computed.sample("test_curated", 2)
    assert a["meta"]["token"] == b["meta"]["token"]
    np.testing.assert_array_equal(a["scene"]["expert_future"], b["scene"]["expert_future"])
    stricter = dataclasses.replace(CONFIG, curation=CurationRules(solved_pdms=0.7))
    assert curation.manifest_entries(stricter, "test_curated", tmp_path) is None
    slot0 = reader.decision_slot("test_curated", 0)
    invalid = next(c for c in range(40) if reader._candidate("test_curated", 0, c, slot0) is None)
    curation.write_manifest(CONFIG, "test_curated", [[invalid, ""]] + rows[1:], tmp_path)
    path = curation.manifest_path("test_curated", tmp_path)
    with pytest.raises(RuntimeError, match=rf"{path}: slot 0 names candidate {invalid}, .*mapworld data curate --split test_curated"):
        EmbeddedWorld(CONFIG, "tiny", curation_manifests=tmp_path).draw("test_curated", 0)


def test_the_shipped_manifests_are_the_default_worlds_curation():
    """The package's manifests (``mapworld data curate``) hold what the default world's curation keeps: at
    least 1 000 validation slots (a validation subset of 500 fits), the whole 2 000-scene test split and the
    5 000 training scenes protocol 3 trains on."""
    computed = EmbeddedWorld(WorldConfig(), "tiny", curation_manifests=False)
    for split, size in (("val_curated", 1000), ("test_curated", 2000), ("train_curated", 5000)):
        rows = curation.manifest_entries(WorldConfig(), split)
        assert rows is not None and len(rows) >= size, split
        last = len(rows) - 1  # the manifest's newest slot, recomputed (the test above covers the mechanism)
        assert rows[last] == computed.curated_slot(split, last), split
