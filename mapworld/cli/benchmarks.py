"""``mapworld bench ...``: every benchmark; the last line printed is JSON."""

from __future__ import annotations

import argparse
import os


def _bench(args: argparse.Namespace) -> None:
    from ..bench import (
        bench_backbone,
        bench_breakdown,
        bench_cache,
        bench_data,
        bench_diffusion_noise,
        bench_fingerprint,
        bench_latency,
        bench_perception,
        bench_schedule,
        bench_score,
        bench_sensor_ablation,
        bench_train,
        print_result,
    )

    if args.what == "protocol":
        from ..bench_protocol import bench_protocol

        if not args.plan:
            raise ValueError("bench protocol: --plan configs/leaderboard.yaml [--plan ...] is required")
        if args.plan_seeds and len(args.plan_seeds) != len(args.plan):
            raise ValueError(f"bench protocol: --plan-seeds gives {len(args.plan_seeds)} counts for "
                             f"{len(args.plan)} --plan files")
        print_result(bench_protocol(args.plan, seeds=args.plan_seeds, steps=args.steps or 10, scenes=args.n or 32,
                                    only=args.only))
        return
    if args.what not in ("sensors", "perception", "diffusion-noise", "confidence", "world-model-target",
                         "fingerprint") and args.n is None:
        args.n = 200
    if args.what not in ("latency", "backbone") and args.runs is None:
        args.runs = 3
    if args.what == "backbone":
        print_result(bench_backbone(args.options, profile=args.profile, runs=args.runs or 5, threads=args.threads,
                                    backbone=args.backbone or "resnet18"))
    elif args.what == "latency":
        if not args.models:
            raise ValueError("bench latency: --models <name> [<name> ...] is required (mapworld.list_models())")
        print_result(bench_latency(args.models, profile=args.profile, batch_sizes=tuple(args.batch_sizes),
                                   runs=args.runs or 30, threads=args.threads, backbone=args.backbone))
    elif args.what == "fingerprint":
        print_result(bench_fingerprint(seed=args.seed, scenes=args.n or 200, against=args.against))
    elif args.what == "score":
        print_result(bench_score(n=args.n, runs=args.runs, seed=args.seed))
    elif args.what == "sensors":
        if not args.config or not args.ckpt:
            raise ValueError("bench sensors: --config zoo/<model>.yaml and --ckpt <checkpoint> are required")
        print_result(bench_sensor_ablation(args.config, args.ckpt, split=args.split, n=args.n))
    elif args.what == "perception":
        if not args.config or not args.ckpt:
            raise ValueError("bench perception: --config zoo/<model>.yaml and --ckpt <checkpoint> are required")
        print_result(bench_perception(args.config, args.ckpt, split=args.split, n=args.n))
    elif args.what == "schedule":
        if not args.config:
            raise ValueError("bench schedule: --config zoo/<model>.yaml is required")
        print_result(bench_schedule(args.config, out=args.out, test=not args.no_test, seed=args.train_seed))
    elif args.what == "diffusion-noise":
        if not args.config or not args.ckpt:
            raise ValueError("bench diffusion-noise: --config zoo/<model>.yaml and --ckpt <checkpoint> are required")
        print_result(bench_diffusion_noise(args.config, args.ckpt, split=args.split, n=args.n or 64))
    elif args.what == "navsim-roundtrip":
        from ..data.navsim.roundtrip import round_trip

        print_result(round_trip(args.n, split=args.split if args.split != "test" else "val", profile=args.profile,
                                sensors=not args.no_sensors, seed=args.seed, scores=True))
    elif args.what == "navsim-official":
        from ..data.navsim.devkit import cross_check

        names = ("root", "python", "navsim_v2", "nuplan") if args.targets else (
            "root", "python", "navsim_v1", "navsim_v2", "nuplan")
        needed = [f"--{n.replace('_', '-')}" for n in names if not getattr(args, n)]
        if needed:
            raise ValueError(f"bench navsim-official: {', '.join(needed)} required (docs/navsim.md)")
        work = args.out if args.out != "outputs/schedule" else "outputs/navsim_official"
        if args.targets:
            from ..data.navsim.devkit import compare_transfuser_targets

            tokens = os.path.join(args.root, "tokens.yaml")  # an export's scene filter: its world scenes first
            print_result(compare_transfuser_targets(args.python, args.navsim_v2, args.nuplan, args.root,
                                                    args.maps_root or os.path.join(args.root, "maps"), args.logs, work,
                                                    n=args.n, tokens=tokens if os.path.isfile(tokens) else None))
        else:
            print_result(cross_check(args.root, args.python, args.navsim_v1, args.navsim_v2, args.nuplan, work,
                                     world_seed=args.world_seed))
    elif args.what in ("confidence", "world-model-target"):
        from ..bench_map_world import bench_confidence, bench_world_model_target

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


def add_commands(sub) -> None:
    b = sub.add_parser("bench", help="benchmarks; the last line printed is JSON")
    b.add_argument("what", choices=["data", "score", "train", "backbone", "schedule", "sensors", "perception", "latency",
                                    "diffusion-noise",
                                    "navsim-roundtrip", "navsim-official", "confidence", "world-model-target",
                                    "fingerprint", "protocol"],
                   help="schedule: fit a zoo config on its default schedule (timed), then test its best checkpoint; "
                        "backbone: TransFuser's backbone step for LiDAR grid / output stride options (--options); "
                        "sensors: PDMS of a checkpoint with the camera or the LiDAR blanked; "
                        "perception: a TransFuser-style checkpoint's BEV semantic IoU per class, vehicle recall / "
                        "precision within 2 m, and how far its plan moves with each sensor blanked (--n scenes); "
                        "latency: inference ms per sample of registered models, ratios to the last one; "
                        "diffusion-noise: how much start noise a trained DiffusionDrive removes; "
                        "navsim-roundtrip: export world samples as NAVSIM data, read them back, compare; "
                        "navsim-official: score an export with the official navsim v1.1 / v2.2 and with our suite; "
                        "confidence: does a multi-mode planner's confidence learn (--steps, --n val scenes); "
                        "world-model-target: MAP-World's world-model CE for the expert vs a candidate 5 m aside; "
                        "fingerprint: hashes of samples and reference-planner scores, to check that a refactor "
                        "changes no behaviour (--against an earlier run's output); "
                        "protocol: every entry's measured run cost under its leaderboard's protocol and the "
                        "projected total (--plan, --plan-seeds, --only; --steps training steps, --n scenes)")
    b.add_argument("--plan", action="append", help="protocol: a leaderboard config (repeatable)")
    b.add_argument("--plan-seeds", type=int, nargs="+", help="protocol: seeds per entry for each --plan "
                   "(default: each plan's own)")
    b.add_argument("--only", nargs="+", metavar="ENTRY", help="protocol: measure just these entries")
    b.add_argument("--models", nargs="+", help="latency: registered model names; ratios are against the last")
    b.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 8], help="latency: batch sizes")
    b.add_argument("--threads", type=int, default=2, help="latency, backbone: intra-op threads")
    b.add_argument("--backbone", help="latency: timm encoder for both branches (default: each model's own); "
                   "backbone: the encoders timed (default resnet18)")
    b.add_argument("--options", nargs="+", default=["64/32", "128/16", "256/32", "128/32", "64/8"],
                   help="backbone: LiDAR grid pixels / output stride pairs; ratios are against the first")
    b.add_argument("--config", action="append", help="train: zoo / overlay configs, in layering order")
    b.add_argument("--steps", type=int, default=None, help="train: timed optimisation steps (default 30); "
                   "confidence, world-model-target: training steps (default 300)")
    b.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="confidence, world-model-target: a LightningCLI override, e.g. model.init_args.num_modes=4")
    b.add_argument("--out", default="outputs/schedule", help="schedule: where the runs are written")
    b.add_argument("--no-test", action="store_true", help="schedule: stop after fit (val metrics only)")
    b.add_argument("--train-seed", type=int, default=None, help="schedule: seed_everything for the run (default: the config's)")
    b.add_argument("--ckpt", help="sensors, perception, diffusion-noise, confidence, world-model-target: the checkpoint to evaluate "
                   "(confidence, world-model-target: instead of training one)")
    b.add_argument("--split", default="test", choices=["val", "test"], help="sensors, perception: the data stage to evaluate")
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
    b.add_argument("--against", metavar="FILE", help="fingerprint: an earlier run's output to compare with")
    b.add_argument("--logs", default="val", help="navsim-official --targets: the navsim_logs folder (default val)")
    b.set_defaults(func=_bench)
