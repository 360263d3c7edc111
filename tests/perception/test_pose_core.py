"""Pose estimation core on synthetic corners with known ground truth."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cdpr_perception import pose_fusion as F
from cdpr_perception import pose_init as P
from cdpr_perception import synthetic as S
from cdpr_perception.cameras import project_base
from cdpr_perception.observations import CameraCorners

SIGMA = 0.05


@pytest.fixture(scope="module")
def scene():
    cams = S.pose_cameras(dist=(-0.08, 0.03, 0.0005, -0.0005, 0.01))
    return cams, S.platform_target()


def test_generalized_pnp_and_fusion_recover_truth(scene):
    cams, tgt = scene
    rng = np.random.default_rng(10)
    T = S.random_platform_pose(rng)
    obs = S.observe(cams, tgt, T, SIGMA, rng)
    assert len(obs) == 4
    g = P.GeneralizedPnP(cams).estimate(obs)
    assert g is not None and g.inlier_mask.all()
    fu = F.PoseFusion(cams, sigma_px=SIGMA)
    res = fu.fuse(obs, g.T_base_platform)
    e = F.pose_error_base(res.T_base_platform, T)
    sd = np.sqrt(np.diag(res.cov_pose))
    assert np.all(np.abs(e) < 5 * sd)
    assert np.linalg.norm(e[3:]) < 2e-4 and np.linalg.norm(e[:3]) < np.deg2rad(0.005)


def test_outlier_corners_rejected(scene):
    cams, tgt = scene
    rng = np.random.default_rng(11)
    T = S.random_platform_pose(rng)
    obs = S.observe(cams, tgt, T, SIGMA, rng)
    clean = [CameraCorners(o.cam_index, o.board, o.corner_id, o.uv.copy(), o.p_platform)
             for o in obs]
    for o in obs:  # 10 % gross outliers
        bad = rng.random(o.n) < 0.1
        o.uv[bad] += rng.normal(0, 30, (int(bad.sum()), 2))
    g = P.GeneralizedPnP(cams).estimate(obs)
    assert g is not None
    assert not g.inlier_mask.all()
    fu = F.PoseFusion(cams, sigma_px=SIGMA)
    inl = P.split_mask(obs, g.inlier_mask)
    res = fu.fuse(inl, g.T_base_platform)
    ref = fu.fuse(clean, T)
    e = F.pose_error_base(res.T_base_platform, T)
    e_ref = F.pose_error_base(ref.T_base_platform, T)
    assert np.linalg.norm(e[3:]) < 3 * np.linalg.norm(e_ref[3:]) + 1e-4


def _monte_carlo(cams, tgt, n, seed, hidden=None):
    rng = np.random.default_rng(seed)
    fu = F.PoseFusion(cams, sigma_px=SIGMA)
    gp = P.GeneralizedPnP(cams)
    T = S.random_platform_pose(rng)
    nees, err, crb = [], [], None
    for _ in range(n):
        obs = S.observe(cams, tgt, T, SIGMA, rng, hidden=hidden)
        g = gp.estimate(obs)
        res = fu.fuse(obs, g.T_base_platform)
        e = F.pose_error_base(res.T_base_platform, T)
        nees.append(e @ np.linalg.solve(res.cov_pose, e) / 6.0)
        err.append(e)
        if crb is None:
            crb = fu.crb(obs, T)
    return np.array(nees), np.array(err), crb


def test_nees_and_crb_efficiency(scene):
    cams, tgt = scene
    nees, err, crb = _monte_carlo(cams, tgt, 60, 12)
    assert 0.5 <= nees.mean() <= 2.0
    rms_t = np.sqrt(np.mean(np.sum(err[:, 3:] ** 2, axis=1)))
    rms_r = np.sqrt(np.mean(np.sum(err[:, :3] ** 2, axis=1)))
    assert rms_t <= 1.2 * np.sqrt(np.trace(crb[3:, 3:]))
    assert rms_r <= 1.2 * np.sqrt(np.trace(crb[:3, :3]))
    # and the bound is not vacuous: error is not far below it either
    assert rms_t >= 0.7 * np.sqrt(np.trace(crb[3:, 3:]))


def test_covariance_grows_when_cameras_hidden(scene):
    cams, tgt = scene
    rng = np.random.default_rng(13)
    T = S.random_platform_pose(rng)
    fu = F.PoseFusion(cams, sigma_px=SIGMA)
    traces = []
    for hidden in [set(), {0}, {0, 1}, {0, 1, 2}]:
        obs = S.observe(cams, tgt, T, SIGMA, np.random.default_rng(1), hidden=hidden)
        g = P.GeneralizedPnP(cams).estimate(obs)
        assert g is not None, hidden
        res = fu.fuse(obs, g.T_base_platform)
        e = F.pose_error_base(res.T_base_platform, T)
        assert np.all(np.abs(e) < 5 * np.sqrt(np.diag(res.cov_pose)))
        traces.append(np.trace(res.cov_pose[3:, 3:]))
    assert all(b > a for a, b in zip(traces, traces[1:], strict=False))


def test_covariance_conversion_matches_finite_differences():
    rng = np.random.default_rng(5)
    T = S.random_platform_pose(rng)
    import gtsam

    Y = gtsam.Pose3(np.linalg.inv(T))
    h = 1e-6
    J = np.zeros((6, 6))
    for k in range(6):
        d = np.zeros(6)
        d[k] = h
        Tp = np.linalg.inv(Y.retract(d).matrix())
        Tm = np.linalg.inv(Y.retract(-d).matrix())
        J[:, k] = (F.pose_error_base(T, Tp) - F.pose_error_base(T, Tm)) / (2 * h)
    A = rng.normal(size=(6, 6))
    cov = A @ A.T
    np.testing.assert_allclose(J @ cov @ J.T, F.cov_base_from_gtsam_inverse(T, cov),
                               rtol=1e-5, atol=1e-9)
    # right-perturbation conversion of T itself
    X = gtsam.Pose3(T)
    for k in range(6):
        d = np.zeros(6)
        d[k] = h
        J[:, k] = (F.pose_error_base(T, X.retract(d).matrix())
                   - F.pose_error_base(T, X.retract(-d).matrix())) / (2 * h)
    np.testing.assert_allclose(J @ cov @ J.T, F.cov_base_from_gtsam_right(T, cov),
                               rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(
        F.cov_gtsam_right_from_base(T, F.cov_base_from_gtsam_right(T, cov)), cov, atol=1e-9)


def test_ippe_flip_resolved_by_other_cameras():
    """A small board seen frontally by one camera: IPPE's second solution sometimes explains
    that camera's corners better than the true one; the other cameras must pick the truth."""
    cams = S.pose_cameras()
    T_true = np.eye(4)
    T_true[:3, 3] = [0, 0, 1.0]
    # small board facing camera 0 (4x4 corners, 10 cm pitch) + the normal target for the others
    R_face = cams[0].T_base_cam[:3, :3] @ Rotation.from_euler("x", 180, degrees=True).as_matrix()
    g = (np.arange(4) - 1.5) * 0.1
    gx, gy = np.meshgrid(g, g)
    small = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(16)]) @ R_face.T + [0, 0, 1.2]
    tgt = S.platform_target()
    flips = 0
    for seed in range(200):
        rng = np.random.default_rng(seed)
        uv, _ = project_base(cams[0], small + T_true[:3, 3])
        o0 = CameraCorners(0, np.zeros(16), np.arange(16) + 1000, uv + rng.normal(0, 0.3, uv.shape),
                           small)
        cands = P.ippe_candidates(cams[0], o0)
        assert len(cands) == 2
        errs = [np.linalg.norm(F.pose_error_base(c.T_base_platform, T_true)[:3]) for c in cands]
        own_best = min(range(2), key=lambda k: cands[k].rms_px)
        right = int(np.argmin(errs))
        if own_best == right or errs[own_best] < 2 * errs[right]:
            continue
        flips += 1
        others = S.observe(cams, tgt, T_true, SIGMA, rng, hidden={0})
        chosen = P.disambiguate(cams, others + [o0], cands)
        assert chosen is not None
        assert chosen is cands[right]
        if flips >= 3:
            break
    assert flips >= 1, "scenario never produced an IPPE flip"


def test_site_geometry_efficiency():
    """cogiro-12 rig and platform target, 100 random poses at 0.05 px corner noise."""
    from cdpr_datasets.site_presets import load_site_preset
    from cdpr_perception.bench import pose_monte_carlo
    from cdpr_servo.robot import load_robot

    rig, targets, _ = load_site_preset()
    r = pose_monte_carlo(rig.cameras, targets, load_robot("cogiro").home_T_base_platform, n=100)
    assert 0.5 <= r["pose_nees_mean"] <= 2.0
    assert r["pose_crb_ratio_trans"] <= 1.2 and r["pose_crb_ratio_rot"] <= 1.2
    assert r["pose_trans_err_mm_rms"] * 5 < r["single_cam_pose_trans_err_mm_mean"]


def test_rig_uncertainty_in_covariance(scene):
    """Cameras known only to their calibration covariance: the pose covariance must include it
    (NEES ~1 with the rig term, >> 1 without)."""
    import copy

    cams, tgt = scene
    rng = np.random.default_rng(21)
    C = np.diag([np.deg2rad(0.01)] * 3 + [1e-3] * 3) ** 2
    T = S.random_platform_pose(rng)
    nees_with, nees_without = [], []
    for _ in range(40):
        obs = S.observe(cams, tgt, T, SIGMA, rng)
        est_cams = []
        for c in cams:
            xi = rng.multivariate_normal(np.zeros(6), C)
            c2 = copy.deepcopy(c)
            c2.T_base_cam = c.T_base_cam.copy()
            c2.T_base_cam[:3, :3] = Rotation.from_rotvec(xi[:3]).as_matrix() @ c.T_base_cam[:3, :3]
            c2.T_base_cam[:3, 3] += xi[3:]
            c2.cov_T_base_cam = C
            est_cams.append(c2)
        for flag, out in ((True, nees_with), (False, nees_without)):
            fu = F.PoseFusion(est_cams, sigma_px=SIGMA, rig_uncertainty=flag)
            res = fu.fuse(obs, T)
            e = F.pose_error_base(res.T_base_platform, T)
            out.append(e @ np.linalg.solve(res.cov_pose, e) / 6)
    assert 0.5 <= np.mean(nees_with) <= 2.0
    assert np.mean(nees_without) > 3.0


@pytest.mark.parametrize("true_sigma", [0.02, 0.1])
def test_a_posteriori_sigma_is_consistent_when_the_prior_is_wrong(scene, true_sigma):
    """Corners noisier or cleaner than the 0.05 px prior: ``'always'`` estimates the pixel
    sigma from the residuals (dof-corrected) and the covariance stays consistent; ``'never'``
    keeps the wrong prior and is off by (true / prior)^2 in NEES."""
    cams, tgt = scene
    rng = np.random.default_rng(21)
    gp = P.GeneralizedPnP(cams)
    fu = {m: F.PoseFusion(cams, sigma_px=SIGMA, estimate_sigma=m, sigma_floor_px=0.01)
          for m in ("always", "never")}
    T = S.random_platform_pose(rng)
    nees: dict[str, list[float]] = {m: [] for m in fu}
    sig = []
    for _ in range(60):
        obs = S.observe(cams, tgt, T, true_sigma, rng)
        g = gp.estimate(obs)
        for m, f in fu.items():
            res = f.fuse(obs, g.T_base_platform)
            e = F.pose_error_base(res.T_base_platform, T)
            nees[m].append(e @ np.linalg.solve(res.cov_pose, e) / 6.0)
            if m == "always":
                sig.append(res.sigma_px)
    assert abs(np.mean(sig) / true_sigma - 1.0) < 0.1
    assert 0.6 <= np.mean(nees["always"]) <= 1.5
    ratio = (true_sigma / SIGMA) ** 2
    assert 0.6 * ratio <= np.mean(nees["never"]) <= 1.5 * ratio


def test_a_posteriori_sigma_needs_enough_residuals(scene):
    """With fewer than ``min_residuals_always`` residual components the prior is the floor
    (a median of few residuals scatters too much to lower it)."""
    cams, tgt = scene
    rng = np.random.default_rng(22)
    T = S.random_platform_pose(rng)
    obs = S.observe(cams, tgt, T, 0.01, rng)
    few = [obs[0].subset(np.arange(obs[0].n) < 6)]
    f = F.PoseFusion(cams, sigma_px=SIGMA, estimate_sigma="always", sigma_floor_px=0.0)
    g = P.GeneralizedPnP(cams).estimate(obs)
    assert f.fuse(few, g.T_base_platform).sigma_px == pytest.approx(SIGMA)
    assert f.fuse(obs, g.T_base_platform).sigma_px < 0.5 * SIGMA
