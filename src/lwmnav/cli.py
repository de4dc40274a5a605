"""`lwmnav` — the one command-line entry point.

Every subcommand takes its config as a dataclass: ``--config PRESET.yaml`` then
``--field value`` flags (see ``lwmnav.config``). ``lwmnav SUBCOMMAND --help`` lists them.
"""

from __future__ import annotations

import argparse
import sys
from typing import Callable

from lwmnav.config import ConfigError


def _data_commands(sub: argparse._SubParsersAction) -> None:
    data = sub.add_parser("data", help="inspect, split and load trajectory datasets")
    dsub = data.add_subparsers(dest="data_command", required=True, metavar="COMMAND")

    check = dsub.add_parser("check", help="validate a dataset (GNM layout) and print a summary")
    check.add_argument("dataset", help="dataset folder (trajectory folders + optional lwmnav_dataset.yaml)")
    check.add_argument("--max-jump-m", type=float, default=None, help="largest plausible distance between keyframes (default: max(2 m, 10 x waypoint spacing))")
    check.add_argument("--no-verify-images", action="store_true", help="only check that images exist, do not decode them")
    check.set_defaults(func=_cmd_data_check)


def _cmd_data_check(args: argparse.Namespace) -> int:
    from lwmnav.data.trajectory import check_dataset

    report = check_dataset(args.dataset, max_jump_m=args.max_jump_m, verify_images=not args.no_verify_images)
    for problem in report.problems:
        print(problem)
    print(report.summary())
    return 1 if report.errors else 0


def _sim_commands(sub: argparse._SubParsersAction) -> None:
    """`lwmnav sim …` — the embedded simulator (owned by lwmnav.sim)."""


COMMAND_GROUPS: list[Callable[[argparse._SubParsersAction], None]] = [_data_commands, _sim_commands]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lwmnav",
        description="Visual robot navigation with latent world models.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for register in COMMAND_GROUPS:
        register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (ConfigError, ValueError, FileNotFoundError) as exc:
        print(f"lwmnav: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
