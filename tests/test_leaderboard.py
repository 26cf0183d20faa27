"""`mapworld leaderboard` on the tiny world: two entries and a broken one, one seed, a few steps; every
output file with the right rows and columns, resuming keeps finished runs, a failed run is reported."""

import csv
import json
import pathlib

import numpy as np
import pytest
import yaml

from mapworld.hub import release_leaderboard
from mapworld.leaderboard import (
    LeaderboardError,
    check_protocol,
    files_hash,
    identity_of_tested_split,
    load_plan,
    paired_bootstrap,
    run,
    write_generated_layers,
)

ROOT = pathlib.Path(__file__).parents[1]


@pytest.fixture()
def plan_file(tmp_path, monkeypatch):
    monkeypatch.chdir(ROOT)  # entries name their configs relative to the repository, as the shipped config does
    short = tmp_path / "short.yaml"
    short.write_text(yaml.safe_dump({"trainer": {"limit_train_batches": 2, "limit_val_batches": 1, "max_epochs": 1},
                                     "data": {"init_args": {"batch_size": 4}}}))
    broken = yaml.safe_load((ROOT / "zoo" / "ego_mlp.yaml").read_text())
    # fit refuses to resume from a file that is no checkpoint (before torch loads: the failing run costs 1 s)
    broken["ckpt_path"] = str(tmp_path / "broken.ckpt")
    (tmp_path / "broken.ckpt").write_bytes(b"not a checkpoint")
    (tmp_path / "broken.yaml").write_text(yaml.safe_dump(broken))
    config = {"results": str(tmp_path / "results"), "split": "test", "seeds": [0, 1], "reference": "ego_mlp",
              "overlays": ["configs/data/world_tiny.yaml", str(short)],
              "entries": [{"name": "constant_velocity", "config": "zoo/constant_velocity.yaml"},
                          {"name": "ego_mlp", "config": "zoo/ego_mlp.yaml"},
                          {"name": "broken", "config": str(tmp_path / "broken.yaml"), "seeds": [1]}]}
    path = tmp_path / "leaderboard.yaml"
    path.write_text(yaml.safe_dump(config))
    return path


@pytest.mark.slow
def test_leaderboard_writes_every_table_resumes_and_reports_failures(plan_file, tmp_path):
    plan = load_plan(str(plan_file))
    records = run(plan, echo=lambda *_: None)
    status = {(r["entry"], r["seed"]): r["status"] for r in records}
    # constant velocity trains nothing: one run stands for every seed
    # and an entry's own seeds replace the plan's
    assert status == {("constant_velocity", 0): "done", ("ego_mlp", 0): "done", ("ego_mlp", 1): "done",
                      ("broken", 1): "failed"}
    failed = next(r for r in records if r["entry"] == "broken")
    assert failed["reason"].startswith("fit failed") and pathlib.Path(failed["log"]).is_file()
    assert "broken.ckpt: not a readable checkpoint" in pathlib.Path(failed["log"]).read_text()
    out = plan.results
    for name in ("leaderboard.md", "leaderboard.csv", "leaderboard.json", "pdms_vs_latency.png", "per_scenario.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    result = json.loads((out / "leaderboard.json").read_text())
    rows = {r["entry"]: r for r in result["rows"]}
    assert list(rows) == ["constant_velocity", "ego_mlp", "broken"] and rows["broken"]["status"] == "failed"
    for name in ("constant_velocity", "ego_mlp"):
        row = rows[name]
        runs = [r for r in records if r["entry"] == name]
        assert row["scenes"] == 8 and row["seeds"] == len(runs)  # the whole tiny test split
        means = [np.mean([float(s["pdms"]) for s in csv.DictReader(open(r["per_scene"]))]) for r in runs]
        assert row["pdms"] == pytest.approx(np.mean(means))
        assert row["pdms_std"] == pytest.approx(np.std(means, ddof=1) if len(means) > 1 else 0.0)
        assert row["latency_ms"] > 0 and row["trajectories"] == 1
        lo, hi = row["pdms_ci95"]
        assert lo <= row["pdms"] <= hi
    assert rows["constant_velocity"]["camera"] is False and rows["ego_mlp"]["fit_s"] > 0
    for r in (r for r in records if r["entry"] == "ego_mlp"):  # the validation curve and the last checkpoint
        assert [p["scenes"] for p in r["val_curve"]] == [4] and pathlib.Path(r["last"]["per_scene"]).is_file()
    assert rows["ego_mlp"]["pdms_last"] is not None and rows["ego_mlp"]["still_rising"] == []
    assert set(result["paired_vs_reference"]) == {"constant_velocity"}
    assert result["paired_vs_reference"]["constant_velocity"]["scenes"] == 8
    assert result["failed"][0]["entry"] == "broken" and result["config_hashes"].keys() == rows.keys()
    assert result["split_identity"] and result["machine"]["cpus"] and result["commit"]
    md = (out / "leaderboard.md").read_text()
    for header in ("| method | #traj | anchors | NC | DAC | EP | TTC | Comf. | PDMS |", "EPDMS", "l2 @ 1s",
                   "coverage", "camera", "paired bootstrap", "PDMS per scenario type", "broken | failed"):
        assert header in md, header
    with open(out / "leaderboard.csv") as f:
        assert [r["entry"] for r in csv.DictReader(f)] == ["constant_velocity", "ego_mlp", "broken"]
    # the best seed of every trained entry becomes a release (mapworld release)
    released = release_leaderboard(out, tmp_path / "releases")
    best = max((r for r in records if r["entry"] == "ego_mlp"),
               key=lambda r: json.loads(pathlib.Path(r["summary"]).read_text())["pdms"])
    assert [(r["name"], r["seed"]) for r in released["releases"]] == [("ego_mlp.embedded", best["seed"])]
    assert set(released["skipped"]) == {"constant_velocity", "broken"}
    card = json.loads((tmp_path / "releases" / "ego_mlp.embedded" / "release.json").read_text())
    assert card["split"] == "test" and card["metrics"]["pdms"] == json.loads(pathlib.Path(best["summary"]).read_text())["pdms"]
    assert card["training"]["commit"] == best["commit"] and "--only ego_mlp" in card["training"]["command"]
    # resuming: finished runs are kept untouched, the failed one is tried again
    def record_file(r):
        return plan.results / "runs" / r["entry"] / f"seed_{r['seed']}" / "record.json"

    kept = {record_file(r): record_file(r).stat().st_mtime_ns for r in records if r["status"] == "done"}
    again = run(plan, echo=lambda *_: None)
    assert {(r["entry"], r["seed"]) for r in again if r.get("skipped")} == {("constant_velocity", 0), ("ego_mlp", 0),
                                                                            ("ego_mlp", 1)}
    for path, mtime in kept.items():
        assert path.stat().st_mtime_ns == mtime
    # ... and their inputs, size and latency, measured once per run and machine, are not measured again
    again_rows = {r["entry"]: r for r in json.loads((out / "leaderboard.json").read_text())["rows"]}
    assert [again_rows[n]["latency_ms"] for n in ("constant_velocity", "ego_mlp")] == [
        rows[n]["latency_ms"] for n in ("constant_velocity", "ego_mlp")]
    # a piece of a long leaderboard: run only some entries, tabulate the others from their records
    bigger = yaml.safe_load(plan_file.read_text())
    bigger["entries"].append({"name": "transfuser", "config": "zoo/transfuser.yaml"})
    plan_file.write_text(yaml.safe_dump(bigger))
    piece = run(load_plan(str(plan_file)), echo=lambda *_: None, only=["constant_velocity"])
    assert {(r["entry"], r["seed"]): r["status"] for r in piece} == {
        ("constant_velocity", 0): "done", ("ego_mlp", 0): "done", ("ego_mlp", 1): "done", ("broken", 1): "failed",
        ("transfuser", 0): "pending"}
    assert "| transfuser | not run yet |" in (out / "leaderboard.md").read_text()
    seeds = run(load_plan(str(plan_file)), echo=lambda *_: None, only=["ego_mlp"], only_seeds=[1])
    assert {(r["entry"], r["seed"]) for r in seeds if r["status"] == "pending"} == {("transfuser", 0)}
    assert next(r for r in seeds if (r["entry"], r["seed"]) == ("ego_mlp", 1))["skipped"]  # done: kept, not redone
    with pytest.raises(LeaderboardError, match="'nobody' is not an entry"):
        run(load_plan(str(plan_file)), echo=lambda *_: None, only=["nobody"])
    # a results folder of another split is refused
    other = yaml.safe_load(plan_file.read_text())
    other["split"] = "val"
    plan_file.write_text(yaml.safe_dump(other))
    with pytest.raises(LeaderboardError, match="holds a leaderboard of split 'test'"):
        run(load_plan(str(plan_file)), echo=lambda *_: None)


def test_bad_leaderboard_configs_are_refused_with_the_reason(plan_file):
    config = yaml.safe_load(plan_file.read_text())
    for change, message in (
        (lambda c: c["entries"].append({"name": "nope", "config": "zoo/no_such_model.yaml"}), "unknown zoo entry"),
        (lambda c: c.update(reference="nobody"), "reference 'nobody'"),
        (lambda c: c.update(colour="red"), "unknown key 'colour'"),
        (lambda c: c["entries"].append(dict(c["entries"][0])), "distinct names"),
        (lambda c: c["entries"][1].update(seeds=[]), r"entries\[1\] \(ego_mlp\): seeds must be a non-empty list"),
        (lambda c: c["entries"][1].update(seeds="0, 1"), "seeds must be a non-empty list of integers, got '0, 1'"),
    ):
        bad = yaml.safe_load(yaml.safe_dump(config))
        change(bad)
        plan_file.write_text(yaml.safe_dump(bad))
        with pytest.raises(LeaderboardError, match=message):
            load_plan(str(plan_file))


def test_paired_bootstrap_finds_a_real_gap_and_not_a_null_one():
    rng = np.random.default_rng(1)
    base = rng.random(400)
    better = paired_bootstrap(base + 0.05, base, np.random.default_rng(0))
    assert better["mean_difference"] == pytest.approx(0.05) and better["p_value"] < 0.01
    assert better["ci95"][0] > 0
    e = rng.normal(0, 0.1, 200)
    null = paired_bootstrap(base + np.concatenate([e, -e]), base, np.random.default_rng(0))  # mean difference 0
    assert null["ci95"][0] < 0 < null["ci95"][1] and null["p_value"] > 0.5


def test_shipped_leaderboards_list_every_zoo_entry_and_paper_ablation(monkeypatch, tmp_path):
    monkeypatch.chdir(ROOT)
    main = load_plan("configs/leaderboard.yaml", results=str(tmp_path / "main"))
    assert {e.configs[0] for e in main.entries} == {f"zoo/{p.name}" for p in (ROOT / "zoo").glob("*.yaml")}
    # every entry, with or without a data section, on protocol 3: the same scenes, the same budget
    write_generated_layers(main)
    assert len({identity_of_tested_split(main, e) for e in main.entries}) == 1
    assert main.split == "test_curated" and main.protocol.name == "curated-train"
    check_protocol(main)
    for entry in main.entries:
        layer = yaml.safe_load(main.generated_layer(entry).read_text())
        assert layer["data"]["init_args"]["train_split"] == "train_curated"
        assert layer["data"]["init_args"]["source"]["init_args"]["world"]["train_curated_size"] == 5000
        assert (layer["trainer"]["max_epochs"], layer["trainer"]["limit_train_batches"]) == (2, None)
        assert layer["trainer"]["val_check_interval"] == pytest.approx(1 / 3)  # 6 validations over 2 epochs
        learned = entry.name not in ("human", "constant_velocity", "pdm_closed")
        assert ("model" in layer) == learned, entry.name
        if learned:  # one cache per data configuration: the sensor planners share theirs
            assert set(layer["data"]["init_args"]["source"]["init_args"]["cache"]) == {"train_curated"}
    cache = {e.name: yaml.safe_load(main.generated_layer(e).read_text())["data"]["init_args"]["source"]["init_args"]
             .get("cache", {}).get("train_curated") for e in main.entries}
    assert cache["transfuser"] == cache["map_world"] != cache["ego_mlp"] != cache["law"]  # LAW reads future frames
    assert main.seeds == (0, 1) and main.reference == "map_world" and not main.quick
    assert {e.name for e in main.entries if e.seeds == (0, 1, 2)} == {"map_world", "map_only", "transfuser",
                                                                       "diffusiondrive"}
    quick = load_plan("configs/leaderboard.yaml", quick=True)
    assert quick.seeds == (0,) and quick.protocol.name == "curated-train-quick" and quick.protocol.train_samples == 320
    assert str(quick.results).endswith("_quick")
    sweep = load_plan("configs/sweeps/lr.yaml")
    assert sweep.split == sweep.protocol.val_split == "val_curated"  # the sweep never sees test
    lrs = {}
    for entry in sweep.entries:
        lrs.setdefault(entry.configs[0], []).append(dict(entry.settings)["model.init_args.lr"])
    # anchor x 1, 3, 10, then half-decade points beyond the edge (x 30, x 100) while the pick is at the edge
    for v in lrs.values():
        assert len(v) >= 3 and [x / v[0] for x in v] == pytest.approx([1, 3, 10, 30, 100][:len(v)], rel=0.1)
    ablations = load_plan("configs/leaderboard_ablations.yaml")
    listed = {c for e in ablations.entries for c in e.configs[1:]}
    papers = {f"configs/ablations/{p.name}" for p in (ROOT / "configs" / "ablations").glob("*.yaml")
              if "`tab:" in p.read_text().splitlines()[0]}
    assert papers <= listed
    assert {t for e in ablations.entries for t in e.tables} == {"tab:masktoken", "tab:mode", "tab:decoder", "tab:ts",
                                                                   "tab:noise"}


def test_ablation_rows_go_to_their_tables_and_the_best_value_is_marked():
    from mapworld.leaderboard import markdown

    def row(name, pdms, tables=()):
        return {"entry": name, "tables": list(tables), "status": "done", "seeds": 2, "pdms": pdms, "pdms_std": 0.01,
                "pdms_ci95": [pdms - 0.1, pdms + 0.1], "trajectories": 1, "anchors": 0, "fit_s": 600.0 + 1000 * pdms,
                "latency_ms": 10 * pdms}

    result = {"quick": False, "command": "mapworld leaderboard", "commit": "abc", "split": "test",
              "split_identity": "x", "seeds": [0, 1], "overlays": [], "machine": {"platform": "p", "cpus": 2},
              "wall_s": 1.0, "runs_wall_s": 2.0, "reference": None, "paired_vs_reference": {}, "per_scenario_pdms": {},
              "failed": [], "rows": [row("base", 0.7, ["tab:noise"]), row("noise_3", 0.8, ["tab:noise"]), row("tf", 0.75)]}
    md = markdown(result)
    main, ablation = md.split("## Ablation `tab:noise`")
    assert "| tf |" in main and "| base |" not in main.split("## Open loop")[0]
    assert "**0.800 +- 0.010**" in ablation and "| base | 0.700 +- 0.010" in ablation
    inputs = main.split("## Inputs")[1].split("\n## ")[0]
    assert "**7.500** | 1350.000 |" in inputs  # latency is ranked, fit time (a wall time) is not
    # rows of runs made by code that has changed since (results/<board>/superseded.json) are marked
    md = markdown({**result, "superseded": {"tf": "made before the confidence fix"}})
    assert "| tf † |" in md and "† `tf`: made before the confidence fix" in md and "| noise_3 † |" not in md


def test_the_archived_leaderboard_marks_the_entries_its_code_superseded():
    from mapworld.leaderboard import superseded_entries

    board = ROOT / "results" / "protocol_1" / "leaderboard"
    marked = superseded_entries(board)
    assert {"map_world", "map_only"} <= set(marked)
    assert json.loads((board / "leaderboard.json").read_text())["superseded"] == marked
    md = (board / "leaderboard.md").read_text()
    assert "| map_world † |" in md and "| map_only † |" in md


def test_config_hash_reads_content_and_old_records_move_to_it(tmp_path, monkeypatch):
    import json

    from mapworld.leaderboard import bytes_hash, files_hash, rehash_records

    monkeypatch.chdir(tmp_path)
    cfg = tmp_path / "a.yaml"
    cfg.write_text("model:\n  lr: 0.001\n")
    before = files_hash(["a.yaml"])
    cfg.write_text("# a comment\nmodel:\n    lr: 0.001  # the same value\n")
    assert files_hash(["a.yaml"]) == before  # comments and layout do not count
    cfg.write_text("model:\n  lr: 0.002\n")
    assert files_hash(["a.yaml"]) != before
    run = tmp_path / "results" / "runs" / "x" / "seed_0"
    run.mkdir(parents=True)
    record = {"configs": ["a.yaml"], "config_hash": bytes_hash([cfg.read_bytes()]), "commit": "unknown"}
    (run / "record.json").write_text(json.dumps(record))
    other = tmp_path / "results" / "runs" / "y" / "seed_0"
    other.mkdir(parents=True)
    (other / "record.json").write_text(json.dumps({**record, "config_hash": "0123456789abcdef"}))
    assert rehash_records(tmp_path / "results") == [str(run / "record.json")]
    moved = json.loads((run / "record.json").read_text())
    assert moved["config_hash"] == files_hash(["a.yaml"]) and moved["config_hash_bytes"] == record["config_hash"]
    assert json.loads((other / "record.json").read_text())["config_hash"] == "0123456789abcdef"  # unproven: kept


def test_records_of_an_older_scorer_are_marked_and_mixed_versions_refused():
    from mapworld.leaderboard import outdated_scorer
    from mapworld.metrics.scorer import SCORER_VERSION

    assert outdated_scorer("tf", [{"scorer_version": SCORER_VERSION}] * 2) is None
    assert f"scored by scorer version 1; the metric suite is at {SCORER_VERSION}" in outdated_scorer("tf", [{}])
    with pytest.raises(LeaderboardError, match=r"entry tf: its runs were scored by scorer versions \[1, 2\]"):
        outdated_scorer("tf", [{}, {"scorer_version": 2}])


def _text_boxes(fig):
    """Window extents of every visible, non-empty text of a drawn figure."""
    from matplotlib.text import Text

    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    undrawn = set()  # matplotlib keeps the labels of ticks outside the view limits but does not draw them
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            lo, hi = sorted(axis.get_view_interval())
            span = (hi - lo) * 1e-9
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                if not lo - span <= tick.get_loc() <= hi + span:
                    undrawn |= {id(tick.label1), id(tick.label2)}
    return [(t.get_text(), t.get_window_extent(renderer)) for t in fig.findobj(Text)
            if t.get_visible() and t.get_text().strip() and id(t) not in undrawn]


def test_the_plots_give_every_entry_its_own_style_titled_axes_a_caption_and_no_overlapping_text():
    from mapworld.leaderboard import PLOTS, figures

    names = ["human", "constant_velocity", "ego_mlp", "pdm_closed", "transfuser", "ltf", "law", "diffusiondrive",
             "diffusiondrive_extra", "wote", "map_only", "map_world"]
    rng = np.random.default_rng(0)
    rows = [{"entry": n, "status": "done", "seeds": 1 if n in ("human", "constant_velocity", "pdm_closed") else 3,
             "trained": n not in ("human", "constant_velocity", "pdm_closed"), "pdms": float(rng.uniform(0.6, 0.9)),
             "pdms_std": 0.01, "latency_ms": float(rng.uniform(1, 40))} for n in names]
    types = ["junction_turn", "lane_change", "pedestrian_crossing", "red_light", "following", "overtaking",
             "stop_and_go", "merge", "parking_exit"]
    result = {"rows": rows, "split": "test", "split_identity": "abc123", "seeds": [0, 1, 2],
              "per_scenario_pdms": {n: {t: float(rng.uniform(0.5, 1)) for t in types} for n in names}}
    figs = figures(result)
    assert set(figs) == set(PLOTS)
    for name, fig in figs.items():
        [ax] = fig.axes
        assert ax.get_xlabel() and ax.get_ylabel() and ax.get_title(), name
        assert "split" in fig._suptitle.get_text() and "seeds" in fig._suptitle.get_text(), name
        legend = fig.legends[0]
        labels = [t.get_text() for t in legend.get_texts()]
        assert [lbl.split(" (")[0] for lbl in labels] == names, name
        if name == "pdms_vs_latency.png":
            assert "error bars: standard deviation" in fig._suptitle.get_text()
            points = [c.lines[0] for c in ax.containers]  # each entry's errorbar: its data line
            styles = {(str(line.get_color()), line.get_marker()) for line in points}
            assert len(styles) == len(names), "a unique colour / marker pair per entry"
            hollow = {lbl.split(" (")[0] for lbl in labels if lbl.endswith("(reference)")}
            assert hollow == {"human", "constant_velocity", "pdm_closed"}
        bounds = fig.bbox
        boxes = _text_boxes(fig)
        for text, box in boxes:
            assert bounds.x0 <= box.x0 and box.x1 <= bounds.x1 and bounds.y0 <= box.y0 and box.y1 <= bounds.y1, \
                (name, text, "leaves the figure")
        for i, (a, box_a) in enumerate(boxes):
            for b, box_b in boxes[i + 1:]:
                assert not box_a.overlaps(box_b), (name, a, b)
        import matplotlib.pyplot as plt

        plt.close(fig)


def test_tables_bold_only_learned_entries_where_a_direction_is_better():
    from mapworld.leaderboard import best_values

    rows = [{"entry": "human", "status": "done", "trained": False, "pdms": 0.95, "trajectories": 1, "mm_nll": 0.0},
            {"entry": "ego_mlp", "status": "done", "trained": True, "pdms": 0.80, "trajectories": 1, "mm_nll": 0.0,
             "mm_collapse": 0.0, "mm_diversity": 0.0},
            {"entry": "map_world", "status": "done", "trained": True, "pdms": 0.85, "trajectories": 10, "mm_nll": 1.2,
             "mm_collapse": 0.3, "mm_diversity": 4.0},
            {"entry": "map_only", "status": "done", "trained": True, "pdms": 0.84, "trajectories": 4, "mm_nll": 1.0,
             "mm_collapse": 0.1, "mm_diversity": 2.0}]
    best = best_values(rows, ["pdms", "mm_nll", "mm_collapse", "mm_diversity", "fit_s"])
    assert best == {"pdms": 0.85, "mm_nll": 1.0, "mm_collapse": 0.1}  # not the human log; not K = 1's NLL 0


def test_a_given_checkpoint_must_be_of_the_entrys_model_and_arguments(tmp_path):
    import torch

    from mapworld.leaderboard import Entry, check_checkpoint, trains

    zoo = str(ROOT / "zoo" / "ego_mlp.yaml")
    ckpt = tmp_path / "given.ckpt"
    for hparams, message in (({"_class_path": "mapworld.models.ego_mlp.EgoStatusMLP", "lr": 1.0e-4}, None),
                             ({"_class_path": "mapworld.models.transfuser.TransFuser"}, "is a mapworld.models.transfuser"),
                             ({"_class_path": "mapworld.models.ego_mlp.EgoStatusMLP", "lr": 0.5}, "has lr=0.5")):
        torch.save({"hyper_parameters": hparams}, ckpt)
        entry = Entry(name="ego_mlp", configs=(zoo,), ckpt=str(ckpt))
        if message is None:
            check_checkpoint(entry)
        else:
            with pytest.raises(LeaderboardError, match=message):
                check_checkpoint(entry)
    assert trains((zoo,)) and not trains((str(ROOT / "zoo" / "constant_velocity.yaml"),))


def test_best_and_last_checkpoints_and_a_still_rising_validation_curve(tmp_path):
    """A fit's best-on-val and last checkpoints are both tested unless saved at one step; the last two
    validations' paired interval marks a run that is still improving."""
    import torch

    from mapworld.leaderboard import RunFailed, checkpoints_to_test, last_two_evaluations, validation_curve

    saved = tmp_path / "checkpoints"
    saved.mkdir()
    with pytest.raises(RunFailed, match="no checkpoint"):
        checkpoints_to_test(saved, tmp_path / "fit.log")
    torch.save({"global_step": 40}, saved / "last.ckpt")
    torch.save({"global_step": 40}, saved / "resume.ckpt")  # the newest state, for resuming: never tested as the best
    assert checkpoints_to_test(saved, tmp_path / "fit.log") == {"best": saved / "last.ckpt"}  # never validated
    torch.save({"global_step": 20}, saved / "epoch=0-step=20.ckpt")
    assert checkpoints_to_test(saved, tmp_path / "fit.log") == {"best": saved / "epoch=0-step=20.ckpt",
                                                                "last": saved / "last.ckpt"}
    torch.save({"global_step": 40}, saved / "epoch=0-step=20.ckpt")  # the best is the last step
    assert checkpoints_to_test(saved, tmp_path / "fit.log") == {"best": saved / "epoch=0-step=20.ckpt"}
    # validation stopped improving at step 20: ModelCheckpoint's last.ckpt is that one, the run ended at step 60
    torch.save({"global_step": 20}, saved / "epoch=0-step=20.ckpt")
    torch.save({"global_step": 20}, saved / "last.ckpt")
    torch.save({"global_step": 60}, saved / "resume.ckpt")
    assert checkpoints_to_test(saved, tmp_path / "fit.log") == {"best": saved / "epoch=0-step=20.ckpt",
                                                                "last": saved / "resume.ckpt"}
    val = tmp_path / "val_scores"
    val.mkdir()
    rng = np.random.default_rng(0)
    base = rng.uniform(0.3, 0.9, 300)
    for step, gain in ((100, 0.0), (200, 0.05), (300, 0.10)):
        with open(val / f"per_scene_step_{step:07d}.csv", "w") as f:
            f.write("token,pdms\n" + "".join(f"t{i},{v + gain + rng.normal(0, 0.02)}\n" for i, v in enumerate(base)))
    curve = validation_curve(val)
    assert [p["step"] for p in curve] == [100, 200, 300] and curve[-1]["pdms"] > curve[0]["pdms"]
    rising = last_two_evaluations(val)
    assert rising["still_rising"] and rising["ci95"][0] > 0 and rising["scenes"] == 300
    with open(val / "per_scene_step_0000400.csv", "w") as f:  # a plateau: the last two agree
        f.write("token,pdms\n" + "".join(f"t{i},{v + 0.10 + rng.normal(0, 0.02)}\n" for i, v in enumerate(base)))
    assert not last_two_evaluations(val)["still_rising"]


@pytest.fixture()
def protocol_plan(tmp_path, monkeypatch):
    """A leaderboard on a protocol of the tiny world: 16 training samples at batch 4, 2 validations on 4 scenes,
    8 test scenes, training read from a feature cache."""
    monkeypatch.chdir(ROOT)
    # tested on ood: a split whose name is not a stage's (the data module's "test" stage reads it)
    protocol = {"name": "tiny", "train_split": "train", "val_split": "val", "test_split": "ood", "profile": "tiny",
                "train_samples": 16, "val_scenes": 4, "evaluations": 2, "warmup_fraction": 0.25, "test_scenes": 8,
                "cache": ["train"], "cache_root": str(tmp_path / "cache"), "lr": {"EgoStatusMLP": 2.0e-4}}
    (tmp_path / "protocol.yaml").write_text(yaml.safe_dump(protocol))
    config = {"results": str(tmp_path / "results"), "split": "ood", "seeds": [0], "reference": None,
              "protocol": str(tmp_path / "protocol.yaml"), "overlays": ["configs/data/world_tiny.yaml"],
              "also_test": ["val"], "compare": [["ego_mlp", "constant_velocity"]],
              # a prepare command reads the run's data, cache included: the cache is built first
              "entries": [{"name": "ego_mlp", "config": "zoo/ego_mlp.yaml", "set": {"data.init_args.batch_size": 4},
                           "prepare": [["anchors", "--k", "2", "--dims", "xy", "--out", str(tmp_path / "anchors.npz")]]},
                          {"name": "constant_velocity", "config": "zoo/constant_velocity.yaml"},
                          {"name": "transfuser", "config": "zoo/transfuser.yaml"}]}  # no protocol lr: refused
    (tmp_path / "leaderboard.yaml").write_text(yaml.safe_dump(config))
    return tmp_path


@pytest.mark.slow
def test_a_protocol_sets_budget_validations_warmup_and_caches_and_refuses_other_data(protocol_plan):
    import torch

    plan = load_plan(str(protocol_plan / "leaderboard.yaml"))
    record, reference, unswept = run(plan, echo=lambda *_: None)
    assert record["status"] == reference["status"] == "done", record.get("reason")
    assert unswept["status"] == "failed" and "protocol tiny has no lr for TransFuser" in unswept["reason"]
    assert "model" not in yaml.safe_load(plan.generated_layer(plan.entries[1]).read_text())  # nothing to train
    # the scored splits are read from caches of each data configuration (a reference planner's too), which are
    # not in the record's configs or hash, and score exactly what generating the scenes scores; neither planner
    # reads sensors, so the constant-velocity run reads the caches the ego MLP's run built
    assert reference["evaluation_caches"] == record["evaluation_caches"] and set(record["evaluation_caches"]) == {
        "ood", "val"}
    assert reference["caches_built"] == [] and set(record["evaluation_caches"].values()) < set(record["caches_built"])
    execution = plan.results / "runs" / "constant_velocity" / "seed_0" / "execution.yaml"
    assert str(execution) not in reference["configs"]
    assert reference["config_hash"] == files_hash(reference["configs"])
    for folder in reference["evaluation_caches"].values():
        assert "scene" in json.loads((pathlib.Path(folder) / "index.json").read_text())["spec"]["groups"]
    from mapworld.cli import main as mapworld_main

    mapworld_main(["test", *(a for c in reference["configs"] for a in ("--config", c)),
                   f"--trainer.logger.init_args.save_dir={protocol_plan / 'generated'}",
                   "--trainer.logger.init_args.version=0", "--trainer.logger.init_args.name=cv",
                   "--trainer.enable_progress_bar=false"])
    generated = protocol_plan / "generated" / "cv" / "version_0" / "test_scores" / "per_scene.csv"
    assert generated.read_text() == pathlib.Path(reference["per_scene"]).read_text()
    # every run is tested on the other split too, and the pair is compared on both, seeds resampled as well
    assert sum(1 for _ in csv.DictReader(open(record["also_test"]["val"]["per_scene"]))) == 4
    splits = json.loads((plan.results / "leaderboard.json").read_text())["splits"]
    assert splits["val"]["pdms"]["ego_mlp"]["scenes"] == 4
    pair = splits["ood"]["compare"]["ego_mlp - constant_velocity"]
    ego = np.mean([float(r["pdms"]) for r in csv.DictReader(open(record["per_scene"]))])
    cv = np.mean([float(r["pdms"]) for r in csv.DictReader(open(reference["per_scene"]))])
    assert pair["scenes_only"]["mean_difference"] == pytest.approx(ego - cv) and pair["seeds"] == [[0], [0]]
    assert pair["seeds_and_scenes"]["scenes"] == 8
    assert "Compared pairs on `val`" in (plan.results / "leaderboard.md").read_text()
    assert record["protocol"] == {"name": "tiny", "identity": plan.protocol.identity(),
                                  "file": str(protocol_plan / "protocol.yaml")}
    # one epoch of 16 samples at batch 4 (the zoo's 3 epochs and batch 64 do not count), validated twice on 4 scenes
    assert [(p["step"], p["scenes"]) for p in record["val_curve"]] == [(2, 4), (4, 4)]
    hparams = torch.load(record["last"]["ckpt"] if not record["last"]["same_as_best"] else record["ckpt"],
                         map_location="cpu", weights_only=False)["hyper_parameters"]
    assert (hparams["lr_schedule"], hparams["warmup_epochs"], hparams["warmup_steps"]) == ("cosine", 0.25, 0)
    assert hparams["lr"] == 2.0e-4  # the protocol's, not the zoo config's
    assert (protocol_plan / "anchors.npz").is_file()  # its prepare command read the cache built before it
    caches = [c for c in record["caches_built"] if pathlib.Path(c).name.startswith("train-")]
    assert len(caches) == 1 and len(record["caches_built"]) == 3  # train, and ood and val (scored)
    assert all((pathlib.Path(c) / "index.json").is_file() for c in record["caches_built"])
    assert sum(1 for r in csv.DictReader(open(record["per_scene"]))) == 8
    # the cache serves every later run of the same data (another seed): nothing is built again
    from mapworld.lightning_cli import data_from_configs
    from mapworld.protocol import build_caches

    assert build_caches(data_from_configs(plan.layers(plan.entries[0]))) == []
    more = yaml.safe_load((protocol_plan / "leaderboard.yaml").read_text())
    # bad input, refused before anything trains: a cache of other scenes for a split of the protocol ...
    stale = protocol_plan / "stale.yaml"
    stale.write_text(yaml.safe_dump({"data": {"init_args": {"source": {"init_args": {"cache": {"ood": caches[0]}}}}}}))
    more["overlays"].append(str(stale))
    (protocol_plan / "leaderboard.yaml").write_text(yaml.safe_dump(more))
    with pytest.raises(LeaderboardError, match="entry ego_mlp: the ood cache does not match protocol tiny"):
        run(load_plan(str(protocol_plan / "leaderboard.yaml")), echo=lambda *_: None)
    # ... an uncurated test split under a protocol that tests on a curated one ...
    protocol = yaml.safe_load((protocol_plan / "protocol.yaml").read_text())
    (protocol_plan / "curated.yaml").write_text(yaml.safe_dump({**protocol, "test_split": "test_curated"}))
    more["protocol"], more["overlays"] = str(protocol_plan / "curated.yaml"), more["overlays"][:1]
    (protocol_plan / "leaderboard.yaml").write_text(yaml.safe_dump(more))
    with pytest.raises(LeaderboardError, match="split 'ood' is not the test split of protocol tiny"):
        load_plan(str(protocol_plan / "leaderboard.yaml"))
    # ... and a results folder of another protocol
    (protocol_plan / "other.yaml").write_text(yaml.safe_dump({**protocol, "evaluations": 4}))
    more["protocol"] = str(protocol_plan / "other.yaml")
    (protocol_plan / "leaderboard.yaml").write_text(yaml.safe_dump(more))
    with pytest.raises(LeaderboardError, match="holds a leaderboard of protocol"):
        run(load_plan(str(protocol_plan / "leaderboard.yaml")), echo=lambda *_: None)


def test_bad_protocols_are_refused_naming_the_field(tmp_path):
    from mapworld.protocol import ProtocolError, load_protocol

    good = yaml.safe_load((ROOT / "configs" / "protocols" / "curated.yaml").read_text())
    for change, message in (
        (lambda p: p.update(colour="red"), "unknown field 'colour'"),
        (lambda p: p.pop("train_samples"), "missing field 'train_samples'"),
        (lambda p: p.update(test_split="tset"), "test_split='tset' is not a split"),
        (lambda p: p.update(evaluations=0), "evaluations=0: expected an integer >= 1"),
        (lambda p: p.update(warmup_fraction=1.5), "warmup_fraction=1.5"),
        (lambda p: p.update(cache=["val"]), "cache: 'val' is not one of"),
        (lambda p: p.update(lr={"TransFuser": -1}), "lr must map model class names to positive learning rates"),
        (lambda p: p.update(test_split="val_curated", test_scenes=100), "test_scenes=100 on the validation split"),
        (lambda p: p.update(epochs=0), "epochs=0: expected an integer >= 1"),
        (lambda p: p.update(epochs=2, evaluations=5), "evaluations=5 is not a multiple of epochs=2"),
    ):
        bad = dict(good)
        change(bad)
        (tmp_path / "p.yaml").write_text(yaml.safe_dump(bad))
        with pytest.raises(ProtocolError, match=message):
            load_protocol(tmp_path / "p.yaml")


def test_the_protocol_gpu_recipe_resolves_on_the_protocol(monkeypatch, tmp_path):
    """configs/recipes/protocol_gpu.yaml on a protocol entry keeps the protocol's budget, batch, lr and
    schedule (here on the CPU: accelerator auto); it is part of the run's config hash."""
    import dataclasses

    from mapworld.leaderboard import files_hash
    from mapworld.lightning_cli import lightning_cli

    monkeypatch.chdir(ROOT)
    plain = load_plan("configs/leaderboard.yaml", results=str(tmp_path))
    gpu = load_plan("configs/leaderboard.yaml", results=str(tmp_path), overlays=["configs/recipes/protocol_gpu.yaml"])
    gpu = dataclasses.replace(gpu, entries=tuple(e for e in gpu.entries if e.name == "transfuser"))
    write_generated_layers(gpu)
    (entry,) = gpu.entries
    assert files_hash(gpu.layers(entry)) != files_hash(plain.layers(entry))
    cli = lightning_cli([a for c in gpu.layers(entry) for a in ("--config", c)], run=False)
    zoo_lr = yaml.safe_load((ROOT / "zoo" / "transfuser.yaml").read_text())["model"]["init_args"]["lr"]
    lr = gpu.protocol.lr_of("TransFuser") or zoo_lr  # the protocol's pick where the sweep has made one
    assert (cli.model.lr, cli.model.warmup_epochs, cli.model.lr_schedule) == (lr, pytest.approx(0.06), "cosine")
    data = cli.datamodule
    assert (data.batch_size, data.num_workers, data.source.world.train_curated_size, data.splits["test"]) == (
        8, 8, 5000, "test_curated")
    assert cli.trainer.max_epochs == 2 and cli.trainer.val_check_interval == pytest.approx(1 / 3)
    assert cli.trainer.precision == "32-true" and cli.trainer.limit_train_batches == 1.0


def test_a_protocols_identity_follows_its_values(tmp_path):
    """Every value counts but ``lr`` (each run's config hash has its family's, through the generated layer);
    ``epochs``, added after the first protocol-2 runs, counts only when set, so the records of a protocol of one
    epoch keep their identity."""
    from mapworld.protocol import load_protocol

    spec = yaml.safe_load((ROOT / "configs" / "protocols" / "lr_sweep.yaml").read_text())
    identities = []
    for change in ({}, {"lr": {}}, {"epochs": 1}, {"evaluations": 3}, {"lr": {"TransFuser": 1e-4}},
                   {"epochs": 2, "evaluations": 2}):
        (tmp_path / "p.yaml").write_text(yaml.safe_dump({**spec, **change}))
        identities.append(load_protocol(tmp_path / "p.yaml").identity())
    assert identities[0] == identities[1] == identities[2] == identities[4] and len(set(identities)) == 3


def test_a_protocol_of_several_epochs_spreads_its_validations_and_warm_up_over_them(tmp_path):
    """epochs passes over train_samples scenes: the trainer's epochs, validations evenly spaced within each
    epoch, and the warm-up a fraction of all the run's steps."""
    from mapworld.protocol import load_protocol, overlay

    spec = yaml.safe_load((ROOT / "configs" / "protocols" / "curated.yaml").read_text())
    (tmp_path / "p.yaml").write_text(yaml.safe_dump({**spec, "epochs": 2, "evaluations": 6, "warmup_fraction": 0.03}))
    protocol = load_protocol(tmp_path / "p.yaml")
    layer = overlay(protocol, trainable=True)
    assert (layer["trainer"]["max_epochs"], layer["trainer"]["val_check_interval"]) == (2, pytest.approx(1 / 3))
    assert layer["model"]["init_args"]["warmup_epochs"] == pytest.approx(0.06)
    assert protocol.samples_seen == 2 * spec["train_samples"]
    assert layer["data"]["init_args"]["source"]["init_args"]["world"] == {
        f"{spec['train_split']}_size": spec["train_samples"], f"{spec['val_split']}_size": spec["val_scenes"]}


@pytest.mark.slow
def test_bench_protocol_measures_every_entry_and_projects_the_plan(protocol_plan, monkeypatch):
    from mapworld.bench_protocol import bench_protocol

    # DiffusionDrive plans from the anchors its prepare command writes to the data cache: the small copy's own
    config = yaml.safe_load((protocol_plan / "leaderboard.yaml").read_text())
    config["entries"].append({"name": "diffusiondrive", "config": "zoo/diffusiondrive.yaml",
                              "set": {"data.init_args.batch_size": 4, "model.init_args.num_modes": 4},
                              "prepare": [["anchors", "--k", "4", "--dims", "xy"]]})
    (protocol_plan / "leaderboard.yaml").write_text(yaml.safe_dump(config))
    monkeypatch.setenv("MAPWORLD_CACHE", str(protocol_plan / "user_cache"))
    plan = load_plan(str(protocol_plan / "leaderboard.yaml"))
    report = bench_protocol([str(protocol_plan / "leaderboard.yaml")], seeds=[3], steps=2, scenes=4,
                            only=["ego_mlp", "constant_velocity", "diffusiondrive"])
    rows = report["plans"][str(protocol_plan / "leaderboard.yaml")]["entries"]
    ego, cv, dd = rows["ego_mlp"], rows["constant_velocity"], rows["diffusiondrive"]
    assert dd["prepare_ms_per_sample"] > 0 and dd["plan_ms"] > 0 and dd["train_samples_per_s"] > 0
    assert not (protocol_plan / "user_cache").exists()  # the user's data cache is not touched
    for row, seeds in ((ego, 3), (cv, 1)):  # a reference planner runs once, whatever the seeds
        assert row["seeds"] == seeds and row["load_ms"] > 0 and row["test_score_ms"] > 0 and row["startup_s"] > 0
        assert row["run_total_s"] == pytest.approx(sum(row["run_s"].values()), abs=0.2)
        assert row["total_s"] == pytest.approx(seeds * row["run_total_s"] + row["caches_s"], abs=0.5)
    # the ego MLP trains: one epoch of the protocol's samples at the measured rate, 2 validations of 4 scenes
    assert ego["run_s"]["train"] == pytest.approx(plan.protocol.train_samples / ego["train_samples_per_s"], abs=0.1)
    assert set(cv["run_s"]) == {"startup", "test"} and cv["cache_ms_per_sample"]["train"] is None
    # neither reads sensors: the constant-velocity runs score from the caches the ego MLP's data built; the ego
    # MLP's prepare command (anchors) ran on the small copy and counts once, with its caches
    assert ego["prepare_ms_per_sample"] > 0 and "prepare_ms_per_sample" not in cv
    assert ego["caches_s"] >= ego["prepare_ms_per_sample"] * plan.protocol.train_samples / 1000 and cv["caches_s"] == 0
    assert report["total_h"] == pytest.approx((ego["total_s"] + cv["total_s"] + dd["total_s"]) / 3600, abs=0.01)
    assert not (protocol_plan / "results").exists()  # measured on copies, nothing of the plan's results written


@pytest.mark.slow
def test_an_interrupted_run_resumes_from_its_last_step_and_scores_as_an_uninterrupted_one(protocol_plan):
    """The leaderboard's process group is killed mid-fit (as when the machine goes away); the next
    leaderboard goes on from the run's last step checkpoint, counts both attempts' time, and ends with the
    scores of a run that was never stopped."""
    import os
    import signal
    import subprocess
    import sys
    import time

    config = yaml.safe_load((protocol_plan / "leaderboard.yaml").read_text())
    protocol = yaml.safe_load((protocol_plan / "protocol.yaml").read_text())
    (protocol_plan / "protocol.yaml").write_text(yaml.safe_dump({**protocol, "train_samples": 96}))
    (protocol_plan / "every_step.yaml").write_text(  # a step checkpoint and a training-log flush after each step
        "save_every_n_steps: 1\ntrainer:\n  log_every_n_steps: 1\n  logger:\n    init_args:\n      flush_logs_every_n_steps: 1\n")
    ego = {**config["entries"][0], "prepare": [], "config": ["zoo/ego_mlp.yaml", str(protocol_plan / "every_step.yaml")]}
    for name in ("stopped", "straight"):
        (protocol_plan / f"{name}.yaml").write_text(yaml.safe_dump(
            {**config, "results": str(protocol_plan / name), "also_test": [], "compare": [], "entries": [ego]}))
    run(load_plan(str(protocol_plan / "straight.yaml")), echo=lambda *_: None)
    straight = json.loads((protocol_plan / "straight" / "runs" / "ego_mlp" / "seed_0" / "record.json").read_text())

    folder = protocol_plan / "stopped" / "runs" / "ego_mlp" / "seed_0"
    first_validation = folder / "fit" / "version_0" / "val_scores" / "per_scene_step_0000012.csv"
    board = subprocess.Popen([sys.executable, "-m", "mapworld", "leaderboard", "--config",
                              str(protocol_plan / "stopped.yaml")], cwd=ROOT, start_new_session=True,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 600
    while not first_validation.is_file() and board.poll() is None and time.time() < deadline:
        time.sleep(0.02)
    os.killpg(board.pid, signal.SIGKILL)  # the leaderboard and its run's process, mid-fit
    board.wait()
    assert first_validation.is_file() and not (folder / "record.json").is_file()
    from mapworld.leaderboard import checkpoint_step

    stopped_at = checkpoint_step(folder / "fit" / "version_0" / "checkpoints" / "resume.ckpt")
    assert 12 <= stopped_at < 24
    first_log = (folder / "fit" / "version_0" / "metrics.csv").read_text()
    assert "train/loss" in first_log.splitlines()[0] and len(first_log.splitlines()) > 12
    # as a run begun by a version that kept no attempts left it: its first attempt starts at the record's start
    spec = json.loads((folder / "run_spec.json").read_text())
    del spec["record"]["attempts"]
    (folder / "run_spec.json").write_text(json.dumps(spec))

    [record] = run(load_plan(str(protocol_plan / "stopped.yaml")), echo=lambda *_: None)
    assert record["status"] == "done" and record["resumed"] is True, record.get("reason")
    assert len(record["attempts"]) == 2 and record["wall_s"] == pytest.approx(
        sum(a["wall_s"] for a in record["attempts"]), abs=0.2) and record["attempts"][0]["wall_s"] > 0
    assert [p["step"] for p in record["val_curve"]] == [p["step"] for p in straight["val_curve"]] == [12, 24]
    assert "Restoring states from the checkpoint" in (folder / "fit.log").read_text()
    # the first attempt's training log is kept beside the resumed attempt's (Lightning deletes metrics.csv)
    assert (folder / "fit" / "version_0" / "metrics_attempt_1.csv").read_text() == first_log
    resumed_steps = {int(r["step"]) for r in csv.DictReader(open(folder / "fit" / "version_0" / "metrics.csv"))}
    assert min(resumed_steps) >= stopped_at - 1 and max(resumed_steps) >= 23
    assert pathlib.Path(record["per_scene"]).read_text() == pathlib.Path(straight["per_scene"]).read_text()
    assert pathlib.Path(record["last"]["per_scene"]).read_text() == pathlib.Path(straight["last"]["per_scene"]).read_text()
