"""``cdpr demo``: the embedded default, end to end on a synthetic CoGiRo site.

1. make a synthetic site: a calibration set and a sequence set of the paper's task
   (``cdpr_datasets``), rendered at a reduced resolution so the demo runs in minutes;
2. calibrate the 12-camera rig from the calibration set (``cdpr_calib``), never reading the
   set's ground-truth rig, and benchmark it against that truth;
3. perceive the sequence with the calibrated rig and with the true rig (``cdpr_perception``):
   pose and tangent errors against the set's ground truth;
4. close the loop in simulation (``cdpr_servo``): the paper's law under the paper's noise,
   with and without the GTSAM smoother (Table III);
5. vision in the loop: the first seconds of the task with the rendered cameras and
   perception as the servo's sensor, with the true and the calibrated rig
   (``cdpr_cli.loop_cmds.demo_loop``);
6. write ``summary.json``, ``index.html`` and ``report.md`` with every figure and plot.

A stage that fails is reported (with its message) and the next stages run when they can;
the exit status is non-zero when any stage failed.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Any

from cdpr_cli.demo_report import Figure, StageReport, write_report
from cdpr_cli.main import add_jobs_option
from cdpr_core.atomic_io import write_text_atomic


def register(commands: Any, bench: Any) -> None:
    """Register ``cdpr demo``."""
    del bench
    p = commands.add_parser(
        "demo",
        help="synthetic CoGiRo site -> calibrate -> perceive -> closed loop -> report",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder")
    p.add_argument("--seed", type=int, default=0, help="seed of the synthetic site")
    add_jobs_option(p, "worker processes")
    p.add_argument(
        "--resolution-scale", type=float, default=0.5,
        help="image resolution relative to the real cameras (at 0.25 the pose cameras see too "
        "few board views to calibrate their intrinsics)",
    )
    p.add_argument("--noise", default="nominal",
                   help="noise preset of the synthetic site: nominal (a site that errs like a "
                        "real one), ideal (sensor noise only), clean or harsh (default: "
                        "nominal; the vision-in-the-loop stage renders ideal, see "
                        "docs/vision_loop.md)")
    p.add_argument("--calib-frames", type=int, default=96, help="calibration frame sets")
    p.add_argument("--sequence-frames", type=int, default=40, help="sequence frame sets")
    p.add_argument("--servo-seeds", type=int, default=3, help="noise seeds of the servo runs")
    p.add_argument("--servo-duration", type=float, default=200.0, help="simulated time, s")
    p.add_argument("--loop-duration", type=float, default=1.5,
                   help="simulated time of the vision-in-the-loop runs, s (0: none)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    p.set_defaults(func=run)


def _stage(
    title: str, stages: list[StageReport], fn: Callable[[StageReport], None]
) -> StageReport:
    st = StageReport(title=title)
    print(f"cdpr demo: {title} ...", file=sys.stderr, flush=True)
    t0 = time.perf_counter()
    try:
        fn(st)
    except Exception as exc:  # a failed stage is reported, the demo goes on
        st.ok = False
        st.message = f"{type(exc).__name__}: {exc}"
        print(f"cdpr demo: {title} FAILED: {st.message}", file=sys.stderr)
        if os.environ.get("CDPR_DEBUG"):
            traceback.print_exc()
    st.seconds = time.perf_counter() - t0
    stages.append(st)
    return st


def _pngs(folder: Path, limit: int = 8) -> list[Path]:
    return sorted(folder.glob("*.png"))[:limit]


def run(args: argparse.Namespace) -> int:
    """Run the demo; returns the exit status."""
    from cdpr_cli.main import CliError
    from cdpr_datasets.render import NOISE_PRESETS
    from cdpr_datasets.sensor_model import unknown_preset_message

    if args.noise not in NOISE_PRESETS:
        raise CliError(unknown_preset_message(args.noise))
    out: Path = args.out
    if out.exists() and any(out.iterdir()) and not args.overwrite:
        raise CliError(f"output folder {out} exists and is not empty (use --overwrite)")
    out.mkdir(parents=True, exist_ok=True)
    stages: list[StageReport] = []
    summary: dict[str, Any] = {"seed": args.seed, "resolution_scale": args.resolution_scale,
                               "noise": args.noise}
    sets: dict[str, Path] = {}
    rig_calibrated = out / "calib" / "rig.yaml"

    def make_sets(st: StageReport) -> None:
        from cdpr_datasets.make_sets import make_demo_sets

        calib_set, seq_set = make_demo_sets(
            out / "sets",
            seed=args.seed,
            resolution_scale=args.resolution_scale,
            calibration_frames=args.calib_frames,
            sequence_frames=args.sequence_frames,
            noise=args.noise,
            jobs=args.jobs,
            progress=True,
        )
        sets["calibration"], sets["sequence"] = Path(calib_set), Path(seq_set)
        st.message = f"calibration set {calib_set}, sequence set {seq_set}"
        st.figures += [
            Figure("calibration frame sets", args.calib_frames),
            Figure("sequence frame sets", args.sequence_frames),
            Figure("resolution scale", args.resolution_scale),
            Figure("noise preset", args.noise),
        ]
        summary["sets"] = {k: str(v) for k, v in sets.items()}

    def calibrate(st: StageReport) -> None:
        from cdpr_calib.bench import bench_calib
        from cdpr_calib.pipeline import calibrate_set
        from cdpr_datasets.site_presets import preset_dir

        s = sets["calibration"]
        report_dir = out / "calib" / "report"
        # camera roles and stereo pairs cannot be seen in the images: they come from the site's
        # design rig (only roles and pairs are read from it)
        res = calibrate_set(
            s, s / "targets.yaml", rig_calibrated, report_dir=report_dir, jobs=args.jobs,
            cache_dir=out / "calib" / "cache", roles_from=preset_dir() / "rig.yaml",
            progress=True,
        )
        bench = bench_calib(s, jobs=args.jobs, peer=True, cache_dir=out / "calib" / "cache")
        summary["calibration"] = {"summary": _jsonable(res), "bench": _jsonable(bench)}
        ours = bench.get("ours", bench)
        for key, unit, target in [
            ("rot_err_deg_median", "deg", "≤ 0.003 (full-res ideal set)"),
            ("rot_err_deg_max", "deg", "≤ 3× median"),
            ("trans_err_mm_median", "mm", "≤ 0.3 (full-res ideal set)"),
            ("trans_err_mm_max", "mm", "≤ 3× median"),
            ("focal_err_rel_max", "", "≤ 2e-4"),
            ("rms_px_median", "px", ""),
            ("nees_mean", "", "0.5–2"),
            ("runtime_s", "s", ""),
        ]:
            if key in ours:
                st.figures.append(Figure(key, ours[key], unit, target))
        st.links.append(("calibration report", report_dir / "index.html"))
        st.images += _pngs(report_dir, 6)

    def perceive(st: StageReport) -> None:
        from cdpr_perception.bench import run_perception_bench
        from cdpr_perception.perceive import perceive_set
        from cdpr_servo.perception_cable_prior import priors_of_set

        s = sets["sequence"]
        priors = priors_of_set(s)  # each processor works on its own copy
        res: dict[str, Any] = {}
        rigs: list[tuple[str, Path | None]] = [("true rig", None)]
        if rig_calibrated.exists():
            rigs.append(("calibrated rig", rig_calibrated))
            perceive_set(s, rig_calibrated, out / "perception" / "measurements.csv",
                         jobs=args.jobs, priors=priors)
            st.links.append(("measurements.csv", out / "perception" / "measurements.csv"))
        for name, rig in rigs:
            bench = run_perception_bench(s, rig, priors=priors)
            res[name] = _jsonable(bench)
            for key, unit, target in [
                ("pose_trans_err_mm_mean", "mm", "≤ 0.5 true rig, ≤ 2 calibrated"),
                ("pose_rot_err_deg_mean", "deg", "≤ 0.01 true rig, ≤ 0.02 calibrated"),
                ("tangent_err_deg_mean", "deg", "≤ 0.02 true rig, ≤ 0.05 calibrated"),
                ("tangent_err_deg_p95", "deg", "≤ 0.05 true rig"),
                ("pose_nees_mean", "", "0.5–2"),
                ("pose_crb_ratio_trans", "", "≈ 1 (RMS error / Cramér–Rao bound)"),
                ("pose_crb_ratio_rot", "", "≈ 1 (RMS error / Cramér–Rao bound)"),
                ("tangent_nees_mean", "", "0.5–2"),
                ("pose_detect_rate", "", ""),
                ("tangent_detect_rate", "", ""),
                ("latency_ms_mean", "ms", "≤ 33 (30 frame sets/s)"),
            ]:
                if key in bench:
                    st.figures.append(Figure(f"{key} ({name})", bench[key], unit, target))
        summary["perception"] = res

    def servo(st: StageReport) -> None:
        from cdpr_servo.closed_loop import run_demo

        folder = out / "servo"
        res = run_demo(folder, seeds=args.servo_seeds, duration_s=args.servo_duration)
        summary["servo"] = _jsonable(res)
        for est, label in (("none", "paper's law, raw pose"), ("smoother", "with smoother")):
            r = res.get(est, {})
            for key, unit in [
                ("final_translation_error_mm_mean", "mm"),
                ("final_translation_error_mm_std", "mm"),
                ("final_rotation_error_deg_mean", "deg"),
                ("final_rotation_error_deg_std", "deg"),
                ("tension_min_N", "N"),
                ("tension_max_N", "N"),
            ]:
                if key in r:
                    st.figures.append(Figure(f"{key} ({label})", r[key], unit))
        st.message = (
            f"CoGiRo, paper's task (0,0,0) → (2,1,1) m, (0°,10°,20°); paper's noise; "
            f"{args.servo_seeds} seeds, {args.servo_duration:g} s simulated. "
            "Paper's Table III: 8.2 ± 6.5 mm, 0.051 ± 0.032°."
        )
        st.images += _pngs(folder, 6)

    _stage("1. synthetic site", stages, make_sets)
    if sets:
        _stage("2. rig calibration", stages, calibrate)
        _stage("3. perception", stages, perceive)
    _stage("4. closed-loop servo", stages, servo)

    def vision_loop(st: StageReport) -> None:
        from cdpr_cli.loop_cmds import DEMO_FIGURES, demo_loop

        folder = out / "loop"
        res = demo_loop(folder, args.resolution_scale, args.loop_duration, args.seed,
                        rig_calibrated if rig_calibrated.exists() else None)
        summary["vision_loop"] = _jsonable(res)
        for name, r in res.items():
            for key, unit, target in DEMO_FIGURES:
                st.figures.append(Figure(f"{key} ({name})", r.get(key), unit, target))
        st.message = (f"the first {args.loop_duration:g} s of the paper's task, catenary plant, "
                      "cameras rendered at the plant's true state and perceived; see "
                      "docs/vision_loop.md")
        st.images += _pngs(folder, 4)

    if args.loop_duration > 0:
        _stage("5. vision in the loop", stages, vision_loop)
    write_text_atomic(out / "summary.json", json.dumps(summary, indent=2))
    index, _ = write_report(out, stages, "cdpr-vision demo: synthetic CoGiRo site")
    failed = [s.title for s in stages if not s.ok]
    print(f"cdpr demo: report {index}", file=sys.stderr)
    if args.json:
        print(json.dumps({**_jsonable(summary), "index": str(index), "failed_stages": failed}))
    if failed:
        print(f"cdpr demo: failed stages: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


def _jsonable(obj: Any) -> Any:
    """Round-trip through JSON (numpy scalars and paths become plain values)."""
    return json.loads(json.dumps(obj, default=lambda o: o.tolist() if hasattr(o, "tolist")
                                 else str(o)))
