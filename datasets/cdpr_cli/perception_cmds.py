"""``cdpr perceive`` and ``cdpr bench perception``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from cdpr_cli.main import add_jobs_option


def _perceive(args: argparse.Namespace) -> int:
    from cdpr_cli.main import CliError
    from cdpr_cli.recording_args import recording_options
    from cdpr_perception.perceive import PerceptionError, perceive_set

    if not Path(args.set).exists():
        raise CliError(f"recording {args.set} does not exist")
    for p, what in ((args.rig, "rig file"), (args.targets, "targets file")):
        if p is not None and not Path(p).is_file():
            raise CliError(f"{what} {p} does not exist")
    from cdpr_cli.execution import cli_executor

    try:
        with cli_executor(args):
            summary = perceive_set(args.set, args.rig, args.out, jobs=args.jobs,
                                   priors=_priors(args), targets_path=args.targets,
                                   recording=recording_options(args),
                                   monitor_cameras=args.monitor_cameras,
                                   online_refine_every=args.online_refine_every)
    except (PerceptionError, ValueError) as exc:
        raise CliError(str(exc)) from None
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"wrote {args.out}: {summary['frames']} frames, {summary['poses']} poses, "
              f"{summary['cable_tangents']} cable tangents", file=sys.stderr)
        for d in summary.get("degraded_frames", []):
            print(f"frame {d['frame_id']}: camera(s) {', '.join(d['cameras'])} excluded from "
                  "the pose (moved against the rig)", file=sys.stderr)
    return 0


def _priors(args: argparse.Namespace) -> Any:
    """Perception priors from ``--robot``, else from the set's own ``robot.yaml``."""
    from cdpr_cli.main import CliError
    from cdpr_servo.perception_cable_prior import priors_of_robot, priors_of_set
    from cdpr_servo.robot import RobotFileError, load_robot

    if args.robot is None:
        return priors_of_set(args.set)
    try:
        return priors_of_robot(load_robot(args.robot))
    except RobotFileError as exc:
        raise CliError(str(exc)) from None


def _bench(args: argparse.Namespace) -> int:
    from cdpr_cli.main import CliError
    from cdpr_perception.bench import run_perception_bench, stage_table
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
        print()
        print(stage_table(out))
    return 0


def register(commands: Any, bench: Any) -> None:
    """Register ``perceive`` and ``bench perception``."""
    from cdpr_cli.execution import add_executor_args
    from cdpr_cli.recording_args import add_recording_options

    p = commands.add_parser("perceive", help="measure platform pose and cable tangents of a set")
    p.add_argument("set", metavar="SOURCE",
                   help="the recording: an image set (the project's layout), a EuRoC folder, a "
                        "folder of image folders or videos, a ROS 1/2 bag or .mcap")
    p.add_argument("--rig", help="rig.yaml (default: the set's own ground-truth rig)")
    p.add_argument("--targets", default=None,
                   help="targets.yaml (default: the set's own; needed for other recordings)")
    p.add_argument("--robot", default=None,
                   help="robot.yaml or preset name for the cable tangents (default: the set's "
                        "own robot.yaml)")
    p.add_argument("--out", required=True, help="measurements.csv to write")
    add_jobs_option(p, "parallel workers (frame chunks)")
    add_executor_args(p)
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.add_argument("--monitor-cameras", action="store_true",
                   help="test every pose camera against the others each frame (a statistical "
                        "test on its residuals); a moved camera is left out of the pose until "
                        "re-estimated and the degraded frames are listed in the summary "
                        "(default: off)")
    p.add_argument("--online-refine-every", type=int, default=0, metavar="N",
                   help="refine the rig from the platform views every N frames in a "
                        "background process and use each refined rig for the pose (the rig "
                        "needs its calibration covariances; default: 0, off)")
    add_recording_options(p)
    p.set_defaults(func=_perceive)
    b = bench.add_parser("perception", help="perception accuracy and timing vs ground truth")
    b.add_argument("set", help="synthetic sequence set with ground truth")
    b.add_argument("--rig", help="rig.yaml (default: the set's own ground-truth rig)")
    b.add_argument("--max-frames", type=int, default=None, help="use only the first N frames")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.set_defaults(func=_bench)
