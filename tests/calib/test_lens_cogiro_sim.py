"""Equidistant-lens (fisheye) stereo cameras on the cogiro-12 site, projection only.

The eight stereo cameras get a wide equidistant lens (``f = 1100 px`` on 2448 x 2048 px:
128 deg across); the pose cameras keep their radtan lens. Intrinsics from
``cv2.fisheye.calibrate`` / ``cv2.calibrateCamera``, extrinsics from the camera graph, then
the BA with each camera's own lens model. The extrinsics must be as good as the BA says:
NEES in [0.5, 2] and the RMS errors within 1.2x of the RMS predicted sigma.
"""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_calib.ba_problem import BAProblem, BAResult, bundle_adjust, pose_error
from cdpr_calib.camera_graph import build_groups, initialise_extrinsics, pnp_edges
from cdpr_calib.intrinsics_init import calibrate_intrinsics
from cdpr_calib.lens import EQUIDISTANT, RADTAN
from cdpr_calib.observations import BASE_BODY

from .calib_synth import SynthScene, cogiro_scene

FISHEYE = np.array([1100.0, 1100.0, 1223.5, 1023.5, -0.012, 0.004, -0.0015, 0.0002])


def calibrate_lenses(s: SynthScene) -> BAResult:
    """Per-camera intrinsics in each camera's lens model, camera graph, BA."""
    from cdpr_calib.rig_io import load_rig
    from cdpr_datasets.site_presets import preset_dir

    rig = load_rig(preset_dir() / "rig.yaml")
    lens = {c: EQUIDISTANT if len(s.intrinsics[c]) == 8 else RADTAN for c in s.cameras}
    intr = {
        c: calibrate_intrinsics(c, [d for d in s.detections if d.camera == c], s.layout,
                                rig[c].resolution, lens=lens[c])[0]
        for c in s.cameras
    }
    groups = build_groups(s.detections, s.layout)
    T_c, T_b, _ = initialise_extrinsics(s.cameras, pnp_edges(groups, intr))
    used = [g for g in groups if g.body == BASE_BODY or g.body in T_b]
    return bundle_adjust(BAProblem(s.cameras, intr, T_c, T_b, used, lens=dict(lens)))


def extrinsic_figures(s: SynthScene, res: BAResult, cams: list[str]) -> dict[str, float]:
    """NEES (mean over ``cams`` of the 6-dof normalised error / 6) and the ratios of the RMS
    rotation / camera-centre errors to the RMS sigma the BA predicts for them."""
    nees, e_rot, e_tr, v_rot, v_tr = [], [], [], [], []
    for c in cams:
        xi = pose_error(res.T_base_cam[c], s.T_base_cam[c])
        cov = res.cov_T_base_cam[c]
        nees.append(float(xi @ np.linalg.solve(cov, xi)) / 6.0)
        e_rot.append(float(xi[:3] @ xi[:3]))
        e_tr.append(float(xi[3:] @ xi[3:]))
        v_rot.append(float(np.trace(cov[:3, :3])))
        v_tr.append(float(np.trace(cov[3:, 3:])))
    return {
        "nees": float(np.mean(nees)),
        "rot_ratio": float(np.sqrt(np.mean(e_rot) / np.mean(v_rot))),
        "tr_ratio": float(np.sqrt(np.mean(e_tr) / np.mean(v_tr))),
        "rot_rms_deg": float(np.degrees(np.sqrt(np.mean(e_rot)))),
        "tr_rms_mm": float(1e3 * np.sqrt(np.mean(e_tr))),
    }


@pytest.mark.parametrize("n_frames", [120])
def test_equidistant_stereo_cameras_cogiro(n_frames: int) -> None:
    s = cogiro_scene(n_frames=n_frames, sigma_px=0.04, seed=0, stereo_intrinsics=FISHEYE)
    stereo = [c for c in s.cameras if len(s.intrinsics[c]) == 8]
    assert len(stereo) == 8
    res = calibrate_lenses(s)
    f = extrinsic_figures(s, res, stereo)
    assert 0.5 <= f["nees"] <= 2.0, f
    assert f["rot_ratio"] <= 1.2 and f["tr_ratio"] <= 1.2, f
    for c in stereo:  # the lens itself comes out right
        assert abs(res.intrinsics[c][0] / FISHEYE[0] - 1) < 3e-4  # measured 5e-5
        assert np.abs(res.intrinsics[c][4:] - FISHEYE[4:]).max() < 1e-3  # measured 6e-4
