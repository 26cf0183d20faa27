"""The NAVSIM reader on a tiny data root in NAVSIM's layout (tests/navsim_fixture.py)."""

from __future__ import annotations

import pickle
from pathlib import Path

import navsim_fixture as nf
import numpy as np
import pytest
import torch

from mapworld.core.profiles import get_profile
from mapworld.data.navsim import features as F
from mapworld.data.navsim import maps
from mapworld.data.navsim.logs import DataRoots, NavsimDataError, load_log, scene_windows
from mapworld.data.navsim.pcd import PCDError, read_pcd, write_pcd
from mapworld.data.navsim.source import NavsimSource

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def navsim_root(tmp_path_factory):
    return nf.build(tmp_path_factory.mktemp("navsim"))


def source(root, **kwargs):
    return NavsimSource({"train": "mini", "val": "mini", "test": "mini"}, profile="tiny", data_root=str(root["data"]),
                        maps_root=str(root["maps"]), **kwargs)


def test_binary_pcd_as_the_devkit_parses_it(tmp_path):
    cloud = np.arange(18, dtype=np.float32).reshape(6, 3)
    write_pcd(tmp_path / "a.pcd", cloud)
    np.testing.assert_array_equal(read_pcd(tmp_path / "a.pcd"), cloud)
    # the devkit's variant: comment lines, mixed field types, trailing zero bytes after the records
    records = np.array([(1.5, -2.0, 0.25, 7, 3, 1)], dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f8"),
                                                          ("intensity", "<u1"), ("ring", "<u2"), ("lidar_info", "<i4")])
    header = ("# .PCD v0.7\nVERSION 0.7\nFIELDS x y z intensity ring lidar_info\nSIZE 4 4 8 1 2 4\n"
              "TYPE F F F U U I\nCOUNT 1 1 1 1 1 1\nWIDTH 1\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 1\nDATA binary\n")
    (tmp_path / "b.pcd").write_bytes(header.encode() + records.tobytes() + b"\0" * 16)
    np.testing.assert_array_equal(read_pcd(tmp_path / "b.pcd")[:, 0], [1.5, -2.0, 0.25, 7, 3, 1])
    (tmp_path / "c.pcd").write_bytes(header.replace("DATA binary", "DATA ascii").encode())
    with pytest.raises(PCDError, match=r"c\.pcd: DATA ascii"):
        read_pcd(tmp_path / "c.pcd")
    (tmp_path / "d.pcd").write_bytes(header.encode() + records.tobytes()[:5])
    with pytest.raises(PCDError, match=r"d\.pcd: 1 points need 23 bytes, the file holds 5"):
        read_pcd(tmp_path / "d.pcd")


def test_lidar_feature_of_a_known_cloud(tmp_path):
    # paper profile: 4 px / m over +-32 m; cell (i, j) = floor((x + 32) * 4), floor((y + 32) * 4)
    pts = [(1.0, 2.0, 1.0)] * 2 + [(-5.1, 0.3, 0.5)] * 7 + [(3.0, 3.0, 0.1), (3.0, 3.0, 150.0), (40.0, 0.0, 1.0)]
    cloud = np.zeros((6, len(pts)), np.float32)
    cloud[:3] = np.array(pts, np.float32).T
    write_pcd(tmp_path / "MergedPointCloud" / "t.pcd", cloud)
    feature = F.lidar_feature({"lidar_path": "MergedPointCloud/t.pcd", "token": "t"}, tmp_path, get_profile("paper"))
    assert feature.shape == (1, 256, 256)
    assert feature[0, 132, 136] == pytest.approx(2 / 5)  # two points above 0.2 m
    assert feature[0, 107, 129] == pytest.approx(1.0)  # seven points, clipped at 5
    assert feature[0, 140, 140] == 0  # z = 0.1 is below the split, z = 150 above the 100 m cut
    assert feature.sum() == pytest.approx(2 / 5 + 1.0)  # x = 40 m is outside the grid


def test_bev_map_of_the_known_polygons(navsim_root):
    # ego on lane 100 at x = 10 m heading +x (y = -1.75): lanes 100-102 cover local y -1.75 ... 8.75 for
    # local x < 50, the walkway 8.75 ... 11.75, centerlines at local y 0, 3.5, 7; the car park is not painted.
    nuplan_map = maps.NuPlanMap(navsim_root["maps"], nf.LOCATION)
    pose = np.array([nf.ORIGIN[0] + 10.0, nf.ORIGIN[1] - 1.75, 0.0])
    bev = F.bev_map_layers(nuplan_map, pose, get_profile("paper"))
    assert bev.shape == (128, 256)

    def at(x, y):  # NAVSIM's pixel: row x / 0.25, column y / 0.25 + 128
        return bev[int(x / 0.25), int(y / 0.25 + 128)]

    assert at(10.1, -1.0) == 1 and at(20.0, 5.0) == 1 and at(20.0, 1.5) == 1
    assert at(10.1, -2.5) == 0  # car park
    assert at(5.0, 10.0) == 2  # walkway
    assert at(12.0, 0.0) == 3 and at(12.0, 3.5) == 3 and at(12.0, 7.0) == 3  # baseline paths, 2 px
    assert at(12.0, -12.0) == 0


def test_samples_follow_the_contract_and_the_logs(navsim_root):
    src = source(navsim_root)
    # two logs of 16 frames, windows of 4 + 10 frames every frame (navtrain / navtest's frame_interval 1)
    assert len(src.scenes("val")) == 6
    sample = src.dataset("val")[0]  # validated against the contract (K = 1: the logged future)
    traj = sample["targets"]["trajectory"].numpy()
    # log 0 drives at 6 m/s along +x, heading 0.02 sin(0.3 t): x advances 3 m a frame
    np.testing.assert_allclose(np.hypot(*np.diff(np.vstack([[0, 0], traj[:, :2]]), axis=0).T), 3.0, atol=0.01)
    assert torch.equal(sample["targets"]["alt_trajectories"][0], sample["targets"]["trajectory"])
    scene = sample["scene"]
    # the route follows lane 100's baseline, then connector 200 and lane 103 (y = -1.75 in UTM)
    route = scene["route"][scene["route_valid"]].numpy()
    yaw = 0.02 * np.sin(0.3 * 1.5)  # the ego's heading at the current frame (t = 1.5 s)
    lateral = np.sin(yaw) * route[:, 0] + np.cos(yaw) * route[:, 1]  # global y relative to the ego's lane
    assert route[:, 0].max() > 150 and np.abs(lateral).max() < 0.01
    # connector 200 is on the route and red until frame 9: light 1 red for (9 - 3) frames = 3 s
    assert scene["light_red"][0].sum() == 30 and scene["light_red"][1:].sum() == 0
    # the lead car (x = 25 + 8 t) is 26 m ahead of the ego (x = 2 + 6 t) at t = 1.5 s; in the t = 0 frame it
    # moves 8 m/s: 30 m at +0.5 s, 31.6 m at +0.7 s (interpolated between frames)
    boxes, valid = scene["agent_boxes"].numpy(), scene["agent_valid"].numpy()
    lead = int(np.argmin(np.where(valid[0], np.abs(boxes[0, :, 0] - 26.0), 1e3)))
    assert scene["agent_class"][lead] == 1 and scene["agent_moving"][0, lead]
    np.testing.assert_allclose(boxes[[0, 5, 7], lead, 0], [26.0, 30.0, 31.6], atol=0.05)
    np.testing.assert_allclose(boxes[0, lead, 3:], [4.5, 1.9], atol=1e-5)
    # the parked car appears at frame 6 (1.5 s after the current frame 3): valid from step 15
    late = [j for j in range(64) if scene["agent_valid"][:, j].any() and not scene["agent_valid"][0, j]]
    assert len(late) == 1 and int(scene["agent_valid"][:, late[0]].float().argmax()) == 15
    assert scene["speed_limit"].item() == pytest.approx(13.4)
    assert scene["ego_state"][3] == pytest.approx(6.0)
    # the devkit's initial state (navsim's ego_status_to_ego_state): no steering, steering rate, yaw rate
    assert torch.all(scene["ego_state"][7:] == 0) and torch.all(scene["ego_past_states"][:, 7:] == 0)


def test_extended_comfort_pairs_follow_the_scored_frames():
    """navsim's ``infer_start_adjacent_mapping``: a token has EC only if its log's frame 0.5 s earlier
    is scored too."""
    from mapworld.data.navsim.source import SceneRef, paired_with_earlier_frames

    a, b = Path("a.pkl"), Path("b.pkl")
    refs = [SceneRef(a, 5, "t5"), SceneRef(a, 6, "t6"), SceneRef(a, 8, "t8"), SceneRef(b, 7, "u7"), SceneRef(a, 4, "t4")]
    assert [r.prev_scored for r in paired_with_earlier_frames(refs)] == [True, True, False, False, False]


def test_the_logged_expert_scores_as_a_compliant_driver(navsim_root):
    from mapworld.data.contract import collate
    from mapworld.metrics.scorer import score_plans

    ds = source(navsim_root).dataset("test")
    batch = collate([ds[i] for i in range(len(ds))])
    scores = score_plans(batch["targets"]["trajectory"], batch["scene"], human_penalty_filter=False)
    for key in ("v1_nc", "v1_dac", "v2_tlc", "v2_ddc", "v2_lk"):
        assert torch.all(scores[key] == 1.0), key


def test_bad_data_roots_are_named(navsim_root, tmp_path, monkeypatch):
    monkeypatch.delenv("OPENSCENE_DATA_ROOT", raising=False)
    with pytest.raises(NavsimDataError, match="OPENSCENE_DATA_ROOT is not set"):
        DataRoots.resolve(None, str(navsim_root["maps"]))
    roots = DataRoots.resolve(str(navsim_root["data"]), str(navsim_root["maps"]))
    log = sorted(roots.logs("mini").glob("*.pkl"))[0]
    frames = pickle.loads(log.read_bytes())
    # a frame dict without a key: the key and the log are named
    broken = tmp_path / "data" / "navsim_logs" / "mini"
    broken.mkdir(parents=True)
    del frames[5]["ego_dynamic_state"]
    (broken / log.name).write_bytes(pickle.dumps(frames))
    bad_roots = DataRoots(tmp_path / "data", roots.maps)
    with pytest.raises(NavsimDataError, match=rf"{log.name} frame 5 .*lacks 'ego_dynamic_state'"):
        load_log(broken / log.name, bad_roots)
    with pytest.raises(NavsimDataError, match="outside OPENSCENE_DATA_ROOT"):
        load_log(broken / log.name, roots)  # pickles load only from the configured root
    with pytest.raises(NavsimDataError, match="not a nuPlan map location"):
        maps.NuPlanMap(roots.maps, "us-ca-nowhere")
    tokens = tmp_path / "tokens.txt"
    tokens.write_text("deadbeefdeadbeef\n")
    src = NavsimSource({"test": {"logs": "mini", "tokens": str(tokens)}}, data_root=str(roots.data),
                       maps_root=str(roots.maps))
    with pytest.raises(NavsimDataError, match="tokens.txt: 1 token.*'deadbeefdeadbeef'"):
        src.scenes("test")


def test_a_missing_sensor_file_names_file_and_token(navsim_root, tmp_path):
    import shutil

    data = tmp_path / "data"
    shutil.copytree(navsim_root["data"], data)
    src = NavsimSource({"test": "mini"}, profile="tiny", data_root=str(data), maps_root=str(navsim_root["maps"]))
    ref = src.scenes("test")[0]
    frame = load_log(ref.log, src.roots)[ref.current]
    (src.roots.sensors("mini") / frame["cams"]["CAM_F0"]["data_path"]).unlink()
    with pytest.raises(NavsimDataError, match=rf"CAM_F0/{ref.token}\.jpg: camera image missing.*token {ref.token}"):
        src.dataset("test")[0]


def test_scene_windows_follow_navsims_filter():
    frames = [{"token": str(i), "roadblock_ids": [] if i == 5 else ["1"]} for i in range(30)]
    assert scene_windows(frames) == [(0, 3), (14, 17)]  # non-overlapping windows of 14, the tail dropped
    windows = scene_windows(frames, frame_interval=1)
    assert len(windows) == 30 - 14 + 1 - 1 and (2, 5) not in windows  # frame 5 has no route


def test_fit_and_test_run_on_navsim_data(navsim_root, tmp_path):
    from mapworld.cli import main

    data = ["--data.init_args.source.class_path=mapworld.data.navsim.source.NavsimSource",
            "--data.init_args.source.init_args.profile=tiny",
            f"--data.init_args.source.init_args.data_root={navsim_root['data']}",
            f"--data.init_args.source.init_args.maps_root={navsim_root['maps']}",
            "--data.init_args.source.init_args.splits={train: mini, val: mini, test: mini}",
            "--data.init_args.batch_size=3", "--data.init_args.num_workers=0",
            f"--trainer.logger.init_args.save_dir={tmp_path}", "--trainer.enable_progress_bar=false"]
    main(["fit", "--config", str(ROOT / "zoo" / "ego_mlp.yaml"), *data, "--trainer.max_epochs=1"])
    ckpt = next(tmp_path.rglob("last.ckpt"))
    main(["test", "--config", str(ROOT / "zoo" / "ego_mlp.yaml"), *data, f"--ckpt_path={ckpt}"])
    import csv

    rows = list(csv.DictReader(next(tmp_path.rglob("test_scores/per_scene.csv")).open()))
    src = source(navsim_root)
    assert [r["token"] for r in rows] == [s.token for s in src.scenes("test")]  # every scene scored, once
    assert all(0.0 <= float(r["pdms"]) <= 1.0 for r in rows)
    # the same checkpoint writes a submission for a split read as logs without annotations
    cfg = tmp_path / "private.yaml"
    cfg.write_text("data:\n  init_args:\n    source:\n      class_path: mapworld.data.navsim.source.NavsimSource\n"
                   f"      init_args:\n        profile: tiny\n        data_root: {navsim_root['data']}\n"
                   f"        maps_root: {navsim_root['maps']}\n"
                   "        splits: {private: {logs: mini, annotated: false}}\n")
    main(["navsim", "submission", "--config", str(ROOT / "zoo" / "ego_mlp.yaml"), "--config", str(cfg),
          "--ckpt", str(ckpt), "--split", "private", "--to", str(tmp_path / "submission.pkl"), "--team-name", "t",
          "--authors", "a", "--email", "e@f.g", "--institution", "i", "--country", "c"])
    assert (tmp_path / "submission.pkl").stat().st_size > 0


def test_the_shipped_navsim_config_trains_with_the_published_recipe(navsim_root, tmp_path, monkeypatch, capsys):
    """configs/navsim.yaml over zoo entries, on the fixture: token lists in navsim's scene-filter layout
    under NAVSIM_DEVKIT_ROOT, data roots from the environment; the recipe sets the published values."""
    from mapworld.cli import main
    from mapworld.data.navsim.source import SCENE_FILTERS
    from mapworld.lightning_cli import lightning_cli

    filters = tmp_path / "navsim_clone" / SCENE_FILTERS
    filters.mkdir(parents=True)
    tokens = [s.token for s in source(navsim_root).scenes("test")]
    (filters / "navtrain.yaml").write_text("num_history_frames: 4\ntokens:\n" + "".join(f"  - '{t}'\n" for t in tokens[:4]))
    (filters / "navtest.yaml").write_text("tokens:\n" + "".join(f"  - '{t}'\n" for t in tokens[4:]))
    monkeypatch.setenv("NAVSIM_DEVKIT_ROOT", str(tmp_path / "navsim_clone"))
    monkeypatch.setenv("OPENSCENE_DATA_ROOT", str(navsim_root["data"]))
    monkeypatch.setenv("NUPLAN_MAPS_ROOT", str(navsim_root["maps"]))
    here = ["--data.init_args.source.init_args.profile=tiny", "--data.init_args.num_workers=0",
            "--data.init_args.source.init_args.splits={navtrain: {logs: mini, tokens: navtrain}, "
            "navtest: {logs: mini, tokens: navtest}}",
            "--trainer.accelerator=cpu", "--trainer.devices=1", "--trainer.precision=32-true",
            f"--trainer.logger.init_args.save_dir={tmp_path}", "--trainer.enable_progress_bar=false"]
    configs = ["--config", str(ROOT / "zoo" / "transfuser.yaml"), "--config", str(ROOT / "configs" / "navsim.yaml")]
    cli = lightning_cli([*configs, *here], run=False)
    assert "recipe: published" in capsys.readouterr().out
    assert (cli.model.lr, cli.model.lr_schedule, cli.trainer.max_epochs, cli.datamodule.batch_size) == \
        (1e-4, "constant", 100, 64)
    assert cli.model.hparams.image_backbone == "resnet34" and cli.model.hparams.profile == "tiny"
    assert len(cli.datamodule.dataset("train")) == 4 and len(cli.datamodule.dataset("test")) == 2
    main(["fit", *configs, *here, "--trainer.max_steps=1", "--trainer.limit_val_batches=1"])
    main(["test", *configs, *here, f"--ckpt_path={next(tmp_path.rglob('last.ckpt'))}"])
    rows = next(tmp_path.rglob("test_scores/per_scene.csv")).read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == tokens[4:]


def test_navsim_feature_cache_reports_failed_tokens_and_resumes(navsim_root, tmp_path):
    import json
    import shutil

    from mapworld.cli import main
    from mapworld.data.cache import CacheError, write_cache

    data = tmp_path / "data"
    shutil.copytree(navsim_root["data"], data)
    src = NavsimSource({"navtrain": "mini"}, profile="tiny", data_root=str(data), maps_root=str(navsim_root["maps"]))
    spec = src.cache_spec("navtrain", shard_size=2)
    victim = src.scenes("navtrain")[3]
    frame = load_log(victim.log, src.roots)[victim.current]
    lidar = src.roots.sensors("mini") / frame["lidar_path"]
    moved = lidar.with_suffix(".bak")
    lidar.rename(moved)
    with pytest.raises(CacheError, match=rf"1 sample\(s\) failed \(first: {victim.token}: .*point cloud missing"):
        write_cache(src.cache_sampler(spec.groups), spec, tmp_path / "cache", workers=2, progress=False)
    report = json.loads((tmp_path / "cache" / "failed.json").read_text())
    assert [f["token"] for f in report["failed"]] == [victim.token] and report["incomplete_shards"] == ["shard-00001"]
    assert sorted(p.name for p in (tmp_path / "cache" / "shards").iterdir()) == ["shard-00000", "shard-00002"]
    assert not (tmp_path / "cache" / "index.json").exists()  # unusable until complete
    moved.rename(lidar)  # the data fixed, a rerun writes the missing shard only
    cfg = tmp_path / "data.yaml"
    cfg.write_text("data:\n  init_args:\n    source:\n      class_path: mapworld.data.navsim.source.NavsimSource\n"
                   f"      init_args:\n        profile: tiny\n        data_root: {data}\n"
                   f"        maps_root: {navsim_root['maps']}\n        splits: {{navtrain: mini}}\n")
    main(["data", "cache", "--config", str(cfg), "--split", "navtrain", "--to", str(tmp_path / "cache"),
          "--shard-size", "2", "--workers", "1", "--quiet"])
    assert not (tmp_path / "cache" / "failed.json").exists()
    cached = NavsimSource({"navtrain": "mini"}, profile="tiny", data_root=str(data), maps_root=str(navsim_root["maps"]),
                          cache={"navtrain": str(tmp_path / "cache")}).dataset("navtrain")
    direct = src.dataset("navtrain")
    for i in (0, 3, 5):
        a, b = cached[i], direct[i]
        assert a["meta"]["token"] == b["meta"]["token"]
        for key in ("lidar", "camera", "ego_status"):
            assert torch.equal(a["features"][key], b["features"][key]), key
        assert torch.equal(a["targets"]["bev_semantic"], b["targets"]["bev_semantic"])


def _stand_in_modules(monkeypatch):
    """navsim's Trajectory and nuplan's TrajectorySampling as plain dataclasses under their module paths."""
    import dataclasses
    import sys
    import types

    @dataclasses.dataclass
    class TrajectorySampling:
        num_poses: int | None = None
        time_horizon: float | None = None
        interval_length: float | None = None

        def __hash__(self):  # nuplan defines one; a dataclass default needs it on Python >= 3.11
            return hash((self.num_poses, self.time_horizon, self.interval_length))

    @dataclasses.dataclass
    class Trajectory:
        poses: np.ndarray
        trajectory_sampling: TrajectorySampling = TrajectorySampling(8, 4.0, 0.5)

    for path, cls in (("navsim.common.dataclasses", Trajectory),
                      ("nuplan.planning.simulation.trajectory.trajectory_sampling", TrajectorySampling)):
        parts = path.split(".")
        for i in range(1, len(parts) + 1):
            monkeypatch.setitem(sys.modules, ".".join(parts[:i]), types.ModuleType(".".join(parts[:i])))
        setattr(sys.modules[path], cls.__name__, cls)
    return Trajectory, TrajectorySampling


def test_submission_has_navsims_pickled_layout(navsim_root, tmp_path, monkeypatch):
    import pickletools

    from mapworld.data.navsim.submission import predict_submission, write_submission
    from mapworld.models import create_model

    unannotated = nf.build(tmp_path / "private", split="private_test_e2e", annotated=False)
    src = NavsimSource({"private_test_e2e": {"logs": "private_test_e2e", "annotated": False}}, profile="tiny",
                       data_root=str(unannotated["data"]), maps_root=str(unannotated["maps"]))
    dataset = src.dataset("private_test_e2e")
    assert "targets" not in dataset[0]  # logs without anns: features only
    model = create_model("transfuser", profile="tiny", image_backbone="resnet18", lidar_backbone="resnet18")
    plans = predict_submission(model, dataset, batch_size=8)
    assert list(plans) == [s.token for s in src.scenes("private_test_e2e")]
    meta = {"team_name": "zoo", "authors": "us", "email": "a@b.c", "institution": "x", "country / region": "y"}
    path = write_submission(tmp_path / "submission.pkl", plans, meta)
    raw = path.read_bytes()
    names = [a for op, a, _ in pickletools.genops(raw) if op.name == "SHORT_BINUNICODE"]
    assert "navsim.common.dataclasses" in names and "numpy.core.multiarray" in names
    assert b"mapworld" not in raw and b"numpy._core" not in raw  # loads where only navsim and numpy 1 exist
    Trajectory, TrajectorySampling = _stand_in_modules(monkeypatch)
    loaded = pickle.loads(raw)
    assert {k: loaded[k] for k in meta} == meta and len(loaded["predictions"]) == 1
    predictions = loaded["predictions"][0]
    assert list(predictions) == list(plans)
    first = predictions[next(iter(plans))]
    assert type(first) is Trajectory and type(first.trajectory_sampling) is TrajectorySampling
    assert vars(first.trajectory_sampling) == {"num_poses": 8, "time_horizon": 4.0, "interval_length": 0.5}
    assert first.poses.dtype == np.float32 and np.array_equal(first.poses, plans[next(iter(plans))])
    with pytest.raises(ValueError, match="'email' is required"):
        write_submission(tmp_path / "bad.pkl", plans, {**meta, "email": ""})
    assert not (tmp_path / "bad.pkl").exists()


EXACT = ("features.ego_status", "features.history", "targets.trajectory", "targets.agent_states",
         "targets.agent_labels", "scene.lane_id", "scene.intersection", "scene.red_light_at_frames",
         "scene.speed_limit", "scene.agent_valid", "scene.agent_boxes_m", "scene.ego_state", "scene.route_m",
         "scene.prev_scored")


@pytest.mark.slow
def test_exported_world_reads_back_as_the_world_produced_it():
    """100 varied val samples without sensors and 8 with: export to a NAVSIM root, read back, compare.

    Exact up to float rounding: everything read from poses, annotations and map ids; within rasterisation
    and interpolation: the rasters (drivable 0.25 m cells), the BEV map (NAVSIM queries a +-32 m square
    that is not turned with the ego, so centerlines near the view's corners can be missing), and the
    10 Hz ego arrays the reader interpolates from 2 Hz frames."""
    from mapworld.data.navsim.roundtrip import round_trip

    report = round_trip(100, profile="tiny")
    a = report["agreement"]
    for key in EXACT:
        assert a[key]["max"] < 1e-5, (key, a[key])
    # repaired lane groups (valid geometry for the devkit) can flip a row of cells along an edge that lies
    # on the sub-pixel rounding boundary (docs/navsim.md): 1.1e-4 of the cells, at most 1.0e-3 of one sample
    assert a["scene.drivable"]["mean"] < 2.5e-4 and a["scene.drivable"]["max"] < 3e-3
    assert a["scene.route_valid"]["max"] <= 0.01  # at most 1 % of a sample's route points, at the ends
    # NAVSIM truncates index coordinates; the world's edges often lie exactly on the 0.25 m lattice, where the
    # export's reprojection (1e-9 m) decides the side: rows of cells along such edges (docs/navsim.md)
    assert a["targets.bev_semantic"]["mean"] < 6e-3 and a["targets.bev_semantic"]["max"] < 0.03
    assert a["targets.future_bev_semantic"]["mean"] < 6e-3
    assert a["targets.future_frame_bev_semantic"]["mean"] < 6e-3  # drawn from the future frame's pose and boxes
    assert a["scene.expert_future_m"]["max"] < 0.25 and a["scene.ego_past_m"]["max"] < 0.25
    assert a["scene.oncoming"]["mean"] < 2.5e-4  # both: outside the route roadblocks' lanes and connectors
    sensors = round_trip(8, profile="tiny", sensors=True)["agreement"]
    assert sensors["features.lidar"]["max"] == 0.0  # the same points, binned the same way
    assert sensors["features.camera"]["max"] < 0.005  # scaled to 1920 x 1080 and back, JPEG quality 95
