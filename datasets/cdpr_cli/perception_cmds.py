"""``cdpr perceive`` and ``cdpr bench perception``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def _perceive(args: argparse.Namespace) -> int:
    from cdpr_cli.main import CliError
    from cdpr_perception.perceive import PerceptionError, perceive_set
    from cdpr_servo.perception_cable_prior import priors_of_set

    if not Path(args.set).exists():
        raise CliError(f"image set {args.set} does not exist")
    if args.rig is not None and not Path(args.rig).is_file():
        raise CliError(f"rig file {args.rig} does not exist")
    from cdpr_cli.execution import cli_executor

    try:
        with cli_executor(args):
            summary = perceive_set(args.set, args.rig, args.out, jobs=args.jobs,
                                   priors=priors_of_set(args.set))
    except (PerceptionError, ValueError) as exc:
        raise CliError(str(exc)) from None
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"wrote {args.out}: {summary['frames']} frames, {summary['poses']} poses, "
              f"{summary['cable_tangents']} cable tangents", file=sys.stderr)
    return 0


def _bench(args: argparse.Namespace) -> int:
    from cdpr_cli.main import CliError
    from cdpr_perception.bench import run_perception_bench
    from cdpr_perception.perceive import PerceptionError
    from cdpr_servo.perception_cable_prior import priors_of_set

    if not Path(args.set).exists():
        raise CliError(f"image set {args.set} does not exist")
    if args.rig is not None and not Path(args.rig).is_file():
        raise CliError(f"rig file {args.rig} does not exist")
    try:
        out = run_perception_bench(args.set, args.rig, max_frames=args.max_frames,
                                   priors=priors_of_set(args.set))
    except (PerceptionError, ValueError) as exc:
        raise CliError(str(exc)) from None
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:36s} {v}")
    return 0


def register(commands: Any, bench: Any) -> None:
    """Register ``perceive`` and ``bench perception``."""
    from cdpr_cli.execution import add_executor_args

    p = commands.add_parser("perceive", help="measure platform pose and cable tangents of a set")
    p.add_argument("set", help="image set folder (DESIGN §4.4 layout)")
    p.add_argument("--rig", help="rig.yaml (default: the set's own ground-truth rig)")
    p.add_argument("--out", required=True, help="measurements.csv to write")
    p.add_argument("--jobs", type=int, default=1, help="parallel workers (frame chunks)")
    add_executor_args(p)
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=_perceive)
    b = bench.add_parser("perception", help="perception accuracy and timing vs ground truth")
    b.add_argument("set", help="synthetic sequence set with ground truth")
    b.add_argument("--rig", help="rig.yaml (default: the set's own ground-truth rig)")
    b.add_argument("--max-frames", type=int, default=None, help="use only the first N frames")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.set_defaults(func=_bench)
