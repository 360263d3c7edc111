"""Imports and exports for every lens model: Kalibr camchain (pinhole-radtan, pinhole-equi)
both ways, COLMAP (checked against pycolmap's own projection), OpenCV FileStorage, rig.yaml."""

from __future__ import annotations

import numpy as np
import pycolmap
import pytest
from scipy.spatial.transform import Rotation

from cdpr_calib.camera_model import CameraModel
from cdpr_calib.export import (
    CamchainError,
    ExportError,
    export_all,
    read_camchain,
    read_colmap_lenses,
    read_opencv_lens,
    read_opencv_yaml,
    write_camchain,
    write_colmap,
    write_opencv_yaml,
)
from cdpr_calib.pipeline import load_initial_guess
from cdpr_calib.rig_io import Rig, RigFileError, load_rig, rig_to_dict, save_rig
from cdpr_calib.yaml_io import write_yaml_atomic

DIST = {"opencv": [-0.1, 0.05, 1e-4, -2e-4, 0.01],
        "equidistant": [-0.02, 0.004, -0.003, 0.0008],
        "rational": [0.2, -0.03, 1e-4, -2e-4, 0.004, 0.3, -0.02, 0.01]}  # fmt: skip


def make_rig(models: tuple[str, ...]) -> Rig:
    rng = np.random.default_rng(0)
    cams = []
    for i, m in enumerate(models):
        T = np.eye(4)
        T[:3, :3] = Rotation.from_rotvec(rng.normal(0, 1, 3)).as_matrix()
        T[:3, 3] = rng.normal(0, 3, 3)
        K = np.array([[900.0 + i, 0, 640.3], [0, 901.5, 480.7], [0, 0, 1]])
        cams.append(CameraModel(f"cam{i:02d}", "pose", None, m, (1280, 960), K,
                                np.array(DIST[m]), T))  # fmt: skip
    return Rig(cams, {})


def test_camchain_both_ways_with_equidistant(tmp_path) -> None:
    rig = make_rig(("opencv", "equidistant", "equidistant"))
    p = tmp_path / "camchain.yaml"
    write_camchain(rig, p)
    text = p.read_text()
    assert text.count("distortion_model: equidistant") == 2
    chain = read_camchain(p)
    for c, r in zip(chain, rig.cameras, strict=True):
        assert c.model == r.model
        np.testing.assert_allclose(c.dist, r.dist)
        np.testing.assert_allclose(c.K, r.K)
    g = load_initial_guess(p)
    assert g.lens == {"cam00": "opencv", "cam01": "equidistant", "cam02": "equidistant"}
    assert g.intrinsics["cam01"].shape == (8,) and g.intrinsics["cam00"].shape == (9,)


def test_kalibr_pinhole_equi_camchain_as_kalibr_writes_it(tmp_path) -> None:
    p = tmp_path / "camchain-kalibr.yaml"
    p.write_text(
        "cam0:\n  camera_model: pinhole\n  intrinsics: [461.6, 460.3, 366.2, 249.0]\n"
        "  distortion_model: equidistant\n"
        "  distortion_coeffs: [-0.0047, 0.0109, -0.0156, 0.0076]\n"
        "  resolution: [752, 480]\n  rostopic: /cam0/image_raw\n"
        "cam1:\n  camera_model: pinhole\n  intrinsics: [460.0, 459.0, 379.9, 255.2]\n"
        "  distortion_model: radtan\n  distortion_coeffs: [-0.28, 0.07, 1e-4, -2e-5]\n"
        "  resolution: [752, 480]\n"
        "  T_cn_cnm1: [[1, 0, 0, -0.11], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n"
    )
    chain = read_camchain(p)
    assert [c.model for c in chain] == ["equidistant", "opencv"]
    np.testing.assert_allclose(chain[0].dist, [-0.0047, 0.0109, -0.0156, 0.0076])
    np.testing.assert_allclose(chain[1].dist, [-0.28, 0.07, 1e-4, -2e-5, 0.0])
    np.testing.assert_allclose(chain[1].T_cam0_cam[:3, 3], [0.11, 0, 0])


def test_camchain_errors_name_file_camera_and_field(tmp_path) -> None:
    p = tmp_path / "bad.yaml"
    p.write_text("cam0:\n  camera_model: pinhole\n  intrinsics: [1, 1, 0, 0]\n"
                 "  distortion_model: fov\n  distortion_coeffs: [0.1]\n  resolution: [4, 4]\n")
    with pytest.raises(CamchainError, match=r"bad.yaml: cam0: field 'distortion_model'.*'fov'"):
        read_camchain(p)
    rig = make_rig(("opencv", "rational"))
    with pytest.raises(ExportError, match="camera 'cam01': Kalibr has no model for the rational"):
        write_camchain(rig, tmp_path / "c.yaml")
    out = export_all(rig, tmp_path / "exports")
    assert "camchain" not in out and "cam01" in out["camchain_skipped"]
    assert (tmp_path / "exports" / "cameras.txt").is_file()


def test_colmap_models_project_like_pycolmap(tmp_path) -> None:
    rig = make_rig(("opencv", "equidistant", "rational"))
    cam_path, _ = write_colmap(rig, tmp_path)
    back = read_colmap_lenses(cam_path)
    rng = np.random.default_rng(1)
    p_cam = np.c_[rng.uniform(-0.6, 0.6, (30, 2)), np.ones(30)] * rng.uniform(1, 5, (30, 1))
    for i, c in enumerate(rig.cameras, start=1):
        lens, K, dist, size = back[i]
        assert lens is c.lens and size == c.resolution
        np.testing.assert_allclose(K, c.K, atol=1e-12)
        np.testing.assert_allclose(dist, c.dist, atol=1e-15)
        model, w, h = lens.colmap, *size
        line = [ln for ln in cam_path.read_text().splitlines() if ln.startswith(f"{i} ")][0]
        params = [float(v) for v in line.split()[4:]]
        col = pycolmap.Camera(model=line.split()[1], width=w, height=h, params=params)
        assert model == line.split()[1] or (model == "OPENCV" and line.split()[1] == "FULL_OPENCV")
        uv_colmap = np.asarray(col.img_from_cam(p_cam)) - 0.5
        np.testing.assert_allclose(uv_colmap, c.project_cam(p_cam), atol=1e-6)


def test_opencv_filestorage_keeps_the_lens(tmp_path) -> None:
    rig = make_rig(("opencv", "equidistant", "rational"))
    for p, c in zip(write_opencv_yaml(rig, tmp_path), rig.cameras, strict=True):
        K, dist, size, T = read_opencv_yaml(p)
        assert read_opencv_lens(p) is c.lens
        np.testing.assert_allclose(dist, c.dist)
        np.testing.assert_allclose(K, c.K)


def test_rig_yaml_model_field(tmp_path) -> None:
    rig = make_rig(("opencv", "equidistant", "rational"))
    d = rig_to_dict(rig)
    d["cameras"][1]["model"] = "fisheye"  # an alias, stored under its canonical name
    write_yaml_atomic(d, tmp_path / "rig.yaml")
    back = load_rig(tmp_path / "rig.yaml")
    assert [c.model for c in back.cameras] == ["opencv", "equidistant", "rational"]
    save_rig(back, tmp_path / "again.yaml")
    assert load_rig(tmp_path / "again.yaml").cameras[2].dist.shape == (8,)
    d["cameras"][1]["model"] = "kannala"
    write_yaml_atomic(d, tmp_path / "bad.yaml")
    with pytest.raises(RigFileError,
                       match=r"bad.yaml: cameras\[1\] \(cam01\): field 'model'.*'kannala'"):
        load_rig(tmp_path / "bad.yaml")
    d["cameras"][1]["model"] = "equidistant"
    d["cameras"][1]["dist"] = DIST["opencv"]
    write_yaml_atomic(d, tmp_path / "bad2.yaml")
    with pytest.raises(RigFileError, match=r"bad2.yaml: cameras\[1\] \(cam01\): field 'dist' "
                                           r"\(equidistant lens: k1 k2 k3 k4\)"):
        load_rig(tmp_path / "bad2.yaml")
