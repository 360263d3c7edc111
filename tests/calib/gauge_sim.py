"""Projection-only trials of the calibration's gauge (relative mode, surveyed boards) with
known truth, shared by ``test_gauge.py`` and ``scripts/gauge_bench.py``."""

from __future__ import annotations

from typing import Any

import numpy as np

from cdpr_calib.ba_problem import BAOptions, BAProblem, BAResult, bundle_adjust, pose_error
from cdpr_calib.camera_graph import build_groups, pnp_edges
from cdpr_calib.gauge import Gauge, fit_board_pose, relative_layout, setup_gauge
from cdpr_calib.observations import TargetLayout

from .calib_synth import SynthScene


def solve(scene: SynthScene, layout: TargetLayout, *, relative: bool = False,
          reference: str | None = None, free_intrinsics: bool = False
          ) -> tuple[Gauge, BAResult]:  # fmt: skip
    """The BA of ``scene``'s detections with ``layout`` (intrinsics at the truth, fixed unless
    ``free_intrinsics``), gauge from :func:`cdpr_calib.gauge.setup_gauge`."""
    groups = build_groups(scene.detections, layout)
    edges = pnp_edges(groups, scene.intrinsics)
    gauge = setup_gauge(scene.cameras, edges, layout, reference=reference, relative=relative)
    used = [g for g in groups if g.body[0] == "base" or g.body in gauge.body_poses]
    problem = BAProblem(scene.cameras, scene.intrinsics, gauge.T_base_cam, gauge.body_poses,
                        used, fixed_intrinsics=set() if free_intrinsics else set(scene.cameras),
                        extrinsics_prior_cov=gauge.extrinsics_prior_cov,
                        body_prior=gauge.body_prior)  # fmt: skip
    return gauge, bundle_adjust(problem, BAOptions())


def errors(res: BAResult, truth: dict[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Per camera: NEES (per dof), rotation and camera-centre errors [rad, m] and the BA's
    predicted RMS of each (sqrt of the trace of the rotation / position covariance)."""
    out = {}
    for c, T in truth.items():
        e = pose_error(res.T_base_cam[c], T)
        cov = res.cov_T_base_cam[c]
        R = res.T_base_cam[c][:3, :3]  # right chart: v in the camera frame; centre error R v
        out[c] = {
            "nees": float(e @ np.linalg.solve(cov, e)) / 6.0,
            "rot": float(np.linalg.norm(e[:3])),
            "pos": float(np.linalg.norm(R @ e[3:])),
            "rot_sigma": float(np.sqrt(np.trace(cov[:3, :3]))),
            "pos_sigma": float(np.sqrt(np.trace(cov[3:, 3:]))),
        }
    return out


def relative_trial(scene: SynthScene, reference: str | None = None,
                   free_intrinsics: bool = False) -> tuple[str, dict[str, dict[str, float]]]:
    """Relative mode on ``scene`` (its fixed boards unknown static bodies): the reference
    camera and the errors of the others against the truth in the reference camera's frame."""
    gauge, res = solve(scene, relative_layout(scene.layout), relative=True, reference=reference,
                       free_intrinsics=free_intrinsics)  # fmt: skip
    ref = gauge.reference_camera
    assert ref is not None
    T_ref_base = np.linalg.inv(scene.T_base_cam[ref])
    truth = {c: T_ref_base @ T for c, T in scene.T_base_cam.items() if c != ref}
    return ref, errors(res, truth)


def surveyed_corners(scene: SynthScene, sigma_m: float, rng: np.random.Generator,
                     ids: dict[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """Per fixed board of ``scene``: its corners (those of ``ids`` where given) in the base
    frame (n, 3) [m] as a survey with noise ``sigma_m`` per corner and axis would give them."""
    out = {}
    for b, T in scene.layout.fixed.items():
        p = scene.layout.board_points[b]
        if ids is not None and b in ids:
            p = p[ids[b]]
        out[b] = p @ T[:3, :3].T + T[:3, 3] + rng.normal(0.0, sigma_m, p.shape)
    return out


def survey_trial(scene: SynthScene, sigma_m: float, rng: np.random.Generator,
                 exact: bool = False, ids: dict[str, np.ndarray] | None = None
                 ) -> dict[str, dict[str, float]]:  # fmt: skip
    """Every fixed board of ``scene`` surveyed corner by corner (:func:`surveyed_corners`;
    only the corners ``ids`` where given), ``T_base_board`` fitted to the noisy corners
    (:func:`cdpr_calib.gauge.fit_board_pose`), then the BA with the survey prior (``exact``:
    the baseline that takes the fitted poses as exact); errors against the truth in the base
    frame."""
    surv = surveyed_corners(scene, sigma_m, rng, ids)
    pts = scene.layout.board_points
    fixed = {b: fit_board_pose(pts[b] if ids is None or b not in ids else pts[b][ids[b]], p)
             for b, p in surv.items()}  # fmt: skip
    sig: dict[str, float | None] = {} if exact else dict.fromkeys(fixed, sigma_m)
    layout = TargetLayout(pts, fixed, dict(scene.layout.platform), sig, dict(ids or {}))
    _, res = solve(scene, layout)
    return errors(res, scene.T_base_cam)


def aligned_after_trial(scene: SynthScene, sigma_m: float, rng: np.random.Generator
                        ) -> dict[str, dict[str, float]]:  # fmt: skip
    """Baseline: relative mode, then a rigid fit after the fact of the fixed boards' corners
    as the BA placed them (reference camera's frame) onto their surveyed positions
    (:func:`surveyed_corners`); the covariance is relative mode's, without the survey's."""
    surv = surveyed_corners(scene, sigma_m, rng)
    gauge, res = solve(scene, relative_layout(scene.layout), relative=True)
    p_ref, p_base = [], []
    for b, p in surv.items():
        T = res.body_poses.get(("surveyed", b))
        if T is not None:
            pts = scene.layout.board_points[b]
            p_ref.append(pts @ T[:3, :3].T + T[:3, 3])
            p_base.append(p)
    T_base_ref = fit_board_pose(np.concatenate(p_ref), np.concatenate(p_base))
    res.T_base_cam = {c: T_base_ref @ T for c, T in res.T_base_cam.items()}
    # a constant left factor leaves the right-chart covariance as it is
    return errors(res, {c: T for c, T in scene.T_base_cam.items()
                        if c != gauge.reference_camera})  # fmt: skip


def summarise(per_cam: list[dict[str, dict[str, float]]]) -> dict[str, Any]:
    """NEES mean and the ratios of the RMS errors to the RMS predicted sigmas over trials."""
    rows = [v for trial in per_cam for v in trial.values()]

    def rms(k: str) -> float:
        return float(np.sqrt(np.mean([r[k] ** 2 for r in rows])))

    return {
        "n": len(rows),
        "nees_mean": float(np.mean([r["nees"] for r in rows])),
        "rot_ratio": rms("rot") / rms("rot_sigma"),
        "pos_ratio": rms("pos") / rms("pos_sigma"),
        "rot_rms_deg": float(np.degrees(rms("rot"))),
        "pos_rms_mm": 1e3 * rms("pos"),
        "pos_sigma_rms_mm": 1e3 * rms("pos_sigma"),
    }
