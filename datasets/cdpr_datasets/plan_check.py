"""Predicted sigma against measured errors: Monte-Carlo runs of the real estimators on the
planned observations (exact projections plus Gaussian noise, no rendering).

- calibration: :func:`cdpr_calib.ba_problem.bundle_adjust` on :func:`~cdpr_datasets.
  plan_calib.noisy_problem` (started at the truth, per-camera noise estimated as usual, the
  fixed boards' bias floor set to the site's ``fixed_bias_px``), errors
  :func:`~cdpr_calib.ba_problem.pose_error` against the truth;
- pose: :meth:`cdpr_perception.pose_fusion.PoseFusion.fuse` on noisy corners of
  :func:`~cdpr_datasets.plan_pose.platform_observations`;
- tangent: :func:`cdpr_perception.cable_tangent.fit_cable_curve_sparse` on the stations of
  :func:`~cdpr_datasets.plan_pose.station_data` moved along their normals by the ridge noise.

Each ratio is ``sqrt(mean |error|^2) / predicted sigma`` (``sqrt(trace)`` of the bound), 1
for an efficient estimator and an exact bound.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from cdpr_calib.ba_problem import BAOptions, bundle_adjust, pose_error
from cdpr_core.types import FloatArray
from cdpr_datasets.make_sets import TENSION_METHOD
from cdpr_datasets.plan_calib import calibration_bound, calibration_scene, noisy_problem
from cdpr_datasets.plan_pose import (
    PlatformCorners,
    grid_poses,
    platform_observations,
    pose_bound,
    station_data,
    tangent_bound,
    tangent_cameras,
)
from cdpr_datasets.site_plan import SitePlan
from cdpr_perception.cable_tangent import (
    CableCurve,
    RidgePoints,
    TangentConfig,
    fit_cable_curve_sparse,
)
from cdpr_perception.observations import CameraCorners
from cdpr_perception.pose_fusion import PoseFusion, pose_error_base
from cdpr_servo.cable_parabolic import cable_state
from cdpr_servo.perception_cable_prior import curve_of_state
from cdpr_servo.statics import InfeasiblePoseError, tension_distribution


def _ratio(err2: Sequence[float], sigma: float) -> float:
    return float(np.sqrt(np.mean(err2)) / sigma)


class _PoseRatios:
    """Per pose: measured RMS errors of estimated poses over the predicted sigma of ``cov``
    (6, 6), rotation first [rad, m]; collected over poses, returned as the checks' dict."""

    def __init__(self) -> None:
        self.rt: list[float] = []
        self.rr: list[float] = []
        self.pt: list[float] = []
        self.pr: list[float] = []

    def add(self, T_est: Sequence[FloatArray], T: FloatArray, cov: FloatArray) -> None:
        e = [pose_error_base(Te, T) for Te in T_est]
        st, sr = float(np.sqrt(np.trace(cov[3:, 3:]))), float(np.sqrt(np.trace(cov[:3, :3])))
        self.rt.append(_ratio([float(v[3:] @ v[3:]) for v in e], st))
        self.rr.append(_ratio([float(v[:3] @ v[:3]) for v in e], sr))
        self.pt.append(st)
        self.pr.append(sr)

    def result(self, trials: int) -> dict[str, Any]:
        return {"translation_ratio": self.rt, "rotation_ratio": self.rr,
                "predicted_translation_mm": [1e3 * v for v in self.pt],
                "predicted_rotation_deg": [float(np.degrees(v)) for v in self.pr],
                "trials": trials}


def calibration_check(plan: SitePlan, trials: int, seed: int = 0) -> dict[str, Any]:
    """Per camera: measured RMS rotation / translation error of ``trials`` bundle adjustments
    over the predicted sigma; and the ratios pooled over the cameras
    (``sqrt(mean |e|^2 / sigma^2)``)."""
    scene = calibration_scene(plan)
    bound = calibration_bound(scene)
    if bound.singular:
        raise ValueError(f"calibration not determined for cameras {bound.singular}")
    rng = np.random.default_rng([seed, 11])
    opts = BAOptions(per_class_sigma=False, static_sigma_floor_px=plan.noise.fixed_bias_px,
                     shared_bias_classes=(), sigma_px_init=plan.noise.pose_px,
                     compute_covariance=False)
    e_r: dict[str, list[float]] = {c: [] for c in scene.cameras}
    e_t: dict[str, list[float]] = {c: [] for c in scene.cameras}
    for _ in range(trials):
        res = bundle_adjust(noisy_problem(scene, rng), opts)
        for c in scene.cameras:
            e = pose_error(res.T_base_cam[c], scene.T_base_cam[c])
            e_r[c].append(float(e[:3] @ e[:3]))
            e_t[c].append(float(e[3:] @ e[3:]))
    sr = {c: bound.rotation_sigma_rad(c) for c in scene.cameras}
    st = {c: bound.translation_sigma_m(c) for c in scene.cameras}
    return {
        "rotation_ratio": {c: _ratio(e_r[c], sr[c]) for c in scene.cameras},
        "translation_ratio": {c: _ratio(e_t[c], st[c]) for c in scene.cameras},
        "rotation_ratio_pooled": float(np.sqrt(np.mean(
            [v / sr[c] ** 2 for c in scene.cameras for v in e_r[c]]))),
        "translation_ratio_pooled": float(np.sqrt(np.mean(
            [v / st[c] ** 2 for c in scene.cameras for v in e_t[c]]))),
        "predicted_rotation_deg": {c: float(np.degrees(v)) for c, v in sr.items()},
        "predicted_translation_mm": {c: 1e3 * v for c, v in st.items()},
        "trials": trials,
    }


def sample_poses(plan: SitePlan, n: int, seed: int = 0) -> list[FloatArray]:
    """``n`` feasible grid poses spread over the workspace (random without replacement)."""
    poses, _ = grid_poses(plan)
    rng = np.random.default_rng([seed, 13])
    out = []
    for i in rng.permutation(len(poses)):
        try:
            tension_distribution(plan.robot, poses[i], method=TENSION_METHOD)
        except (InfeasiblePoseError, ValueError):
            continue
        out.append(poses[i])
        if len(out) == n:
            break
    return out


def pose_check(plan: SitePlan, poses: Sequence[FloatArray], trials: int, seed: int = 0
               ) -> dict[str, Any]:  # fmt: skip
    """Per pose: RMS translation / rotation error of :class:`PoseFusion` over ``trials`` noisy
    corner sets, over the predicted sigma."""
    cams = plan.rig.by_role("pose")
    target = PlatformCorners.of_plan(plan)
    s = plan.noise.pose_px
    fusion = PoseFusion(cams, sigma_px=s, estimate_sigma="never", huber_k=10.0)
    rng = np.random.default_rng([seed, 17])
    ratios = _PoseRatios()
    for T in poses:
        obs = platform_observations(cams, target, T, [plan.detect_factor(c.name) for c in cams])
        cov = pose_bound(cams, obs, T, s)
        if not np.all(np.isfinite(cov)):
            continue
        T_est = []
        for _ in range(trials):
            noisy = [CameraCorners(o.cam_index, o.board, o.corner_id,
                                   o.uv + rng.normal(0.0, s, o.uv.shape), o.p_platform)
                     for o in obs]
            T0 = T.copy()
            T0[:3, :3] = Rotation.from_rotvec(rng.normal(0, 1e-3, 3)).as_matrix() @ T[:3, :3]
            T0[:3, 3] += rng.normal(0, 2e-3, 3)
            T_est.append(fusion.fuse(noisy, T0).T_base_platform)
        ratios.add(T_est, T, cov)
    return ratios.result(trials)


def tangent_check(plan: SitePlan, poses: Sequence[FloatArray], trials: int, seed: int = 0,
                  cables: Sequence[int] | None = None, cfg: TangentConfig | None = None
                  ) -> dict[str, Any]:  # fmt: skip
    """Per (pose, cable): RMS angle error of the sparse curve fit over ``trials`` noisy
    station sets, over the predicted sigma of the fit (without the model floor, which stands
    for effects this simulation does not have)."""
    cfg = cfg or TangentConfig()
    stereo = plan.rig.by_role("stereo")
    rng = np.random.default_rng([seed, 19])
    ratios, pred = [], []
    for T in poses:
        th = tension_distribution(plan.robot, T, method=TENSION_METHOD)
        st = cable_state(plan.robot, T, th)
        curves = [curve_of_state(st, i) for i in range(plan.robot.n_cables)]
        chosen = tangent_cameras(stereo, curves, cfg)
        for i in (range(len(curves)) if cables is None else cables):
            cams = [stereo[j] for j in chosen[i]]
            fit_cov, _, _ = tangent_bound(cams, curves[i], cfg, plan.diameter_m,
                                          plan.noise.ridge_px)
            if not np.all(np.isfinite(fit_cov)):
                continue
            data = [(c, *station_data(c, curves[i], cfg, plan.diameter_m)) for c in cams]
            data = [d for d in data if len(d[3]) >= 5]
            u_true = curves[i].u_A()
            e2 = []
            for _ in range(trials):
                ridges, spans = [], []
                for _c, uv, nrm, x in data:
                    off = rng.normal(0.0, plan.noise.ridge_px, len(x))
                    ridges.append(RidgePoints(uv + off[:, None] * nrm, nrm, np.ones(len(x))))
                    spans.append(x)
                cv = curves[i]  # the fit starts from a prior off the truth, as on site
                prior = CableCurve(cv.A_base, cv.gamma + rng.normal(0, 2e-3),
                                   cv.a + rng.normal(0, 2e-3), cv.c * (1 + rng.normal(0, 0.05)))
                fit = fit_cable_curve_sparse([d[0] for d in data], ridges, spans, prior)
                if fit is None:
                    raise RuntimeError("the curve fit failed on exact stations")
                ang = np.arccos(np.clip(fit.u_A_base @ u_true, -1.0, 1.0))
                e2.append(float(ang**2))
            s = float(np.sqrt(np.trace(fit_cov)))
            ratios.append(_ratio(e2, s))
            pred.append(float(np.degrees(s)))
    return {"ratio": ratios, "predicted_fit_deg": pred, "trials": trials}


def rig_pose_check(plan: SitePlan, poses: Sequence[FloatArray], trials: int, seed: int = 0
                   ) -> dict[str, Any]:  # fmt: skip
    """Per pose: RMS pose error of :class:`PoseFusion` with exact corners seen by the true
    cameras but fused with cameras drawn from the calibration bound (one joint draw of every
    camera's extrinsics and intrinsics per trial), over the predicted sigma of
    :func:`~cdpr_datasets.plan_pose.pose_rig_covariance`."""
    import gtsam

    from cdpr_calib.projection import K_dist_to_intrinsics, intrinsics_to_K_dist
    from cdpr_datasets.plan_calib import N_CAM
    from cdpr_datasets.plan_pose import pose_rig_covariance

    cal = calibration_bound(calibration_scene(plan))
    cams = plan.rig.by_role("pose")
    target = PlatformCorners.of_plan(plan)
    s = plan.noise.pose_px
    w, V = np.linalg.eigh(cal.cov_joint)
    L = V * np.sqrt(np.maximum(w, 0.0))
    k_of = {c: k for k, c in enumerate(cal.joint_cameras)}
    rng = np.random.default_rng([seed, 23])
    draws = []
    for _ in range(trials):
        xi = L @ rng.normal(size=len(w))
        moved = []
        for c in cams:
            x = xi[N_CAM * k_of[c.name]: N_CAM * (k_of[c.name] + 1)]
            T = np.asarray(gtsam.Pose3(c.T_base_cam).retract(x[:6]).matrix(), float)
            K, dist = intrinsics_to_K_dist(K_dist_to_intrinsics(c.K, c.dist) + x[6:])
            moved.append(replace(c, K=K, dist=dist, T_base_cam=T, cov_T_base_cam=None,
                                 cov_intrinsics=None, extra=dict(c.extra)))
        draws.append(PoseFusion(moved, sigma_px=s, estimate_sigma="never", huber_k=10.0))
    ratios = _PoseRatios()
    for T in poses:
        obs = platform_observations(cams, target, T, [plan.detect_factor(c.name) for c in cams])
        cov = pose_rig_covariance(cams, obs, T, s, cal)
        if not obs or not np.all(np.isfinite(cov)):
            continue
        ratios.add([fusion.fuse(obs, T).T_base_platform for fusion in draws], T, cov)
    return ratios.result(trials)
