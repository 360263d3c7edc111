"""Camera model: projection against a direct evaluation, ray round trips, Jacobian, scaling."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cdpr_calib.camera_model import (
    CameraModel,
    CameraModelError,
    distort_jacobian,
    distort_normalized,
)


def _camera(dist: tuple[float, ...] = (-0.12, 0.025, 0.0008, -0.0005, -0.002)) -> CameraModel:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.3, -0.2, 0.1]).as_matrix()
    T[:3, 3] = [1.0, -2.0, 5.0]
    K = np.array([[1700.0, 0.0, 2050.3], [0.0, 1702.0, 1497.1], [0.0, 0.0, 1.0]])
    return CameraModel("cam00", "pose", None, "opencv", (4096, 3000), K, np.array(dist), T)


def test_project_matches_direct_formula() -> None:
    cam = _camera()
    rng = np.random.default_rng(0)
    p_cam = np.c_[rng.uniform(-3, 3, (50, 2)), rng.uniform(4, 10, 50)]
    p_base = p_cam @ cam.T_base_cam[:3, :3].T + cam.T_base_cam[:3, 3]
    xy = distort_normalized(p_cam[:, :2] / p_cam[:, 2:], cam.dist)
    uv_direct = xy @ cam.K[:2, :2].T + cam.K[:2, 2]
    np.testing.assert_allclose(cam.project(p_base), uv_direct, atol=1e-9)
    assert np.all(cam.points_in_front(p_base))
    assert not np.any(cam.points_in_front(2 * cam.center_base - p_base))


@pytest.mark.parametrize(
    "dist", [(-0.12, 0.025, 0.0008, -0.0005, -0.002), (-0.2, 0.04, 0.002, -0.001, 0.0)]
)
def test_pixel_rays_round_trip_whole_image(dist: tuple[float, ...]) -> None:
    cam = _camera(dist)
    w, h = cam.resolution
    u, v = np.meshgrid(np.linspace(-0.5, w - 0.5, 60), np.linspace(-0.5, h - 0.5, 45))
    uv = np.stack([u.ravel(), v.ravel()], axis=1)
    rays = cam.pixel_rays_cam(uv)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, atol=1e-12)
    assert np.all(rays[:, 2] > 0)
    err = np.abs(cam.project_cam(rays * 7.0) - uv).max()
    assert err <= 1e-4
    # base-frame rays from the centre hit points projecting back to uv
    p_base = cam.center_base + 3.0 * cam.pixel_rays_base(uv)
    assert np.abs(cam.project(p_base) - uv).max() <= 1e-4


def test_distort_jacobian_central_differences() -> None:
    dist = np.array([-0.2, 0.05, 0.003, -0.002, -0.01])
    rng = np.random.default_rng(1)
    xy = rng.uniform(-0.9, 0.9, (20, 2))
    J = distort_jacobian(xy, dist)
    h = 1e-6
    for k in range(2):
        d = np.zeros(2)
        d[k] = h
        num = (distort_normalized(xy + d, dist) - distort_normalized(xy - d, dist)) / (2 * h)
        np.testing.assert_allclose(J[:, :, k], num, atol=1e-8)


def test_scaled_keeps_pixel_convention() -> None:
    cam = _camera()
    half = cam.scaled(0.5)
    assert half.resolution == (2048, 1500)
    p_base = cam.center_base + 5.0 * cam.pixel_rays_base(np.array([[100.0, 200.0], [-0.5, -0.5]]))
    uv_half = half.project(p_base)
    np.testing.assert_allclose(
        uv_half, 0.5 * (np.array([[100.0, 200.0], [-0.5, -0.5]]) + 0.5) - 0.5, atol=1e-6
    )


def test_invalid_fields_name_camera_and_field() -> None:
    cam = _camera()
    with pytest.raises(CameraModelError, match="cam00.*role"):
        CameraModel("cam00", "eye", None, "opencv", (10, 10), cam.K, cam.dist, cam.T_base_cam)
    with pytest.raises(CameraModelError, match="cam00.*dist"):
        CameraModel("cam00", "pose", None, "opencv", (10, 10), cam.K, np.zeros(4), cam.T_base_cam)
    bad = cam.T_base_cam.copy()
    bad[:3, :3] *= 2
    with pytest.raises(CameraModelError, match="T_base_cam"):
        CameraModel("cam00", "pose", None, "opencv", (10, 10), cam.K, cam.dist, bad)
    with pytest.raises(CameraModelError, match="pair"):
        CameraModel("cam01", "stereo", None, "opencv", (10, 10), cam.K, cam.dist, cam.T_base_cam)
