"""``cdpr plan`` (predicted accuracy of a site before buying cameras) and ``cdpr bench plan``."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any


def _load(args: argparse.Namespace) -> Any:
    from cdpr_cli.main import CliError
    from cdpr_datasets.site_plan import SitePlanError, load_site_plan, preset_site_plan

    if (args.site is None) == (args.preset is None):
        raise CliError("give a site file or --preset NAME (not both)")
    try:
        plan = preset_site_plan(args.preset) if args.preset else load_site_plan(args.site)
    except SitePlanError as exc:
        raise CliError(str(exc)) from None
    if args.grid is not None:
        if any(g < 1 for g in args.grid):
            raise CliError("--grid: three integers >= 1")
        plan.workspace.grid = tuple(args.grid)
    if getattr(args, "frames", None) is not None:
        if args.frames < 4:
            raise CliError("--frames must be >= 4")
        plan.calibration.frames = args.frames
    return plan


def _plan(args: argparse.Namespace) -> int:
    from cdpr_cli.main import CliError
    from cdpr_datasets.plan_report import write_plan_outputs
    from cdpr_datasets.plan_run import run_plan
    from cdpr_datasets.site_plan import SitePlanError

    plan = _load(args)
    try:
        result = run_plan(plan, what_if=not args.no_what_if,
                          what_if_grid=tuple(args.what_if_grid), progress=not args.quiet)
    except (SitePlanError, RuntimeError) as exc:
        raise CliError(str(exc)) from None
    summary = write_plan_outputs(result, args.out)
    if args.json:
        print(json.dumps(summary))
    else:
        f = summary["figures"]
        print(f"wrote {Path(args.out) / 'report.md'}: pose translation p90 "
              f"{f['pose_translation_p90_mm']} mm, calibration rotation median "
              f"{f['calib_rotation_median_deg']} deg, {result.runtime_s:.1f} s",
              file=sys.stderr)
    return 0


def _bench(args: argparse.Namespace) -> int:
    """Planning runtime on the grid, and predicted vs Monte-Carlo measured errors."""
    import numpy as np

    from cdpr_datasets.plan_check import (
        calibration_check,
        pose_check,
        rig_pose_check,
        sample_poses,
        tangent_check,
    )
    from cdpr_datasets.plan_run import run_plan

    plan = _load(args)
    t0, c0 = time.perf_counter(), time.process_time()
    result = run_plan(plan, what_if=False, progress=False)
    runtime, cpu = time.perf_counter() - t0, time.process_time() - c0
    m = result.site.metrics
    out: dict[str, Any] = {
        "site": plan.name, "grid": list(plan.workspace.grid),
        "grid_poses": int(np.prod(plan.workspace.grid)),
        "calibration_frames": plan.calibration.frames,
        "plan_runtime_s": runtime,
        "plan_cpu_s": cpu,
        "pose_translation_p90_mm": m["pose_translation_p90_mm"],
        "calib_rotation_median_deg": m["calib_rotation_median_deg"],
        "pose_total_translation_p90_mm": m["pose_total_translation_p90_mm"],
    }
    if args.trials > 0:
        poses = sample_poses(plan, args.poses, args.seed)
        pc = pose_check(plan, poses, args.trials, args.seed)
        tc = tangent_check(plan, poses[: max(1, args.poses // 3)], args.trials, args.seed)
        plan.calibration.frames = args.check_frames
        cc = calibration_check(plan, args.calib_trials, args.seed)
        rc = rig_pose_check(plan, poses, args.trials, args.seed)

        def rng(v: list[float]) -> list[float]:
            return [float(np.min(v)), float(np.median(v)), float(np.max(v))] if v else []

        out.update({
            "check_trials": args.trials,
            "pose_measured_over_predicted_t_min_med_max": rng(pc["translation_ratio"]),
            "pose_measured_over_predicted_r_min_med_max": rng(pc["rotation_ratio"]),
            "tangent_measured_over_predicted_min_med_max": rng(tc["ratio"]),
            "calib_check_frames": args.check_frames,
            "calib_trials": args.calib_trials,
            "calib_rotation_ratio_pooled": cc["rotation_ratio_pooled"],
            "calib_translation_ratio_pooled": cc["translation_ratio_pooled"],
            "calib_rotation_ratio_min_med_max": rng(list(cc["rotation_ratio"].values())),
            "calib_translation_ratio_min_med_max": rng(list(cc["translation_ratio"].values())),
            "pose_from_calib_t_ratio_min_med_max": rng(rc["translation_ratio"]),
            "pose_from_calib_r_ratio_min_med_max": rng(rc["rotation_ratio"]),
        })
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:46s} {v}")
    return 0


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("site", nargs="?", default=None, help="site file (YAML, see docs/planning.md)")
    p.add_argument("--preset", default=None, help="a shipped site instead of a file: cogiro")
    p.add_argument("--grid", type=int, nargs=3, default=None, metavar=("NX", "NY", "NZ"),
                   help="workspace grid (default: the site file's, 10 10 5)")
    p.add_argument("--frames", type=int, default=None,
                   help="calibration frames of the view plan (default: the site file's, 300)")
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")


def register(commands: Any, bench: Any) -> None:
    """Register ``plan`` and ``bench plan``."""
    p = commands.add_parser(
        "plan", help="predicted calibration, pose and tangent accuracy of a site (no rendering)")
    _common(p)
    p.add_argument("--out", required=True, help="output folder (report.md, PNG maps, JSON)")
    p.add_argument("--no-what-if", action="store_true", help="skip the what-if comparisons")
    p.add_argument("--what-if-grid", type=int, nargs=3, default=[5, 5, 3],
                   metavar=("NX", "NY", "NZ"), help="grid of the what-if comparisons")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_plan)
    b = bench.add_parser("plan", help="planning runtime; predicted vs Monte-Carlo errors")
    _common(b)
    b.add_argument("--trials", type=int, default=60, help="Monte-Carlo trials per pose (0: none)")
    b.add_argument("--poses", type=int, default=12, help="grid poses of the pose check")
    b.add_argument("--check-frames", type=int, default=60,
                   help="calibration frames of the calibration check")
    b.add_argument("--calib-trials", type=int, default=30, help="bundle adjustments")
    b.add_argument("--seed", type=int, default=0, help="seed of the Monte-Carlo draws")
    b.set_defaults(func=_bench)
