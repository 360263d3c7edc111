"""Cable tangent: ridge detection, sagging-curve stereo fit, orientation, baseline, faults."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_perception import cable_tangent as C
from cdpr_perception import synthetic as S
from cdpr_perception.cameras import project_base
from cdpr_perception.measurement import tangent_basis
from cdpr_servo.cable_parabolic import cable_profile_base, cable_state
from cdpr_servo.robot import load_robot
from cdpr_servo.statics import tension_distribution

A = np.array([-7.3, -5.3, 5.4])
B = np.array([0.3, 0.2, 1.5])


def _truth(c: float = 7.5e-4) -> C.CableCurve:
    d = B - A
    bx = float(np.hypot(d[0], d[1]))
    return C.CableCurve(A, float(np.arctan2(d[1], d[0])), float((d[2] - c * bx**2) / bx), c)


def _angle_deg(u, v):
    return float(np.degrees(np.arccos(np.clip(np.dot(u, v), -1, 1))))


@pytest.fixture(scope="module")
def cams():
    return S.stereo_pair_looking_at(A, B - A, resolution=(960, 720), focal_px=1050.0)


def test_orientation_matches_parabolic_model():
    robot = load_robot("cogiro")
    T = robot.home_T_base_platform
    st = cable_state(robot, T, tension_distribution(robot, T))
    for i in range(robot.n_cables):
        cur = C.CableCurve.from_state(st, i)
        np.testing.assert_allclose(cur.u_A(), st.u_A_base[i], atol=1e-12)
        # the curve passes through B and matches the model's profile
        s = np.linspace(0, 1, 7)
        np.testing.assert_allclose(cur.points(s * st.B_cable[i, 0]),
                                   cable_profile_base(st, i, s), atol=1e-9)


def _sample_ridges(cams, curve, sigma, rng):
    out = []
    xs = np.linspace(0.05, 2.05, 400)
    for cam in cams:
        uv, _ = project_base(cam, curve.points(xs))
        tang = np.gradient(uv, axis=0)
        nrm = np.column_stack([-tang[:, 1], tang[:, 0]])
        nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
        out.append(C.RidgePoints(uv + nrm * rng.normal(0, sigma, (len(uv), 1)), nrm,
                                 np.ones(len(uv))))
    return out


def test_curve_fit_recovers_tangent_with_calibrated_covariance(cams):
    truth = _truth()
    prior = C.CableCurve(A, truth.gamma + 2e-3, truth.a - 2e-3, truth.c * 0.5)
    rng = np.random.default_rng(0)
    z2, errs = [], []
    for _ in range(30):
        ridges = _sample_ridges(cams, truth, 0.1, rng)
        fit = C.fit_cable_curve(cams, ridges, prior, (0.05, 2.05), corr_px=1.0)
        assert fit is not None and fit.n_cameras == 2
        E = tangent_basis(fit.u_A_base)
        e = E @ (truth.u_A() - fit.u_A_base)
        z2.append(e @ np.linalg.solve(fit.cov_tangent, e) / 2)
        errs.append(_angle_deg(fit.u_A_base, truth.u_A()))
    assert np.mean(errs) < 0.01
    assert 0.5 < np.mean(z2) < 2.0


def test_ridge_detector_is_subpixel(cams):
    truth = _truth()
    img = S.render_cable(cams[0], truth.points(np.linspace(0, 3, 3000)), 3.0, noise_grey=0.0)
    roi = C.roi_polyline(cams[0], truth, 0.1, 2.0)
    rp = C.detect_ridge(img, roi, 5.0, 1.2)
    assert rp.n > 200
    xs = np.linspace(0.0, 3.0, 30000)
    uv, _ = project_base(cams[0], truth.points(xs))
    from scipy.spatial import cKDTree

    d, _ = cKDTree(uv).query(rp.uv)
    assert np.median(d) < 0.05


def test_rendered_pair_beats_straight_line_baseline(cams):
    truth = _truth()
    rng = np.random.default_rng(1)
    pts = truth.points(np.linspace(0, 3, 3000))
    imgs = [S.render_cable(c, pts, 3.0, rng=rng) for c in cams]
    prior = C.CableCurve(A, truth.gamma - 1e-3, truth.a + 1e-3, truth.c * 1.3)
    res = C.measure_cable(cams, imgs, prior)
    assert res.observation.u_A_base is not None, res.observation.reason
    err = _angle_deg(res.observation.u_A_base, truth.u_A())
    base = _angle_deg(res.baseline_u_A_base, truth.u_A())
    assert err < 0.005
    assert base > 2 * err
    assert res.observation.cov_tangent.shape == (2, 2)


def test_cable_hidden_or_outside_roi_gives_reason(cams):
    truth = _truth()
    blank = [np.full((720, 960), 200, np.uint8)] * 2
    res = C.measure_cable(cams, blank, truth)
    assert res.observation.u_A_base is None
    assert "ridge points" in res.observation.reason and "st0" in res.observation.reason
    # a prior that projects outside the images
    far = C.CableCurve(A + [0, 0, 50.0], truth.gamma, truth.a, truth.c)
    res = C.measure_cable(cams, blank, far)
    assert res.observation.u_A_base is None and "outside the image" in res.observation.reason
    # one image missing: the pair is incomplete
    img = S.render_cable(cams[0], truth.points(np.linspace(0, 3, 3000)), 3.0)
    res = C.measure_cable(cams, [img, None], truth)
    assert res.observation.u_A_base is None and "st1: no image" in res.observation.reason


def test_curve_jacobian_matches_central_differences(cams):
    truth = _truth()
    rng = np.random.default_rng(4)
    ridges = _sample_ridges(cams, truth, 0.2, rng)
    data = [(c, r.uv[::10], r.normal[::10], np.linspace(0.05, 2.05, 400)[::10])
            for c, r in zip(cams, ridges, strict=True)]
    p = np.array([truth.gamma + 1e-3, truth.a - 2e-3, truth.c * 1.2])
    J = C.curve_jacobian(p, data, A)
    Jn = np.zeros_like(J)
    for k, h in enumerate([1e-6, 1e-6, 1e-7]):
        d = np.zeros(3)
        d[k] = h
        Jn[:, k] = (C.curve_residuals(p + d, data, A) - C.curve_residuals(p - d, data, A)) / (2 * h)
    np.testing.assert_allclose(J, Jn, rtol=1e-5, atol=1e-4 * np.abs(Jn).max())
    # two-parameter form (curvature held)
    J2 = C.curve_jacobian(p[:2], data, A, c_fixed=p[2])
    np.testing.assert_allclose(J2, J[:, :2])
