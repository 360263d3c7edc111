"""``calibrate_set`` end to end on images of a rig with an equidistant (fisheye) camera: the
lens model comes from the ``--roles`` rig, the intrinsics from ``cv2.fisheye.calibrate``, the
BA uses each camera's lens, and the rig written keeps it."""

from __future__ import annotations

import numpy as np

from cdpr_calib.ba_problem import rotation_translation_error
from cdpr_calib.pipeline import calibrate_set
from cdpr_calib.rig_io import load_rig

from .calib_images import make_image_set

FISHEYE = np.array([420.0, 420.0, 321.2, 238.4, -0.03, 0.008, -0.003, 0.0005])


def test_calibrate_set_with_an_equidistant_camera(tmp_path) -> None:
    root = tmp_path / "set"
    truth = make_image_set(root, n_cams=3, n_frames=12, seed=0, intrinsics={2: FISHEYE})
    out = tmp_path / "rig.yaml"
    summary = calibrate_set(root, root / "targets.yaml", out, roles_from=root / "rig.yaml")
    rig = load_rig(out)
    assert [c.model for c in rig.cameras] == ["opencv", "opencv", "equidistant"]
    for m in truth["models"]:
        est = rig[m.name]
        rot, tr = rotation_translation_error(est.T_base_cam, m.T_base_cam)
        assert np.degrees(rot) < 1.0 and tr < 0.03, (m.name, np.degrees(rot), tr)
        assert abs(est.K[0, 0] / m.K[0, 0] - 1) < 0.01
    cam = rig["cam02"]
    assert cam.dist.shape == (4,) and cam.cov_intrinsics is not None
    assert cam.cov_intrinsics.shape == (8, 8)
    assert summary["trustworthy"] and summary["sigma_px"] < 0.5
