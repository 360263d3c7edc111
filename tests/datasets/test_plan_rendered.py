"""``cdpr plan``'s pose sigma against the errors of ``cdpr perceive``'s frame processor on
rendered images (the site's true rig, ``ideal`` sensor preset, the pose cameras' platform
tiles only), on the cogiro preset and on the planning tests' second site.

The default test renders half-resolution frames at two poses (the plan predicts at the same
resolution: its ``resolution_scale`` what-if; ~10 s of CPU, most of it the renderer's static
layer); 2 x 8 frame sets measure the RMS error with a sampling spread of about +-25 % (95 %),
so it checks the pooled ratio within 1.3 widened by that spread. The slow test runs every
checked pose of both sites with 24 frame sets each.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cdpr_datasets.plan_rendered import (
    RenderedCheckConfig,
    check_poses,
    jittered,
    rendered_pose_check,
    scaled_plan,
)
from cdpr_datasets.site_plan import PlanNoise, SitePlan, load_site_plan, preset_site_plan

from .plan_sites import hall_site

FACTOR = 1.3
"""The claim: predicted sigma and measured RMS error agree within this factor."""


def test_check_poses_are_the_grid_corners_and_centre() -> None:
    plan = preset_site_plan("cogiro")
    got = check_poses(plan)
    idx = [i for i, _ in got]
    assert (1, 1, 1) in idx and (0, 0, 0) in idx and (2, 2, 2) in idx
    assert all(all(v in (0, 2) for v in i) or i == (1, 1, 1) for i in idx)
    lo = plan.robot.task_pose(plan.workspace.lo_task_m, np.zeros(3))
    T000 = dict(got)[(0, 0, 0)]
    np.testing.assert_allclose(T000, lo, atol=1e-12)


def test_scaled_plan_scales_the_pose_cameras_and_their_detectability() -> None:
    plan = preset_site_plan("cogiro")
    half = scaled_plan(plan, 0.5)
    for c, h in zip(plan.rig.by_role("pose"), half.rig.by_role("pose"), strict=True):
        assert tuple(h.resolution) == (c.resolution[0] // 2, c.resolution[1] // 2)
        assert half.detect_factor(c.name) == 0.5
    assert half.noise.pose_px == plan.noise.pose_px  # the corner noise in px is kept
    assert scaled_plan(plan, 1.0) is plan


def test_jitter_moves_the_pose_by_its_sigmas() -> None:
    rng = np.random.default_rng(0)
    T = preset_site_plan("cogiro").robot.home_T_base_platform
    np.testing.assert_array_equal(jittered(T, 0.0, 0.0, rng), T)
    d = np.array([jittered(T, 0.01, 0.0, rng)[:3, 3] - T[:3, 3] for _ in range(400)])
    assert 0.009 < d.std() < 0.011  # per axis


def _hall(tmp: Path) -> SitePlan:
    plan = load_site_plan(hall_site(tmp))
    plan.noise = PlanNoise()  # the documented rendered corner noise, as for cogiro
    return plan


def _check_pooled(res: dict, band: float) -> None:
    p = res["pooled"]
    assert p["poses"] == len(res["poses"])
    for key in ("translation", "rotation"):
        assert 1 / band <= p[f"ratio_{key}"] <= band, (key, p)
        lo, hi = p[f"ratio_{key}_ci95"]
        assert lo <= p[f"ratio_{key}"] <= hi
    for r in res["poses"]:
        assert r["lost"] == 0
        # the detected corners, against the projected truth: near the plan's corner noise
        assert 0.5 * res["pose_px"] < r["corner_rms_px"] < 2.0 * res["pose_px"], r


def test_rendered_pose_error_matches_the_plan_cogiro_half_resolution() -> None:
    """Two poses (a low corner and the centre), 8 seeds each, half resolution."""
    plan = preset_site_plan("cogiro")
    cfg = RenderedCheckConfig(resolution_scale=0.5, seeds=8, bootstrap=500)
    poses = [i for i, (idx, _) in enumerate(check_poses(scaled_plan(plan, 0.5)))
             if idx in ((0, 0, 0), (1, 1, 1))]
    res = rendered_pose_check(plan, cfg, pose_indices=poses)
    assert len(res["poses"]) == 2
    assert res["resolution"]["cam00"] == [2048, 1500]
    _check_pooled(res, FACTOR * 1.25)


@pytest.mark.slow
@pytest.mark.parametrize("site", ["cogiro", "hall"])
def test_rendered_pose_error_matches_the_plan_every_pose(site: str, tmp_path: Path) -> None:
    """Every checked pose (grid corners and centre), 24 seeds, half resolution: pooled ratio
    within 1.3, and each pose's interval reaching into the 1.3 band."""
    plan = preset_site_plan("cogiro") if site == "cogiro" else _hall(tmp_path)
    res = rendered_pose_check(plan, RenderedCheckConfig(resolution_scale=0.5, seeds=24))
    assert len(res["poses"]) == 9
    _check_pooled(res, FACTOR)
    for r in res["poses"]:
        for key in ("translation", "rotation"):
            lo, hi = r[f"ratio_{key}_ci95"]
            assert lo <= FACTOR and hi >= 1 / FACTOR, (r["grid_index"], key, lo, hi)


def test_rendered_tangents_hall_half_resolution(tmp_path: Path) -> None:
    """The second site's two stereo pairs at half resolution, the centre pose, 6 seeds: the
    plan's cables (those of the two corners with a pair) are the ones perception measures, in
    every frame set; the ratio to the plan's sigma is not within 1.3 per cable (heavy-tailed
    errors, ``docs/planning.md``): its median within the measured 0.5-2.5."""
    from cdpr_datasets.plan_rendered import rendered_tangent_check

    plan = _hall(tmp_path)
    cfg = RenderedCheckConfig(resolution_scale=0.5, seeds=6, bootstrap=200)
    idx = [i for i, (g, _) in enumerate(check_poses(scaled_plan(plan, 0.5, "all")))
           if g == (1, 1, 1)]
    res = rendered_tangent_check(plan, cfg, pose_indices=idx)
    assert res["resolution"]["st0"] == [734, 614]
    sm = res["summary"]
    assert sm["plan_only"] == 0 and sm["measured_only"] == 0
    measured = [r for r in res["cables"] if "ratio" in r]
    assert [r["cable"] for r in measured] == [1, 2, 3, 4]
    assert all(r["measured_seeds"] == 6 for r in measured)
    assert all(0.005 < r["predicted_deg"] < 0.02 for r in measured)
    assert 0.5 < sm["ratio_min_median_max"][1] < 2.5, sm


def test_calibration_vs_rig_measures_each_cameras_error_against_its_sigma() -> None:
    """A 'calibrated' rig whose cameras are off by 2 of their predicted sigmas in rotation
    and 0.5 in centre: ratios 2 and 0.5 per camera and pooled; a missing camera is listed."""
    import gtsam

    from cdpr_calib.rig_io import Rig
    from cdpr_datasets.plan_calib import calibration_bound, calibration_scene
    from cdpr_datasets.plan_rendered import calibration_vs_rig

    plan = preset_site_plan("cogiro")
    plan.calibration = replace(plan.calibration, frames=40, seed=2)
    bound = calibration_bound(calibration_scene(plan))
    moved = []
    for cam in plan.rig.cameras[:-1]:
        sr, st = bound.rotation_sigma_rad(cam.name), bound.translation_sigma_m(cam.name)
        xi = np.array([2 * sr, 0.0, 0.0, 0.0, 0.5 * st, 0.0])
        T = np.asarray(gtsam.Pose3(cam.T_base_cam).retract(xi).matrix(), float)
        moved.append(replace(cam, T_base_cam=T))
    res = calibration_vs_rig(plan, Rig(moved, {}), plan.rig, frames=40, seed=2)
    rows = [r for r in res["cameras"] if "missing" not in r]
    assert len(rows) == len(plan.rig.cameras) - 1
    assert res["cameras"][-1] == {"camera": plan.rig.cameras[-1].name, "missing": True}
    for r in rows:
        assert abs(r["ratio_rotation"] - 2.0) < 0.02, r
        assert abs(r["ratio_translation"] - 0.5) < 0.02, r
    assert abs(res["pooled_ratio_rotation"] - 2.0) < 0.02
    lo, hi = res["pooled_ratio_translation_ci95"]
    assert lo <= res["pooled_ratio_translation"] <= hi
