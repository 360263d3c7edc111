"""Rig refinement with the fixed (surveyed) boards seen in operation (projection-only)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cdpr_calib.observations import BoardDetection
from cdpr_calib.rig_io import Rig
from cdpr_calib.rig_refine import (
    RigRefineError,
    cov_base_from_right,
    cov_right_from_base,
    fixed_board_information,
    refine_rig,
)
from cdpr_calib.targets import Targets
from cdpr_datasets import refine_bench as B
from cdpr_perception import synthetic as S
from cdpr_perception.target_detection import PlatformTarget


@pytest.fixture(scope="module")
def floor_site() -> tuple[Rig, Targets, np.ndarray]:
    rig, targets, T_c = B.preset_site()
    return rig, B.with_floor_board(targets), T_c


def _frames(rig_true: Rig, targets: Targets, T_c: np.ndarray, n: int, seed: int,
            sigma_px: float, bias_px: float = 0.0):
    rng = np.random.default_rng(seed)
    cams = rig_true.by_role("pose")
    tgt = S.target_from_platform(PlatformTarget.from_targets(targets))
    poses = B.sequence_poses(n, T_c, rng)
    frames = B.project_frames(cams, tgt, poses, sigma_px, rng)
    vis = B.visible_fixed(rig_true.cameras, targets)
    fixed = B.fixed_frames(rig_true.cameras, targets, poses, sigma_px, bias_px, rng, vis,
                           B.platform_box())
    return poses, frames, fixed, [c.name for c in cams]


def _motion_about(p: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """Rigid motion (4, 4): rotation ``xi[:3]`` about the point ``p``, then ``xi[3:]``."""
    M = np.eye(4)
    M[:3, :3] = Rotation.from_rotvec(xi[:3]).as_matrix()
    M[:3, 3] = p - M[:3, :3] @ p + xi[3:]
    return M


def test_pose_cameras_of_the_preset_hardly_see_its_floor_boards() -> None:
    """By the planner's detectability proxy only cam01 detects one of the preset's four
    0.25 m floor boards; the what-if board under the workspace is detected by all four."""
    rig, targets, _ = B.preset_site()
    pose = rig.by_role("pose")
    seen = B.visible_fixed(pose, targets)
    assert {c for c, _ in seen} == {"cam01"}
    seen_whatif = B.visible_fixed(pose, B.with_floor_board(targets))
    assert {c for c, b in seen_whatif if b == "floor4"} == {c.name for c in pose}


def test_hidden_by_box() -> None:
    c = np.array([0.0, 0.0, 10.0])
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 5.0]
    lo, hi = np.array([-0.5, -0.5, 0.0]), np.array([0.5, 0.5, 1.0])
    p = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 0.0, 8.0], [0.4, 0.0, 0.0]])
    np.testing.assert_array_equal(B.hidden_by_box(c, p, T, lo, hi), [True, False, False, True])


def test_fixed_boards_correct_the_common_motion_platform_views_cannot_see(floor_site) -> None:
    """The whole rig moved rigidly about the workspace centre (0.004 deg per axis, 0.5 mm per
    axis, about 2 sigma of the common motion the prior allows): platform views leave it there
    (the gauge), the fixed boards' views bring it back."""
    rig_true, targets, T_c = floor_site
    M = _motion_about(T_c[:3, 3], np.r_[np.radians([0.004, -0.004, 0.004]),
                                        1e-3 * np.array([0.5, -0.5, 0.5])])
    cov = B.calibration_cov(0.016, 0.5)
    moved = Rig([replace(c, T_base_cam=M @ c.T_base_cam, cov_T_base_cam=cov)
                 for c in rig_true.cameras], {})
    poses, frames, fixed, names = _frames(rig_true, targets, T_c, 30, seed=7, sigma_px=0.005)
    start = {f: M @ T for f, T in enumerate(poses)}
    views = B.platform_views(names, frames)
    alone = refine_rig(moved, views, start)
    res = refine_rig(moved, views, start, fixed_views=fixed,
                     fixed_points_base=B.fixed_points_base(targets))
    # the pose at the platform (fresh frames): the common motion's error there stays with
    # platform views alone, and is removed with the fixed boards
    test_poses, test, _, _ = _frames(rig_true, targets, T_c, 8, seed=9, sigma_px=0.005)
    err = {}
    for key, rig in (("moved", moved), ("alone", alone.rig), ("fixed", res.rig)):
        est = B.estimate_poses([rig.camera(n) for n in names], test, 0.005)
        err[key] = np.mean([1e3 * np.linalg.norm(e[0][:3, 3] - T[:3, 3])
                            for e, T in zip(est, test_poses, strict=True) if e is not None])
    assert err["moved"] > 0.7
    assert err["alone"] > 0.8 * err["moved"], err
    assert err["fixed"] < err["moved"] / 4, err
    assert res.summary()["gauge_held_by_prior"] is None
    assert "observed through the fixed boards" in res.rig.metadata["refinement"]["gauge"]
    assert set(res.fixed_boards["cam00"]) == {"floor4"}
    # the stereo cameras see their pulley plates: refined too, none held
    assert res.held_by_prior == []


def test_fixed_board_information_is_the_ba_posterior_of_a_fixed_only_camera(floor_site) -> None:
    """A stereo camera refined from its pulley plate and its prior alone: the BA's marginal
    is (prior information + fixed-board information)^-1, the latter in the base convention
    of ``cov_T_base_cam``."""
    rig_true, targets, T_c = floor_site
    rng = np.random.default_rng(3)
    cov = B.calibration_cov(0.016, 0.5)
    drawn = B.draw_rig(rig_true, cov, rng)
    poses, frames, fixed, names = _frames(rig_true, targets, T_c, 10, seed=4, sigma_px=0.08,
                                          bias_px=0.04)
    init = B.estimate_poses([drawn.camera(n) for n in names], frames, 0.08)
    start = {f: e[0] for f, e in enumerate(init) if e is not None}
    res = refine_rig(drawn, B.platform_views(names, frames), start, fixed_views=fixed,
                     fixed_points_base=B.fixed_points_base(targets))
    from cdpr_calib.ba_problem import BAProblem

    problem = BAProblem(list(res.ba.T_base_cam), res.ba.intrinsics, res.ba.T_base_cam, {},
                        res.ba.groups)
    info = fixed_board_information(res.ba, problem, B.RefineOptions().ba)
    cam = "cam04"
    assert res.fixed_boards[cam] == ["pulley0"]
    T = res.rig.camera(cam).T_base_cam
    post = np.linalg.inv(np.linalg.inv(cov) + info[cam])
    got = res.rig.camera(cam).cov_T_base_cam
    np.testing.assert_allclose(cov_right_from_base(T, got), cov_right_from_base(T, post),
                               rtol=0.05, atol=1e-3 * np.max(np.abs(cov_right_from_base(T, post))))
    np.testing.assert_allclose(cov_base_from_right(T, cov_right_from_base(T, got)), got,
                               rtol=1e-9, atol=1e-20)
    # and the stereo camera's rotation comes closer to the truth
    assert B.rig_errors(res.rig, rig_true, [cam])["rot_deg_max"] < \
        B.rig_errors(drawn, rig_true, [cam])["rot_deg_max"]


def test_fixed_views_bad_input_is_a_clear_error(floor_site) -> None:
    rig_true, targets, T_c = floor_site
    cov = B.calibration_cov(0.016, 0.5)
    rig = Rig([replace(c, cov_T_base_cam=cov) for c in rig_true.cameras], {})
    poses, frames, fixed, names = _frames(rig_true, targets, T_c, 3, seed=8, sigma_px=0.08)
    views = B.platform_views(names, frames)
    start = dict(enumerate(poses))
    pts = B.fixed_points_base(targets)
    with pytest.raises(RigRefineError, match="fixed_points_base"):
        refine_rig(rig, views, start, fixed_views=fixed)
    bad = BoardDetection("cam00", 0, "plat_px", np.arange(4), np.zeros((4, 2)))
    with pytest.raises(RigRefineError, match="cam00.*plat_px.*not a fixed board"):
        refine_rig(rig, views, start, fixed_views=[bad], fixed_points_base=pts)
    bad = BoardDetection("cam00", 0, "floor4", np.array([0, 999]), np.zeros((2, 2)))
    with pytest.raises(RigRefineError, match="corner id out of range.*floor4"):
        refine_rig(rig, views, start, fixed_views=[bad], fixed_points_base=pts)
    bad = BoardDetection("camX", 0, "floor4", np.arange(4), np.zeros((4, 2)))
    with pytest.raises(RigRefineError, match="camX"):
        refine_rig(rig, views, start, fixed_views=[bad], fixed_points_base=pts)


def test_bench_case_fixed_boards_beat_platform_views_alone(floor_site) -> None:
    """Cheap form of ``cdpr bench refine``'s what-if case (30 frames, one draw): with the
    floor board the pose translation comes within 1.5x of the true rig's, without it not."""
    rig, targets, T_c = floor_site
    r = B.refine_case(rig, targets, T_c, sigma_rot_deg=0.016, sigma_mm=0.5, n_frames=30,
                      n_test=15, seed=0)
    assert r["ratios_fixed"]["pose_trans_refined_over_true"] < 1.5
    assert r["ratios"]["pose_trans_refined_over_true"] > 1.5
    assert r["ratios_fixed"]["rig_trans_drawn_over_refined"] > \
        r["ratios"]["rig_trans_drawn_over_refined"]
    assert 0.2 < r["pose_refined_fixed"]["nees_mean"] < 3.0
