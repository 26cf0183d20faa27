"""The NAVSIM export as the official devkit reads it: pickles numpy 1 can load, map geometry valid as
stored and once reprojected, a real navsim scene filter with the frames v2's EC needs; and
``mapworld data verify-navsim`` naming what the devkit would reject."""

import pickle
import shutil

import numpy as np
import pytest
import shapely
import yaml
from helpers import run_cli
from pyproj import Transformer

from mapworld.data.navsim import maps
from mapworld.data.navsim.export import CURRENT, LOCATION_CRS, export_world, map_tables
from mapworld.data.navsim.logs import numpy_2_references
from mapworld.data.navsim.source import NavsimSource
from mapworld.data.navsim.verify import verify_root
from mapworld.data.world import EmbeddedWorld, WorldConfig

N = 24  # val samples; their maps hold lane groups that rounding in UTM makes invalid (repairs happen)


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


def test_every_written_geometry_is_valid_as_stored_and_once_the_devkit_reprojects_it(world, exported):
    report = verify_root(exported)
    assert report["ok"], report["problems"][:3]
    assert report["geometries_checked"] > 500
    # a repair moves no polygon's area by more than 1e-4 m^2, and repairs did happen on these maps
    crs, east, north = LOCATION_CRS["us-ma-boston"]
    to_stored = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    to_projected = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    repaired = 0
    for i in range(8):
        tables = map_tables(world.draw("val", i)[0].scene.roadmap, np.array([east, north]), 100_000)
        for name in (maps.ROADBLOCK, maps.ROADBLOCK_CONNECTOR):
            for g in tables[name]["geometry"]:
                stored = maps.stored_geometry(g, to_stored, to_projected, name)
                back = shapely.transform(stored, lambda xy: np.stack(to_projected.transform(xy[:, 0], xy[:, 1]), 1))
                assert stored.is_valid and back.is_valid
                assert abs(back.area - g.area) <= maps.REPAIR_AREA_TOLERANCE
                repaired += not g.is_valid
    assert repaired > 0


def test_a_polygon_no_small_repair_can_fix_is_refused_naming_it():
    bow_tie = shapely.Polygon([(0, 0), (10, 10), (10, 0), (0, 10)])  # its lobes cancel: area 0, repaired 50 m^2
    same = Transformer.from_crs("EPSG:32619", "EPSG:32619", always_xy=True)
    with pytest.raises(ValueError, match=r"lane_groups_polygons fid 7: invalid polygon .*Self-intersection"):
        maps.stored_geometry(bow_tie, same, same, "lane_groups_polygons fid 7")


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


def test_verify_navsim_names_the_file_and_object_the_devkit_would_reject(exported, tmp_path, capsys):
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
    run = run_cli(capsys, "data", "verify-navsim", str(bad))
    assert run.returncode == 1, run.stderr[-2000:]
    problems = "\n".join(yaml.safe_load(run.stdout)["problems"])
    assert f"{log}: references 'numpy._core.multiarray'" in problems
    assert f"{gpkg}: layer 'walkways' fid {fid} is invalid as stored (Self-intersection" in problems
    assert f"layer 'walkways' fid {fid} is invalid in EPSG:32611" in problems
    assert "No objects to concatenate" in problems and "tokens.yaml" in problems
    assert problems.count("\n") == 3  # nothing else is flagged


def test_our_side_of_the_devkit_cross_check_scores_the_export_as_the_world(world, exported):
    """``mapworld bench navsim-official`` without the devkit: the four proposals scored through
    NavsimSource; EC only for the world tokens (their earlier frames are scored too), and the human's
    scores equal the world's own for the same samples."""

    from mapworld.data.contract import collate
    from mapworld.data.navsim.devkit import PROPOSALS, our_scores
    from mapworld.metrics.scorer import score_plans

    ours, plans = our_scores(exported, "val", exported / "tokens.yaml")
    tokens = list(plans)
    assert len(tokens) == 2 * N and set(ours) == set(PROPOSALS)
    world_tokens = tokens[:N]  # the filter lists the world samples first, then their earlier frames
    assert all(np.isfinite(ours["human"][t]["v2_ec"]) for t in world_tokens)
    assert all(np.isnan(ours["stop"][t]["v2_ec"]) for t in tokens[N:])
    samples = [world.sample("val", i) for i in range(N)]
    batch = collate([{k: s[k] for k in ("targets", "scene")} for s in samples])
    theirs = score_plans(batch["targets"]["trajectory"], batch["scene"], epdms=False)["pdms"].numpy()
    mine = np.array([ours["human"][s["meta"]["token"]]["pdms"] for s in samples])
    assert np.mean(np.abs(theirs - mine) <= 0.01) >= 0.9


def test_the_cross_check_refuses_a_devkit_it_was_not_validated_against(tmp_path):
    import sys

    from mapworld.data.navsim.devkit import DevkitError, check_checkout, check_environment, git_blob_sha

    (tmp_path / "empty").mkdir()
    with pytest.raises(DevkitError, match=r"--navsim-v2 .*pdm_scorer.py not found; expected a checkout of navsim v2.2"):
        check_checkout("navsim_v2", tmp_path / "empty")
    scorer = tmp_path / "fork" / "navsim/planning/simulation/planner/pdm_planner/scoring/pdm_scorer.py"
    scorer.parent.mkdir(parents=True)
    scorer.write_text("# a fork\n")
    with pytest.raises(DevkitError, match=r"pdm_scorer.py is not navsim v1.1's \(commit 0811876c\)"):
        check_checkout("navsim_v1", tmp_path / "fork")
    assert git_blob_sha(scorer) == "b5c48cb4a57a0f69a36caea48c03ddb11fe0ff3a"  # git hash-object of that content
    # this interpreter runs numpy 2: refused, naming the pin
    with pytest.raises(DevkitError, match=r"numpy 2\.[0-9.]+, the devkit pins 1\.23\.x|must import"):
        check_environment(sys.executable)
