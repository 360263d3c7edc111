"""Rig refinement and camera health on a recorded sequence set (``cdpr refine``).

Perception runs over the set with the initial rig (tracking, target detection, fusion); the
platform corners each pose camera contributed to the fused pose and the fused pose are the
refinement's views and starting poses (:func:`cdpr_calib.rig_refine.refine_rig`). The pose of
every frame is then fused again from the same corners with the refined rig (no second image
pass), and the camera health monitor (:mod:`cdpr_calib.camera_health`) runs over the sequence
with the refined rig. When the set carries its ground truth (a synthetic set's own
``rig.yaml`` and ``groundtruth/platform.csv``), the summary compares both rigs and both pose
series with it.

The fixed (surveyed) boards of the set's ``targets.yaml`` are detected (the calibration's
ChArUco detector, :func:`cdpr_calib.detect.detect_images`) in every camera's images of every
``fixed_every``-th frame: a static camera sees them the same way in every frame, and their views
are merged per camera and board anyway. They give the refinement the base frame that platform
views lack, and refine the cameras that see a fixed board but not the platform (the stereo
cameras and their pulley plates).

The pose covariance "after" adds the refined rig's common rigid motion (``common_motion_cov_at``:
from the priors alone without fixed-board views, with their information added otherwise);
"before" adds the initial rig's per-camera covariances as independent
(``PoseFusion(rig_uncertainty=True)``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cdpr_calib.observations import BoardDetection
from cdpr_calib.rig_io import Rig, load_rig, save_rig
from cdpr_calib.rig_refine import (
    PlatformView,
    RefineOptions,
    RigRefineError,
    common_motion_cov_at,
    refine_rig,
)
from cdpr_calib.targets import Targets, corner_points_board
from cdpr_core.progress import progress_bar
from cdpr_core.types import FloatArray
from cdpr_perception.camera_health_loop import apply_health, monitor_for
from cdpr_perception.measurement import Measurement
from cdpr_perception.observations import CameraCorners
from cdpr_perception.pose_fusion import PoseFusion, pose_error_base


def _pose_figures(poses: dict[int, tuple[FloatArray, FloatArray]],
                  truth: dict[int, FloatArray]) -> dict[str, float] | None:
    et, er, nees = [], [], []
    for f, (T, C) in poses.items():
        if f not in truth:
            continue
        xi = pose_error_base(T, truth[f])
        et.append(1e3 * float(np.linalg.norm(xi[3:])))
        er.append(float(np.degrees(np.linalg.norm(xi[:3]))))
        nees.append(float(xi @ np.linalg.solve(C, xi)) / 6.0)
    if not et:
        return None
    return {"trans_mm_mean": float(np.mean(et)), "rot_deg_mean": float(np.mean(er)),
            "nees_mean": float(np.mean(nees)), "frames": len(et)}


def rig_figures(rig: Rig, truth: Rig, names: list[str]) -> dict[str, Any]:
    """Per camera and median over ``names``: extrinsic error (deg, mm of the centre) and NEES
    of ``cov_T_base_cam`` against ``truth``."""
    per: dict[str, dict[str, float]] = {}
    for n in names:
        c, t = rig.camera(n), truth.camera(n)
        xi = pose_error_base(c.T_base_cam, t.T_base_cam)
        d = {"rot_deg": float(np.degrees(np.linalg.norm(xi[:3]))),
             "trans_mm": 1e3 * float(np.linalg.norm(xi[3:]))}
        if c.cov_T_base_cam is not None:
            d["nees"] = float(xi @ np.linalg.solve(c.cov_T_base_cam, xi)) / 6.0
        per[n] = d
    out: dict[str, Any] = {
        "rot_deg_median": float(np.median([d["rot_deg"] for d in per.values()])),
        "trans_mm_median": float(np.median([d["trans_mm"] for d in per.values()])),
        "per_camera": per,
    }
    if all("nees" in d for d in per.values()):
        out["nees_mean"] = float(np.mean([d["nees"] for d in per.values()]))
    return out


FixedViews = tuple[list[BoardDetection], dict[str, FloatArray], list[str]]


def fixed_board_views(reader: Any, targets: Targets, cameras: list[str], frames: list[int],
                      every: int = 10, progress: bool = False) -> FixedViews:
    """Detections of the fixed boards of ``targets`` in the images of ``cameras`` at every
    ``every``-th frame of ``frames``.

    Returns the detections, every fixed board's corners (m, 3) in the base frame [m] (for
    :func:`cdpr_calib.rig_refine.refine_rig`) and warnings (unreadable images).
    """
    from cdpr_calib.detect import detect_images, to_board_detections

    if not targets.fixed:
        return [], {}, []
    names = {fb.board for fb in targets.fixed}
    sub = Targets([b for b in targets.boards if b.name in names], [], list(targets.fixed))
    points = {}
    for fb in targets.fixed:
        T = np.asarray(fb.T_base_board, float)
        points[fb.board] = corner_points_board(targets.board(fb.board)) @ T[:3, :3].T + T[:3, 3]
    picked = list(frames)[::max(int(every), 1)]
    images = [(c, f, reader.entry(c, f).path) for c in cameras for f in picked
              if reader.has_image(c, f)]
    bar = progress_bar(total=len(images), desc="fixed boards", enabled=progress)
    dets = detect_images(images, sub, progress=bar.update)
    bar.close()
    warnings = [f"camera {d.camera} frame {d.frame_id}: {d.error}: no fixed-board detection"
                for d in dets if d.error is not None]
    return [d for d in to_board_detections(dets) if d.board in names], points, warnings


def refine_sequence(set_dir: str | Path, init_rig: str | Path, out_rig: str | Path, *,
                    frames: list[int] | None = None, refine_intrinsics: bool = False,
                    progress: bool = False, fixed_boards: bool = True,
                    fixed_every: int = 10) -> dict[str, Any]:
    """Refine ``init_rig`` from the platform views of a sequence set and write ``out_rig``.

    ``fixed_boards``: add the fixed boards of the set's ``targets.yaml`` seen in its images
    (:func:`fixed_board_views`, every ``fixed_every``-th frame).

    Returns the JSON summary: refinement figures (:meth:`RefineResult.summary`), health
    events, and when the set has ground truth the rig's and the poses' errors and NEES before
    and after. Raises :class:`RigRefineError` or ``PerceptionError`` with a clear message.
    """

    from cdpr_perception.perceive import iter_measurements, open_set

    reader, cams, targets, warnings = open_set(set_dir, init_rig)
    rig0 = load_rig(init_rig)
    if "refinement" in rig0.metadata and rig0.joint_covariance is None:
        warnings.append(
            f"{init_rig} is a refined rig without its joint covariance: its covariances are "
            "marginals of a refinement, and as a prior they would count the unobservable "
            "common motion once per camera; the calibration's rig (or a refined rig with its "
            "rig_covariance.npz) is the right prior")
    names = [c.name for c in cams if c.role == "pose"]
    views: list[PlatformView] = []
    start: dict[int, FloatArray] = {}
    corners: dict[int, list[CameraCorners]] = {}
    before: dict[int, tuple[FloatArray, FloatArray]] = {}
    sigma: list[float] = []
    fids = reader.frames() if frames is None else frames
    it = iter_measurements(set_dir, init_rig, frames=fids)
    for fid, m, ex in progress_bar(it, total=len(fids), desc="perceive", enabled=progress):
        if not m.pose_valid or not ex.fused_corners or m.T_base_platform is None:
            continue
        start[fid] = m.T_base_platform
        corners[fid] = ex.fused_corners
        for o in ex.fused_corners:
            views.append(PlatformView(names[o.cam_index], fid, o.corner_id, o.p_platform, o.uv))
        if np.isfinite(ex.sigma_px):
            sigma.append(float(ex.sigma_px))
    if not views:
        raise RigRefineError(f"{set_dir}: the platform target was not found in any frame")
    s_px = float(np.median(sigma)) if sigma else 0.1
    fixed: list[BoardDetection] = []
    points: dict[str, FloatArray] = {}
    if fixed_boards:
        fixed, points, w_fixed = fixed_board_views(
            reader, targets, [c.name for c in cams], sorted(start), fixed_every, progress)
        warnings.extend(w_fixed)
    res = refine_rig(rig0, views, start, RefineOptions(refine_intrinsics=refine_intrinsics),
                     fixed_views=fixed or None, fixed_points_base=points or None)
    save_rig(res.rig, out_rig)
    cm0 = np.asarray(res.rig.metadata["refinement"]["common_motion_cov_base_origin"])
    fu0 = PoseFusion([rig0.camera(n) for n in names], sigma_px=s_px, rig_uncertainty=True,
                     rig_covariance=rig0.joint_covariance)
    # after: the refined rig's joint covariance (the posterior's, common motion included)
    fu1 = PoseFusion([res.rig.camera(n) for n in names], sigma_px=s_px)
    fu1_cov = PoseFusion([res.rig.camera(n) for n in names], sigma_px=s_px,
                         rig_covariance=res.rig.joint_covariance)
    after: dict[int, tuple[FloatArray, FloatArray]] = {}
    mon = monitor_for(res.rig, names, s_px)
    degraded = 0
    for fid in sorted(corners):
        obs = corners[fid]
        f0 = fu0.fuse(obs, start[fid])
        before[fid] = (f0.T_base_platform, f0.cov_pose)
        f1 = fu1.fuse(obs, start[fid])
        if res.rig.joint_covariance is not None:
            after[fid] = (f1.T_base_platform, fu1_cov.fuse(obs, start[fid]).cov_pose)
        else:
            after[fid] = (f1.T_base_platform, f1.cov_pose + common_motion_cov_at(
                cm0, f1.T_base_platform[:3, 3]))
        ts = reader.timestamp_ns(names[obs[0].cam_index], fid) * 1e-9 \
            if reader.has_image(names[obs[0].cam_index], fid) else float(fid)
        m = Measurement(0, f1.T_base_platform, f1.cov_pose)
        if apply_health(mon, names, fu1, m, obs, ts, fid).degraded:
            degraded += 1
    summary: dict[str, Any] = {"set": str(set_dir), "init": str(init_rig), "out": str(out_rig),
                               "warnings": warnings, "refinement": res.summary(),
                               "health_events": [e.as_dict() for e in mon.events],
                               "degraded_frames": degraded}
    if reader.has("rig.yaml"):
        truth = reader.rig()
        summary["rig_before"] = rig_figures(rig0, truth, names)
        summary["rig_after"] = rig_figures(res.rig, truth, names)
    gt = reader.groundtruth_platform() if reader.has("groundtruth/platform.csv") else {}
    if gt:
        summary["pose_before"] = _pose_figures(before, gt)
        summary["pose_after"] = _pose_figures(after, gt)
    return summary


__all__ = ["fixed_board_views", "monitor_for", "refine_sequence", "rig_figures"]
