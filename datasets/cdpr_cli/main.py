"""The ``cdpr`` entry point: builds the argument parser from the command-group modules.

Each group module exposes ``register(commands, bench)``: ``commands`` is the top-level
sub-parser collection, ``bench`` the one under ``cdpr bench``. A command's handler is stored
as ``func`` and returns the process exit status.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

GROUP_MODULES = (
    "cdpr_cli.servo_cmds",
    "cdpr_cli.dataset_cmds",
    "cdpr_cli.calib_cmds",
    "cdpr_cli.perception_cmds",
    "cdpr_cli.demo_cmd",
    "cdpr_cli.sweep_cmd",
)


class CliError(Exception):
    """A user-facing error: printed as one line on stderr, exit status 2."""


def build_parser() -> argparse.ArgumentParser:
    """Return the full ``cdpr`` parser."""
    parser = argparse.ArgumentParser(
        prog="cdpr",
        description="Calibrate, perceive and servo a large cable-driven parallel robot.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    bench_parser = commands.add_parser("bench", help="benchmarks printing one JSON object")
    bench = bench_parser.add_subparsers(dest="bench", required=True, metavar="WHAT")
    for name in GROUP_MODULES:
        importlib.import_module(name).register(commands, bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``cdpr``; return the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        status = int(args.func(args))
    except CliError as exc:
        print(f"cdpr: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("cdpr: interrupted", file=sys.stderr)
        return 130
    return status


if __name__ == "__main__":
    sys.exit(main())
