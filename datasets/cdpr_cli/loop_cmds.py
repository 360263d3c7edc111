"""Vision in the loop from the command line: ``cdpr servo sim --measure render`` and
``cdpr bench loop``.

``cdpr_servo`` does not import the renderer; this module wires the rendered sensor
(:mod:`cdpr_datasets.rendered_sensor`) into the closed loop.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

SENSOR_FIGURES = ("pose_err_mm", "pose_err_deg", "pose_nees", "tangent_err_deg_mean",
                  "tangent_err_deg_max", "tangent_nees", "pose_sigma_mm", "pose_sigma_deg",
                  "tangent_sigma_deg", "pose_nees_no_rig", "pose_rig_sigma_mm",
                  "pose_rig_sigma_deg")
NEES_BAND = (0.5, 2.0)
"""A consistent pose covariance keeps the NEES per degree of freedom in this band."""
BENCH_STAGES = ("render", "detection", "fusion", "tangents", "smoother", "D_a", "plant")


def _error(msg: str) -> Exception:
    from cdpr_cli.main import CliError

    return CliError(msg)


def add_render_options(p: argparse.ArgumentParser) -> None:
    """The options of ``--measure render`` on ``cdpr servo sim`` (and ``bench loop``)."""
    from cdpr_cli.dataset_cmds import add_render_cache_args

    g = p.add_argument_group("rendered cameras (--measure render)")
    g.add_argument("--rig", type=Path, default=None,
                   help="rig.yaml perception uses (default: the site's true rig)")
    g.add_argument("--resolution-scale", type=float, default=0.5,
                   help="cameras rendered at this scale of the site's resolution (default 0.5)")
    g.add_argument("--latency", type=int, default=1, metavar="PERIODS",
                   help="periods between an image's capture and its use (default 1)")
    g.add_argument("--fault", action="append", default=[], metavar="SPEC",
                   help="KIND:CAMERAS:START_S:DURATION_S[:DELAY_S], KIND lost|occluded|late|"
                        "reorder, CAMERAS a name, pose, stereo or all (repeatable)")
    g.add_argument("--motion-blur", type=int, default=1, metavar="N",
                   help="sub-exposures averaged over a 20 ms exposure (1: none)")
    g.add_argument("--roi-margin", type=float, default=None, metavar="PX",
                   help="render only around the platform and cables with this margin")
    g.add_argument("--roi-supersample", choices=["adaptive", "full"], default="adaptive",
                   help="with --roi-margin: supersample the platform box only along its edges "
                        "(adaptive) or every pixel of its tiles as full frames do (full) "
                        "(default adaptive)")
    g.add_argument("--render-noise", default="ideal",
                   help="renderer noise preset: clean | ideal (sensor noise only) | nominal "
                        "(adds defocus, illumination changes and JPEG; full frames only, as ROI "
                        "rendering cannot apply them) | harsh (default ideal: the loop's "
                        "figures are measured on it)")
    add_render_cache_args(g)
    g.add_argument("--no-rig-uncertainty", dest="rig_uncertainty", action="store_false",
                   help="leave the calibrated rig's uncertainty (its joint covariance file) out "
                        "of the pose covariance")
    g.add_argument("--max-lost", type=int, default=None,
                   help="readings without a pose the smoother predicts through before the "
                        "winches stop (default 0; 5 with --estimator smoother)")


def render_options(resolution_scale: float, rig: Path | None = None, latency: int = 1,
                   faults: list[str] | None = None) -> argparse.Namespace:
    """The options of :func:`add_render_options` with their defaults, for callers that do not
    parse a command line (``cdpr demo``, scripts)."""
    return argparse.Namespace(resolution_scale=resolution_scale, render_noise="ideal",
                              latency=latency, motion_blur=1, roi_margin=None,
                              roi_supersample="adaptive", render_cache=None,
                              no_render_cache=False, fault=list(faults or []),
                              robot="cogiro", rig=rig,
                              rig_uncertainty=True)


def rendered_sensor(args: argparse.Namespace, robot: Any, seed: int, period_s: float,
                    parked_T_base_platform: Any = None) -> Any:
    """The rendered sensor of the parsed options (CliError on bad options).

    ``parked_T_base_platform``: (4, 4) the pose the robot starts from (where it was parked),
    perception's tracking prior for the first frame; None: the robot's home pose.
    """
    from cdpr_cli.dataset_cmds import render_cache_dir
    from cdpr_datasets.rendered_sensor import (
        RenderedSensorConfig,
        faults_of,
        site_rendered_sensor,
    )
    from cdpr_perception.frame_processor import ProcessorConfig

    try:
        cfg = RenderedSensorConfig(
            resolution_scale=args.resolution_scale, noise=args.render_noise,
            deadline_s=max(args.latency, 0) * period_s, blur_samples=args.motion_blur,
            roi_margin_px=args.roi_margin, seed=seed, faults=faults_of(args.fault),
            roi_supersample=getattr(args, "roi_supersample", "adaptive"),
            render_cache=render_cache_dir(args))
        processor = ProcessorConfig(initial_pose=None if parked_T_base_platform is None else
                                    np.asarray(parked_T_base_platform, dtype=float),
                                    rig_uncertainty=None if getattr(args, "rig_uncertainty", True)
                                    else False)
        return site_rendered_sensor(robot, args.robot, cfg, args.rig, processor)
    except ValueError as exc:
        raise _error(str(exc)) from None


def render_config(args: argparse.Namespace, cfg: Any) -> Any:
    """The loop's settings for rendered cameras: latency and lost-pose tolerance."""
    if args.latency < 0:
        raise _error("--latency must be >= 0")
    max_lost = args.max_lost if args.max_lost is not None else (
        5 if cfg.estimator == "smoother" else 0)
    return replace(cfg, latency_periods=args.latency, max_lost_measurements=max_lost)


def perception_figures(results: list[Any]) -> dict[str, Any]:
    """Perception along the runs: means of the sensor figures over every reading used, the
    pose detection rate, tangents from the model, CPU per stage per period."""
    out: dict[str, Any] = {}
    for key in SENSOR_FIGURES:
        vals = np.concatenate([r.history.get(f"sensor_{key}", np.zeros(0)) for r in results])
        vals = vals[np.isfinite(vals)]
        name = f"perception_{key}" if key.endswith("_mean") else f"perception_{key}_mean"
        out[name] = float(np.mean(vals)) if vals.size else None
    n = sum(int(r.history["t_s"].size) for r in results)
    poses = sum(int(np.count_nonzero(np.isfinite(r.history.get("sensor_pose_err_mm",
                                                               np.zeros(0))))) for r in results)
    out["perception_pose_rate"] = poses / n if n else None
    for key in ("pose_nees", "pose_nees_no_rig"):
        vals = np.concatenate([r.history.get(f"sensor_{key}", np.zeros(0)) for r in results])
        vals = vals[np.isfinite(vals)]
        lo, hi = NEES_BAND
        out[f"perception_{key}_in_band"] = (
            float(np.mean((vals >= lo) & (vals <= hi))) if vals.size else None)
        out[f"perception_{key}_median"] = float(np.median(vals)) if vals.size else None
    out["tangents_from_model_per_period"] = (
        float(sum(r.history["n_tangents_model"].sum() for r in results)) / n if n else None)
    out["cpu_per_period_s"] = stage_cpu(results)
    out["equivalent_noise_model"] = equivalent_noise(out)
    out["events"] = [[f"{e['t_start_s']:.1f}-{(e['t_end_s'] or 0):.1f} s: {e['event']}"
                      for e in r.summary["events"]] for r in results]
    return out


def equivalent_noise(fig: dict[str, Any]) -> dict[str, float] | None:
    """The paper's uniform noise model with the second moments perception reports
    (``NoiseModel`` of ``cdpr servo sim --measure noise``): ball radius ``√5 σ_t``, rotation
    angle ``3 σ_r``, tangent angle ``√6 σ_u`` (per-axis variances a²/5, θ²/9, θ²/6).

    With a calibrated rig's term in the pose covariance, also that term as the noise model's
    slow bias (``bias_translation_sigma_mm``, ``bias_rotation_sigma_deg``: its 1σ per axis,
    constant over a run: ``--noise-bias-mm``, ``--noise-bias-deg``) and the white part left
    besides it (``white_translation_max_mm``, ``white_rotation_max_deg``)."""
    st, sr, su = (fig.get(f"perception_{k}_mean") for k in
                  ("pose_sigma_mm", "pose_sigma_deg", "tangent_sigma_deg"))
    if st is None or sr is None or su is None:
        return None
    out = {"translation_max_mm": math.sqrt(5.0) * st, "rotation_max_deg": 3.0 * sr,
           "tangent_max_deg": math.sqrt(6.0) * su}
    bt, br = fig.get("perception_pose_rig_sigma_mm_mean"), fig.get(
        "perception_pose_rig_sigma_deg_mean")
    if bt is not None and br is not None:
        out.update({"bias_translation_sigma_mm": bt, "bias_rotation_sigma_deg": br,
                    "white_translation_max_mm": math.sqrt(5.0 * max(st**2 - bt**2, 0.0)),
                    "white_rotation_max_deg": 3.0 * math.sqrt(max(sr**2 - br**2, 0.0))})
    return out


def stage_cpu(results: list[Any]) -> dict[str, float]:
    """Mean CPU (s) per control period of each loop stage over the runs."""
    keys = {"render": "sensor_cpu_render_s", "detection": "sensor_cpu_detection_s",
            "fusion": "sensor_cpu_fusion_s", "tangents": "sensor_cpu_tangents_s",
            "smoother": "cpu_smoother_s", "D_a": "cpu_D_a_s", "plant": "cpu_plant_s"}
    out = {}
    for stage, key in keys.items():
        vals = np.concatenate([r.history.get(key, np.zeros(0)) for r in results])
        vals = vals[np.isfinite(vals)]
        out[stage] = float(np.mean(vals)) if vals.size else float("nan")
    return out


def render_seed(shared: tuple[argparse.Namespace, Any], seed: int) -> tuple[Any, float]:
    """One seed of ``servo sim --measure render``, a task of the executor (a worker loads
    the robot itself); ``shared = (args, cfg)``. Returns the run's ``SimResult`` and the
    renderer's set-up CPU (s)."""
    from cdpr_servo.sim_tasks import worker_robot

    args, cfg = shared
    return _run_seed(args, cfg, worker_robot(cfg.robot), seed)


def _run_seed(args: argparse.Namespace, cfg: Any, robot: Any, seed: int) -> tuple[Any, float]:
    from cdpr_servo.closed_loop import run, task_poses
    from cdpr_servo.plant import PlantLimitError
    from cdpr_servo.statics import InfeasiblePoseError

    sensor = rendered_sensor(args, robot, seed, cfg.period_s, task_poses(robot, cfg)[0])
    try:
        res = run(replace(cfg, seed=seed), robot, sensor)
    except (InfeasiblePoseError, PlantLimitError) as exc:
        raise _error(f"cannot start the simulation of {args.robot}: {exc}") from None
    finally:
        sensor.close()
    return res, float(sensor.setup_cpu_s)


def _seed_runs(args: argparse.Namespace, cfg: Any, robot: Any, seeds: list[int]
               ) -> Iterator[tuple[int, Any, float, str]]:  # fmt: skip
    """``(seed, SimResult, set-up CPU, worker "pid@host")`` per seed, in seed order. With
    ``--jobs 1`` or one seed the runs are made here one after the other (a bad option is the
    CLI's own error); else each seed is a task of the ``--executor`` layer, in a worker
    process of its own."""
    from cdpr_core.progress import progress_bar

    if args.jobs == 1 or len(seeds) == 1:
        here = f"{os.getpid()}@{os.uname().nodename}"
        for s in progress_bar(seeds, desc="servo sim (render)", enabled=len(seeds) >= 2):
            res, setup_cpu_s = _run_seed(args, cfg, robot, s)
            yield s, res, setup_cpu_s, here
        return
    from cdpr_cli.execution import cli_executor

    with cli_executor(args) as ex:
        for r in progress_bar(ex.map(render_seed, seeds, shared=(args, cfg)), total=len(seeds),
                              desc="servo sim (render)"):  # fmt: skip
            if not r.ok:
                error = r.error or ""
                if error.startswith("CliError: "):  # the CLI's own error, raised in a worker
                    raise _error(f"{error.removeprefix('CliError: ')} (seed {seeds[r.index]})")
                raise _error(f"cannot run the simulation of {args.robot} (seed "
                             f"{seeds[r.index]}): {error}")
            res, setup_cpu_s = r.value
            yield seeds[r.index], res, setup_cpu_s, r.worker or ""


def sim_render(args: argparse.Namespace, cfg: Any, robot: Any) -> dict[str, Any]:
    """``cdpr servo sim --measure render``: the runs of every seed; the JSON object."""
    from cdpr_servo import plots
    from cdpr_servo.closed_loop import nominal_convergence_time_s, save_result
    from cdpr_servo.closed_loop import table3_statistics as stats_of

    cfg = render_config(args, cfg)
    results, runs = [], []
    setup = []
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    workers = []
    for s, res, setup_cpu_s, worker in _seed_runs(args, cfg, robot, seeds):
        setup.append(setup_cpu_s)
        workers.append(worker)
        results.append(res)
        runs.append(res.summary)
        if args.out is not None:
            save_result(res, args.out, f"seed{s}")
            if s == args.first_seed:
                plots.plot_run(res, args.out, f"seed{s}")
                plots.plot_sensor(res, args.out, f"seed{s}")
    stats = stats_of(cfg, runs)
    t_conv = nominal_convergence_time_s(cfg)
    stats["holding_time_s"] = cfg.duration_s - t_conv if math.isfinite(t_conv) else None
    stats.update(measure="render", plant=args.plant, tension_gain_per_s=cfg.tension_gain_per_s,
                 feature=cfg.pbvs.feature, messages=[r["message"] for r in runs if r["message"]])
    stats.update(rig="true" if args.rig is None else str(args.rig),
                 resolution_scale=args.resolution_scale, latency_periods=cfg.latency_periods,
                 max_lost_measurements=cfg.max_lost_measurements, faults=list(args.fault),
                 motion_blur_samples=args.motion_blur, roi_margin_px=args.roi_margin,
                 roi_supersample=getattr(args, "roi_supersample", "adaptive"),
                 render_setup_cpu_s=float(setup[0]) if setup else None,
                 render_setup_cpu_s_per_seed=[float(x) for x in setup],
                 run_workers=workers)
    stats.update(perception_figures(results))
    return stats


# ---- bench loop -------------------------------------------------------------------------
class _RenderComparison:
    """A sensor that also renders every frame in the other mode (timed: ROI when the loop
    runs on full frames, full frames when it runs in ROI mode) and perceives it with a
    second processor, to compare with the reading it returns."""

    def __init__(self, inner: Any, margin_px: float) -> None:
        from cdpr_perception.frame_processor import FrameProcessor

        self.inner = inner
        self.loop_roi = inner.cfg.roi_margin_px is not None
        self.margin = None if self.loop_roi else margin_px
        p = inner.processor
        self.processor = FrameProcessor(p.pose_cams + p.stereo_cams, inner.targets,
                                        p.cable_prior, p.cfg, p.rig_covariance)
        self.rows: list[dict[str, float]] = []

    def read(self, truth: Any) -> Any:
        from cdpr_datasets.rendered_sensor import reading_figures
        from cdpr_perception.pose_fusion import pose_error_base

        reading = self.inner.read(truth)
        frame = self.inner._frame
        self.inner._frame = frame - 1  # the same noise seed as the loop's render
        c0 = time.thread_time()
        imgs = self.inner.render(truth, self.margin)
        cpu = time.thread_time() - c0
        self.inner._frame = frame
        m, _ = self.processor.process(imgs, int(round(truth.t_s * 1e9)))
        other, mine = ("full", "roi") if self.loop_roi else ("roi", "full")
        row = {f"{other}_cpu_render_s": cpu,
               f"{mine}_cpu_render_s": reading.figures["cpu_render_s"]}
        fig = reading_figures(m, truth)
        row[f"{other}_pose_err_mm"] = fig["pose_err_mm"]
        row[f"{mine}_pose_err_mm"] = reading.figures["pose_err_mm"]
        row[f"{other}_tangent_err_deg_mean"] = fig["tangent_err_deg_mean"]
        row[f"{mine}_tangent_err_deg_mean"] = reading.figures["tangent_err_deg_mean"]
        full = reading.measurement
        if m.T_base_platform is not None and full.T_base_platform is not None:
            e = pose_error_base(m.T_base_platform, full.T_base_platform)
            row["roi_vs_full_pose_mm"] = 1e3 * float(np.linalg.norm(e[3:]))
        self.rows.append(row)
        return reading


def bench_loop(args: argparse.Namespace) -> dict[str, Any]:
    """``cdpr bench loop``: a short rendered run; CPU per stage per control period, and ROI
    rendering against full frames on the same states."""
    from cdpr_servo.closed_loop import SimConfig, run, task_poses
    from cdpr_servo.pbvs import PBVSOptions
    from cdpr_servo.robot import load_robot

    robot = load_robot(args.robot)
    cfg = SimConfig(robot=args.robot, duration_s=args.duration, plant=args.plant,
                    estimator=args.estimator, pbvs=PBVSOptions(gain=args.gain))
    cfg = render_config(args, cfg)
    sensor = rendered_sensor(args, robot, 0, cfg.period_s, task_poses(robot, cfg)[0])
    wrapped = _RenderComparison(sensor, args.compare_roi_margin)
    c0 = time.process_time()
    res = run(cfg, robot, wrapped)
    cpu_run = time.process_time() - c0
    sensor.close()
    wrapped.processor.close()
    n = max(int(res.history["t_s"].size), 1)
    per = stage_cpu([res])
    rows = wrapped.rows[cfg.latency_periods:]

    def mean(key: str) -> float | None:
        v = np.array([r.get(key, np.nan) for r in rows], dtype=float)
        v = v[np.isfinite(v)]
        return float(np.mean(v)) if v.size else None

    full, roi = mean("full_cpu_render_s"), mean("roi_cpu_render_s")
    perceive = per["detection"] + per["fusion"] + per["tangents"]
    return {
        "robot": args.robot,
        "plant": args.plant,
        "resolution_scale": args.resolution_scale,
        "periods": n,
        "status": res.summary["status"],
        "final_translation_error_mm": res.summary["final_translation_error_mm"],
        "cpu_per_period_s": per,
        "cpu_per_period_total_s": float(sum(per.values())),
        "render_cpu_s_first_period": (float(res.history["sensor_cpu_render_s"][0])
                                      if "sensor_cpu_render_s" in res.history
                                      and res.history["sensor_cpu_render_s"].size else None),
        "render_plus_perceive_cpu_s": per["render"] + perceive,
        "goal_render_plus_perceive_cpu_s": 0.25,
        "render_full_cpu_s_mean": full,
        "render_roi_cpu_s_mean": roi,
        "loop_render_mode": "roi" if wrapped.loop_roi else "full",
        "roi_margin_px": args.roi_margin if wrapped.loop_roi else args.compare_roi_margin,
        "roi_supersample": args.roi_supersample,
        "roi_to_full_render_ratio": (roi / full) if full and roi else None,
        "render_plus_perceive_cpu_s_roi": (roi + perceive) if roi else None,
        "render_plus_perceive_cpu_s_full": (full + perceive) if full else None,
        "perception_pose_err_mm_mean_full": mean("full_pose_err_mm"),
        "perception_pose_err_mm_mean_roi": mean("roi_pose_err_mm"),
        "perception_tangent_err_deg_mean_full": mean("full_tangent_err_deg_mean"),
        "perception_tangent_err_deg_mean_roi": mean("roi_tangent_err_deg_mean"),
        "roi_vs_full_pose_diff_mm_mean": mean("roi_vs_full_pose_mm"),
        "setup_cpu_s": sensor.setup_cpu_s,
        "render_cache_dir": (None if sensor.cfg.render_cache is None
                             else str(sensor.cfg.render_cache)),
        "setup_cameras_from_cache": sensor.setup_cache_hits,
        "process_cpu_s": cpu_run,
        "note": "thread CPU of one process with OpenCV on one thread; the comparison's "
                "renders (the other mode) are not in cpu_per_period_s",
    }


def _bench_cmd(args: argparse.Namespace) -> int:
    out = bench_loop(args)
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k}: {v}")
    return 0


def register_bench(bench: Any) -> None:
    """``cdpr bench loop``."""
    p = bench.add_parser("loop", help="vision in the loop: CPU per stage per control period, "
                                      "ROI against full-frame rendering")
    p.add_argument("--robot", default="cogiro", help="preset name or robot.yaml")
    p.add_argument("--plant", choices=["model", "catenary"], default="catenary",
                   help="parabolic inextensible model or elastic catenary")
    p.add_argument("--estimator", choices=["none", "smoother"], default="none",
                   help="pose smoother between perception and the control law")
    p.add_argument("--duration", type=float, default=3.0, help="run length, s")
    p.add_argument("--gain", type=float, default=0.5, help="λ, 1/s")
    p.add_argument("--compare-roi-margin", type=float, default=24.0, metavar="PX",
                   help="ROI margin of the rendering compared with full frames when the loop "
                        "runs on full frames (with --roi-margin the loop renders ROIs and the "
                        "comparison full frames), px")
    add_render_options(p)
    p.set_defaults(func=_bench_cmd)


# ---- cdpr demo ------------------------------------------------------------------------------
DEMO_FIGURES = (("status", "", ""),
                ("perception_pose_err_mm_mean", "mm", ""),
                ("perception_pose_err_deg_mean", "deg", ""),
                ("perception_pose_nees_mean", "", "0.5–2"),
                ("perception_tangent_err_deg_mean", "deg", ""),
                ("perception_pose_rate", "", ""),
                ("render_cpu_s_per_period", "s", ""),
                ("perceive_cpu_s_per_period", "s", "≤ 0.033"))
"""What ``cdpr demo`` reports of each vision-in-the-loop run: (key, unit, target)."""


def demo_loop(out_dir: Path, resolution_scale: float, duration_s: float, seed: int = 0,
              calibrated_rig: Path | None = None) -> dict[str, dict[str, Any]]:
    """``cdpr demo``'s vision-in-the-loop runs: the start of the paper's task on the
    catenary plant, cameras rendered at ``resolution_scale``, perceived with the true rig and
    (when given) the calibrated one; histories and plots in ``out_dir``. Returns per rig the
    run's status, final errors and perception figures."""
    from cdpr_servo import plots
    from cdpr_servo.closed_loop import SimConfig, run, save_result, task_poses
    from cdpr_servo.robot import load_robot

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    robot = load_robot("cogiro")
    cfg = SimConfig(duration_s=duration_s, plant="catenary", estimator="smoother",
                    latency_periods=1, max_lost_measurements=5, seed=seed)
    rigs: list[tuple[str, Path | None]] = [("true rig", None)]
    if calibrated_rig is not None and Path(calibrated_rig).is_file():
        rigs.append(("calibrated rig", Path(calibrated_rig)))
    res: dict[str, dict[str, Any]] = {}
    for name, rig in rigs:
        sensor = rendered_sensor(render_options(resolution_scale, rig), robot, seed,
                                 cfg.period_s, task_poses(robot, cfg)[0])
        try:
            r = run(cfg, robot, sensor)
        finally:
            sensor.close()
        stem = name.replace(" ", "_")
        save_result(r, out_dir, stem)
        plots.plot_sensor(r, out_dir, stem)
        fig = perception_figures([r])
        cpu = fig.pop("cpu_per_period_s")
        res[name] = {"status": r.summary["status"], "message": r.summary["message"],
                     "steps": r.summary["steps"],
                     "final_translation_error_mm": r.summary["final_translation_error_mm"],
                     "final_rotation_error_deg": r.summary["final_rotation_error_deg"],
                     "render_cpu_s_per_period": cpu["render"],
                     "perceive_cpu_s_per_period": cpu["detection"] + cpu["fusion"]
                     + cpu["tangents"], **fig}
    return res
