"""The mapworld command: preview writes a PNG, the data benchmark ends with a JSON line."""

import json
import pathlib
import subprocess
import sys

import cv2
import pytest
from helpers import run_cli


@pytest.fixture()
def command(capsys):
    """``command(*args)``: ``mapworld ARGS`` in this process (helpers.run_cli)."""
    return lambda *args: run_cli(capsys, *args)


def test_preview_writes_a_png(tmp_path, command):
    out = tmp_path / "preview.png"
    res = command("preview", "--split", "val", "--index", "4", "--out", str(out), "--profile", "tiny")
    assert res.returncode == 0, res.stderr
    img = cv2.imread(str(out))
    assert img is not None and img.shape[0] >= 512 and img.std() > 10


def test_preview_bad_index_is_a_clear_error(tmp_path):
    # as a process (python -m mapworld), like tests/test_cli_errors.py: the exit code and stderr a shell sees
    res = subprocess.run([sys.executable, "-m", "mapworld", "preview", "--index", "5000", "--out",
                          str(tmp_path / "x.png")], capture_output=True, text=True)
    assert res.returncode == 2 and "out of range for split 'val'" in res.stderr
    assert not (tmp_path / "x.png").exists()


def test_bench_data_prints_json_last(command):
    res = command("bench", "data", "--profile", "tiny", "--n", "4", "--runs", "1")
    assert res.returncode == 0, res.stderr
    result = json.loads(res.stdout.strip().splitlines()[-1])
    assert result["samples_per_s"] > 0 and result["eval_samples_per_s"] > 0


def test_report_world_prints_json_last(command):
    res = command("report", "world", "--split", "val", "--n", "6", "--workers", "1")
    assert res.returncode == 0, res.stderr
    result = json.loads(res.stdout.strip().splitlines()[-1])
    assert result["samples"] == 6 and abs(sum(result["scenario_mix"].values()) - 1.0) < 0.01
    # stderr is not a terminal: a plain progress line (the last one at the end), never on stdout
    assert res.stderr.splitlines()[-1].startswith("report world val: 6/6 (100 %), "), res.stderr[-2000:]
    assert "report world" not in res.stdout
    assert 0.0 <= result["with_event"] <= 1.0 and "alt_ge_3m_at_4s" in result


def test_progress_off_a_terminal_prints_lines_at_its_interval():
    import io

    from mapworld.progress import progress

    out = io.StringIO()
    assert list(progress(range(3), label="x", every_s=0.0, stream=out, terminal=False)) == [0, 1, 2]
    lines = out.getvalue().splitlines()
    assert [ln.split(",")[0] for ln in lines] == ["x: 1/3 (33 %)", "x: 2/3 (67 %)", "x: 3/3 (100 %)", "x: 3/3 (100 %)"]
    assert "ETA" in lines[0] and lines[-1].endswith(" in all")
    quiet = io.StringIO()
    list(progress(iter(range(3)), label="y", every_s=3600.0, stream=quiet, terminal=False))
    [only] = quiet.getvalue().splitlines()  # no interval passed: the end line alone; no total known: no ETA
    assert only.startswith("y: 3, ") and "ETA" not in only


def test_score_reference_planner_prints_json_last(command):
    res = command("score", "--planner", "constant_velocity", "--n", "4")
    assert res.returncode == 0, res.stderr
    result = json.loads(res.stdout.strip().splitlines()[-1])
    assert result["samples"] == 4 and 0.0 <= result["pdms"] <= 1.0 and "ol_l2_at_3s" in result
    res = command("score", "--planner", "oracle", "--n", "4")
    assert res.returncode == 2 and "--planner 'oracle'" in res.stderr


def test_bench_breakdown_names_every_stage(command):
    res = command("bench", "data", "--breakdown", "--profile", "tiny", "--n", "3")
    assert res.returncode == 0, res.stderr
    result = json.loads(res.stdout.strip().splitlines()[-1])
    stages = result["ms_per_sample"]
    assert {"scene_build", "simulation", "cameras", "lidar_cast"} <= set(stages)
    assert all(v > 0 for v in stages.values()) and abs(result["total_ms"] - sum(stages.values())) < 0.05


def test_bench_train_prints_json_last(tmp_path, command):
    root = pathlib.Path(__file__).parents[1]
    res = command("bench", "train", "--config", str(root / "zoo" / "ego_mlp.yaml"), "--config",
               str(root / "configs" / "data" / "world_tiny.yaml"), "--steps", "2")
    assert res.returncode == 0, res.stderr[-2000:]
    result = json.loads(res.stdout.strip().splitlines()[-1])
    assert result["train_samples_per_s"] > 0 and result["peak_mem_mb"] > 0 and result["batch_size"] == 4


def test_preview_is_rgb_on_its_profiles_bev_grid():
    """render_preview returns RGB like bev_rgb (matplotlib's order): the BEV panel shows bev_rgb's colours of
    every class in the sample; a sample of another profile is refused naming the BEV target."""
    import numpy as np
    import pytest

    from mapworld.data.world import EmbeddedWorld, WorldConfig
    from mapworld.viz import bev_rgb, render_preview

    sample = EmbeddedWorld(WorldConfig(), "tiny", sensors=False).sample("val", 4)
    bev = np.asarray(sample["targets"]["bev_semantic"])
    img = render_preview(sample, "tiny")
    assert img.dtype == np.uint8 and img.shape[2] == 3
    shown = {tuple(c) for c in img.reshape(-1, 3)}
    expected = {tuple(c) for c in bev_rgb(bev).reshape(-1, 3)}
    assert any(c[0] != c[2] for c in expected) and expected <= shown, expected - shown
    with pytest.raises(ValueError, match="targets.bev_semantic is 32 x 64; the profile's BEV grid is 64 x 128"):
        render_preview(sample, "default")


def test_preview_panels_are_titled_and_the_scene_map_has_a_legend_of_its_marks():
    import cv2
    import numpy as np

    from mapworld.data.world import EmbeddedWorld, WorldConfig
    from mapworld.viz import FONT, SCENE_LEGEND, fit_text, preview_panels, scene_panel

    sample = EmbeddedWorld(WorldConfig(), "tiny", sensors=True).sample("val", 3)
    panels = preview_panels(sample, "tiny")
    titles = [t for t, _ in panels]
    assert len(titles) == len(set(titles)) == 5 and all(t.strip() for t in titles)
    assert any(t.startswith("front cameras") for t in titles) and any(t.startswith("LiDAR") for t in titles)
    for title, img in panels:
        if img is not None:  # each title fits its panel: never clipped
            assert cv2.getTextSize(title, FONT, fit_text(title, img.shape[1]), 1)[0][0] <= img.shape[1] - 8, title
    # every fill colour the scene map paints is in the legend, and the legend names nothing the map never draws
    shown = {tuple(int(v) for v in c) for c in scene_panel(sample).reshape(-1, 3)}
    legend = {colour for _, colour, _ in SCENE_LEGEND}
    painted = {(95, 95, 95), (80, 80, 80), (200, 200, 200), (80, 255, 80), (255, 255, 255)} & shown
    assert painted <= legend and painted, painted
    assert np.asarray(sample["features"]["camera"]).size and "legend" in titles


def test_bench_latency_times_an_anchor_planner_without_its_anchor_file(capsys, tmp_path, monkeypatch):
    """WoTE's paper model has 256 anchors; timing its plan needs no anchor file (the cost does not depend on
    the anchors' values), so the bench runs on a fresh machine."""
    import json

    from mapworld.cli import main

    monkeypatch.setenv("MAPWORLD_CACHE", str(tmp_path))  # no anchor file of any size here
    main(["bench", "latency", "--models", "wote", "diffusiondrive", "--profile", "tiny", "--runs", "2",
          "--batch-sizes", "1", "--threads", "1"])
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["latency_ms"]["wote"] > 0 and result["ratios"]["wote/diffusiondrive"] > 0


def test_bench_backbone_compares_lidar_grids_and_output_strides(command):
    res = command("bench", "backbone", "--profile", "tiny", "--options", "32/32", "32/8", "--runs", "1", "--threads", "1")
    assert res.returncode == 0, res.stderr
    rows = json.loads(res.stdout.strip().splitlines()[-1])["options"]
    assert [(r["bev_tokens"], r["planning_bev"]) for r in rows] == [([1, 1], [8, 8]), ([4, 4], [8, 8])]
    assert rows[0]["vs_first"] == 1.0 and all(r["step_s"] > 0 for r in rows)
    bad = command("bench", "backbone", "--options", "128x16")
    assert bad.returncode == 2 and "--options '128x16': expected PIXELS/STRIDE" in bad.stderr
