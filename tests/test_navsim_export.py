"""The NAVSIM export as the official devkit reads it: pickles numpy 1 can load, a real navsim scene
filter with the frames v2's EC needs; and ``mapworld data verify-navsim`` naming what the devkit
would reject (invalid map geometry included)."""

import pickle
import shutil
import subprocess
import sys

import numpy as np
import pytest
import shapely
import yaml
from pyproj import Transformer

from mapworld.data.navsim.export import CURRENT, export_world
from mapworld.data.navsim.logs import numpy_2_references
from mapworld.data.navsim.source import NavsimSource
from mapworld.data.navsim.verify import verify_root
from mapworld.data.world import EmbeddedWorld, WorldConfig

N = 24  # val samples; their maps hold lane groups that rounding in UTM makes invalid


@pytest.fixture(scope="module")
def world():
    return EmbeddedWorld(WorldConfig(seed=0), "tiny", sensors=False)


@pytest.fixture(scope="module")
def exported(world, tmp_path_factory):
    root = tmp_path_factory.mktemp("export")
    export_world(world, "val", range(N), root, sensors=False)
    return root


def test_every_log_pickle_loads_without_numpy_2_names(exported):
    """navsim and nuplan-devkit pin numpy 1.23, which cannot import ``numpy._core`` (numpy 2's)."""
    logs = sorted((exported / "navsim_logs" / "val").glob("*.pkl"))
    assert len(logs) == N
    for path in logs:
        data = path.read_bytes()
        assert numpy_2_references(data) == [], path
        frames = pickle.loads(data)
        assert isinstance(frames[CURRENT]["anns"]["gt_boxes"], np.ndarray)
    assert numpy_2_references(pickle.dumps(frames)) != []  # the scan sees what numpy 2's own pickler writes


def test_verify_navsim_finds_the_invalid_lane_groups_the_export_still_writes(exported):
    """Known and not yet fixed (docs/navsim.md): unions of touching lane polygons that rounding in UTM
    makes self-intersecting. A repair closes the world's zero-width seams that its own rasters keep,
    so it waits for the one raster convention; until then verify-navsim names every such feature."""
    report = verify_root(exported)
    assert report["geometries_checked"] > 500
    invalid = [p for p in report["problems"] if " is invalid " in p]
    assert invalid and all("'lane_groups_polygons'" in p or "'lane_group_connectors'" in p for p in invalid)
    assert not [p for p in report["problems"] if " is invalid " not in p]  # pickles and filter are fine


def test_the_scene_filter_is_navsims_and_holds_the_frames_v2s_ec_pairs(world, exported):
    """navsim's navtest.yaml layout; each sample's token, then its log's frame 0.5 s earlier (v2's
    ``infer_start_adjacent_mapping`` pairs adjacent scored tokens of a log)."""
    f = yaml.safe_load((exported / "tokens.yaml").read_text())
    assert f["_target_"] == "navsim.common.dataclasses.SceneFilter" and f["_convert_"] == "all"
    assert (f["num_history_frames"], f["num_future_frames"], f["frame_interval"], f["has_route"]) == (4, 10, 1, True)
    assert f["log_names"] == [f"mapworld-val-{i:06d}" for i in range(N)]
    current, earlier = f["tokens"][:N], f["tokens"][N:]
    assert current == [world.token("val", i) for i in range(N)] and len(earlier) == N
    for i, token in enumerate(earlier):
        frames = pickle.loads((exported / "navsim_logs" / "val" / f"mapworld-val-{i:06d}.pkl").read_bytes())
        assert frames[CURRENT - 1]["token"] == token and frames[CURRENT]["token"] == current[i]
        assert frames[CURRENT]["timestamp"] - frames[CURRENT - 1]["timestamp"] == 500_000
    source = NavsimSource({"val": {"logs": "val", "tokens": str(exported / "tokens.yaml")}}, profile="tiny",
                          sensors=False, data_root=str(exported), maps_root=str(exported / "maps"))
    tokens = [ref.token for ref in source.scenes("val")]
    assert tokens == current + earlier  # the world samples first, in order
    assert verify_root(exported)["ec_nan_tokens"] == N  # the earlier frames' own predecessors are not scored


def test_verify_navsim_names_the_file_and_object_the_devkit_would_reject(exported, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(exported, bad)
    log = bad / "navsim_logs" / "val" / "mapworld-val-000003.pkl"
    log.write_bytes(pickle.dumps(pickle.loads(log.read_bytes())))  # numpy 2's own pickler
    location = "us-nv-las-vegas-strip"
    bow_tie = shapely.Polygon([(664000, 3990000), (664010, 3990010), (664010, 3990000), (664000, 3990010)])
    to_stored = Transformer.from_crs("EPSG:32611", "EPSG:4326", always_xy=True)
    stored = shapely.transform(bow_tie, lambda xy: np.stack(to_stored.transform(xy[:, 0], xy[:, 1]), 1))
    gpkg = next((bad / "maps" / location).glob("*/map.gpkg"))
    from pyogrio import raw

    raw.write(str(gpkg), np.array([shapely.to_wkb(stored)], dtype=object), [], [], layer="walkways", driver="GPKG",
              geometry_type="Polygon", crs="EPSG:4326", append=True)
    fid = int(raw.read(str(gpkg), layer="walkways", return_fids=True, read_geometry=False)[1].max())
    f = yaml.safe_load((bad / "tokens.yaml").read_text())
    f["tokens"] = f["tokens"][:N]  # the frames 0.5 s earlier left out
    (bad / "tokens.yaml").write_text(yaml.safe_dump(f))
    run = subprocess.run([sys.executable, "-m", "mapworld", "data", "verify-navsim", str(bad)],
                         capture_output=True, text=True)
    assert run.returncode == 1, run.stderr[-2000:]
    problems = "\n".join(yaml.safe_load(run.stdout)["problems"])
    assert f"{log}: references 'numpy._core.multiarray'" in problems
    assert f"{gpkg}: layer 'walkways' fid {fid} is invalid as stored (Self-intersection" in problems
    assert f"layer 'walkways' fid {fid} is invalid in EPSG:32611" in problems
    assert "No objects to concatenate" in problems and "tokens.yaml" in problems
    assert problems.count("walkways") == 2  # as stored and reprojected; nothing else is new
    assert "mapworld-val-000003.pkl" in problems and problems.count(".pkl:") == 1
