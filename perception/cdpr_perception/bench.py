"""``cdpr bench perception``: accuracy against a set's ground truth, efficiency, timing.

All frames are processed in order by one tracking processor (images loaded before the timer
starts: the latency is that of a frame set already in memory). Figures (JSON keys carry units):

- ``pose_trans_err_mm_*``, ``pose_rot_err_deg_*``: fused pose vs ``groundtruth/platform.csv``;
  the same for the two baselines, ``single_cam_*`` (the best camera's own PnP, the camera with
  the lowest mean translation error over the set) and ``gpnp_*`` (pycolmap generalized PnP
  without the graph);
- ``pose_nees_mean``: mean of ``xi^T P^-1 xi / 6`` (1 for a consistent covariance); with a
  calibrated rig carrying its joint covariance the pose covariance has the rig's term
  (:mod:`cdpr_perception.rig_uncertainty`), and ``pose_nees_no_rig_mean`` is the same
  without it, ``pose_nees_in_band`` / ``pose_nees_no_rig_in_band`` the fraction of frames
  in 0.5-2;
- ``pose_crb_ratio_trans`` / ``_rot``: RMS error / sqrt(trace CRB), the CRB computed from the
  same graph (the fused corners) at the true pose with the fitted pixel sigma;
- ``tangent_err_deg_*`` vs ``groundtruth/cables.csv`` and ``tangent_nees_mean``
  (``e^T C^-1 e / 2`` in the tangent basis), ``line_tangent_err_deg_*`` for the
  straight-line stereo baseline over the first 0.5 m;
- ``pose_detect_rate``, ``tangent_detect_rate``, ``latency_ms_{mean,p95}`` (tracking frames),
  ``cold_latency_ms`` (first frame, no prior pose) and ``time_<stage>_ms_mean``.

Timing: the figures above come from the processor as configured for production (no
baselines); a second processor on the same frames computes the baselines, outside the timed
calls. Latencies are wall times of ``FrameProcessor.process`` on a frame set already in
memory; ``latency_cpu_ms_mean`` / ``cold_cpu_ms`` are the process CPU times of the same calls
(all threads: above the wall time when the stages overlap) and ``cpu_<stage>_ms_mean`` /
``_p95`` the CPU per stage over the tracking frames (``detection``, ``pnp``, ``graph``,
``cables``, ``total``; ``smoother``: the fixed-lag :class:`PoseSmoother` fed each frame's
fused pose, outside the processor). ``cpu_pipeline_ms_mean`` / ``_p95`` are the processor's CPU
plus the smoother's per frame set and ``cpu_frame_sets_per_s`` its inverse: the rate one core
sustains, which the wall-time ``frame_sets_per_s`` on a loaded machine is not. The cold
frame is the first one, with the libraries already imported: the processor imports them when
constructed (``processor_init_ms``, not part of the cold latency; numba alone takes ~0.4 s to
import).
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path
from typing import Any

import numpy as np

from cdpr_perception.cable_prior import PerceptionPriors
from cdpr_perception.frame_processor import FrameProcessor, ProcessorConfig
from cdpr_perception.measurement import tangent_basis
from cdpr_perception.perceive import (
    PerceptionError,
    load_frame,
    open_set,
    perceive_set,
    rig_covariance_of,
    with_home_prior,
)
from cdpr_perception.pose_fusion import PoseFusion, pose_error_base
from cdpr_perception.pose_smoother import PoseSmoother

STAGES = ("detection", "pnp", "graph", "cables", "smoother", "total")
"""Stages whose CPU the bench reports (``cpu_<stage>_ms_mean`` / ``_p95``)."""

__all__ = ["STAGES", "perceive_set", "pose_monte_carlo", "run_perception_bench", "stage_table"]


def _stats(prefix: str, values: list[float]) -> dict[str, float | None]:
    if not values:
        return {f"{prefix}_mean": None, f"{prefix}_median": None, f"{prefix}_p95": None}
    a = np.asarray(values, float)
    return {f"{prefix}_mean": float(a.mean()), f"{prefix}_median": float(np.median(a)),
            f"{prefix}_p95": float(np.percentile(a, 95))}


def _pose_errs(T_est: Any, T_true: Any) -> tuple[float, float]:
    e = pose_error_base(T_est, T_true)
    return float(np.linalg.norm(e[3:]) * 1e3), float(np.degrees(np.linalg.norm(e[:3])))


def _angle_deg(u: Any, v: Any) -> float:
    return float(np.degrees(np.arccos(np.clip(np.dot(u, v), -1.0, 1.0))))


def run_perception_bench(set_dir: str | Path, rig_path: str | Path | None = None,
                         max_frames: int | None = None,
                         config: ProcessorConfig | None = None,
                         priors: PerceptionPriors | None = None) -> dict[str, Any]:
    """Benchmark perception on a sequence set (see module docstring); returns the JSON dict.

    ``priors``: the robot's cable prior (None: no tangent figures), home pose and warnings
    (listed after the set's own), e.g. ``cdpr_servo.perception_cable_prior.priors_of_set``.
    The production and the baseline processors each work on their own copy of the prior.

    Raises PerceptionError when the set has no platform ground truth.
    """
    from cdpr_calib.image_set import DatasetError

    priors = priors or PerceptionPriors()
    reader, cams, targets, warnings = open_set(set_dir, rig_path)
    warnings += priors.warnings
    prior = priors.cables
    try:
        gt_pose = reader.groundtruth_platform()
    except DatasetError as exc:
        raise PerceptionError(f"benchmark needs ground truth: {exc}") from None
    gt_cab: dict[int, Any] = {}
    if prior is not None and reader.has("groundtruth/cables.csv"):
        gt_cab = reader.groundtruth_cables()
    cfg = with_home_prior(config or ProcessorConfig(), priors.home_T_base_platform)
    cfg_base = dataclasses.replace(cfg, baselines=True, threads=1)
    cfg = dataclasses.replace(cfg, baselines=False)
    t_init = time.perf_counter()
    fp = FrameProcessor(cams, targets, prior, cfg, rig_covariance=rig_covariance_of(rig_path))
    init_ms = (time.perf_counter() - t_init) * 1e3
    fp_base = FrameProcessor(cams, targets, prior, cfg_base)
    fusion = PoseFusion(fp.pose_cams)
    frames = reader.frames()[: max_frames or None]
    tr, rot, nees, lat = [], [], [], []
    nees_no_rig: list[float] = []
    g_tr, g_rot = [], []
    single: dict[str, list[tuple[float, float]]] = {c.name: [] for c in fp.pose_cams}
    tan, line_tan = [], []
    tan_nees: list[float] = []
    n_pose = n_tan = n_tan_total = 0
    sq_t, sq_r, crb_t, crb_r = [], [], [], []
    stage: dict[str, list[float]] = {}
    cold_ms = cold_cpu_ms = float("nan")
    lat_cpu: list[float] = []
    pipe_cpu: list[float] = []
    smoother = PoseSmoother()
    n_verified = n_conflicts = 0
    for k, fid in enumerate(frames):
        imgs, ts, _ = load_frame(reader, cams, fid)
        t0, c0 = time.perf_counter(), time.process_time()
        m, ex = fp.process(imgs, ts)
        dt_ms = (time.perf_counter() - t0) * 1e3
        cpu_ms = (time.process_time() - c0) * 1e3
        c0 = time.process_time()
        if m.pose_valid and m.T_base_platform is not None and m.cov_pose is not None:
            smoother.add_frame(k, _time_s(ts, k), m.T_base_platform, m.cov_pose)
        smooth_ms = (time.process_time() - c0) * 1e3
        _, exb = fp_base.process(imgs, ts)
        n_verified += ex.lock_check.endswith(": ok")
        n_conflicts += "conflict" in ex.lock_check
        if k == 0:
            cold_ms, cold_cpu_ms = dt_ms, cpu_ms
        else:
            lat.append(dt_ms)
            lat_cpu.append(cpu_ms)
            for key, v in ex.timing_s.items():
                stage.setdefault(f"time_{key}", []).append(v * 1e3)
            for key, v in ex.cpu_s.items():
                stage.setdefault(f"cpu_{key}", []).append(v * 1e3)
            stage.setdefault("cpu_smoother", []).append(smooth_ms)
            pipe_cpu.append(cpu_ms + smooth_ms)
        T_true = gt_pose.get(fid)
        if T_true is None:
            continue
        if m.pose_valid and m.T_base_platform is not None and m.cov_pose is not None:
            n_pose += 1
            a, b = _pose_errs(m.T_base_platform, T_true)
            tr.append(a)
            rot.append(b)
            e = pose_error_base(m.T_base_platform, T_true)
            nees.append(float(e @ np.linalg.solve(m.cov_pose, e)) / 6.0)
            cov_white = m.cov_pose if ex.cov_rig is None else m.cov_pose - ex.cov_rig
            nees_no_rig.append(float(e @ np.linalg.solve(cov_white, e)) / 6.0)
            sq_t.append(float(e[3:] @ e[3:]))
            sq_r.append(float(e[:3] @ e[:3]))
            if ex.fused_corners:
                crb = fusion.crb(ex.fused_corners, T_true, ex.sigma_px)
                crb_t.append(float(np.trace(crb[3:, 3:])))
                crb_r.append(float(np.trace(crb[:3, :3])))
        if exb.generalized_pnp is not None:
            a, b = _pose_errs(exb.generalized_pnp, T_true)
            g_tr.append(a)
            g_rot.append(b)
        for name, Ts in exb.single_camera.items():
            single[name].append(_pose_errs(Ts, T_true))
        truth = gt_cab.get(fid)
        if truth is not None and m.cables:
            for i, c in enumerate(m.cables):
                n_tan_total += 1
                if c.u_A_base is not None:
                    n_tan += 1
                    tan.append(_angle_deg(c.u_A_base, truth.u_A_base[i]))
                    if c.cov_tangent is not None:
                        et = tangent_basis(c.u_A_base) @ (truth.u_A_base[i] - c.u_A_base)
                        tan_nees.append(float(et @ np.linalg.solve(c.cov_tangent, et)) / 2)
                if i < len(exb.baseline_u_A) and exb.baseline_u_A[i] is not None:
                    line_tan.append(_angle_deg(exb.baseline_u_A[i], truth.u_A_base[i]))
    fp.close()
    n = max(sum(1 for f in frames if f in gt_pose), 1)
    out: dict[str, Any] = {"set": str(set_dir), "rig": "set" if rig_path is None else str(rig_path),
                           "frames": len(frames)}
    out.update(_stats("pose_trans_err_mm", tr))
    out.update(_stats("pose_rot_err_deg", rot))
    out.update(_stats("tangent_err_deg", tan))
    out["pose_detect_rate"] = n_pose / n
    out["tangent_detect_rate"] = (n_tan / n_tan_total) if n_tan_total else None
    out["latency_ms_mean"] = float(np.mean(lat)) if lat else None
    out["latency_ms_p95"] = float(np.percentile(lat, 95)) if lat else None
    out["cold_latency_ms"] = cold_ms
    out["frame_sets_per_s"] = 1e3 / float(np.mean(lat)) if lat else None
    out["latency_cpu_ms_mean"] = float(np.mean(lat_cpu)) if lat_cpu else None
    out["cpu_pipeline_ms_mean"] = float(np.mean(pipe_cpu)) if pipe_cpu else None
    out["cpu_pipeline_ms_p95"] = float(np.percentile(pipe_cpu, 95)) if pipe_cpu else None
    out["cpu_frame_sets_per_s"] = 1e3 / float(np.mean(pipe_cpu)) if pipe_cpu else None
    out["cold_cpu_ms"] = cold_cpu_ms
    out["processor_init_ms"] = init_ms
    out["threads"] = cfg.threads
    out["lock_verified_frames"] = n_verified
    out["lock_conflict_frames"] = n_conflicts
    out["pose_nees_mean"] = float(np.mean(nees)) if nees else None
    out["pose_nees_no_rig_mean"] = float(np.mean(nees_no_rig)) if nees_no_rig else None
    for key, vals in (("pose_nees_in_band", nees), ("pose_nees_no_rig_in_band", nees_no_rig)):
        arr = np.asarray(vals)
        out[key] = float(np.mean((arr >= 0.5) & (arr <= 2.0))) if arr.size else None
    out["tangent_nees_mean"] = float(np.mean(tan_nees)) if tan_nees else None
    out["pose_crb_ratio_trans"] = (float(np.sqrt(np.mean(sq_t) / np.mean(crb_t)))
                                   if crb_t else None)
    out["pose_crb_ratio_rot"] = (float(np.sqrt(np.mean(sq_r) / np.mean(crb_r)))
                                 if crb_r else None)
    best = min((nm for nm in single if single[nm]),
               key=lambda nm: float(np.mean([e[0] for e in single[nm]])), default=None)
    out["single_cam_best"] = best
    out.update(_stats("single_cam_pose_trans_err_mm", [e[0] for e in single.get(best, [])]
                      if best else []))
    out.update(_stats("single_cam_pose_rot_err_deg", [e[1] for e in single.get(best, [])]
                      if best else []))
    out.update(_stats("gpnp_pose_trans_err_mm", g_tr))
    out.update(_stats("gpnp_pose_rot_err_deg", g_rot))
    out.update(_stats("line_tangent_err_deg", line_tan))
    for key, vals in stage.items():
        out[f"{key}_ms_mean"] = float(np.mean(vals))
    for name in STAGES:
        vals = stage.get(f"cpu_{name}", [])
        out[f"cpu_{name}_ms_p95"] = float(np.percentile(vals, 95)) if vals else None
    out["warnings"] = warnings
    return out


def _time_s(timestamp: Any, k: int) -> float:
    """A frame's time stamp in seconds for the smoother (``timestamp`` in ns; the frame index
    at 10 Hz when the set has none)."""
    t = float(timestamp) if timestamp is not None else 0.0
    return t * 1e-9 if t > 0 else 0.1 * k


def stage_table(out: dict[str, Any]) -> str:
    """The per-stage CPU of a bench result as a short text table (ms per frame set)."""
    rows = [f"{'stage':10s} {'cpu mean':>9s} {'cpu p95':>9s}  ms/frame set, one core"]
    for name in STAGES:
        mean, p95 = out.get(f"cpu_{name}_ms_mean"), out.get(f"cpu_{name}_ms_p95")
        if mean is not None and p95 is not None:
            rows.append(f"{name:10s} {mean:9.2f} {p95:9.2f}")
    if out.get("cpu_pipeline_ms_mean") is not None:
        rows.append(f"{'pipeline':10s} {out['cpu_pipeline_ms_mean']:9.2f} "
                    f"{out['cpu_pipeline_ms_p95']:9.2f}  -> "
                    f"{out['cpu_frame_sets_per_s']:.1f} frame sets/s of CPU")
    return "\n".join(rows)


def pose_monte_carlo(cams: list[Any], targets: Any, T_center: Any, sigma_px: float = 0.05,
                     n: int = 200, spread_m: tuple[float, float, float] = (2.0, 2.0, 0.5),
                     seed: int = 0) -> dict[str, float]:
    """Pose estimation core on synthetic corners of a real rig and target (no images):
    random poses around ``T_center``, white corner noise ``sigma_px``. Returns RMS errors,
    NEES (ξᵀP⁻¹ξ/6), CRB ratios (RMS / sqrt(mean trace CRB)) and the mean error of the
    single-camera PnP baseline."""
    from cdpr_perception import synthetic as S
    from cdpr_perception.pose_init import GeneralizedPnP, single_camera_pnp
    from cdpr_perception.target_detection import PlatformTarget

    pose_cams = [c for c in cams if c.role == "pose"]
    tgt = S.target_from_platform(PlatformTarget.from_targets(targets))
    fu = PoseFusion(pose_cams, sigma_px=sigma_px)
    gp = GeneralizedPnP(pose_cams)
    rng = np.random.default_rng(seed)
    nees, et, er, ct, cr, single = [], [], [], [], [], []
    for _ in range(n):
        T = np.array(T_center, float)
        T[:3, 3] += rng.uniform(-1, 1, 3) * np.asarray(spread_m)
        obs = S.observe(pose_cams, tgt, T, sigma_px, rng)
        g = gp.estimate(obs)
        if g is None:
            continue
        f = fu.fuse(obs, g.T_base_platform)
        e = pose_error_base(f.T_base_platform, T)
        nees.append(float(e @ np.linalg.solve(f.cov_pose, e)) / 6)
        et.append(float(e[3:] @ e[3:]))
        er.append(float(e[:3] @ e[:3]))
        C = fu.crb(obs, T)
        ct.append(float(np.trace(C[3:, 3:])))
        cr.append(float(np.trace(C[:3, :3])))
        for o in obs:
            sc = single_camera_pnp(pose_cams[o.cam_index], o)
            if sc is not None:
                single.append(_pose_errs(sc.T_base_platform, T)[0])
    return {
        "sigma_px": sigma_px, "trials": len(nees),
        "pose_trans_err_mm_rms": float(np.sqrt(np.mean(et)) * 1e3),
        "pose_rot_err_deg_rms": float(np.degrees(np.sqrt(np.mean(er)))),
        "pose_nees_mean": float(np.mean(nees)),
        "pose_crb_ratio_trans": float(np.sqrt(np.mean(et) / np.mean(ct))),
        "pose_crb_ratio_rot": float(np.sqrt(np.mean(er) / np.mean(cr))),
        "single_cam_pose_trans_err_mm_mean": float(np.mean(single)),
    }
