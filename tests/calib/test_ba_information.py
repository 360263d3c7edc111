"""Views that carry no information, weakly tied cameras and the dense covariance fallback
(cdpr_calib.ba_information), on projection-only data with known truth.

The scene is the structure of a half-resolution CoGiRo calibration set that stopped the
calibration with "the final problem is singular ... b3": six cameras with fixed intrinsics,
the base frame held only by one softly surveyed pulley plate (1 mm per corner) that two
stereo cameras see; a pose camera (cam02) tied to the others only by four 4-corner platform
views, and seen alone on two close wand views.
"""

from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np
import pytest

from cdpr_calib.ba_information import (
    DenseMarginals,
    SingularInformation,
    uninformative_views,
    weak_ties,
)
from cdpr_calib.ba_motion import MotionModel
from cdpr_calib.ba_problem import (
    BAOptions,
    BAProblem,
    BAResult,
    BundleAdjustmentError,
    bundle_adjust,
    pose_error,
)
from cdpr_calib.camera_graph import build_groups, pnp_edges
from cdpr_calib.gauge import fit_board_pose, setup_gauge
from cdpr_calib.observations import BoardDetection, TargetLayout
from cdpr_calib.pipeline import TrustLimits, _trust_checks

from .calib_synth import project

CAMERAS = ["cam00", "cam01", "cam02", "cam03", "cam04", "cam05"]
# (camera, frame, board) of every view the rendered set's detector found
VIEWS = [
    ("cam00", 0, "wand"), ("cam00", 4, "wand"), ("cam00", 12, "wand"), ("cam01", 1, "wand"),
    ("cam01", 5, "wand"), ("cam02", 2, "wand"), ("cam02", 6, "wand"), ("cam03", 3, "wand"),
    ("cam03", 7, "wand"), ("cam04", 8, "wand"), ("cam04", 12, "wand"), ("cam05", 8, "wand"),
    ("cam05", 12, "wand"), ("cam04", 0, "pulley0"), ("cam05", 0, "pulley0"),
    ("cam00", 0, "plat_mx"), ("cam00", 13, "plat_my"), ("cam00", 14, "plat_my"),
    ("cam00", 15, "plat_mx"), ("cam01", 0, "plat_mx"), ("cam01", 13, "plat_mx"),
    ("cam01", 13, "plat_top"), ("cam01", 14, "plat_mx"), ("cam02", 0, "plat_px"),
    ("cam02", 14, "plat_py"), ("cam02", 14, "plat_top"), ("cam02", 15, "plat_top"),
    ("cam03", 0, "plat_px"), ("cam03", 14, "plat_px"), ("cam03", 15, "plat_px"),
    ("cam03", 15, "plat_top"),
]  # fmt: skip


def lone_view_problem(seed: int = 0, sigma_px: float = 0.015, survey_sigma_m: float = 1e-3,
                      views: list[tuple[str, int, str]] | None = None
                      ) -> tuple[BAProblem, dict[str, np.ndarray]]:  # fmt: skip
    """The bundle adjustment problem of the scene (module docstring) and the true
    ``T_base_cam``: the preset's view plan (16 frames, half resolution), ``views`` (default
    :data:`VIEWS`) projected with Gaussian noise ``sigma_px``, the pulley plate surveyed with
    ``survey_sigma_m`` per corner (the BA's prior), intrinsics fixed at the truth."""
    from cdpr_calib.projection import K_dist_to_intrinsics
    from cdpr_calib.targets import corner_points_board
    from cdpr_datasets.make_sets import calibration_plan
    from cdpr_datasets.site_presets import load_site_preset
    from cdpr_servo.robot import load_robot

    rig, targets, site = load_site_preset()
    rig = rig.scaled(0.5)
    plans = {p.frame_id: p for p in calibration_plan(load_robot("cogiro"), rig, targets, site,
                                                     16, 0)}  # fmt: skip
    pts = {b.name: corner_points_board(b) for b in targets.boards}
    fixed = {f.board: f.T_base_board for f in targets.fixed}
    platform = {p.board: p.T_platform_board for p in targets.platform}
    intr = {c: K_dist_to_intrinsics(rig[c].K, rig[c].dist) for c in CAMERAS}
    T_true = {c: rig[c].T_base_cam for c in CAMERAS}
    rng = np.random.default_rng(seed)
    dets = []
    for c, f, b in views or VIEWS:
        pl = plans[f]
        T_b = fixed[b] if b in fixed else pl.T_base_platform @ platform[b] if b in platform \
            else dict(pl.boards)[b]
        uv, p_cam = project(T_true[c], intr[c], pts[b] @ T_b[:3, :3].T + T_b[:3, 3])
        w, h = rig[c].resolution
        ok = (p_cam[:, 2] > 0.2) & (uv[:, 0] > 4) & (uv[:, 0] < w - 5) & (uv[:, 1] > 4) \
            & (uv[:, 1] < h - 5)
        ids = np.nonzero(ok)[0].astype(np.int64)
        dets.append(BoardDetection(c, f, b, ids, uv[ok] + rng.normal(0, sigma_px, (ids.size, 2))))
    seen_fixed = sorted({b for _, _, b in views or VIEWS if b in fixed})
    surveyed = {}
    for b in seen_fixed:
        p_base = pts[b] @ fixed[b][:3, :3].T + fixed[b][:3, 3]
        surveyed[b] = fit_board_pose(pts[b], p_base + rng.normal(0, survey_sigma_m, p_base.shape))
    layout = TargetLayout(pts, surveyed, platform, dict.fromkeys(surveyed, survey_sigma_m))
    groups = build_groups(dets, layout)
    gauge = setup_gauge(CAMERAS, pnp_edges(groups, intr), layout)
    used = [g for g in groups if g.body[0] == "base" or g.body in gauge.body_poses]
    problem = BAProblem(CAMERAS, intr, gauge.T_base_cam, gauge.body_poses, used,
                        fixed_intrinsics=set(CAMERAS),
                        body_prior=gauge.body_prior)  # fmt: skip
    return problem, T_true


def _errors_in_sigmas(res: BAResult, T_true: dict[str, np.ndarray]) -> dict[str, float]:
    """Per camera: the largest error of its 6 pose coordinates in units of their 1-sigma."""
    return {c: float(np.max(np.abs(pose_error(res.T_base_cam[c], T))
                            / np.sqrt(np.diag(res.cov_T_base_cam[c]))))
            for c, T in T_true.items()}  # fmt: skip


@pytest.fixture(scope="module")
def scene() -> tuple[BAProblem, dict[str, np.ndarray]]:
    return lone_view_problem()


def test_lone_views_found_only_where_they_carry_no_information(scene) -> None:
    problem, _ = scene
    lone = {(problem.groups[i].camera, problem.groups[i].frame_id)
            for i in uninformative_views(problem)}
    # the wand views seen by one camera alone; not frame 8 or 12 (two or three cameras), not
    # the platform (several cameras), not the surveyed plate (a prior)
    assert lone == {("cam00", 0), ("cam00", 4), ("cam01", 1), ("cam01", 5), ("cam02", 2),
                    ("cam02", 6), ("cam03", 3), ("cam03", 7)}  # fmt: skip
    # free intrinsics: the lone views measure them
    assert uninformative_views(replace(problem, fixed_intrinsics={"cam00"})) != []
    assert all(problem.groups[i].camera == "cam00"
               for i in uninformative_views(replace(problem, fixed_intrinsics={"cam00"})))
    # a time-offset model: a carried board's views may tie the camera's offset
    assert uninformative_views(replace(problem, motion=MotionModel({}))) == []


def test_lone_views_no_longer_make_the_problem_singular(scene) -> None:
    """Failed before: GTSAM's Cholesky gave up ('the final problem is singular ... b3')."""
    problem, T_true = scene
    res = bundle_adjust(problem, BAOptions())
    assert len(res.dropped_groups) == 8
    dropped = next(w for w in res.warnings if "left out" in w)
    assert "cam02: wand@2" in dropped and "wand@6" in dropped
    # the cameras within 4 sigma of the truth
    assert max(_errors_in_sigmas(res, T_true).values()) < 4.0
    # the lone views keep their residuals (fitted to the solved cameras): the per-camera
    # statistics are those of the joint problem
    assert len(res.groups) == len(problem.groups) and ("board", "wand", "2") in res.body_poses
    joint = bundle_adjust(problem, BAOptions(drop_uninformative_views=False,
                                             compute_covariance=False))  # fmt: skip
    for c, st in res.camera_stats().items():
        ref = joint.camera_stats()[c]
        assert st["corners"] == ref["corners"] and st["frames"] == ref["frames"], c
        assert st["rms_px"] == pytest.approx(ref["rms_px"], rel=0.05), c


def test_dense_fallback_gives_the_covariance_gtsam_could_not(scene) -> None:
    """With the lone views kept, GTSAM's Cholesky fails; the dense information matrix is
    positive definite (ill-conditioned, not singular), and its covariances equal those of the
    problem without the lone views (which carry exactly zero information on the cameras)."""
    problem, T_true = scene
    kept = bundle_adjust(problem, BAOptions(drop_uninformative_views=False))
    dropped = bundle_adjust(problem, BAOptions())
    assert any("dense information matrix" in w and "not singular" in w for w in kept.warnings)
    assert not any("dense" in w for w in dropped.warnings)
    for c in CAMERAS:
        s_kept = np.sqrt(np.diag(kept.cov_T_base_cam[c]))
        s_drop = np.sqrt(np.diag(dropped.cov_T_base_cam[c]))
        # the variance factors differ a little (the lone views' residuals and dof)
        np.testing.assert_allclose(s_kept, s_drop, rtol=0.1, err_msg=c)
        dxi = pose_error(kept.T_base_cam[c], dropped.T_base_cam[c])
        assert np.all(np.abs(dxi) < 0.2 * s_drop), c
    assert max(_errors_in_sigmas(kept, T_true).values()) < 4.0


def test_weakly_tied_cameras_are_named_with_their_views(scene) -> None:
    problem, _ = scene
    weak = weak_ties(problem.cameras, problem.groups, problem.body_prior, 24)
    # cam00 shares a 63-corner wand view with cam04/cam05; those two share the plate
    assert sorted(weak) == ["cam01", "cam02", "cam03"]
    assert {g.body[0] for g in weak["cam02"]} == {"platform"}
    res = bundle_adjust(problem, BAOptions())
    note = next(w for w in res.warnings if w.startswith("cam02 is weakly tied"))
    assert "platform@14" in note and "16 corners" in note and "1-sigma" in note
    _, problems = _trust_checks(CAMERAS, res, TrustLimits(max_trans_sigma_mm=20.0), {},
                                problem.body_prior)  # fmt: skip
    msg = next(p for p in problems if p.startswith("cam02:"))
    assert "tied to the others by 16 corners only" in msg and "platform@0" in msg


def _pose_graph(with_prior: bool) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """A small pose chain x0..x3 (between factors of mixed precision), x0 held by a prior."""
    rng = np.random.default_rng(1)
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    poses = [gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(0, 0.3, 3)), rng.normal(0, 2, 3))
             for _ in range(4)]  # fmt: skip
    for i, p in enumerate(poses):
        values.insert(gtsam.symbol("x", i), p)
    if with_prior:
        graph.add(gtsam.PriorFactorPose3(gtsam.symbol("x", 0), poses[0],
                                         gtsam.noiseModel.Isotropic.Sigma(6, 1e-3)))  # fmt: skip
    for i in range(3):
        sig = np.array([1e-3, 2e-3, 1e-3, 1e-2, 5e-2, 1e-2]) * (10.0**i)
        graph.add(gtsam.BetweenFactorPose3(gtsam.symbol("x", i), gtsam.symbol("x", i + 1),
                                           poses[i].between(poses[i + 1]),
                                           gtsam.noiseModel.Diagonal.Sigmas(sig)))  # fmt: skip
    return graph, values


def test_dense_marginals_match_gtsam() -> None:
    graph, values = _pose_graph(with_prior=True)
    ref = gtsam.Marginals(graph, values)
    dense = DenseMarginals(graph, values)
    assert np.all(dense.eigenvalues > 0)
    for i in range(4):
        k = gtsam.symbol("x", i)
        np.testing.assert_allclose(dense.marginalCovariance(k), ref.marginalCovariance(k),
                                   rtol=1e-6, atol=1e-14)  # fmt: skip
    keys = gtsam.KeyVector([gtsam.symbol("x", 1), gtsam.symbol("x", 3)])
    jm = ref.jointMarginalCovariance(keys)
    np.testing.assert_allclose(dense.jointMarginalCovariance(keys).at(keys[0], keys[1]),
                               jm.at(keys[0], keys[1]), rtol=1e-6, atol=1e-14)  # fmt: skip


def test_dense_marginals_name_the_variables_of_a_null_direction() -> None:
    graph, values = _pose_graph(with_prior=False)
    labels = {gtsam.symbol("x", i): f"pose {i}" for i in range(4)}
    with pytest.raises(SingularInformation, match="null direction.*pose"):
        DenseMarginals(graph, values, labels)


def test_board_scale_and_surveyed_point_keys_do_not_collide(scene) -> None:
    """Failed before: both used the GTSAM symbol 'q', so a problem with surveyed points and
    an estimated board scale inserted one key twice."""
    from cdpr_calib.ba_motion import BoardScaleModel, MotionVariables
    from cdpr_calib.ba_problem import _Keys

    problem, _ = scene
    p = replace(problem, board_scale=BoardScaleModel({"wand"}))
    bodies = sorted({g.body for g in p.groups if g.body[0] != "base"})
    extra = MotionVariables(p, bodies)
    keys = _Keys(p.cameras, bodies, ("m0", "m1"))
    assert extra.k_scale and not set(extra.k_scale.values()) & set(keys.point.values())
    labels = {gtsam.DefaultKeyFormatter(k) for k in extra.k_scale.values()}
    assert labels == {"s0"}


def test_a_camera_seen_only_in_lone_views_is_named(scene) -> None:
    problem, _ = scene
    # cam02 without its platform views: only its two lone wand views are left
    p = replace(problem, groups=[g for g in problem.groups
                                 if g.camera != "cam02" or g.body[0] != "platform"])
    with pytest.raises(BundleAdjustmentError, match="cam02 only sees boards.*wand@2"):
        bundle_adjust(p, BAOptions())
