"""``cdpr plan``: the bounds against the estimators' own covariances and Monte-Carlo errors on
the cogiro preset and on a second, different site; the site file; the what-ifs."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from cdpr_calib.ba_problem import BAOptions, bundle_adjust
from cdpr_datasets.plan_calib import calibration_bound, calibration_scene, noisy_problem
from cdpr_datasets.plan_check import (
    calibration_check,
    pose_check,
    rig_pose_check,
    sample_poses,
    tangent_check,
)
from cdpr_datasets.plan_pose import (
    PlatformCorners,
    platform_observations,
    pose_bound,
    station_data,
    tangent_bound,
    tangent_cameras,
)
from cdpr_datasets.plan_run import run_plan
from cdpr_datasets.plan_whatif import apply_variant, effect
from cdpr_datasets.site_plan import SitePlan, SitePlanError, load_site_plan, preset_site_plan
from cdpr_perception.cable_tangent import RidgePoints, TangentConfig, fit_cable_curve_sparse
from cdpr_perception.pose_fusion import PoseFusion
from cdpr_servo.cable_parabolic import cable_state
from cdpr_servo.perception_cable_prior import curve_of_state
from cdpr_servo.statics import tension_distribution

from .plan_sites import hall_site

FACTOR = 1.3
"""Predicted sigma and measured RMS error agree within this factor (both ways)."""


@pytest.fixture(scope="module")
def cogiro() -> SitePlan:
    plan = preset_site_plan("cogiro")
    plan.calibration.frames = 40
    plan.workspace.grid = (3, 3, 2)
    return plan


@pytest.fixture(scope="module")
def hall(tmp_path_factory: pytest.TempPathFactory) -> SitePlan:
    return load_site_plan(hall_site(tmp_path_factory.mktemp("hall"), grid=(3, 3, 2), frames=40))


def _sites(request: pytest.FixtureRequest, name: str) -> SitePlan:
    plan: SitePlan = request.getfixturevalue(name)
    return plan


def test_pose_bound_is_pose_fusion_crb(cogiro: SitePlan) -> None:
    """The planner's pose bound (BA body Jacobian, numpy) equals PoseFusion.crb (GTSAM)."""
    cams = cogiro.rig.by_role("pose")
    T = cogiro.robot.task_pose([1.0, -0.5, 0.4], np.radians([3.0, -5.0, 20.0]))
    obs = platform_observations(cams, PlatformCorners.of_plan(cogiro), T)
    assert len(obs) >= 2
    ours = pose_bound(cams, obs, T, 0.03)
    ref = PoseFusion(cams).crb(obs, T, sigma_px=0.03)
    np.testing.assert_allclose(ours, ref, rtol=2e-3, atol=1e-3 * np.max(np.abs(ref)))


def test_calibration_bound_is_the_ba_covariance(cogiro: SitePlan) -> None:
    """The BA's own marginal covariance on the planned views (noisy pixels) agrees with the
    bound: the same information matrix, up to the BA's estimate of the noise."""
    scene = calibration_scene(cogiro)
    bound = calibration_bound(scene)
    assert not bound.singular
    res = bundle_adjust(noisy_problem(scene, np.random.default_rng(3)),
                        BAOptions(per_class_sigma=False, shared_bias_classes=(),
                                  static_sigma_floor_px=cogiro.noise.fixed_bias_px))
    for c in scene.cameras:
        ba = np.sqrt(np.trace(res.cov_T_base_cam[c][:3, :3]))
        assert ba == pytest.approx(bound.rotation_sigma_rad(c), rel=0.12), c
        ba_t = np.sqrt(np.trace(res.cov_T_base_cam[c][3:, 3:]))
        assert ba_t == pytest.approx(bound.translation_sigma_m(c), rel=0.12), c


def test_tangent_bound_is_the_fit_covariance(cogiro: SitePlan) -> None:
    """The sparse fit's own covariance on noisy stations agrees with the predicted one."""
    cfg = TangentConfig()
    T = cogiro.robot.task_pose([0.5, 0.5, 0.2], np.zeros(3))
    st = cable_state(cogiro.robot, T, tension_distribution(cogiro.robot, T, method="centroid"))
    curves = [curve_of_state(st, i) for i in range(cogiro.robot.n_cables)]
    stereo = cogiro.rig.by_role("stereo")
    chosen = tangent_cameras(stereo, curves, cfg)
    rng = np.random.default_rng(4)
    s = cogiro.noise.ridge_px
    for i in (0, 5):
        cams = [stereo[j] for j in chosen[i]]
        assert len(cams) == 2
        pred, _, n = tangent_bound(cams, curves[i], cfg, cogiro.diameter_m, s)
        data = [(c, *station_data(c, curves[i], cfg, cogiro.diameter_m)) for c in cams]
        ratios = []
        for _ in range(20):
            ridges = [RidgePoints(uv + rng.normal(0, s, len(x))[:, None] * nrm, nrm,
                                  np.ones(len(x))) for _, uv, nrm, x in data]
            fit = fit_cable_curve_sparse(cams, ridges, [d[3] for d in data], curves[i])
            assert fit is not None
            ratios.append(np.trace(fit.cov_tangent) / np.trace(pred))
        assert np.mean(ratios) == pytest.approx(1.0, rel=0.1)


@pytest.mark.parametrize("site", ["cogiro", "hall"])
def test_pose_and_tangent_sigma_agree_with_monte_carlo(site: str, request: pytest.FixtureRequest
                                                       ) -> None:  # fmt: skip
    """Over poses spread in the workspace, PoseFusion's RMS errors and the sparse tangent
    fit's are within FACTOR of the predicted sigma, at every pose (and cable)."""
    plan = _sites(request, site)
    poses = sample_poses(plan, 5, seed=1)
    assert len(poses) == 5
    pc = pose_check(plan, poses, 40, seed=1)
    assert len(pc["translation_ratio"]) == 5
    for key in ("translation_ratio", "rotation_ratio"):
        r = np.asarray(pc[key])
        assert np.all((r > 1 / FACTOR) & (r < FACTOR)), (key, r)
    tc = tangent_check(plan, poses[:2], 50, seed=1)
    r = np.asarray(tc["ratio"])
    assert len(r) >= 8
    assert np.all((r > 1 / FACTOR) & (r < FACTOR)), r


@pytest.mark.parametrize("site", ["cogiro", "hall"])
def test_pose_error_from_the_calibration_agrees_with_monte_carlo(
        site: str, request: pytest.FixtureRequest) -> None:
    """Exact corners fused with cameras drawn from the calibration's joint bound: the RMS
    pose error at each pose is within FACTOR of the propagated sigma."""
    plan = _sites(request, site)
    rc = rig_pose_check(plan, sample_poses(plan, 4, seed=3), 50, seed=3)
    assert len(rc["translation_ratio"]) == 4
    for key in ("translation_ratio", "rotation_ratio"):
        r = np.asarray(rc[key])
        assert np.all((r > 1 / FACTOR) & (r < FACTOR)), (key, r)


@pytest.mark.parametrize("site", ["cogiro", "hall"])
def test_calibration_sigma_agrees_with_monte_carlo(site: str, request: pytest.FixtureRequest
                                                   ) -> None:  # fmt: skip
    """Bundle adjustments of noisy planned views: the RMS extrinsic errors over the cameras
    (pooled) are within FACTOR of the predicted sigma."""
    plan = _sites(request, site)
    cc = calibration_check(plan, 6, seed=2)
    for key in ("rotation_ratio_pooled", "translation_ratio_pooled"):
        assert 1 / FACTOR < cc[key] < FACTOR, (key, cc[key])


@pytest.mark.slow
@pytest.mark.parametrize("site", ["cogiro", "hall"])
def test_calibration_sigma_per_camera_monte_carlo(site: str, request: pytest.FixtureRequest
                                                  ) -> None:  # fmt: skip
    """The same per camera, with enough trials for a per-camera figure (60-frame plans)."""
    base = _sites(request, site)
    plan = replace(base, calibration=replace(base.calibration, frames=60))
    cc = calibration_check(plan, 30, seed=5)
    for key in ("rotation_ratio", "translation_ratio"):
        r = np.asarray(list(cc[key].values()))
        assert np.all((r > 1 / FACTOR) & (r < FACTOR)), (key, cc[key])


def test_what_ifs_move_the_figures_the_right_way(cogiro: SitePlan) -> None:
    """Dropping a pose camera worsens the pose, a longer lens improves it, a dropped stereo
    camera loses tangents; the result ranks the variants by |effect|."""
    plan = preset_site_plan("cogiro")
    plan.calibration.frames = 40
    plan.workspace.grid = (3, 3, 2)
    plan.what_if = [
        {"name": "drop", "drop_cameras": ["cam01"]},
        {"name": "lens", "cameras": ["cam00", "cam01", "cam02", "cam03"], "focal_scale": 1.5},
        {"name": "stereo", "drop_cameras": ["cam06"]},
    ]
    res = run_plan(plan, what_if_grid=(3, 3, 2))
    by = {w.name: w for w in res.what_ifs}
    base = res.what_if_base
    assert base is not None
    m0 = base.metrics
    assert by["drop"].evaluation.metrics["pose_translation_p90_mm"] > \
        1.2 * m0["pose_translation_p90_mm"]
    assert by["lens"].evaluation.metrics["pose_translation_p90_mm"] < \
        0.9 * m0["pose_translation_p90_mm"]
    assert by["lens"].effect < 0
    assert by["stereo"].evaluation.metrics["tangent_coverage"] < m0["tangent_coverage"]
    effects = [abs(w.effect) for w in res.what_ifs]
    assert effects == sorted(effects, reverse=True)
    e, which = effect(m0, m0)
    assert e == 0.0 and which == ""


def test_resolution_what_if_keeps_detection_and_scales_pixels(cogiro: SitePlan) -> None:
    """Half the resolution: the same corners detected (thresholds scale with the image),
    the pose sigma about doubles for the same pixel noise."""
    names = [c.name for c in cogiro.rig.by_role("pose")]
    half = apply_variant(cogiro, {"name": "h", "cameras": names, "resolution_scale": 0.5}, "t")
    T = cogiro.robot.task_pose([0.0, 0.0, 0.5], np.zeros(3))
    tgt = PlatformCorners.of_plan(cogiro)
    c0, c1 = cogiro.rig.by_role("pose"), half.rig.by_role("pose")
    o0 = platform_observations(c0, tgt, T)
    o1 = platform_observations(c1, tgt, T, [half.detect_factor(c.name) for c in c1])
    assert [o.n for o in o0] == [o.n for o in o1]
    s0 = np.trace(pose_bound(c0, o0, T, 0.03)[3:, 3:]) ** 0.5
    s1 = np.trace(pose_bound(c1, o1, T, 0.03)[3:, 3:]) ** 0.5
    assert s1 / s0 == pytest.approx(2.0, rel=0.02)


def _write(tmp_path: Path, data: dict[str, object]) -> Path:
    p = tmp_path / "site.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


@pytest.mark.parametrize(("data", "words"), [
    ({"preset": "cogiro-12"}, ["site.yaml", "robot"]),
    ({"robot": "nope", "preset": "cogiro-12"}, ["site.yaml", "robot", "nope"]),
    ({"robot": "cogiro", "preset": "cogiro-12", "noise": {"pose_px": -1}},
     ["site.yaml", "noise.pose_px"]),
    ({"robot": "cogiro", "preset": "cogiro-12", "workspace": {"grid": [2, 2]}},
     ["site.yaml", "workspace.grid"]),
    ({"robot": "cogiro", "rig": "missing.yaml", "preset": "cogiro-12"},
     ["site.yaml", "rig", "missing.yaml"]),
    ({"robot": "cogiro"}, ["site.yaml", "'rig'"]),
    ({"robot": "cogiro", "preset": "cogiro-12", "cameras": []}, ["site.yaml", "cameras"]),
])
def test_site_file_errors_name_file_and_field(tmp_path: Path, data: dict[str, object],
                                              words: list[str]) -> None:
    with pytest.raises(SitePlanError) as err:
        load_site_plan(_write(tmp_path, data))
    for w in words:
        assert w in str(err.value)


@pytest.mark.parametrize(("spec", "words"), [
    ({"drop_cameras": ["cam99"]}, ["what_if[0].drop_cameras", "cam99"]),
    ({"cameras": ["cam00"]}, ["what_if[0]", "focal_scale"]),
    ({"move_stereo_pair": {"index": 7, "along_axis_m": 1}}, ["index", "7"]),
    ({"add_fixed_board": {"like": "nope", "name": "x", "center_base_m": [0, 0, 0]}},
     ["add_fixed_board.like", "nope"]),
    ({"drop_cameras": ["cam00"], "cameras": ["cam01"]}, ["exactly one"]),
])
def test_what_if_errors_name_the_variant(tmp_path: Path, spec: dict[str, object],
                                         words: list[str]) -> None:
    p = _write(tmp_path, {"robot": "cogiro", "preset": "cogiro-12",
                          "workspace": {"grid": [1, 1, 1]}, "what_if": [spec]})
    with pytest.raises(SitePlanError) as err:
        run_plan(load_site_plan(p))
    assert str(p) in str(err.value)
    for w in words:
        assert w in str(err.value)


def test_added_board_and_moved_pair(cogiro: SitePlan) -> None:
    """A larger floor board at the centre is seen by the pose cameras and tightens their
    calibration; a moved pair moves both its cameras."""
    v = apply_variant(cogiro, {"add_fixed_board": {"like": "floor0", "name": "floor9",
                                                   "size_scale": 1.6,
                                                   "center_base_m": [0.5, 0.0, 0.003]}}, "t")
    assert v.targets.board("floor9").square_m == pytest.approx(0.4)
    ids = [(b.dictionary, b.first_marker_id, b.n_markers) for b in v.targets.boards]
    for d, f, n in ids:  # marker ids stay unique per dictionary
        assert not any(d == d2 and f != f2 and f < f2 + n2 and f2 < f + n
                       for d2, f2, n2 in ids)
    sc = calibration_scene(v)
    seen = {x.camera for x in sc.views if x.board == "floor9"}
    assert {"cam00", "cam01", "cam02", "cam03"} <= seen
    m = apply_variant(cogiro, {"move_stereo_pair": {"index": 0, "translate_m": [0, 0, 0.5]}},
                      "t")
    left, right = cogiro.rig.stereo_pairs()[0]
    for c in (left, right):
        moved = m.rig[c.name].center_base - c.center_base
        np.testing.assert_allclose(moved, [0, 0, 0.5], atol=1e-12)


def test_undetermined_camera_is_named_not_fatal(cogiro: SitePlan) -> None:
    """A camera left with the view of one surveyed plate (a single plane cannot pin 9
    intrinsics and a pose) is reported undetermined; the others keep their bound."""
    scene = calibration_scene(cogiro)
    full = calibration_bound(scene)
    plate = [v for v in scene.views if v.camera == "cam05" and v.board.startswith("pulley")]
    assert len(plate) == 1
    scene.views = [v for v in scene.views if v.camera != "cam05" or v is plate[0]]
    b = calibration_bound(scene)
    assert b.singular == ["cam05"]
    assert np.all(np.isinf(b.cov_T_base_cam["cam05"]))
    for c in ("cam00", "cam04", "cam11"):
        assert np.isfinite(b.rotation_sigma_rad(c))
        assert b.rotation_sigma_rad(c) >= full.rotation_sigma_rad(c) * (1 - 1e-9)
