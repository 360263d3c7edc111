"""Perception with cameras of every lens model, against the truth: platform pose
(single-camera PnP on undistorted corners, generalized PnP with pycolmap in the camera's own
model, the fusion) and the cable tangent of an equidistant stereo pair."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_perception import cable_tangent as C
from cdpr_perception import pose_fusion as F
from cdpr_perception import pose_init as P
from cdpr_perception import synthetic as S
from cdpr_perception.cameras import project_base
from cdpr_perception.measurement import tangent_basis

SIGMA = 0.05
LENSES = {
    "opencv": (2400.0, (-0.08, 0.03, 0.0005, -0.0005, 0.01)),
    "rational": (2400.0, (0.1, -0.02, 0.0005, -0.0005, 0.003, 0.18, -0.015, 0.002)),
    "equidistant": (1300.0, (-0.015, 0.003, -0.002, 0.0005)),
}


@pytest.mark.parametrize("model", list(LENSES))
def test_pose_from_each_lens_model(model: str) -> None:
    focal, dist = LENSES[model]
    cams = S.pose_cameras(focal_px=focal, dist=dist, model=model)
    tgt = S.platform_target()
    rng = np.random.default_rng(3)
    T = S.random_platform_pose(rng)
    obs = S.observe(cams, tgt, T, SIGMA, rng)
    assert len(obs) == 4
    single = P.single_camera_pnp(cams[obs[0].cam_index], obs[0])
    assert single is not None
    e1 = F.pose_error_base(single.T_base_platform, T)
    assert np.linalg.norm(e1[3:]) < 5e-3  # one camera alone: mm-level
    assert single.rms_px < 3 * SIGMA
    g = P.GeneralizedPnP(cams).estimate(obs)
    assert g is not None and g.inlier_mask.all()
    res = F.PoseFusion(cams, sigma_px=SIGMA).fuse(obs, g.T_base_platform)
    e = F.pose_error_base(res.T_base_platform, T)
    sd = np.sqrt(np.diag(res.cov_pose))
    assert np.all(np.abs(e) < 5 * sd), (e, sd)
    assert max(res.rms_px_per_camera.values()) < 2 * SIGMA


def test_cable_tangent_from_equidistant_stereo_pair() -> None:
    """The sagging-curve fit on ridge points of a wide-angle (equidistant) pair: tangent to
    better than 0.01 deg on average, NEES of its covariance in [0.5, 2]."""
    A, B = np.array([-7.3, -5.3, 5.4]), np.array([0.3, 0.2, 1.5])
    cams = S.stereo_pair_looking_at(A, B - A, resolution=(960, 720), focal_px=600.0,
                                    model="equidistant", dist=(-0.02, 0.004, -0.001, 0.0002))
    d = B - A
    bx = float(np.hypot(d[0], d[1]))
    c = 7.5e-4
    truth = C.CableCurve(A, float(np.arctan2(d[1], d[0])), float((d[2] - c * bx**2) / bx), c)
    prior = C.CableCurve(A, truth.gamma + 2e-3, truth.a - 2e-3, truth.c * 0.5)
    rng = np.random.default_rng(0)
    xs = np.linspace(0.05, 2.05, 400)
    z2, errs = [], []
    for _ in range(20):
        ridges = []
        for cam in cams:
            uv, _ = project_base(cam, truth.points(xs))
            tang = np.gradient(uv, axis=0)
            nrm = np.column_stack([-tang[:, 1], tang[:, 0]])
            nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
            ridges.append(C.RidgePoints(uv + nrm * rng.normal(0, 0.1, (len(uv), 1)), nrm,
                                        np.ones(len(uv))))
        fit = C.fit_cable_curve(cams, ridges, prior, (0.05, 2.05), corr_px=1.0)
        assert fit is not None and fit.n_cameras == 2
        e = tangent_basis(fit.u_A_base) @ (truth.u_A() - fit.u_A_base)
        z2.append(e @ np.linalg.solve(fit.cov_tangent, e) / 2)
        errs.append(float(np.degrees(np.arccos(np.clip(fit.u_A_base @ truth.u_A(), -1, 1)))))
    assert np.mean(errs) < 0.01, np.mean(errs)
    assert 0.5 < np.mean(z2) < 2.0, np.mean(z2)
