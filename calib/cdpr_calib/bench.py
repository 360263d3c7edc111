"""``cdpr bench calib``: calibration accuracy against a synthetic set's ground truth.

Figures per camera and summarised (median / max over cameras):

- ``rot_err_deg``: angle of ``R_est^T R_true``; ``trans_err_mm``: distance of camera centres,
- ``focal_err_rel``: ``max(|fx/fx_true - 1|, |fy/fy_true - 1|)``,
- ``rms_px``: RMS reprojection of the inliers, ``nees``: ``xi^T Sigma^-1 xi / 6`` with
  ``xi = Log(T_est^-1 T_true)`` and the extrinsic covariance of the final problem,

for: our pipeline (``ours``), the same bundle adjustment started at the ground truth
(``ba_from_truth``; ratio of the extrinsic errors), the bundle adjustment started from the
truth perturbed by 5 deg / 0.3 m / 5 % focal (``perturbed``: difference to ours), and OpenCV 5's
``cv2.calibrateMultiview`` on the same detections after per-camera ``calibrateCamera`` as its
tutorial does:

- ``opencv``: the whole rig (:func:`opencv_whole_rig`). Every rigid body is a pattern: each
  carried-board view, each platform board per platform pose (platform frame), each fixed
  board (base frame), on the corners all the frame's cameras see (:func:`whole_rig_frames`:
  OpenCV 5.0.0 uses the "unseen" -1 points it documents). The fixed-board frames' poses give
  ``T_cam0_base``, so the peer is compared in the base frame directly like ours, and also
  after the best rigid alignment to the truth (``aligned``, against ``ours_aligned``), with
  ``*_ratio_opencv_over_ours`` for every figure.
- ``opencv_groups``: the tutorial's case, complete carried-board views only, per group of
  cameras they link (the stereo pairs on the cogiro-12 sets), compared on the poses relative
  to the group's reference camera (:func:`opencv_groups`).

Only the ground truth files of the set are read here, never by the calibration itself.


The figures are computed in :mod:`cdpr_calib.bench_metrics`, the OpenCV peers run in
:mod:`cdpr_calib.bench_peers`; this module runs the benchmark and re-exports their names.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from .ba_problem import BAProblem, BAResult, bundle_adjust, rotation_translation_error
from .bench_metrics import align_to_truth, camera_errors, summarise
from .bench_peers import (
    PeerFrames,
    complete_carried_views,
    complete_view_groups,
    opencv_groups,
    opencv_report,
    opencv_whole_rig,
    run_opencv_multiview,
    run_opencv_whole_rig,
    whole_rig_frames,
)
from .detect import DetectorParams
from .observations import BASE_BODY, BodyKey, FloatArray
from .pipeline import CalibrationOutput, run_calibration

__all__ = [
    "PeerFrames",
    "align_to_truth",
    "bench_calib",
    "camera_errors",
    "complete_carried_views",
    "complete_view_groups",
    "opencv_groups",
    "opencv_report",
    "opencv_whole_rig",
    "run_opencv_multiview",
    "run_opencv_whole_rig",
    "summarise",
    "whole_rig_frames",
]


def _truth_bodies(reader: Any, out: CalibrationOutput) -> dict[BodyKey, FloatArray]:
    """True poses of the moving bodies of the problem (boards.csv, platform.csv)."""
    bodies: dict[BodyKey, FloatArray] = {}
    boards = reader.groundtruth_boards() if reader.has("groundtruth/boards.csv") else {}
    plat = reader.groundtruth_platform() if reader.has("groundtruth/platform.csv") else {}
    for g in out.result.groups:
        b = g.body
        if b == BASE_BODY or b in bodies:
            continue
        if b[0] == "platform" and int(b[1]) in plat:
            bodies[b] = plat[int(b[1])]
        elif b[0] == "board" and int(b[2]) in boards and b[1] in boards[int(b[2])]:
            bodies[b] = boards[int(b[2])][b[1]]
    return bodies


def _rerun_ba(
    out: CalibrationOutput,
    intr: dict[str, FloatArray],
    T: dict[str, FloatArray],
    bodies: dict[BodyKey, FloatArray],
) -> BAResult:
    from .camera_graph import bodies_from_cameras, pnp_edges
    from .gauge import survey_priors

    # the boards surveyed with an uncertainty are variables held by their survey prior, as in
    # the pipeline's problem (without them such a problem has no gauge), started at the survey
    priors = survey_priors(out.layout)
    bodies = {**{b: T_b.copy() for b, (T_b, _) in priors.items()}, **bodies}
    groups = out.result.groups
    missing = {g.body for g in groups if g.body != BASE_BODY and g.body not in bodies}
    if missing:
        extra = bodies_from_cameras(T, pnp_edges(groups, intr))
        bodies = {**bodies, **{b: extra[b] for b in missing if b in extra}}
    groups = [g for g in groups if g.body == BASE_BODY or g.body in bodies]
    return bundle_adjust(BAProblem(out.cameras, intr, T, bodies, groups, body_prior=priors))


def bench_calib(
    set_dir: str | Path,
    targets: str | Path | None = None,
    jobs: int = 1,
    peer: bool = True,
    seed: int = 0,
    progress: bool = False,
    cache_dir: str | Path | None = None,
    detector: DetectorParams | None = None,
) -> dict[str, Any]:
    """Run the benchmark; returns the JSON-ready dict (``detector``: detection settings,
    default :class:`DetectorParams`)."""
    from cdpr_calib.image_set import DatasetReader

    set_dir = Path(set_dir)
    targets_path = Path(targets) if targets else set_dir / "targets.yaml"
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="cdpr_bench_calib_") as tmp:
        out = run_calibration(
            set_dir,
            targets_path,
            jobs=jobs,
            cache_dir=Path(cache_dir) if cache_dir else Path(tmp) / "cache",
            progress=progress,
            detector=detector,
        )
    runtime = time.perf_counter() - t0
    reader = DatasetReader(set_dir, check_files=False)
    gt = reader.rig()
    T_true = {c.name: c.T_base_cam for c in gt.cameras if c.name in out.cameras}
    intr_true = {c.name: c.intrinsics for c in gt.cameras if c.name in out.cameras}
    res = out.result
    ours = camera_errors(res.T_base_cam, res.intrinsics, T_true, intr_true, res.cov_T_base_cam)
    stats = res.camera_stats()
    for c in ours:
        ours[c]["rms_px"] = stats[c]["rms_px"]
        ours[c]["frames"] = stats[c]["frames"]
    report: dict[str, Any] = {
        "set": str(set_dir),
        "n_cameras": len(out.cameras),
        "n_images": out.summary["n_images"],
        "sigma_px": res.sigma_px,
        "variance_factor": res.variance_factor,
        "detector": asdict(detector or DetectorParams()),
    }
    report["ours"] = {
        **summarise(ours),
        "runtime_s": runtime,
        "detect_s": out.timings_s.get("detect_s", 0.0),
        "ba_s": out.timings_s.get("ba_s", 0.0),
        "per_camera": ours,
    }

    # BA started at the ground truth
    bodies_true = _truth_bodies(reader, out)
    res_gt = _rerun_ba(
        out,
        {c: v.copy() for c, v in intr_true.items()},
        {c: v.copy() for c, v in T_true.items()},
        bodies_true,
    )
    gt_err = camera_errors(
        res_gt.T_base_cam, res_gt.intrinsics, T_true, intr_true, res_gt.cov_T_base_cam
    )
    s_gt = summarise(gt_err)
    report["ba_from_truth"] = {
        **s_gt,
        "rot_err_ratio_median": report["ours"]["rot_err_deg_median"]
        / max(s_gt["rot_err_deg_median"], 1e-12),
        "trans_err_ratio_median": report["ours"]["trans_err_mm_median"]
        / max(s_gt["trans_err_mm_median"], 1e-12),
        "same_optimum_rot_diff_deg_max": max(
            float(
                np.degrees(rotation_translation_error(res.T_base_cam[c], res_gt.T_base_cam[c])[0])
            )
            for c in out.cameras
        ),
        "same_optimum_trans_diff_mm_max": max(
            1e3 * rotation_translation_error(res.T_base_cam[c], res_gt.T_base_cam[c])[1]
            for c in out.cameras
        ),
    }

    # BA started from a perturbed truth
    rng = np.random.default_rng(seed)
    T_p, intr_p = {}, {}
    for c in out.cameras:
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        T = T_true[c].copy()
        T[:3, :3] = Rotation.from_rotvec(np.radians(5.0) * axis).as_matrix() @ T[:3, :3]
        T[:3, 3] += 0.3 * d
        T_p[c] = T
        k = intr_true[c].copy()
        k[:2] *= 1.05
        intr_p[c] = k
    res_p = _rerun_ba(out, intr_p, T_p, {})
    report["perturbed"] = {
        "rot_diff_deg_max": max(
            float(np.degrees(rotation_translation_error(res_p.T_base_cam[c], res.T_base_cam[c])[0]))
            for c in out.cameras
        ),
        "trans_diff_mm_max": max(
            1e3 * rotation_translation_error(res_p.T_base_cam[c], res.T_base_cam[c])[1]
            for c in out.cameras
        ),
        "focal_diff_rel_max": max(
            float(abs(res_p.intrinsics[c][0] / res.intrinsics[c][0] - 1)) for c in out.cameras
        ),
    }

    # OpenCV peer, both compared after their best rigid alignment to the truth
    ours_al = camera_errors(
        align_to_truth(res.T_base_cam, T_true), res.intrinsics, T_true, intr_true
    )
    report["ours_aligned"] = summarise(ours_al)
    if peer:
        report["opencv"] = opencv_report(
            run_opencv_whole_rig(out), report["ours"], report["ours_aligned"], T_true, intr_true
        )
        report["opencv_groups"] = opencv_groups(
            out, res.T_base_cam, res.intrinsics, T_true, intr_true
        )
    return report
