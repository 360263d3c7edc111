"""Perception's camera helpers on the rig's CameraModel, for every lens model."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_calib.camera_model import CameraModel
from cdpr_calib.lens import LENS_MODELS, LensModel
from cdpr_perception.cameras import (
    cam_dist,
    ideal_pixels,
    project_base,
    simple_camera,
    undistort_to_normalized,
)
from cdpr_perception.synthetic import look_at

DIST = {"radtan": [-0.1, 0.03, 1e-4, -2e-4, -0.003],
        "rational": [0.2, -0.03, 1e-4, -2e-4, 0.004, 0.3, -0.02, 0.01],
        "equidistant": [-0.02, 0.004, -0.003, 0.0008]}  # fmt: skip


def _cam(lens: LensModel) -> CameraModel:
    K = np.array([[800.0, 0.0, 639.5], [0.0, 802.0, 479.5], [0.0, 0.0, 1.0]])
    return simple_camera("cam00", K, np.array(DIST[lens.name]), (1280, 960),
                         look_at(np.array([1.0, 2.0, 3.0]), np.zeros(3)), model=lens.rig_model)


def test_projection_cache_follows_intrinsics() -> None:
    """The cache was keyed on the camera object's id() and its pose only: changing K or the
    distortion of the same camera object returned the pixels of the old intrinsics."""
    cam = _cam(LENS_MODELS[0])
    p = np.array([[0.3, -0.2, 0.1], [-0.4, 0.5, 0.2]])
    uv0, _ = project_base(cam, p)
    cam.K = cam.K * np.array([[1.1], [1.1], [1.0]])
    cam.dist = np.zeros(5)
    uv1, _ = project_base(cam, p)
    np.testing.assert_allclose(uv1, cam.project(p), atol=1e-9)
    assert np.abs(uv1 - uv0).max() > 1.0


@pytest.mark.parametrize("lens", LENS_MODELS, ids=lambda m: m.name)
def test_helpers_go_through_the_lens(lens: LensModel) -> None:
    cam = _cam(lens)
    rng = np.random.default_rng(0)
    p = rng.normal(0.0, 0.6, (40, 3))
    uv, depth = project_base(cam, p)
    np.testing.assert_allclose(uv, cam.project(p), atol=1e-9)
    np.testing.assert_allclose(depth, cam.to_cam(p)[:, 2], atol=1e-12)
    p_cam = cam.to_cam(p)
    np.testing.assert_allclose(undistort_to_normalized(cam, uv), p_cam[:, :2] / p_cam[:, 2:],
                               atol=1e-9)
    ideal = p_cam[:, :2] / p_cam[:, 2:] @ cam.K[:2, :2].T + cam.K[:2, 2]
    np.testing.assert_allclose(ideal_pixels(cam, uv), ideal, atol=1e-6)
    if lens.name == "equidistant":
        with pytest.raises(ValueError, match="camera 'cam00': the equidistant lens has no OpenCV"):
            cam_dist(cam)
    else:
        np.testing.assert_allclose(cam_dist(cam), DIST[lens.name])
