"""The ``mapworld`` command: world preview, benchmarks (training commands join with the zoo core)."""

from __future__ import annotations

import argparse
import sys


def _preview(args: argparse.Namespace) -> None:
    from .data.world import EmbeddedWorld, WorldConfig
    from .viz import write_preview

    world = EmbeddedWorld(WorldConfig(seed=args.seed), args.profile)
    sample = world.sample(args.split, args.index)
    write_preview(sample, args.out)
    meta = sample["meta"]
    print(f"wrote {args.out}: {meta['split']}[{args.index}] {meta['scenario_type']} token {meta['token']}")


def _bench(args: argparse.Namespace) -> None:
    from .bench import bench_data, print_result

    if args.what == "data":
        print_result(bench_data(profile=args.profile, n=args.n, runs=args.runs, seed=args.seed))


def _report(args: argparse.Namespace) -> None:
    from .bench import print_result
    from .data.world.report import world_report

    print_result(world_report(split=args.split, n=args.n, profile=args.profile, seed=args.seed,
                              workers=args.workers))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mapworld", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("preview", help="draw one sample of the embedded world to a PNG")
    p.add_argument("--split", default="val", choices=["train", "val", "test", "ood"])
    p.add_argument("--index", type=int, default=0)
    p.add_argument("--out", default="preview.png")
    p.add_argument("--profile", default="default")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_preview)
    b = sub.add_parser("bench", help="benchmarks; the last line printed is JSON")
    b.add_argument("what", choices=["data"])
    b.add_argument("--profile", default="default")
    b.add_argument("--n", type=int, default=200, help="training samples per run")
    b.add_argument("--runs", type=int, default=3)
    b.add_argument("--seed", type=int, default=0)
    b.set_defaults(func=_bench)
    r = sub.add_parser("report", help="statistics of a world split (scenario mix, events, future spread)")
    r.add_argument("what", choices=["world"])
    r.add_argument("--split", default="val", choices=["train", "val", "test", "ood"])
    r.add_argument("--n", type=int, default=1000)
    r.add_argument("--profile", default="tiny")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--workers", type=int, default=2)
    r.set_defaults(func=_report)
    return parser


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(sys.argv[1:] if argv is None else argv)
    try:
        args.func(args)
    except (ValueError, IndexError, OSError) as err:
        print(f"mapworld {args.command}: error: {err}", file=sys.stderr)
        raise SystemExit(2) from None


if __name__ == "__main__":
    main()
