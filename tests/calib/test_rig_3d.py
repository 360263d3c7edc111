"""3D export of the rig: frusta written by open3d and read back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import open3d as o3d

from cdpr_calib.rig_3d import frustum_points_base, write_rig_ply
from cdpr_datasets.site_presets import load_site_preset


def test_frusta_round_trip_through_ply(tmp_path: Path) -> None:
    rig, _, _ = load_site_preset()
    A = np.array([[7.0, 5.0, 5.4], [-7.0, 5.0, 5.4]])
    path = write_rig_ply(tmp_path / "rig.ply", rig.cameras, depth_m=0.4, extra_points_base=A)
    ls = o3d.io.read_line_set(path)
    pts = np.asarray(ls.points)
    n = len(rig.cameras)
    assert pts.shape == (5 * n + 2, 3)
    assert np.asarray(ls.lines).shape == (8 * n, 2)
    for j, cam in enumerate(rig.cameras):
        np.testing.assert_allclose(pts[5 * j], np.asarray(cam.T_base_cam)[:3, 3], atol=1e-6)
        # the image corners lie on rays through the centre at the given depth along z_cam
        p = frustum_points_base(cam, 0.4)
        z_cam = np.asarray(cam.T_base_cam)[:3, 2]
        np.testing.assert_allclose((p[1:] - p[0]) @ z_cam, 0.4, atol=1e-9)
    np.testing.assert_allclose(pts[-2:], A, atol=1e-6)
