"""``cdpr refine`` (rig refinement from a sequence set) and ``cdpr bench refine``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def register(commands: Any, bench: Any) -> None:
    """Register ``refine`` and ``bench refine``."""
    p = commands.add_parser(
        "refine", help="refine a calibrated rig from the platform views of a sequence set")
    p.add_argument("set", help="sequence set (images of the platform in operation)")
    p.add_argument("--init", required=True, help="rig.yaml from 'cdpr calibrate' (the prior)")
    p.add_argument("--out", required=True, help="refined rig.yaml to write")
    p.add_argument("--max-frames", type=int, default=None, help="use only the first N frames")
    p.add_argument("--refine-intrinsics", action="store_true",
                   help="also refine the pose cameras' intrinsics (prior: their covariance)")
    p.add_argument("--no-fixed-boards", action="store_true",
                   help="do not use the fixed (surveyed) boards seen in the set's images")
    p.add_argument("--fixed-every", type=int, default=10, metavar="N",
                   help="detect the fixed boards in every N-th frame (default 10)")
    p.add_argument("--json", action="store_true", help="print the JSON summary")
    p.set_defaults(func=_refine)
    b = bench.add_parser("refine", help="rig refinement and bumped-camera detection "
                                        "(projection-only frames)")
    b.add_argument("--seeds", type=int, default=5, help="rig draws per case")
    b.add_argument("--frames", type=int, default=150, help="refinement frames")
    b.add_argument("--health-frames", type=int, default=1000,
                   help="frames of the unmoved-rig false-alarm run")
    b.add_argument("--no-online", action="store_true",
                   help="skip the online (background) refinement's CPU cost run")
    b.add_argument("--no-health", action="store_true",
                   help="skip the bumped-camera runs")
    b.add_argument("--no-fixed", action="store_true",
                   help="refine from the platform views only (no fixed-board side)")
    b.add_argument("--cases", nargs="+", default=None, metavar="CASE",
                   help="refinement cases to run (default: all; see refine_bench.CASES)")
    b.add_argument("--calibration-scale", type=float, default=1.0,
                   help="scale of the planned calibrations' errors in the N-frame cases "
                        "(their Cramér–Rao joint covariance times its square; default 1.0)")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.set_defaults(func=_bench)


def _refine(args: argparse.Namespace) -> int:
    from cdpr_calib.image_set import DatasetError
    from cdpr_calib.rig_io import RigFileError
    from cdpr_calib.rig_refine import RigRefineError
    from cdpr_cli.main import CliError
    from cdpr_perception.perceive import PerceptionError
    from cdpr_perception.refine_set import refine_sequence

    if not Path(args.set).exists():
        raise CliError(f"sequence set {args.set} does not exist")
    if not Path(args.init).is_file():
        raise CliError(f"rig file {args.init} does not exist")
    try:
        frames = None
        if args.max_frames is not None:
            from cdpr_calib.image_set import DatasetReader

            frames = DatasetReader(args.set).frames()[: args.max_frames]
        summary = refine_sequence(args.set, args.init, args.out, frames=frames,
                                  refine_intrinsics=args.refine_intrinsics,
                                  progress=sys.stderr.isatty(),
                                  fixed_boards=not args.no_fixed_boards,
                                  fixed_every=args.fixed_every)
    except (RigRefineError, PerceptionError, DatasetError, RigFileError) as exc:
        raise CliError(str(exc)) from None
    if args.json:
        print(json.dumps(summary))
    else:
        print(report_text(summary), file=sys.stderr)
    return 0


def report_text(summary: dict[str, Any]) -> str:
    """A short readable report of :func:`refine_sequence`'s summary."""
    r = summary["refinement"]
    lines = [f"wrote {summary['out']}: {r['frames']} frames, cameras refined "
             f"{', '.join(r['refined_cameras'])}; held by the prior (neither platform nor "
             f"fixed-board views): {', '.join(r['held_by_prior']) or 'none'}"]
    cm = r["common_motion_sigma"]
    if r.get("fixed_boards"):
        seen = "; ".join(f"{c}: {', '.join(b)}" for c, b in r["fixed_boards"].items())
        lines.append(f"gauge: the base frame is observed through the fixed boards ({seen}); "
                     f"common rigid motion of the platform cameras {cm['rot_deg']:.4f} deg / "
                     f"{cm['trans_mm']:.3f} mm (1 sigma at the platform)")
    else:
        lines.append(f"gauge: a common rigid motion of the cameras is not observable from "
                     f"platform views (no fixed board seen); the prior holds it at "
                     f"{cm['rot_deg']:.4f} deg / {cm['trans_mm']:.3f} mm (1 sigma at the "
                     f"platform)")
    for name, c in r["cameras"].items():
        lines.append(f"  {name}: moved {c['change_deg']:.4f} deg / {c['change_mm']:.3f} mm; "
                     f"sigma {c['prior_sigma_deg']:.4f} -> {c['posterior_sigma_deg']:.4f} deg, "
                     f"{c['prior_sigma_mm']:.3f} -> {c['posterior_sigma_mm']:.3f} mm; "
                     f"rms {c['rms_px']:.3f} px")
    for key in ("rig", "pose"):
        b, a = summary.get(f"{key}_before"), summary.get(f"{key}_after")
        if b and a:
            if key == "rig":
                lines.append(f"rig vs truth (median): {b['rot_deg_median']:.4f} -> "
                             f"{a['rot_deg_median']:.4f} deg, {b['trans_mm_median']:.3f} -> "
                             f"{a['trans_mm_median']:.3f} mm; nees {b.get('nees_mean', 0):.2f}"
                             f" -> {a.get('nees_mean', 0):.2f}")
            else:
                lines.append(f"pose vs truth (mean): {b['trans_mm_mean']:.3f} -> "
                             f"{a['trans_mm_mean']:.3f} mm, {b['rot_deg_mean']:.4f} -> "
                             f"{a['rot_deg_mean']:.4f} deg; nees {b['nees_mean']:.2f} -> "
                             f"{a['nees_mean']:.2f}")
    for w in summary.get("warnings", []):
        lines.append(f"warning: {w}")
    for e in summary["health_events"]:
        lines.append(f"camera {e['camera']} {e['kind']} at frame {e['frame_id']} "
                     f"(t = {e['time_s']:.2f} s): {e['shift_px']:.3f} px in the image")
    return "\n".join(lines)


def _bench(args: argparse.Namespace) -> int:
    from cdpr_datasets.refine_bench import run_health_bench, run_online_bench, run_refine_bench

    try:
        out = run_refine_bench(n_seeds=args.seeds, n_frames=args.frames,
                               progress=sys.stderr.isatty(), cases=args.cases,
                               fixed=not args.no_fixed,
                               calibration_scale=args.calibration_scale)
    except ValueError as exc:
        print(f"cdpr bench refine: {exc}", file=sys.stderr)
        return 2
    if not args.no_health:
        out["health"] = run_health_bench(n_frames=args.health_frames)
    if not args.no_online:
        out["online"] = run_online_bench()
    print(json.dumps(out) if args.json else json.dumps(out, indent=1))
    return 0
