"""The joint extrinsics prior (one GTSAM factor over several cameras) and its use in the rig
refinement, on projection-only frames with known truth."""

from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cdpr_calib.joint_prior import (
    joint_cov_base_from_right,
    joint_cov_right_from_base,
    joint_prior_factor,
)
from cdpr_calib.rig_io import Rig, load_rig, save_rig
from cdpr_calib.rig_refine import (
    RefineOptions,
    common_motion_basis,
    common_motion_sigma,
    refine_rig,
)
from cdpr_datasets import refine_bench as B
from cdpr_perception import synthetic as S
from cdpr_perception.target_detection import PlatformTarget


def _random_pose(rng: np.random.Generator) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
    T[:3, 3] = rng.normal(size=3) * 3
    return T


def test_joint_factor_jacobian_matches_finite_differences() -> None:
    rng = np.random.default_rng(0)
    T0 = [_random_pose(rng) for _ in range(3)]
    A = rng.normal(size=(18, 18))
    factor = joint_prior_factor([gtsam.symbol("c", i) for i in range(3)], T0,
                                A @ A.T + np.eye(18))
    values = gtsam.Values()
    for i, T in enumerate(T0):
        values.insert(gtsam.symbol("c", i), gtsam.Pose3(T).retract(0.05 * rng.normal(size=6)))
    lin = factor.linearize(values)
    Jw, bw = lin.jacobian()  # whitened: R J, -R e
    R = np.linalg.cholesky(np.linalg.inv(A @ A.T + np.eye(18))).T  # any square root works:
    e0 = factor.unwhitenedError(values)
    J = np.zeros((18, 18))
    h = 1e-6
    for i in range(3):
        k = gtsam.symbol("c", i)
        for d in range(6):
            dv = np.zeros(6)
            dv[d] = h
            vp, vm = gtsam.Values(values), gtsam.Values(values)
            vp.update(k, values.atPose3(k).retract(dv))
            vm.update(k, values.atPose3(k).retract(-dv))
            J[:, 6 * i + d] = (factor.unwhitenedError(vp) - factor.unwhitenedError(vm)) / (2 * h)
    # the whitened Jacobian's Gram matrix is J^T Sigma^-1 J whatever the square root
    np.testing.assert_allclose(Jw.T @ Jw, (R @ J).T @ (R @ J), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(Jw.T @ bw, -(R @ J).T @ (R @ e0), rtol=1e-6, atol=1e-9)
    # per block the error is PriorFactorPose3's
    for i, T in enumerate(T0):
        pf = gtsam.PriorFactorPose3(gtsam.symbol("c", i), gtsam.Pose3(T),
                                    gtsam.noiseModel.Isotropic.Sigma(6, 1.0))
        np.testing.assert_allclose(e0[6 * i: 6 * i + 6], pf.unwhitenedError(values),
                                   atol=1e-12)


def test_chart_conversion_round_trips_and_matches_per_camera() -> None:
    from cdpr_core.geometry import cov_body_from_base

    rng = np.random.default_rng(1)
    T = [_random_pose(rng) for _ in range(2)]
    A = rng.normal(size=(12, 12))
    C = A @ A.T
    Cr = joint_cov_right_from_base(T, C)
    np.testing.assert_allclose(joint_cov_base_from_right(T, Cr), C, atol=1e-12)
    np.testing.assert_allclose(Cr[6:, 6:], cov_body_from_base(T[1], C[6:, 6:]), atol=1e-12)


@pytest.fixture(scope="module")
def preset() -> tuple[Rig, object, np.ndarray]:
    return B.preset_site()


def _setup(rig_true: Rig, targets: object, T_c: np.ndarray, drawn: Rig, n: int, seed: int
           ) -> tuple[list[B.PlatformView], dict[int, np.ndarray], list[str]]:  # fmt: skip
    rng = np.random.default_rng(seed)
    cams = rig_true.by_role("pose")
    names = [c.name for c in cams]
    tgt = S.target_from_platform(PlatformTarget.from_targets(targets))  # type: ignore[arg-type]
    frames = B.project_frames(cams, tgt, B.sequence_poses(n, T_c, rng), 0.08, rng)
    init = B.estimate_poses([drawn.camera(c) for c in names], frames, 0.08)
    start = {f: e[0] for f, e in enumerate(init) if e is not None}
    views = [v for v in B.platform_views(names, frames) if v.frame_id in start]
    return views, start, names


def _with_joint(rig: Rig, cov_ext: np.ndarray, names: list[str]) -> Rig:
    """``rig`` carrying the joint extrinsics covariance ``cov_ext`` of ``names`` (no
    intrinsics uncertainty) and its blocks as ``cov_T_base_cam``."""
    jc = B.extrinsics_only_covariance(rig, names, cov_ext)
    cams = [replace(c, cov_T_base_cam=jc.block(c.name)[:6, :6], cov_intrinsics=None)
            if c.name in names else c for c in rig.cameras]
    return Rig(cams, dict(rig.metadata), jc)


def test_block_diagonal_joint_prior_is_the_per_camera_priors(preset) -> None:
    rig_true, targets, T_c = preset
    drawn = B.draw_rig(rig_true, B.calibration_cov(0.016, 0.5), np.random.default_rng(2))
    names = [c.name for c in rig_true.by_role("pose")]
    cov = np.zeros((6 * len(names), 6 * len(names)))
    for i, n in enumerate(names):
        cov[6 * i: 6 * i + 6, 6 * i: 6 * i + 6] = drawn.camera(n).cov_T_base_cam
    joint = _with_joint(drawn, cov, names)
    views, start, _ = _setup(rig_true, targets, T_c, drawn, 20, seed=3)
    a = refine_rig(joint, views, start)
    b = refine_rig(joint, views, start, RefineOptions(joint_prior=False))
    assert a.joint_prior_cameras == names and b.joint_prior_cameras == []
    for n in names:
        np.testing.assert_allclose(a.rig.camera(n).T_base_cam, b.rig.camera(n).T_base_cam,
                                   atol=1e-9)
        np.testing.assert_allclose(a.rig.camera(n).cov_T_base_cam,
                                   b.rig.camera(n).cov_T_base_cam, rtol=1e-5, atol=1e-16)
    np.testing.assert_allclose(a.cov_joint_base, b.cov_joint_base, rtol=1e-5, atol=1e-16)


def test_common_motion_sigma_of_a_joint_prior_is_its_common_part(preset) -> None:
    """A prior whose error is a rigid motion of the whole rig (covariance ``G S G^T``) plus a
    small independent part: the common motion's covariance is ``S``; the per-camera
    marginals taken as independent would make it ~``S / k``."""
    rig_true, _, _ = preset
    cams = rig_true.by_role("pose")
    p = np.array([0.5, 0.0, 1.0])
    G = common_motion_basis(np.array([c.T_base_cam[:3, 3] for c in cams]), p)
    S_g = np.diag([np.radians(0.004) ** 2] * 3 + [(0.3e-3) ** 2] * 3)
    C = G @ S_g @ G.T + np.eye(6 * len(cams)) * 1e-14
    cams = [replace(c, cov_T_base_cam=C[6 * i: 6 * i + 6, 6 * i: 6 * i + 6])
            for i, c in enumerate(cams)]
    cov_j, _ = common_motion_sigma(cams, p, joint_cov_base=C)
    d = np.sqrt(np.diag(S_g))
    np.testing.assert_allclose(cov_j / np.outer(d, d), np.eye(6), atol=2e-3)
    cov_i, _ = common_motion_sigma(cams, p)
    assert np.trace(cov_i) < 0.5 * np.trace(S_g)


def test_refinement_with_the_joint_prior_is_honest_and_carries_its_posterior(preset, tmp_path
                                                                            ) -> None:
    """Rigs drawn jointly from a correlated covariance (a common motion and independent
    parts): the refined rig's joint covariance (which it carries, and which survives
    save/load) covers its error (joint NEES per dof near 1), and its common motion stays
    where the prior put it."""
    rig_true, targets, T_c = preset
    names = [c.name for c in rig_true.by_role("pose")]
    cams = [rig_true.camera(n) for n in names]
    G = common_motion_basis(np.array([c.T_base_cam[:3, 3] for c in cams]), T_c[:3, 3])
    S_g = np.diag([np.radians(0.01) ** 2] * 3 + [(0.4e-3) ** 2] * 3)
    C = G @ S_g @ G.T + np.kron(np.eye(len(names)), B.calibration_cov(0.008, 0.2))
    base = _with_joint(rig_true, C, names)
    assert base.joint_covariance is not None
    nees = []
    for seed in range(3):
        drawn = B.draw_rig_joint(rig_true, base.joint_covariance, np.random.default_rng(seed))
        views, start, _ = _setup(rig_true, targets, T_c, drawn, 30, seed=10 + seed)
        res = refine_rig(drawn, views, start)
        assert res.rig.joint_covariance is not None
        e = np.concatenate([B.pose_error_base(res.rig.camera(n).T_base_cam,
                                              rig_true.camera(n).T_base_cam) for n in names])
        Cp = res.rig.joint_covariance.extrinsics(names)
        nees.append(float(e @ np.linalg.solve(Cp, e)) / len(e))
        # the data cannot see the common motion: its GLS estimate stays near the drawn one's
        W = np.linalg.inv(C)
        e0 = np.concatenate([B.pose_error_base(drawn.camera(n).T_base_cam,
                                               rig_true.camera(n).T_base_cam) for n in names])
        g0, g1 = (np.linalg.solve(G.T @ W @ G, G.T @ W @ x) for x in (e0, e))
        assert np.linalg.norm(g1[3:] - g0[3:]) < 0.3 * max(np.linalg.norm(g0[3:]), 1e-4)
    assert 0.4 < np.mean(nees) < 2.0, nees
    save_rig(res.rig, tmp_path / "rig.yaml")
    back = load_rig(tmp_path / "rig.yaml")
    assert back.joint_covariance is not None
    np.testing.assert_allclose(back.joint_covariance.extrinsics(names), Cp, rtol=1e-9)


def test_error_split_separates_a_rigid_motion_from_relative_errors(preset) -> None:
    """A rig moved by one rigid motion has only a common error; one camera moved alone has
    (mostly) a relative one; the parts add up to the error."""
    rig_true, _, T_c = preset
    names = [c.name for c in rig_true.by_role("pose")]
    k = len(names)
    G = common_motion_basis(np.array([rig_true.camera(n).T_base_cam[:3, 3] for n in names]),
                            T_c[:3, 3])
    C = np.kron(np.eye(k), B.calibration_cov(0.005, 0.15))
    g = np.r_[np.radians([0.003, -0.002, 0.004]), 3e-4, -2e-4, 1e-4]
    xi = G @ g
    moved = Rig([B.perturb_camera(c, xi[6 * names.index(c.name): 6 * names.index(c.name) + 6])
                 if c.name in names else c for c in rig_true.cameras])
    s = B.error_split(moved, rig_true, names, C, C, T_c[:3, 3])
    assert s["relative"]["centre_mm_median"] < 1e-3 * s["base"]["centre_mm_median"]
    np.testing.assert_allclose(s["common"]["centre_mm_median"], s["base"]["centre_mm_median"],
                               rtol=1e-3)
    one = Rig([B.perturb_camera(c, np.r_[0, 0, 0, 3e-4, 0, 0]) if c.name == names[0] else c
               for c in rig_true.cameras])
    s1 = B.error_split(one, rig_true, names, C, C, T_c[:3, 3])
    assert s1["relative"]["centre_mm_median"] > s1["common"]["centre_mm_median"]
    # predicted: the independent prior's common part is ~1/sqrt(k) of each camera's sigma
    assert s1["common"]["centre_sigma_mm_median"] < 0.7 * s1["base"]["centre_sigma_mm_median"]


def test_short_calibration_covariance_is_correlated_and_carried_by_the_draw(preset) -> None:
    rig_true, targets, _ = preset
    cov = B.short_calibration_covariance(rig_true, targets, frames=60)
    assert set(cov.cameras) == set(rig_true.names)
    drawn = B.draw_rig_joint(rig_true, cov, np.random.default_rng(0))
    assert drawn.joint_covariance is not None
    a, b = cov.cameras[0], cov.cameras[1]
    blk = cov.block(a, b)[:6, :6]
    assert np.abs(blk).max() > 0  # cross-camera correlation present
    np.testing.assert_allclose(drawn.camera(a).cov_T_base_cam, cov.block(a)[:6, :6])


def test_larger_floor_boards_keep_their_centres_and_are_detected_by_every_pose_camera(
        preset) -> None:
    from cdpr_calib.targets import corner_points_board

    rig_true, targets, _ = preset
    big = B.with_scaled_floor_boards(targets, 1.6)
    for name in B.FLOOR_BOARDS:
        a, b = targets.board(name), big.board(name)
        assert np.isclose(b.square_m, 1.6 * a.square_m) and b.first_marker_id == a.first_marker_id
        pa, pb = B.fixed_points_base(targets)[name], B.fixed_points_base(big)[name]
        np.testing.assert_allclose(pa.mean(axis=0), pb.mean(axis=0), atol=1e-9)
        assert len(pb) == len(corner_points_board(a))
    pose = {c.name for c in rig_true.by_role("pose")}
    seen = {c for c, board in B.visible_fixed(rig_true.cameras, big) if board in B.FLOOR_BOARDS}
    assert seen == pose
    # as shipped (0.25 m squares) only one pose camera detects a floor board
    seen0 = {c for c, board in B.visible_fixed(rig_true.cameras, targets)
             if board in B.FLOOR_BOARDS}
    assert len(seen0) == 1
