"""The ``mapworld`` command (and ``lightning``): world preview, data, benchmarks, scores, the zoo's
anchors and leaderboard, pretrained releases; ``fit|validate|test|predict`` go to the LightningCLI
(:mod:`mapworld.lightning_cli`). Each group of verbs is a module of this package."""

from __future__ import annotations

import argparse
import sys

from ..lightning_cli import LIGHTNING_COMMANDS, data_from_configs, lightning_cli, resolve_model_from_data
from . import benchmarks, data, releases, world, zoo

__all__ = ["LIGHTNING_COMMANDS", "build_parser", "data_from_configs", "lightning_cli", "lightning_main", "main",
           "resolve_model_from_data"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mapworld", description=__doc__)
    parser.epilog = ("training and evaluation: mapworld fit|validate|test|predict --config zoo/<model>.yaml "
                     "[--config configs/...] (LightningCLI; --help on each)")
    sub = parser.add_subparsers(dest="command", required=True)
    for group in (world, benchmarks, data, zoo, releases):
        group.add_commands(sub)
    return parser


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

