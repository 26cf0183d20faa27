"""The DrivingScore metric (DDP-safe states, per-scene CSV and JSON) and properties of the scores."""

import csv
import json
import math
import multiprocessing as mp
import os
import socket

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mapworld.data.contract import collate, to_torch
from mapworld.data.world import EmbeddedWorld, WorldConfig
from mapworld.metrics.pdms import V1_KEYS, V2_KEYS, v1_aggregate, v2_aggregate
from mapworld.metrics.reference import constant_velocity, reference_plan
from mapworld.metrics.scorer import SCORER_VERSION, DrivingScore, score_plans

N = 8


@pytest.fixture(scope="module")
def batch():
    world = EmbeddedWorld(WorldConfig(), "tiny")
    return collate([to_torch(world.sample("val", i)) for i in range(N)])


def _update(metric, batch, rows):
    sub = {g: ({k: (v[rows] if isinstance(v, torch.Tensor) else [v[i] for i in rows]) if not isinstance(v, dict)
                else {kk: vv[rows] for kk, vv in v.items()} for k, v in batch[g].items()})
           for g in ("features", "targets", "scene", "meta")}
    plan, earlier, _ = reference_plan("human", sub)
    metric.update(plan, sub["scene"], sub["meta"], prev_plan=earlier, prev_state=sub["features"]["prev"]["ego_state"])


def test_merged_states_equal_one_pass(batch):
    whole, left, right = DrivingScore(), DrivingScore(), DrivingScore()
    _update(whole, batch, list(range(N)))
    _update(left, batch, list(range(N // 2)))
    _update(right, batch, list(range(N // 2, N)))
    left.merge_state(right)
    a, b = whole.compute(), left.compute()
    assert a.keys() == b.keys() and all(torch.allclose(a[k], b[k], equal_nan=True) for k in a)
    assert sorted(r["token"] for r in left.rows()) == sorted(batch["meta"]["token"])


def test_every_batch_gets_epdms_including_the_first(batch):
    """Regression: the EPDMS switch once shared its name with the per-scene EPDMS state, so the
    first update of every evaluation (an empty state list is falsy) was scored without EPDMS."""
    metric = DrivingScore()
    _update(metric, batch, list(range(N // 2)))
    _update(metric, batch, list(range(N // 2, N)))
    rows = metric.rows()
    assert len(rows) == N and all(not math.isnan(r["epdms"]) and not math.isnan(r["v2_nc"]) for r in rows)
    plan, earlier, _ = reference_plan("human", batch)
    direct = score_plans(plan, batch["scene"], earlier, batch["features"]["prev"]["ego_state"])
    assert [r["epdms"] for r in rows] == pytest.approx(direct["epdms"].tolist())
    assert not math.isnan(float(metric.compute()["epdms"]))


def test_pdms_alone_equals_the_pdms_of_a_full_scoring(batch):
    """Validation scores PDMS alone (no earlier-frame plan, no EPDMS); its values are the test's PDMS."""
    plan = constant_velocity(batch["scene"]["ego_state"]) + 0.3 * torch.randn(N, 8, 3, generator=torch.Generator()
                                                                                 .manual_seed(0)).clamp(-1, 1)
    earlier, _ = reference_plan("human", batch)[1:]
    alone = score_plans(plan, batch["scene"], epdms=False)
    full = score_plans(plan, batch["scene"], earlier, batch["features"]["prev"]["ego_state"])
    assert torch.equal(alone["pdms"], full["pdms"]) and alone["pdms"].std() > 0
    assert all(torch.equal(alone[k], full[k]) for k in V1_KEYS)
    assert "epdms" not in alone and "epdms" in full


def test_per_scene_csv_and_summary(batch, tmp_path):
    m = DrivingScore()
    _update(m, batch, list(range(N)))
    csv_path, json_path = m.write(tmp_path / "run", {"planner": "human"})
    rows = list(csv.DictReader(open(csv_path)))
    assert [r["token"] for r in rows] == list(batch["meta"]["token"])
    assert list(rows[0]) == ["token", "scenario_type", *V1_KEYS, *V2_KEYS, "reason"]
    summary = json.load(open(json_path))
    assert summary["scenes"] == N and summary["planner"] == "human"
    assert summary["scorer_version"] == SCORER_VERSION  # tables refuse to mix records of other versions
    assert summary["pdms"] == pytest.approx(np.mean([float(r["pdms"]) for r in rows]), abs=1e-5)
    assert sorted(os.listdir(tmp_path / "run")) == ["per_scene.csv", "summary.json"]  # no temporary left


def _ddp_worker(rank, port, batch, queue):
    import torch.distributed as dist

    torch.set_num_threads(1)
    dist.init_process_group("gloo", init_method=f"tcp://127.0.0.1:{port}", rank=rank, world_size=2)
    m = DrivingScore()
    _update(m, batch, list(range(rank, N, 2)))  # each process scores every other scene
    result = {k: float(v) for k, v in m.compute().items()}
    with m.sync_context(should_sync=True):
        tokens = [r["token"] for r in m.rows()]
    queue.put((rank, result, tokens))
    dist.destroy_process_group()


def test_ddp_with_gloo_sees_every_scene(batch):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ctx = mp.get_context("spawn")  # a forked child of a multi-threaded torch parent can hang
    queue = ctx.Queue()
    procs = [ctx.Process(target=_ddp_worker, args=(r, port, batch, queue)) for r in range(2)]
    for p in procs:
        p.start()
    results = dict((r, (res, tok)) for r, res, tok in (queue.get(timeout=180) for _ in procs))
    for p in procs:
        p.join(timeout=60)
        assert p.exitcode == 0
    single = DrivingScore()
    _update(single, batch, list(range(N)))
    expected = {k: float(v) for k, v in single.compute().items()}
    for rank in (0, 1):
        res, tokens = results[rank]
        assert sorted(tokens) == sorted(batch["meta"]["token"])
        assert all(math.isclose(res[k], expected[k], abs_tol=1e-9) or (math.isnan(res[k]) and math.isnan(expected[k]))
                   for k in expected)


unit = st.floats(0.0, 1.0)
sub_score = st.fixed_dictionaries({
    "nc": st.sampled_from([0.0, 0.5, 1.0]), "dac": st.sampled_from([0.0, 1.0]), "ddc": st.sampled_from([0.0, 0.5, 1.0]),
    "tlc": st.sampled_from([0.0, 1.0]), "ttc_v1": st.sampled_from([0.0, 1.0]), "ttc_v2": st.sampled_from([0.0, 1.0]),
    "c": st.sampled_from([0.0, 1.0]), "lk": st.sampled_from([0.0, 1.0]), "hc": st.sampled_from([0.0, 1.0]),
    "progress": st.floats(0.0, 80.0)})


def _t(d):
    return {k: torch.tensor([v], dtype=torch.float64) for k, v in d.items()}


@settings(max_examples=200, deadline=None, derandomize=True)
@given(sub_score, st.sampled_from(list(V1_KEYS[:-1]) + ["ddc", "tlc", "lk", "hc", "ec"]), st.floats(5.0, 100.0), unit)
def test_scores_are_monotone_in_every_sub_score(s, name, best, ec):
    key = {"v1_nc": "nc", "v1_dac": "dac", "v1_ttc": "ttc_v1", "v1_c": "c", "v1_ep": "progress"}.get(name, name)
    best = max(best, s["progress"])
    lo, hi = dict(s), dict(s)
    if key == "progress":
        hi["progress"] = min(best, s["progress"] + 10.0)
    elif key != "ec":
        lo[key], hi[key] = 0.0, 1.0
    ec_lo, ec_hi = (0.0, 1.0) if key == "ec" else (ec, ec)
    b = torch.tensor([best], dtype=torch.float64)
    assert v1_aggregate(_t(lo), b)["pdms"] <= v1_aggregate(_t(hi), b)["pdms"] + 1e-12
    assert (v2_aggregate(_t(lo), b, ec=torch.tensor([ec_lo], dtype=torch.float64))["epdms"]
            <= v2_aggregate(_t(hi), b, ec=torch.tensor([ec_hi], dtype=torch.float64))["epdms"] + 1e-12)
    for r in (v1_aggregate(_t(s), b), v2_aggregate(_t(s), b)):
        assert all(0.0 <= float(v) <= 1.0 for k, v in r.items() if not math.isnan(float(v)))


@pytest.fixture(scope="module")
def invariance_worlds():
    return EmbeddedWorld(WorldConfig(), "tiny")


@settings(max_examples=6, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.integers(0, 11), st.floats(-math.pi, math.pi), st.floats(-5e3, 5e3), st.floats(-5e3, 5e3))
def test_scores_do_not_depend_on_where_the_world_lies(invariance_worlds, index, theta, tx, ty):
    """Rotate and translate the whole world before the sample (rasters included) is built."""
    moved = EmbeddedWorld(WorldConfig(), "tiny", global_frame=(theta, tx, ty))
    results = []
    for world in (invariance_worlds, moved):
        b = collate([to_torch(world.sample("val", index))])
        plans = torch.cat([b["targets"]["trajectory"].double(), constant_velocity(b["features"]["ego_status"])])
        scene = {k: torch.cat([v, v]) if isinstance(v, torch.Tensor) else v for k, v in b["scene"].items()}
        results.append(score_plans(plans, scene))
    for k in V1_KEYS + V2_KEYS[:-2] + ("epdms",):
        assert torch.allclose(results[0][k], results[1][k], atol=1e-6), k
