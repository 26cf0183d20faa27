"""``mapworld bench sensors`` of an older commit, with this checkout's per-scene paired intervals.

Commits before 5565343 report only the mean PDMS of each blanked variant. This script runs that commit's
own ``bench_sensor_ablation`` (its model, data and scorer, unchanged), keeps the per-scene rows its
scorers return, and adds what today's ``mapworld bench sensors`` reports: each drop (full - blanked, scene
by scene) with its paired 95 % bootstrap interval (``paired_bootstrap`` of this checkout's
``mapworld/metrics/intervals.py``, loaded by path, seed 0), on all scenes, ``red_light`` scenes and scenes
with and without a labelled agent. The output has the layout of today's report.

    git worktree add /work/before c23951b --detach
    cp mapworld/data/world/curated/test_curated.json /work/before/mapworld/data/world/curated/  # same key
    PYTHONPATH=/work/before python results/sensors/older_commit.py --config zoo/transfuser.yaml \\
        --config <a layer: data.init_args.test_split: test_curated> --ckpt <checkpoint> --out results/sensors/before.json
"""

from __future__ import annotations

import argparse
import importlib.util
import json
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def _intervals():
    spec = importlib.util.spec_from_file_location("intervals_today", HERE.parent.parent / "mapworld" / "metrics" / "intervals.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def main() -> None:
    import mapworld
    from mapworld import bench
    from mapworld.metrics.scorer import DrivingScore
    from mapworld.models.planner import PlannerModule

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", action="append", required=True)
    p.add_argument("--ckpt", required=True)
    p.add_argument("--split", default="test", choices=["val", "test"])
    p.add_argument("--out", required=True)
    args = p.parse_args()

    rows_by_variant: list[list[dict]] = []  # in the order the variants' scorers report: full, camera, lidar
    with_agents: dict[str, bool] = {}
    rows, plan_earlier = DrivingScore.rows, PlannerModule.plan_earlier

    def keep_rows(self):
        out = rows(self)
        rows_by_variant.append(out)
        return out

    def note_agents(self, batch):
        has = batch["targets"]["agent_labels"].any(-1).tolist()
        with_agents.update(zip(batch["meta"]["token"], has, strict=True))
        return plan_earlier(self, batch)

    DrivingScore.rows, PlannerModule.plan_earlier = keep_rows, note_agents
    result = bench.bench_sensor_ablation(args.config, args.ckpt, split=args.split)
    names = ["full", "blank_camera", "blank_lidar"]
    per_scene = {}
    for name, variant_rows in zip(names, rows_by_variant, strict=True):
        groups = {"all": variant_rows, "red_light": [r for r in variant_rows if r["scenario_type"] == "red_light"],
                  "with_agents": [r for r in variant_rows if with_agents[r["token"]]],
                  "without_agents": [r for r in variant_rows if not with_agents[r["token"]]]}
        per_scene[name] = {g: {r["token"]: float(r["pdms"]) for r in rs} for g, rs in groups.items()}
    paired_bootstrap = _intervals().paired_bootstrap
    result["drop"] = {}
    for name in names[1:]:
        result["drop"][name] = {}
        for group, full in per_scene["full"].items():
            tokens = sorted(full)
            if tokens:
                test = paired_bootstrap(np.array([full[t] for t in tokens]),
                                        np.array([per_scene[name][group][t] for t in tokens]), np.random.default_rng(0))
                result["drop"][name][group] = {**test, "scenes": len(tokens)}
    result["mapworld"] = str(Path(mapworld.__file__).parent)
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result["drop"]))


if __name__ == "__main__":
    main()
