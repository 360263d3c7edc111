"""Exports: Kalibr camchain, COLMAP, OpenCV FileStorage round trips."""

from __future__ import annotations

import json

import numpy as np
from scipy.spatial.transform import Rotation

from cdpr_calib.camera_model import CameraModel
from cdpr_calib.export import (
    read_camchain,
    read_colmap_cameras,
    read_opencv_yaml,
    write_camchain,
    write_colmap,
    write_opencv_yaml,
)
from cdpr_calib.pipeline import load_initial_guess
from cdpr_calib.rig_io import Rig


def make_rig() -> Rig:
    rng = np.random.default_rng(0)
    cams = []
    for i in range(3):
        T = np.eye(4)
        T[:3, :3] = Rotation.from_rotvec(rng.normal(0, 1, 3)).as_matrix()
        T[:3, 3] = rng.normal(0, 3, 3)
        K = np.array([[900 + i, 0, 640.3], [0, 901.5, 480.7], [0, 0, 1]])
        dist = np.array([-0.1, 0.05, 1e-4, -2e-4, 0.01 * (i + 1)])
        pair = None if i == 0 else {"index": 0, "side": "left" if i == 1 else "right"}
        cams.append(
            CameraModel(
                f"cam{i:02d}",
                "pose" if i == 0 else "stereo",
                pair,
                "opencv",
                (1280, 960),
                K,
                dist,
                T,
            )
        )
    return Rig(cams, {})


def test_camchain_round_trip_and_import_as_initial_guess(tmp_path) -> None:
    rig = make_rig()
    p = tmp_path / "camchain.yaml"
    write_camchain(rig, p)
    chain = read_camchain(p)
    for c, r in zip(chain, rig.cameras, strict=True):
        assert c.name == r.name
        assert np.allclose(c.K, r.K) and np.allclose(c.dist, r.dist)
        assert c.T_base_cam is not None and np.allclose(c.T_base_cam, r.T_base_cam)
        # the Kalibr chain itself gives the poses relative to cam0
        assert np.allclose(c.T_cam0_cam, np.linalg.inv(rig.cameras[0].T_base_cam) @ r.T_base_cam)
        assert c.role == r.role and c.pair == r.pair
    g = load_initial_guess(p)
    assert np.allclose(g.intrinsics["cam01"][:4], [901, 901.5, 640.3, 480.7])
    assert g.roles["cam02"] == ("stereo", {"index": 0, "side": "right"})


def test_colmap_export_shifts_principal_point_and_gives_cam_from_rig(tmp_path) -> None:
    rig = make_rig()
    cam_path, rig_path = write_colmap(rig, tmp_path)
    cams = read_colmap_cameras(cam_path)
    model, w, h, params = cams[2]
    assert model == "FULL_OPENCV" and (w, h) == (1280, 960)
    assert np.allclose(params[:4], [901, 901.5, 640.8, 481.2])
    assert np.allclose(params[4:9], rig.cameras[1].dist)
    cfg = json.loads(rig_path.read_text())[0]["cameras"]
    assert cfg[0]["ref_sensor"] is True
    q = cfg[2]["cam_from_rig_rotation"]
    T = np.eye(4)
    T[:3, :3] = Rotation.from_quat([q[1], q[2], q[3], q[0]]).as_matrix()
    T[:3, 3] = cfg[2]["cam_from_rig_translation"]
    expect = np.linalg.inv(rig.cameras[2].T_base_cam) @ rig.cameras[0].T_base_cam
    assert np.allclose(T, expect, atol=1e-9)


def test_opencv_filestorage_round_trip(tmp_path) -> None:
    rig = make_rig()
    paths = write_opencv_yaml(rig, tmp_path / "opencv")
    for p, c in zip(paths, rig.cameras, strict=True):
        K, dist, size, T = read_opencv_yaml(p)
        assert np.allclose(K, c.K) and np.allclose(dist, c.dist) and size == c.resolution
        assert np.allclose(T, c.T_base_cam)
