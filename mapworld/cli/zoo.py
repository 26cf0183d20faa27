"""Zoo commands: ``anchors``, ``anchor-scores`` and ``leaderboard``."""

from __future__ import annotations

import argparse
import json

from ..lightning_cli import data_from_configs


def _loads(load, *args) -> bool:
    """Whether ``load(*args)`` accepts the file (``--if-missing``: a valid file is kept)."""
    try:
        load(*args)
    except (FileNotFoundError, ValueError):
        return False
    return True


def _split_file_arguments(p: argparse.ArgumentParser) -> None:
    """The options of the commands that write a file per training split into the data cache."""
    p.add_argument("--data", action="append", metavar="CONFIG", help="the run's config(s), as given to fit")
    p.add_argument("--split", default=None, help="a split of the data source (default: the run's training split)")
    p.add_argument("--root", default=None, help="data cache directory (default $MAPWORLD_CACHE or ~/.cache/mapworld)")
    p.add_argument("--out", default=None, help="write here instead of the cache directory")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--if-missing", action="store_true", help="keep a valid file that is already there")


def _anchors(args: argparse.Namespace) -> None:
    import json
    import time

    from ..models.anchors import anchor_path, cluster_anchors, load_anchors, write_anchors

    if not args.data:
        raise ValueError("--data: give the config(s) of the run whose training split is clustered")
    datamodule = data_from_configs(args.data)
    source, split = datamodule.source, args.split or datamodule.splits["train"]
    identity = source.identity(split)
    target = args.out or anchor_path(identity, args.k, args.dims, args.root)
    if args.if_missing and _loads(load_anchors, target, identity, args.k, args.dims):
        print(json.dumps({"anchors": str(target), "identity": identity, "kept": True}))
        return
    t0 = time.perf_counter()
    trajectories = source.expert_trajectories(split, workers=args.workers)
    t1 = time.perf_counter()
    anchors = cluster_anchors(trajectories, args.k, args.dims, seed=args.seed)
    path = write_anchors(target, anchors, identity, split, args.dims, len(trajectories))
    print(json.dumps({"anchors": str(path), "identity": identity, "split": split, "k": args.k, "dims": args.dims,
                      "samples": len(trajectories), "trajectories_s": round(t1 - t0, 1),
                      "cluster_s": round(time.perf_counter() - t1, 1)}))


def _anchor_scores(args: argparse.Namespace) -> None:
    import json
    import sys
    import time

    from ..models.anchors import (
        anchor_path,
        anchors_digest,
        load_anchors,
        load_scores,
        score_anchors,
        score_path,
        write_scores,
    )

    if not args.data:
        raise ValueError("--data: give the config(s) of the run whose training split is scored")
    datamodule = data_from_configs(args.data)
    source = datamodule.source
    args.split = args.split or datamodule.splits["train"]
    identity = source.identity(args.split)
    anchors = load_anchors(args.anchors or anchor_path(identity, args.k, "xyh", args.root), identity, args.k, "xyh")
    digest = anchors_digest(anchors)
    target = args.out or score_path(identity, args.k, digest, args.root)
    if args.if_missing and _loads(load_scores, target, identity, args.k, digest):
        print(json.dumps({"anchor_scores": str(target), "identity": identity, "kept": True}))
        return
    dataset = source.scoring_dataset(args.split)
    t0 = time.perf_counter()
    step = max(1, len(dataset) // args.chunk // 20)

    def progress(done: int, total: int) -> None:
        if done % step == 0 or done == total:
            print(f"anchor-scores: {done}/{total} chunks, {time.perf_counter() - t0:.0f} s", file=sys.stderr)

    tokens, scores = score_anchors(dataset, anchors, args.workers, args.chunk, progress)
    seconds = time.perf_counter() - t0
    path = write_scores(target, tokens, scores, identity, args.split, digest, seconds)
    print(json.dumps({"anchor_scores": str(path), "identity": identity, "split": args.split, "k": args.k,
                      "samples": len(tokens), "seconds": round(seconds, 1),
                      "mean": dict(zip(("nc", "dac", "ep", "ttc", "comfort"),
                                       [round(float(v), 4) for v in scores.reshape(-1, scores.shape[-1]).mean(0)],
                                       strict=True))}))


def _leaderboard(args: argparse.Namespace) -> None:
    from ..leaderboard import load_plan, run

    plan = load_plan(args.config, quick=args.quick, results=args.results, overlays=args.overlay)
    if args.rehash:
        from ..leaderboard import rehash_records

        changed = rehash_records(plan.results)
        print(f"leaderboard: {len(changed)} record(s) moved to the content hash")
        records = run(plan, only=[])  # tabulate again with the new hashes
    else:
        records = run(plan, only=args.only, only_seeds=args.seeds)
    failed = [r for r in records if r["status"] == "failed"]
    pending = [r for r in records if r["status"] == "pending"]
    table = json.loads((plan.results / "leaderboard.json").read_text()).get("rows", [])
    for row in table:
        if row.get("status") == "done":
            spread = f" +- {row['pdms_std']:.3f}" if row.get("seeds", 0) > 1 else ""
            print(f"  {row['entry']}: PDMS {row['pdms']:.3f}{spread}, EPDMS {row.get('epdms', float('nan')):.3f} "
                  f"({row['seeds']} seed(s), {row['scenes']} scenes)")
        else:
            print(f"  {row['entry']}: {row.get('status')}")
    print(f"leaderboard: {len(records) - len(failed) - len(pending)} runs done, {len(failed)} failed, "
          f"{len(pending)} not run yet; tables in {plan.results / 'leaderboard.md'}, plots "
          f"{plan.results / 'pdms_vs_latency.png'} and {plan.results / 'per_scenario.png'}")


def add_commands(sub) -> None:
    a = sub.add_parser("anchors", help="k-means trajectory anchors of a training split (DiffusionDrive, WoTE)")
    a.add_argument("--k", type=int, required=True, help="number of anchors (DiffusionDrive 20, WoTE 256)")
    a.add_argument("--dims", required=True, choices=["xy", "xyh"], help="xy: KMeans (DiffusionDrive); "
                   "xyh: MiniBatchKMeans (WoTE)")
    _split_file_arguments(a)
    a.add_argument("--seed", type=int, default=0, help="k-means random_state")
    a.set_defaults(func=_anchors)
    r = sub.add_parser("anchor-scores", help="NC, DAC, EP, TTC and comfort of every xyh anchor on every sample of "
                       "a training split (WoTE's simulation-reward targets)")
    r.add_argument("--k", type=int, required=True, help="number of anchors (the xyh file of `mapworld anchors`)")
    _split_file_arguments(r)
    r.add_argument("--anchors", default=None, help="anchor file (default: the cache's file for the split)")
    r.add_argument("--chunk", type=int, default=16, help="samples scored together")
    r.set_defaults(func=_anchor_scores)
    lb = sub.add_parser("leaderboard", help="train and test zoo entries over seeds; tables, plots (docs/leaderboard.md)")
    lb.add_argument("--config", default="configs/leaderboard.yaml")
    lb.add_argument("--quick", action="store_true", help="the config's quick section: one seed, short runs")
    lb.add_argument("--results", default=None, help="results folder (default: the config's)")
    lb.add_argument("--rehash", action="store_true",
                    help="move records written with the old byte hash of their configs to the content hash "
                         "where git shows the same configs, then tabulate")
    lb.add_argument("--seeds", nargs="+", type=int, metavar="SEED", help="run just these seeds now (of the entries "
                    "run now); tabulate the others from their records")
    lb.add_argument("--overlay", action="append", default=[], metavar="CFG",
                    help="a config layered on every entry after the plan's overlays, e.g. a device recipe "
                         "(configs/recipes/protocol_gpu.yaml); it is part of every run's config hash")
    lb.add_argument("--only", nargs="+", metavar="ENTRY", help="run just these entries now; tabulate the others "
                    "from their records (a resumable piece of a long leaderboard)")
    lb.set_defaults(func=_leaderboard)
