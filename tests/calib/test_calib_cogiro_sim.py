"""The issue's accuracy figures on the cogiro-12 rig, projection-only (no rendering).

Corner noise 0.04 px (the ChArUco saddle precision of the detector); intrinsics from
calibrateCamera, extrinsics from the camera graph, then the robust BA.
"""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_calib.ba_problem import BAProblem, bundle_adjust, pose_error, rotation_translation_error
from cdpr_calib.camera_graph import build_groups, initialise_extrinsics, pnp_edges
from cdpr_calib.intrinsics_init import calibrate_intrinsics
from cdpr_calib.observations import BASE_BODY

from .calib_synth import cogiro_plan_scene, cogiro_scene


def calibrate(s, scale: float = 1.0):
    rig_res = {}
    from cdpr_calib.rig_io import load_rig
    from cdpr_datasets.site_presets import preset_dir

    for c in load_rig(preset_dir() / "rig.yaml").scaled(scale).cameras:
        rig_res[c.name] = c.resolution
    intr = {
        c: calibrate_intrinsics(
            c, [d for d in s.detections if d.camera == c], s.layout, rig_res[c]
        )[0]
        for c in s.cameras
    }
    groups = build_groups(s.detections, s.layout)
    T_c, T_b, _ = initialise_extrinsics(s.cameras, pnp_edges(groups, intr))
    used = [g for g in groups if g.body == BASE_BODY or g.body in T_b]
    return bundle_adjust(BAProblem(s.cameras, intr, T_c, T_b, used))


@pytest.mark.slow
def test_cogiro_rig_figures_projection_only() -> None:
    s = cogiro_scene(n_frames=300, sigma_px=0.04, seed=0)
    res = calibrate(s)
    rot, tr, nees, foc = [], [], [], []
    for c in s.cameras:
        r, t = rotation_translation_error(res.T_base_cam[c], s.T_base_cam[c])
        rot.append(np.degrees(r))
        tr.append(1e3 * t)
        xi = pose_error(res.T_base_cam[c], s.T_base_cam[c])
        nees.append(float(xi @ np.linalg.solve(res.cov_T_base_cam[c], xi)) / 6)
        foc.append(abs(res.intrinsics[c][0] / s.intrinsics[c][0] - 1))
    assert np.median(rot) <= 0.003 and max(rot) <= 0.009
    assert np.median(tr) <= 0.3 and max(tr) <= 0.9
    assert max(foc) <= 2e-4
    assert 0.5 <= np.mean(nees) <= 2.0


def figures(s, res) -> dict[str, float]:
    rot, tr, nees, foc = [], [], [], []
    for c in s.cameras:
        r, t = rotation_translation_error(res.T_base_cam[c], s.T_base_cam[c])
        rot.append(np.degrees(r))
        tr.append(1e3 * t)
        xi = pose_error(res.T_base_cam[c], s.T_base_cam[c])
        nees.append(float(xi @ np.linalg.solve(res.cov_T_base_cam[c], xi)) / 6)
        foc.append(abs(res.intrinsics[c][0] / s.intrinsics[c][0] - 1))
    return {
        "rot_med": float(np.median(rot)),
        "rot_max": max(rot),
        "tr_med": float(np.median(tr)),
        "tr_max": max(tr),
        "foc_max": max(foc),
        "nees": float(np.mean(nees)),
    }


@pytest.mark.slow
def test_calibration_set_view_plan_projection_only() -> None:
    """The view plan of the rendered calibration sets (the default frame count, half
    resolution, with a detectability proxy): every camera calibrates, the covariance is
    honest, and the figures stay near those measured when the plan was made
    (docs/calibration.md)."""
    from cdpr_calib.observations import merge_static_detections
    from cdpr_datasets.make_sets import DEFAULT_CALIBRATION_FRAMES

    s = cogiro_plan_scene(n_frames=DEFAULT_CALIBRATION_FRAMES, resolution_scale=0.5, seed=0)
    s.detections = merge_static_detections(s.detections, s.layout)
    f = figures(s, calibrate(s, 0.5))
    # measured with the 10x8 wand, 300 frames: 0.012 / 0.015 deg, 0.46 / 0.63 mm, nees 1.10
    assert f["rot_med"] <= 0.018 and f["tr_med"] <= 0.7, f
    assert f["rot_max"] <= 0.03 and f["tr_max"] <= 1.0, f
    assert 0.5 <= f["nees"] <= 2.0, f
