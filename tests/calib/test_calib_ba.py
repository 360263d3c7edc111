"""Bundle adjustment and initialisation on synthetic corners with known truth."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cdpr_calib.ba_problem import (
    BAProblem,
    BAResult,
    BundleAdjustmentError,
    bundle_adjust,
    pose_error,
    rotation_translation_error,
)
from cdpr_calib.camera_graph import (
    CameraGraphError,
    bodies_from_cameras,
    build_groups,
    initialise_extrinsics,
    pnp_edges,
)
from cdpr_calib.intrinsics_init import calibrate_intrinsics
from cdpr_calib.observations import BASE_BODY, BoardDetection

from .calib_synth import SynthScene, make_scene


def initialised_problem(s: SynthScene) -> BAProblem:
    groups = build_groups(s.detections, s.layout)
    intr = {
        c: calibrate_intrinsics(
            c, [d for d in s.detections if d.camera == c], s.layout, s.resolution
        )[0]
        for c in s.cameras
    }
    edges = pnp_edges(groups, intr)
    T_c, T_b, _ = initialise_extrinsics(s.cameras, edges)
    used = [g for g in groups if g.body == BASE_BODY or g.body in T_b]
    return BAProblem(s.cameras, intr, T_c, T_b, used)


def truth_problem(s: SynthScene) -> BAProblem:
    groups = build_groups(s.detections, s.layout)
    return BAProblem(
        s.cameras,
        {c: v.copy() for c, v in s.intrinsics.items()},
        {c: v.copy() for c, v in s.T_base_cam.items()},
        {b: v.copy() for b, v in s.body_poses.items()},
        groups,
    )


def nees(res: BAResult, s: SynthScene) -> list[float]:
    out = []
    for c in s.cameras:
        xi = pose_error(res.T_base_cam[c], s.T_base_cam[c])
        out.append(float(xi @ np.linalg.solve(res.cov_T_base_cam[c], xi)) / 6.0)
    return out


def test_recovers_truth_consistently_with_covariance() -> None:
    values = []
    for seed in range(3):
        s = make_scene(n_frames=24, sigma_px=0.15, seed=seed)
        res = bundle_adjust(initialised_problem(s))
        assert res.sigma_px == pytest.approx(0.15, rel=0.1)
        assert res.variance_factor == pytest.approx(1.0, abs=0.15)
        for c in s.cameras:
            sig = np.sqrt(np.diag(res.cov_T_base_cam[c]))
            err = np.abs(pose_error(res.T_base_cam[c], s.T_base_cam[c]))
            assert np.all(err < 5 * sig), (c, err, sig)
            f_sig = np.sqrt(res.cov_intrinsics[c][0, 0])
            assert abs(res.intrinsics[c][0] - s.intrinsics[c][0]) < 5 * f_sig
        values += nees(res, s)
    # 12 cameras x 6 dof: the mean normalised NEES is ~1 with sd ~0.2
    assert 0.5 < np.mean(values) < 1.8


def test_same_optimum_from_truth_and_from_perturbed_start() -> None:
    s = make_scene(n_frames=24, sigma_px=0.15, seed=5)
    res_truth = bundle_adjust(truth_problem(s))
    rng = np.random.default_rng(1)
    p = truth_problem(s)
    for c in s.cameras:
        dR = Rotation.from_rotvec(np.radians(5.0) * rng.normal(size=3) / np.sqrt(3)).as_matrix()
        T = p.T_base_cam[c].copy()
        T[:3, :3] = dR @ T[:3, :3]
        T[:3, 3] += 0.3 * rng.normal(size=3) / np.sqrt(3)
        p.T_base_cam[c] = T
        p.intrinsics[c][:2] *= 1.05
    # bodies re-located from the perturbed cameras, as the pipeline does with an initial guess
    p.body_poses = bodies_from_cameras(p.T_base_cam, pnp_edges(p.groups, p.intrinsics))
    res_pert = bundle_adjust(p)
    for c in s.cameras:
        d = pose_error(res_pert.T_base_cam[c], res_truth.T_base_cam[c])
        sig = np.sqrt(np.diag(res_truth.cov_T_base_cam[c]))
        assert np.all(np.abs(d) < 1e-3 * sig + 1e-9), (c, d / sig)
        assert res_pert.intrinsics[c] == pytest.approx(res_truth.intrinsics[c], rel=1e-6, abs=1e-8)


def test_outliers_are_rejected_and_do_not_bias() -> None:
    s = make_scene(n_frames=24, sigma_px=0.15, seed=7)
    clean = bundle_adjust(initialised_problem(s))
    rng = np.random.default_rng(3)
    dets = []
    n_bad = 0
    for d in s.detections:
        px = d.pixels.copy()
        if d.board == "wand" and rng.random() < 0.3:
            k = rng.choice(len(px), size=2, replace=False)
            px[k] += rng.uniform(5, 30, size=(2, 2)) * rng.choice([-1, 1], size=(2, 2))
            n_bad += 2
        dets.append(BoardDetection(d.camera, d.frame_id, d.board, d.corner_ids, px))
    s.detections = dets
    res = bundle_adjust(initialised_problem(s))
    n_rej = sum(int((~m).sum()) for m in res.inliers)
    assert n_bad <= n_rej <= n_bad + 10
    assert res.sigma_px == pytest.approx(0.15, rel=0.15)
    for c in s.cameras:
        r_err, t_err = rotation_translation_error(res.T_base_cam[c], clean.T_base_cam[c])
        sig_t = np.sqrt(np.trace(clean.cov_T_base_cam[c][3:, 3:]))
        assert t_err < 0.5 * sig_t + 1e-4


def test_disconnected_camera_graph_names_the_cut_off_cameras() -> None:
    s = make_scene(n_cams=4, n_frames=60, sigma_px=0.15, seed=2, isolate=(3,))
    with pytest.raises(CameraGraphError) as exc:
        initialised_problem(s)
    assert exc.value.cameras == ["cam03"]
    assert "cam03" in str(exc.value) and "cam02" not in str(exc.value)


def test_no_fixed_board_means_no_gauge() -> None:
    s = make_scene(n_frames=10, seed=1)
    p = truth_problem(s)
    p.groups = [g for g in p.groups if g.board != "fixed0"]
    with pytest.raises(BundleAdjustmentError, match="gauge"):
        bundle_adjust(p)


def test_noise_estimated_per_body_class() -> None:
    """Fixed-board corners 3x noisier than the carried board's: each class gets its own
    sigma within a camera, and the covariance stays honest."""
    from dataclasses import replace

    from cdpr_calib.ba_problem import BAOptions

    s = make_scene(n_frames=24, sigma_px=0.1, seed=3)
    rng = np.random.default_rng(4)
    s.detections = [
        replace(d, pixels=d.pixels + rng.normal(0, 0.3, d.pixels.shape))
        if d.board in s.layout.fixed
        else d
        for d in s.detections
    ]
    res = bundle_adjust(truth_problem(s))
    fixed = [v for k, v in res.sigma_px_per_class.items() if k.endswith("|fixed")]
    board = [v for k, v in res.sigma_px_per_class.items() if k.endswith("|board")]
    assert np.median(fixed) == pytest.approx(0.316, rel=0.2)
    assert np.median(board) == pytest.approx(0.1, rel=0.15)
    assert 0.4 < np.mean(nees(res, s)) < 2.0
    one = bundle_adjust(truth_problem(s), BAOptions(per_class_sigma=False))
    assert set(one.sigma_px_per_class.values()) <= set(one.sigma_px_per_camera.values())


def test_static_sigma_floor_weights_down_the_fixed_boards() -> None:
    """The fixed boards fix the gauge: a larger noise floor on their views makes every
    camera's extrinsics less certain, and no floor gives the plain per-class weighting."""
    from cdpr_calib.ba_problem import BAOptions

    s = make_scene(n_frames=12, sigma_px=0.1, seed=8)
    trace = {}
    for floor in (0.0, 0.3, 1.0):
        res = bundle_adjust(truth_problem(s), BAOptions(static_sigma_floor_px=floor))
        trace[floor] = np.mean([np.trace(res.cov_T_base_cam[c][3:, 3:]) for c in s.cameras])
    assert trace[0.0] < trace[0.3] < trace[1.0]


def test_repeated_views_of_a_moving_body_get_the_bias_floor() -> None:
    """A view standing for several identical ones (``n_views > 1``, as a merged still-platform
    view) gets the noise floor of the repeated views, like the fixed boards; the same view from
    a single image does not; ``n_views`` goes from the detection to its group."""
    from dataclasses import replace

    from cdpr_calib.ba_problem import BAOptions, group_sigma_px

    s = make_scene(n_frames=4, sigma_px=0.1, seed=8)
    opts = BAOptions(static_sigma_floor_px=0.04)
    groups = build_groups(s.detections, s.layout)
    fixed = next(g for g in groups if g.body == BASE_BODY)
    moving = next(g for g in groups if g.body != BASE_BODY)
    assert group_sigma_px(fixed, 0.03, opts) == pytest.approx(0.05)
    assert group_sigma_px(moving, 0.03, opts) == pytest.approx(0.03)
    assert group_sigma_px(replace(moving, n_views=40), 0.03, opts) == pytest.approx(0.05)
    assert group_sigma_px(fixed, 0.03, BAOptions(static_sigma_floor_px=0.0)) == 0.03
    d = next(d for d in s.detections if d.board not in s.layout.fixed)
    assert build_groups([replace(d, n_views=3)], s.layout)[0].n_views == 3


def _platform_scene_with_repeated_bias(bias_px: float, seed: int) -> SynthScene:
    """:func:`make_scene` with its moving board mounted on the platform (one body per frame),
    and a fixed error of ``bias_px`` per axis (drawn once per camera and corner) added to
    every view of each corner on top of the scene's independent noise."""
    from dataclasses import replace

    s = make_scene(n_frames=24, sigma_px=0.1, seed=seed)
    s.layout = replace(s.layout, platform={"wand": np.eye(4)})
    s.body_poses = {
        (("platform", k[2]) if k[0] == "board" else k): v for k, v in s.body_poses.items()
    }
    rng = np.random.default_rng(seed + 100)
    bias = {c: rng.normal(0, bias_px, (len(s.layout.board_points["wand"]), 2)) for c in s.cameras}
    s.detections = [
        replace(d, pixels=d.pixels + bias[d.camera][d.corner_ids]) if d.board == "wand" else d
        for d in s.detections
    ]
    return s


def test_shared_bias_px_recovers_the_repeated_part_of_the_errors() -> None:
    """Residuals = a per-corner constant (sd 0.03 px) + independent noise (sd 0.1 px) over 20
    views: the estimate finds the constant's sd; without a constant it finds ~0."""
    from cdpr_calib.ba_problem import BAOptions, ObservationGroup, shared_bias_px

    rng = np.random.default_rng(0)
    n_corners, n_views = 400, 20
    ids = np.arange(n_corners)
    for s_true in (0.03, 0.0):
        b = rng.normal(0, s_true, (n_corners, 2))
        groups, res = [], []
        for f in range(n_views):
            groups.append(ObservationGroup("cam00", ("platform", str(f)), f, "p0", ids,
                                           np.zeros((n_corners, 3)), np.zeros((n_corners, 2))))
            res.append(b + rng.normal(0, 0.1, (n_corners, 2)))
        p = BAProblem(["cam00"], {}, {}, {}, groups)
        masks = [np.ones(n_corners, dtype=bool)] * n_views
        s_est = shared_bias_px(p, res, masks, BAOptions())["cam00|platform"]
        # sampling sd of the estimate of s^2: ~0.1^2 / sqrt(20 * 400) per axis
        assert s_est == pytest.approx(s_true, abs=0.006)
        none = shared_bias_px(p, res, masks, BAOptions(shared_bias_classes=()))
        assert none == {}


def test_repeated_platform_bias_enters_the_covariance() -> None:
    """A platform corner error that repeats in every view (0.08 px per axis, fixed per camera
    and corner, against 0.1 px of independent noise): the BA estimates it from its residuals
    and widens the extrinsic covariance of every camera over the plain weighting. The model
    gives each view the whole repeated part, so with a repeated part this large against the
    per-view noise it errs on the safe side (NEES below 1, not above)."""
    from cdpr_calib.ba_problem import BAOptions

    with_model, without = [], []
    for seed in (3, 4):
        s = _platform_scene_with_repeated_bias(0.08, seed)
        res = bundle_adjust(truth_problem(s))
        est = [v for k, v in res.shared_bias_px.items() if k.endswith("|platform")]
        assert len(est) == len(s.cameras)
        assert 0.6 * 0.08 < np.median(est) < 1.1 * 0.08
        plain = bundle_adjust(truth_problem(s), BAOptions(shared_bias_classes=()))
        assert plain.shared_bias_px == {}
        for c in s.cameras:
            assert np.trace(res.cov_T_base_cam[c][:3, :3]) > np.trace(
                plain.cov_T_base_cam[c][:3, :3])
        with_model += nees(res, s)
        without += nees(plain, s)
    assert 0.2 < np.mean(with_model) < np.mean(without)
    assert np.mean(with_model) < 2.0
