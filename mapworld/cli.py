"""The ``mapworld`` command: world preview, benchmarks (training commands join with the zoo core)."""

from __future__ import annotations

import argparse
import os
import sys


def _preview(args: argparse.Namespace) -> None:
    from .data.world import EmbeddedWorld, WorldConfig
    from .viz import write_preview

    world = EmbeddedWorld(WorldConfig(seed=args.seed), args.profile, sensors=not args.no_sensors)
    sample = world.sample(args.split, args.index)
    write_preview(sample, args.profile, args.out)
    meta = sample["meta"]
    print(f"wrote {args.out}: {meta['split']}[{args.index}] {meta['scenario_type']} token {meta['token']}")


def _bench(args: argparse.Namespace) -> None:
    from .bench import (
        bench_breakdown,
        bench_cache,
        bench_data,
        bench_diffusion_noise,
        bench_latency,
        bench_schedule,
        bench_score,
        bench_sensor_ablation,
        bench_train,
        print_result,
    )

    if args.what not in ("sensors", "diffusion-noise", "confidence", "world-model-target") and args.n is None:
        args.n = 200
    if args.what != "latency" and args.runs is None:
        args.runs = 3
    if args.what == "latency":
        if not args.models:
            raise ValueError("bench latency: --models <name> [<name> ...] is required (mapworld.list_models())")
        print_result(bench_latency(args.models, profile=args.profile, batch_sizes=tuple(args.batch_sizes),
                                   runs=args.runs or 30, threads=args.threads, backbone=args.backbone))
    elif args.what == "score":
        print_result(bench_score(n=args.n, runs=args.runs, seed=args.seed))
    elif args.what == "sensors":
        if not args.config or not args.ckpt:
            raise ValueError("bench sensors: --config zoo/<model>.yaml and --ckpt <checkpoint> are required")
        print_result(bench_sensor_ablation(args.config, args.ckpt, split=args.split, n=args.n))
    elif args.what == "schedule":
        if not args.config:
            raise ValueError("bench schedule: --config zoo/<model>.yaml is required")
        print_result(bench_schedule(args.config, out=args.out, test=not args.no_test, seed=args.train_seed))
    elif args.what == "diffusion-noise":
        if not args.config or not args.ckpt:
            raise ValueError("bench diffusion-noise: --config zoo/<model>.yaml and --ckpt <checkpoint> are required")
        print_result(bench_diffusion_noise(args.config, args.ckpt, split=args.split, n=args.n or 64))
    elif args.what == "navsim-roundtrip":
        from .data.navsim.roundtrip import round_trip

        print_result(round_trip(args.n, split=args.split if args.split != "test" else "val", profile=args.profile,
                                sensors=not args.no_sensors, seed=args.seed, scores=True))
    elif args.what == "navsim-official":
        from .data.navsim.devkit import cross_check

        names = ("root", "python", "navsim_v2", "nuplan") if args.targets else (
            "root", "python", "navsim_v1", "navsim_v2", "nuplan")
        needed = [f"--{n.replace('_', '-')}" for n in names if not getattr(args, n)]
        if needed:
            raise ValueError(f"bench navsim-official: {', '.join(needed)} required (docs/navsim.md)")
        work = args.out if args.out != "outputs/schedule" else "outputs/navsim_official"
        if args.targets:
            from .data.navsim.devkit import compare_transfuser_targets

            tokens = os.path.join(args.root, "tokens.yaml")  # an export's scene filter: its world scenes first
            print_result(compare_transfuser_targets(args.python, args.navsim_v2, args.nuplan, args.root,
                                                    args.maps_root or os.path.join(args.root, "maps"), args.logs, work,
                                                    n=args.n, tokens=tokens if os.path.isfile(tokens) else None))
        else:
            print_result(cross_check(args.root, args.python, args.navsim_v1, args.navsim_v2, args.nuplan, work,
                                     world_seed=args.world_seed))
    elif args.what in ("confidence", "world-model-target"):
        from .bench_map_world import bench_confidence, bench_world_model_target

        if not args.config:
            raise ValueError(f"bench {args.what}: --config zoo/<model>.yaml is required")
        run = bench_confidence if args.what == "confidence" else bench_world_model_target
        sizes = {k: v for k, v in (("steps", args.steps), ("val_scenes", args.n)) if v is not None}
        print_result(run(args.config, args.set or [], ckpt=args.ckpt, **sizes))
    elif args.what == "train":
        if not args.config:
            raise ValueError("bench train: --config zoo/<model>.yaml is required")
        print_result(bench_train(args.config, steps=args.steps or 30))
    elif args.breakdown:
        print_result(bench_breakdown(profile=args.profile, n=args.n, seed=args.seed))
    elif args.from_cache:
        print_result(bench_cache(args.from_cache, n=args.n * 5, runs=args.runs))
    else:
        print_result(bench_data(profile=args.profile, n=args.n, runs=args.runs, seed=args.seed,
                                sensors=not args.no_sensors))


def _world_source(args: argparse.Namespace):
    from .data.datamodule import WorldSource
    from .data.world import WorldConfig

    sizes = {f"{args.split}_size": args.size} if args.size is not None else {}
    return WorldSource(WorldConfig(seed=args.seed, **sizes), args.profile, sensors=args.sensors,
                       future_sensors=args.future_sensors)


def _data(args: argparse.Namespace) -> None:
    import json

    from .data.cache import verify_cache, write_cache

    if args.action == "verify-navsim":
        from .data.navsim.verify import verify_root

        result = verify_root(args.dir, tokens=args.tokens)
        print(json.dumps(result, indent=1))
        if not result["ok"]:
            raise SystemExit(1)
        return
    if args.action == "export-navsim":
        from .data.navsim.export import export_world
        from .data.world import EmbeddedWorld, WorldConfig

        world = EmbeddedWorld(WorldConfig(seed=args.seed), args.profile, sensors=args.sensors)
        n = args.n if args.n is not None else world.config.size(args.split)
        print(json.dumps(export_world(world, args.split, range(n), args.to, sensors=args.sensors)))
        return
    if args.action == "cache":
        if args.config:
            source = data_from_configs(args.config).source  # e.g. configs/navsim.yaml: --split navtrain
        else:
            if args.split not in ("train", "val", "test", "ood"):
                raise ValueError(f"--split {args.split!r}: the embedded world's splits are train, val, test, ood "
                                 "(other split names come from a data config: --config)")
            source = _world_source(args)
        groups = tuple(g.strip() for g in args.groups.split(",") if g.strip())
        unknown = sorted(set(groups) - {"features", "targets", "scene", "meta"})
        if unknown:
            raise ValueError(f"--groups: unknown group {unknown[0]!r}; choose from features, targets, scene, meta")
        spec = source.cache_spec(args.split, groups=groups + (() if "meta" in groups else ("meta",)),
                                 shard_size=args.shard_size)
        # the world's generator, or a source's sampler that builds only the cached groups (NAVSIM)
        sampler = source.generator if hasattr(source, "generator") else source.cache_sampler(spec.groups)
        index = write_cache(sampler, spec, args.to, workers=args.workers, progress=not args.quiet)
        print(json.dumps({"index": str(index), **verify_cache(args.to)}))
    else:
        print(json.dumps(verify_cache(args.dir)))


def _navsim(args: argparse.Namespace) -> None:
    import json

    import torch

    from .data.navsim.submission import predict_submission, write_submission

    cli = lightning_cli([a for c in args.config for a in ("--config", c)], run=False)
    state = torch.load(args.ckpt, map_location="cpu", weights_only=False)  # a checkpoint this zoo wrote
    cli.model.load_state_dict(state["state_dict"])
    plans = predict_submission(cli.model, cli.datamodule.source.dataset(args.split), args.batch_size)
    meta = {"team_name": args.team_name, "authors": args.authors, "email": args.email,
            "institution": args.institution, "country / region": args.country}
    path = write_submission(args.to, plans, meta)
    print(json.dumps({"submission": str(path), "split": args.split, "scenes": len(plans)}))


def _report(args: argparse.Namespace) -> None:
    from .bench import print_result
    from .data.world.report import world_report

    print_result(world_report(split=args.split, n=args.n, profile=args.profile, seed=args.seed,
                              workers=args.workers))


def _score(args: argparse.Namespace) -> None:
    from .bench import print_result
    from .metrics.score import score_planner

    print_result(score_planner(args.planner, split=args.split, n=args.n, seed=args.seed, out=args.out,
                               workers=args.workers))


def data_from_configs(paths: list[str]):
    """The data module that ``lightning fit --config P1 --config P2 ...`` would build (the ``data``
    sections of the configs merged, later ones overriding; the default data module where none has
    one), without building the model."""
    from jsonargparse import ArgumentParser
    from lightning.pytorch import LightningDataModule
    from omegaconf import OmegaConf

    sections = [OmegaConf.load(p).get("data") for p in paths]
    parser = ArgumentParser(exit_on_error=False)
    parser.add_subclass_arguments(LightningDataModule, "data", required=True)
    # layered one by one as the CLI layers --config files (a later class_path keeps only the
    # earlier init_args the new class accepts)
    config = parser.parse_object({"data": {"class_path": "mapworld.data.datamodule.DrivingDataModule"}})
    for section in sections:
        if section is not None:
            config = parser.parse_object({"data": OmegaConf.to_container(section)}, config)
    return parser.instantiate(config).data


def _loads(load, *args) -> bool:
    """Whether ``load(*args)`` accepts the file (``--if-missing``: a valid file is kept)."""
    try:
        load(*args)
    except (FileNotFoundError, ValueError):
        return False
    return True


def _anchors(args: argparse.Namespace) -> None:
    import json
    import time

    from .models.anchors import anchor_path, cluster_anchors, load_anchors, write_anchors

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

    from .models.anchors import (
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
    from .leaderboard import load_plan, run

    plan = load_plan(args.config, quick=args.quick, results=args.results)
    if args.rehash:
        from .leaderboard import rehash_records

        changed = rehash_records(plan.results)
        print(f"leaderboard: {len(changed)} record(s) moved to the content hash")
        records = run(plan, only=[])  # tabulate again with the new hashes
    else:
        records = run(plan, only=args.only)
    failed = [r for r in records if r["status"] == "failed"]
    pending = [r for r in records if r["status"] == "pending"]
    print(f"leaderboard: {len(records) - len(failed) - len(pending)} runs done, {len(failed)} failed, "
          f"{len(pending)} not run yet; tables in {plan.results}")


def _export(args: argparse.Namespace) -> None:
    import json

    from .hub import export_release

    cfg = export_release(args.ckpt, args.to, name=args.name, config=args.config, metrics=args.metrics,
                         split=args.split)
    print(json.dumps({"release": cfg.name, "to": str(args.to), "model": cfg.model, "split": cfg.split,
                      "metrics": {k: cfg.metrics[k] for k in list(cfg.metrics)[:4]},
                      "files": {f.name: f.sha256 for f in cfg.files}}))


def _release(args: argparse.Namespace) -> None:
    import json

    from .hub import release_leaderboard

    print(json.dumps(release_leaderboard(args.results, args.to, tag=args.tag)))


def _download(args: argparse.Namespace) -> None:
    import json

    from .hub import download_release, hub_settings
    from .hub.load import resolve
    from .hub.pretrained import pretrained_cfgs

    if args.list:
        cfgs, problems = pretrained_cfgs()
        for problem in problems:
            print(f"mapworld download: {problem}", file=sys.stderr)
        print(json.dumps({name: {"model": c.model, "pdms": c.metrics.get("pdms", c.metrics.get("val/pdms")),
                                 "split": c.split,
                                 "sources": [str(s) for s in c.sources]} for name, c in sorted(cfgs.items())}))
        return
    if not args.name:
        raise ValueError("download: give a release name (mapworld download --list shows them)")
    cfg = resolve(args.name)
    paths = download_release(cfg, args.to, progress=not args.quiet)
    print(json.dumps({"release": cfg.name, "files": {n: str(p) for n, p in paths.items()},
                      "cache": str(hub_settings().cache_dir)}))


def _split_file_arguments(p: argparse.ArgumentParser) -> None:
    """The options of the commands that write a file per training split into the data cache."""
    p.add_argument("--data", action="append", metavar="CONFIG", help="the run's config(s), as given to fit")
    p.add_argument("--split", default=None, help="a split of the data source (default: the run's training split)")
    p.add_argument("--root", default=None, help="data cache directory (default $MAPWORLD_CACHE or ~/.cache/mapworld)")
    p.add_argument("--out", default=None, help="write here instead of the cache directory")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--if-missing", action="store_true", help="keep a valid file that is already there")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mapworld", description=__doc__)
    parser.epilog = ("training and evaluation: mapworld fit|validate|test|predict --config zoo/<model>.yaml "
                     "[--config configs/...] (LightningCLI; --help on each)")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("preview", help="draw one sample of the embedded world to a PNG")
    p.add_argument("--split", default="val", choices=["train", "val", "test", "ood"])
    p.add_argument("--index", type=int, default=0)
    p.add_argument("--out", default="preview.png")
    p.add_argument("--profile", default="default")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-sensors", action="store_true", help="skip the camera strip and the LiDAR panel")
    p.set_defaults(func=_preview)
    b = sub.add_parser("bench", help="benchmarks; the last line printed is JSON")
    b.add_argument("what", choices=["data", "score", "train", "schedule", "sensors", "latency", "diffusion-noise",
                                    "navsim-roundtrip", "navsim-official", "confidence", "world-model-target"],
                   help="schedule: fit a zoo config on its default schedule (timed), then test its best checkpoint; "
                        "sensors: PDMS of a checkpoint with the camera or the LiDAR blanked; "
                        "latency: inference ms per sample of registered models, ratios to the last one; "
                        "diffusion-noise: how much start noise a trained DiffusionDrive removes; "
                        "navsim-roundtrip: export world samples as NAVSIM data, read them back, compare; "
                        "navsim-official: score an export with the official navsim v1.1 / v2.2 and with our suite; "
                        "confidence: does a multi-mode planner's confidence learn (--steps, --n val scenes); "
                        "world-model-target: MAP-World's world-model CE for the expert vs a candidate 5 m aside")
    b.add_argument("--models", nargs="+", help="latency: registered model names; ratios are against the last")
    b.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 8], help="latency: batch sizes")
    b.add_argument("--threads", type=int, default=2, help="latency: intra-op threads for every model")
    b.add_argument("--backbone", help="latency: timm encoder for both branches (default: each model's own)")
    b.add_argument("--config", action="append", help="train: zoo / overlay configs, in layering order")
    b.add_argument("--steps", type=int, default=None, help="train: timed optimisation steps (default 30); "
                   "confidence, world-model-target: training steps (default 300)")
    b.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="confidence, world-model-target: a LightningCLI override, e.g. model.init_args.num_modes=4")
    b.add_argument("--out", default="outputs/schedule", help="schedule: where the runs are written")
    b.add_argument("--no-test", action="store_true", help="schedule: stop after fit (val metrics only)")
    b.add_argument("--train-seed", type=int, default=None, help="schedule: seed_everything for the run (default: the config's)")
    b.add_argument("--ckpt", help="sensors, diffusion-noise, confidence, world-model-target: the checkpoint to evaluate "
                   "(confidence, world-model-target: instead of training one)")
    b.add_argument("--split", default="test", choices=["val", "test"], help="sensors: the split to evaluate")
    b.add_argument("--profile", default="default")
    b.add_argument("--n", type=int, default=None,
                   help="training samples (data) or val scenes (score) per run (default 200); sensors: scenes (default all); "
                        "confidence / world-model-target: val scenes (default 256 / 64)")
    b.add_argument("--runs", type=int, default=None, help="repetitions (default 3; latency: 30 timed rounds)")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--no-sensors", action="store_true", help="world, targets and scene context only")
    b.add_argument("--from-cache", metavar="DIR", help="read rate of a feature cache instead")
    b.add_argument("--breakdown", action="store_true", help="milliseconds per stage of sample generation")
    b.add_argument("--root", help="navsim-official: an export of mapworld data export-navsim")
    b.add_argument("--world-seed", type=int, default=None,
                   help="navsim-official: the export's --seed; also scores the world's own samples (WorldSource)")
    b.add_argument("--python", help="navsim-official: the devkit environment's interpreter (numpy 1.23)")
    b.add_argument("--navsim-v1", help="navsim-official: a navsim v1.1 checkout (0811876c)")
    b.add_argument("--navsim-v2", help="navsim-official: a navsim v2.2 checkout (0a380a90)")
    b.add_argument("--nuplan", help="navsim-official: a nuplan-devkit checkout (e9241677)")
    b.add_argument("--targets", action="store_true",
                   help="navsim-official: compare TransFuser's targets with navsim's TransfuserTargetBuilder instead")
    b.add_argument("--maps-root", help="navsim-official --targets: the maps (default <root>/maps)")
    b.add_argument("--logs", default="val", help="navsim-official --targets: the navsim_logs folder (default val)")
    b.set_defaults(func=_bench)
    d = sub.add_parser("data", help="feature caches: build and verify")
    dsub = d.add_subparsers(dest="action", required=True)
    c = dsub.add_parser("cache", help="write a split as checksummed shards (resumable)")
    c.add_argument("--split", required=True, help="train / val / test / ood, or a split of --config's source")
    c.add_argument("--to", required=True, metavar="DIR")
    c.add_argument("--config", action="append", default=None, metavar="CFG",
                   help="data config(s) whose source to cache (e.g. configs/navsim.yaml); "
                        "without one: the embedded world built from the options below")
    c.add_argument("--profile", default="default")
    c.add_argument("--sensors", action=argparse.BooleanOptionalAction, default=True)
    c.add_argument("--future-sensors", action="store_true")
    c.add_argument("--groups", default="features,targets,meta", help="comma list of features,targets,scene,meta")
    c.add_argument("--size", type=int, default=None, help="split size (default: the world config's)")
    c.add_argument("--shard-size", type=int, default=256)
    c.add_argument("--workers", type=int, default=2)
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--quiet", action="store_true")
    x = dsub.add_parser("export-navsim", help="write world samples as a NAVSIM data root (logs, sensors, nuPlan maps)")
    x.add_argument("--split", default="val", choices=["train", "val", "test", "ood"])
    x.add_argument("--to", required=True, metavar="DIR")
    x.add_argument("--n", type=int, default=None, help="the first n samples (default: the whole split)")
    x.add_argument("--profile", default="paper", help="the camera render's size before scaling to 1920 x 1080")
    x.add_argument("--sensors", action=argparse.BooleanOptionalAction, default=True)
    x.add_argument("--seed", type=int, default=0)
    x.set_defaults(func=_data)
    v = dsub.add_parser("verify", help="check every shard of a cache against its checksums")
    v.add_argument("dir")
    vn = dsub.add_parser("verify-navsim", help="what in a NAVSIM data root the official devkit would reject: numpy-2 "
                         "pickles, invalid map geometry, a scene filter without the frames v2's EC needs (exit 1)")
    vn.add_argument("dir")
    vn.add_argument("--tokens", default=None, help="the scene filter (default: DIR/tokens.yaml)")
    for q in (c, v, vn):
        q.set_defaults(func=_data)
    n = sub.add_parser("navsim", help="NAVSIM data: leaderboard submissions (docs/navsim.md)")
    nsub = n.add_subparsers(dest="action", required=True)
    q = nsub.add_parser("submission", help="write NAVSIM's submission.pkl for a split of logs without annotations")
    q.add_argument("--config", action="append", required=True, metavar="CFG",
                   help="the run's configs, e.g. zoo/map_world.yaml and configs/navsim.yaml")
    q.add_argument("--ckpt", required=True, help="checkpoint of that run")
    q.add_argument("--split", default="private_test_e2e", help="a split of the data source")
    q.add_argument("--to", default="submission.pkl")
    q.add_argument("--batch-size", type=int, default=16)
    for field in ("team-name", "authors", "email", "institution", "country"):
        q.add_argument(f"--{field}", required=True, help="required by NAVSIM's leaderboard")
    q.set_defaults(func=_navsim)
    r = sub.add_parser("report", help="statistics of a world split (scenario mix, events, future spread)")
    r.add_argument("what", choices=["world"])
    r.add_argument("--split", default="val", choices=["train", "val", "test", "ood"])
    r.add_argument("--n", type=int, default=1000)
    r.add_argument("--profile", default="tiny")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--workers", type=int, default=2)
    r.set_defaults(func=_report)
    s = sub.add_parser("score", help="PDMS, EPDMS, open-loop and multi-modal metrics of a reference planner")
    s.add_argument("--planner", required=True, help="human, constant_velocity or pdm_closed")
    s.add_argument("--split", default="val", choices=["train", "val", "test", "ood"])
    s.add_argument("--n", type=int, default=200)
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--out", metavar="DIR", help="write per_scene.csv and summary.json there")
    s.add_argument("--workers", type=int, default=1, help="sample-generating worker processes")
    s.set_defaults(func=_score)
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
    e = sub.add_parser("export", help="write a checkpoint as a release: safetensors weights, config, model card "
                       "(docs/pretrained.md)")
    e.add_argument("--ckpt", required=True, help="a checkpoint of mapworld fit (RUN/checkpoints/*.ckpt)")
    e.add_argument("--to", required=True, metavar="DIR", help="release directory (index.json + one folder per release)")
    e.add_argument("--name", help="<zoo entry>.<tag> (default: the entry and embedded / navsim from the data)")
    e.add_argument("--config", help="the run's resolved config (default: RUN/config.yaml)")
    e.add_argument("--metrics", help="summary.json of a test run of this checkpoint (default: its val score)")
    e.add_argument("--split", help="the split --metrics was scored on (default: its stage)")
    e.set_defaults(func=_export)
    rl = sub.add_parser("release", help="the best run of every leaderboard entry as a release (docs/pretrained.md)")
    rl.add_argument("--results", default="results/leaderboard", help="a leaderboard's results folder")
    rl.add_argument("--to", required=True, metavar="DIR", help="release directory")
    rl.add_argument("--tag", help="release tag (default: embedded / navsim from the data)")
    rl.set_defaults(func=_release)
    dl = sub.add_parser("download", help="fetch and verify a pretrained release into the cache (or --to DIR)")
    dl.add_argument("name", nargs="?", help="<zoo entry>.<tag>, or a zoo entry for its first release")
    dl.add_argument("--to", default=None, metavar="DIR", help="also copy the release's files to DIR/<name>/")
    dl.add_argument("--list", action="store_true", help="list the releases the configured sources hold")
    dl.add_argument("--quiet", action="store_true", help="no progress bar")
    dl.set_defaults(func=_download)
    lb = sub.add_parser("leaderboard", help="train and test zoo entries over seeds; tables, plots (docs/leaderboard.md)")
    lb.add_argument("--config", default="configs/leaderboard.yaml")
    lb.add_argument("--quick", action="store_true", help="the config's quick section: one seed, short runs")
    lb.add_argument("--results", default=None, help="results folder (default: the config's)")
    lb.add_argument("--rehash", action="store_true",
                    help="move records written with the old byte hash of their configs to the content hash "
                         "where git shows the same configs, then tabulate")
    lb.add_argument("--only", nargs="+", metavar="ENTRY", help="run just these entries now; tabulate the others "
                    "from their records (a resumable piece of a long leaderboard)")
    lb.set_defaults(func=_leaderboard)
    return parser


LIGHTNING_COMMANDS = ("fit", "validate", "test", "predict")


def resolve_model_from_data(config) -> str | None:
    """Model arguments left at null that describe the data take the data source's values: ``profile``
    (the sensor profile) and ``future_bev_horizons`` (the horizons of targets.future_bev_semantic).
    Returns a message when both sides set a profile and they differ (the input sizes would not match)."""
    model_args = config.get("model.init_args")
    source = config.get("data.init_args.source")
    if model_args is None or not hasattr(source, "get"):
        return None
    if "future_bev_horizons" in model_args and model_args.future_bev_horizons is None:
        world = source.get("init_args.world")
        horizons = world.get("future_bev_horizons") if hasattr(world, "get") else \
            source.get("init_args.future_bev_horizons")  # a source without a world (NAVSIM) names them itself
        if horizons is not None:
            model_args.future_bev_horizons = list(horizons)
    if "profile" not in model_args:
        return None
    data_profile = source.get("init_args.profile")
    if model_args.profile is None:
        model_args.profile = data_profile
    elif data_profile is not None and model_args.profile != data_profile:
        return (f"model.init_args.profile={model_args.profile!r} but data.init_args.source.init_args.profile="
                f"{data_profile!r}: the model's input sizes follow its profile; set both to one profile or leave "
                "the model's at null to follow the data")
    return None


def lightning_cli(args: list[str], run: bool = True):
    """LightningCLI over the zoo: any PlannerModule, the shared data module, omegaconf configs."""
    from lightning.pytorch.cli import LightningCLI, SaveConfigCallback
    from lightning.pytorch.loggers import WandbLogger

    from .data.datamodule import DrivingDataModule
    from .models import PlannerModule

    class RunConfig(SaveConfigCallback):
        """The resolved config beside the run, with ``run.json`` (the command and the commit, which a
        release's model card quotes); with wandb also in the run's synced files and its config."""

        log_dir = None

        def setup(self, trainer, pl_module, stage: str) -> None:
            # trainer.log_dir is a collective under DDP: asked by every rank here, not in save_config,
            # which only rank 0 runs (a rank-0-only broadcast would wait for the others forever)
            if not self.already_saved:
                self.log_dir = trainer.log_dir
            super().setup(trainer, pl_module, stage)

        def save_config(self, trainer, pl_module, stage: str) -> None:
            import json
            import shlex

            from . import __version__
            from .hub.release import RUN_INFO, source_commit

            if self.log_dir:
                info = {"command": "mapworld " + shlex.join(sys.argv[1:] if args is None else args),
                        "commit": source_commit(), "mapworld": __version__, "stage": stage}
                os.makedirs(self.log_dir, exist_ok=True)
                with open(os.path.join(self.log_dir, RUN_INFO), "w") as f:
                    json.dump(info, f, indent=1)
            if isinstance(trainer.logger, WandbLogger):
                run = trainer.logger.experiment
                self.parser.save(self.config, os.path.join(run.dir, self.config_filename), skip_none=False,
                                 overwrite=True, multifile=False)
                run.config.update(self.config.as_dict(), allow_val_change=True)

    class ZooCLI(LightningCLI):
        release = None  # (release, its config, its weights) of --init_from / --ckpt_path pretrained:NAME

        def add_arguments_to_parser(self, parser) -> None:
            parser.set_defaults({"data": {"class_path": "mapworld.data.datamodule.DrivingDataModule"}})
            parser.add_argument("--recipe", choices=["zoo", "published"], default="zoo",
                                help="zoo: the config's own schedule; published: the model's paper recipe "
                                     "(optimiser, epochs, backbones, batch from the devices; mapworld.models.recipes)")
            parser.add_argument("--init_from", type=str | None, default=None,
                                help="pretrained:NAME (or a release folder): start from a release's weights; in "
                                     "fit the optimiser and the loop start afresh (fine-tuning). validate / test / "
                                     "predict also take --ckpt_path pretrained:NAME (docs/pretrained.md)")

        def before_instantiate_classes(self) -> None:
            from .models.recipes import RecipeError, apply_published

            config = self.config[self.subcommand] if self.subcommand else self.config
            problem = resolve_model_from_data(config)
            if problem:
                self.parser.error(problem)
            if config.get("recipe") == "published":
                try:
                    summary = apply_published(config)
                except RecipeError as err:
                    self.parser.error(str(err))
                print(summary or f"recipe: published: {config.get('model.class_path')} has no published recipe; "
                      "the config's settings stay")
            self.release = self._resolve_release(config)

        def _resolve_release(self, config):
            """The release named by ``--init_from`` or ``--ckpt_path pretrained:NAME``, fetched and verified
            before anything is built; a release of another model class stops the run here."""
            from .hub import HubError
            from .hub.load import PREFIX, argument_differences, release_config, release_weights, resolve

            ckpt = config.get("ckpt_path")
            if isinstance(ckpt, str) and ckpt.startswith(PREFIX):
                if self.subcommand == "fit":
                    self.parser.error(f"fit --ckpt_path {ckpt}: ckpt_path resumes the optimiser and loop state, which "
                                      f"a release (weights only) does not have; use --init_from {ckpt}")
                if config.get("init_from"):
                    self.parser.error("give either --ckpt_path pretrained:NAME or --init_from, not both")
                config["ckpt_path"], config["init_from"] = None, ckpt
            spec = config.get("init_from")
            if not spec:
                return None
            try:
                release = resolve(spec)
                release_cfg = release_config(release)
                tensors = release_weights(release)
            except HubError as err:
                self.parser.error(str(err))
            if release_cfg["model"]["class_path"] != config.get("model.class_path"):
                self.parser.error(f"release {release.name} is a {release_cfg['model']['class_path']} (zoo entry "
                                  f"{release.model}); this run's model is {config.get('model.class_path')}: use "
                                  f"--config zoo/{release.model}.yaml")
            run_args = config.get("model.init_args")
            differences = argument_differences(release_cfg["model"].get("init_args") or {},
                                               run_args.as_dict() if hasattr(run_args, "as_dict") else dict(run_args))
            if differences:
                print(f"release {release.name}: this run sets model.init_args differently (release, run): "
                      + ", ".join(f"{k}={a!r} vs {b!r}" for k, (a, b) in differences.items()), file=sys.stderr)
            return release, release_cfg, tensors

        def _apply_release(self) -> None:
            if self.release is None:
                return
            from .hub import HubError
            from .hub.load import fit_weights

            release, release_cfg, tensors = self.release
            try:
                fit_weights(self.model, tensors, release.name, release_cfg)
            except HubError as err:
                print(f"mapworld {self.subcommand}: error: {err}", file=sys.stderr)
                raise SystemExit(2) from None
            print(f"weights: release {release.name} (verified sha256 {release.file('model.safetensors').sha256[:12]})")

        def before_validate(self) -> None:
            self._apply_release()

        def before_test(self) -> None:
            self._apply_release()

        def before_predict(self) -> None:
            self._apply_release()

        def before_fit(self) -> None:
            if not getattr(self.model, "trainable", True):
                print(f"{type(self.model).__name__} has nothing to train; use validate, test or predict")
                raise SystemExit(0)
            self._apply_release()

    return ZooCLI(PlannerModule, DrivingDataModule, subclass_mode_model=True, subclass_mode_data=True,
                  parser_kwargs={"parser_mode": "omegaconf"}, seed_everything_default=0,
                  save_config_callback=RunConfig, save_config_kwargs={"overwrite": True}, args=args, run=run)


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in LIGHTNING_COMMANDS:
        lightning_cli(argv)
        return
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except (ValueError, IndexError, OSError, RuntimeError) as err:
        print(f"mapworld {args.command}: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None


def lightning_main(argv: list[str] | None = None) -> None:
    """The ``lightning`` command: ``fit|validate|test|predict`` behave exactly like ``mapworld``;
    any other subcommand goes to the Lightning AI SDK's CLI when ``lightning-sdk`` is installed."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in LIGHTNING_COMMANDS:
        main(argv)
        return
    from importlib.metadata import entry_points

    others = [ep for ep in entry_points(group="console_scripts", name="lightning") if not ep.value.startswith("mapworld")]
    if not others:
        print(f"lightning {' '.join(argv[:1]) or ''}: not a mapworld command (mapworld provides lightning "
              f"{'|'.join(LIGHTNING_COMMANDS)}); other subcommands belong to the Lightning AI SDK, which is not "
              "installed (pip install lightning-sdk). mapworld ... always works.", file=sys.stderr)
        raise SystemExit(2)
    sys.argv = ["lightning", *argv]
    others[0].load()()


if __name__ == "__main__":
    main()
