"""Rig refinement from platform views (projection-only frames with known truth)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cdpr_calib.ba_problem import BAProblem, BundleAdjustmentError, ObservationGroup, check_problem
from cdpr_calib.rig_io import Rig
from cdpr_calib.rig_refine import (
    RigRefineError,
    common_motion_cov_at,
    common_motion_sigma,
    cov_base_from_right,
    cov_right_from_base,
    refine_rig,
)
from cdpr_calib.targets import Targets
from cdpr_datasets import refine_bench as B
from cdpr_perception import synthetic as S
from cdpr_perception.target_detection import PlatformTarget


@pytest.fixture(scope="module")
def preset() -> tuple[Rig, Targets, np.ndarray]:
    return B.preset_site()


def _frames(rig_true: Rig, targets: Targets, T_c: np.ndarray, n: int, seed: int,
            sigma_px: float = 0.08):
    rng = np.random.default_rng(seed)
    cams = rig_true.by_role("pose")
    tgt = S.target_from_platform(PlatformTarget.from_targets(targets))
    poses = B.sequence_poses(n, T_c, rng)
    return poses, B.project_frames(cams, tgt, poses, sigma_px, rng), [c.name for c in cams]


def test_cov_conversions_round_trip() -> None:
    rng = np.random.default_rng(0)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
    A = rng.normal(size=(6, 6))
    C = A @ A.T
    np.testing.assert_allclose(cov_base_from_right(T, cov_right_from_base(T, C)), C,
                               atol=1e-12)


def test_common_motion_cov_at_matches_moving_the_rig() -> None:
    """A rigid motion about the origin seen at a point p: finite check of v_p = v - [p]x w."""
    rng = np.random.default_rng(1)
    w, v = 1e-6 * rng.normal(size=3), 1e-6 * rng.normal(size=3)
    p = np.array([3.0, -2.0, 1.0])
    R = Rotation.from_rotvec(w).as_matrix()
    moved = R @ p + v
    cov = common_motion_cov_at(np.outer(np.r_[w, v], np.r_[w, v]), p)
    y = np.r_[w, moved - p]
    np.testing.assert_allclose(cov, np.outer(y, y), rtol=1e-4, atol=1e-21)


def test_refinement_fixes_pointing_keeps_the_gauge_and_is_honest(preset) -> None:
    rig_true, targets, T_c = preset
    rng = np.random.default_rng(5)
    cov = B.calibration_cov(0.016, 0.5)
    drawn = B.draw_rig(rig_true, cov, rng)
    poses, frames, names = _frames(rig_true, targets, T_c, 60, seed=6)
    init = B.estimate_poses([drawn.camera(n) for n in names], frames, 0.08)
    start = {f: e[0] for f, e in enumerate(init) if e is not None}
    res = refine_rig(drawn, B.platform_views(names, frames), start)
    before = B.rig_errors(drawn, rig_true, names)
    after = B.rig_errors(res.rig, rig_true, names)
    assert after["rot_deg_median"] < before["rot_deg_median"] / 3
    assert 0.2 < after["nees_mean"] < 3.0
    # stereo cameras see no platform: unchanged, listed as held by the prior
    assert set(res.held_by_prior) == {c.name for c in rig_true.by_role("stereo")}
    for n in res.held_by_prior:
        np.testing.assert_array_equal(res.rig.camera(n).T_base_cam, drawn.camera(n).T_base_cam)
    assert res.summary()["gauge_held_by_prior"]["trans_mm"] > 0
    assert "base frame held by the prior" in res.rig.metadata["refinement"]["gauge"]
    # refined platform poses are close to the truth (same frames)
    err = [np.linalg.norm(res.platform_poses[f][:3, 3] - poses[f][:3, 3]) for f in start]
    assert np.median(err) < 2e-3


def test_a_common_rigid_motion_of_the_rig_is_not_observable_and_stays(preset) -> None:
    """Move the whole true rig by one rigid motion: platform views cannot see it, so the
    refinement leaves every camera where the prior put it."""
    rig_true, targets, T_c = preset
    xi = np.r_[np.radians([0.02, -0.01, 0.015]), 1e-3 * np.array([0.8, -0.5, 0.3])]
    M = np.eye(4)
    M[:3, :3] = Rotation.from_rotvec(xi[:3]).as_matrix()
    M[:3, 3] = xi[3:]
    cov = B.calibration_cov(0.016, 0.5)
    moved = Rig([replace(c, T_base_cam=M @ c.T_base_cam, cov_T_base_cam=cov)
                 for c in rig_true.cameras], {})
    poses, frames, names = _frames(rig_true, targets, T_c, 30, seed=7, sigma_px=0.005)
    start = {f: M @ T for f, T in enumerate(poses)}
    res = refine_rig(moved, B.platform_views(names, frames), start)
    for n in names:
        d = B.rig_errors(res.rig, moved, [n])
        assert d["rot_deg_max"] < 5e-4 and d["trans_mm_max"] < 0.05, (n, d)


def test_rig_without_covariance_is_a_clear_error(preset) -> None:
    rig_true, targets, T_c = preset
    _, frames, names = _frames(rig_true, targets, T_c, 3, seed=8)
    with pytest.raises(RigRefineError, match="cam00.*cov_T_base_cam"):
        refine_rig(rig_true, B.platform_views(names, frames), {f: T_c for f in range(3)})
    cov = B.calibration_cov(0.01, 0.3)
    rig = Rig([replace(c, cov_T_base_cam=cov) for c in rig_true.cameras], {})
    with pytest.raises(RigRefineError, match="no initial platform pose"):
        refine_rig(rig, B.platform_views(names, frames), {0: T_c})
    with pytest.raises(RigRefineError, match="no platform view"):
        refine_rig(rig, [], {})


def test_ba_without_fixed_board_needs_priors_on_every_camera() -> None:
    g = ObservationGroup("c0", ("platform", "0"), 0, "p", np.zeros(4, np.int64),
                         np.zeros((4, 3)), np.zeros((4, 2)))
    pb = BAProblem(["c0"], {"c0": np.ones(9)}, {"c0": np.eye(4)}, {("platform", "0"): np.eye(4)},
                   [g])
    with pytest.raises(BundleAdjustmentError, match="gauge"):
        check_problem(pb)
    pb.extrinsics_prior_cov = {"c0": np.eye(6)}
    check_problem(pb)


def test_common_motion_sigma_shrinks_with_more_cameras(preset) -> None:
    rig_true = preset[0]
    cov = B.calibration_cov(0.016, 0.5)
    cams = [replace(c, cov_T_base_cam=cov) for c in rig_true.cameras]
    _, s4 = common_motion_sigma(cams[:4], np.zeros(3))
    _, s12 = common_motion_sigma(cams, np.zeros(3))
    assert s12["trans_mm"] < s4["trans_mm"] < 0.5


def test_well_calibrated_rig_moves_within_its_sigma_and_the_pose_is_not_worse(preset) -> None:
    """A rig as good as the 300-frame calibration (0.0015 deg / 0.15 mm per axis): the
    refinement moves each camera by at most 3 of its own sigma (per base axis), and the pose
    rotation error on other frames does not grow."""
    rig_true, targets, T_c = preset
    out = B.refine_case(rig_true, targets, T_c, sigma_rot_deg=0.0015, sigma_mm=0.15,
                        n_frames=80, n_test=30, seed=3)
    sig = np.sqrt(np.diag(B.calibration_cov(0.0015, 0.15)))
    refined = out["refinement"]
    assert refined["refined_cameras"] == ["cam00", "cam01", "cam02", "cam03"]
    for name, c in refined["cameras"].items():
        assert c["change_deg"] <= 3 * np.sqrt(3) * np.degrees(sig[0]), (name, c)
        assert c["change_mm"] <= 3 * np.sqrt(3) * 1e3 * sig[3], (name, c)
    assert out["pose_refined"]["rot_deg_mean"] <= 1.05 * out["pose_drawn"]["rot_deg_mean"]
    assert 0.3 < out["pose_refined"]["nees_mean"] < 3.0


def test_intrinsics_refined_with_their_prior_when_asked(preset) -> None:
    """--refine-intrinsics: the pose cameras' intrinsics become variables with the diagonal of
    cov_intrinsics as prior; a camera without cov_intrinsics keeps its own."""
    from cdpr_calib.rig_refine import RefineOptions

    rig_true, targets, T_c = preset
    cov = B.calibration_cov(0.016, 0.5)
    ci = np.diag(np.r_[2.0, 2.0, 1.0, 1.0, 1e-4, 1e-4, 1e-5, 1e-5, 1e-5] ** 2)
    cams = []
    for c in B.draw_rig(rig_true, cov, np.random.default_rng(9)).cameras:
        K = c.K.copy()
        K[0, 0] += 1.5  # focal 1.5 px off (under 1 sigma)
        cams.append(replace(c, K=K, cov_intrinsics=None if c.name == "cam03" else ci))
    rig = Rig(cams, {})
    poses, frames, names = _frames(rig_true, targets, T_c, 40, seed=10)
    res = refine_rig(rig, B.platform_views(names, frames), dict(enumerate(poses)),
                     RefineOptions(refine_intrinsics=True))
    assert res.rig.metadata["refinement"]["refined_intrinsics"] == ["cam00", "cam01", "cam02"]
    np.testing.assert_array_equal(res.rig.camera("cam03").K, rig.camera("cam03").K)
    for n in ("cam00", "cam01", "cam02"):
        new, old = res.rig.camera(n), rig.camera(n)
        assert not np.array_equal(new.K, old.K)
        assert abs(new.K[0, 0] - old.K[0, 0]) < 3 * 2.0
        assert new.cov_intrinsics is not None and new.cov_intrinsics[0, 0] < ci[0, 0]
