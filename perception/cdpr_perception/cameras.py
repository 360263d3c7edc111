"""The camera interface perception needs, and OpenCV projection helpers on it.

Perception uses only these attributes of a calibrated camera (``cdpr_calib.camera_model.
CameraModel`` has them): ``name``, ``role`` (``'pose'`` | ``'stereo'``), ``K`` (3, 3),
``dist`` (5,) OpenCV ``k1 k2 p1 p2 k3``, ``resolution`` (w, h) px and ``T_base_cam`` (4, 4).
:class:`SimpleCamera` is a minimal value type with the same attributes, used by the synthetic
generators of :mod:`cdpr_perception.synthetic`.

Pixels follow the OpenCV convention: the centre of the top-left pixel is (0, 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import cv2
import numpy as np

from cdpr_core.types import FloatArray


class PerceptionCamera(Protocol):
    """What perception reads from a calibrated camera."""

    name: str
    role: str
    K: Any
    dist: Any
    resolution: Any
    T_base_cam: Any


@dataclass
class SimpleCamera:
    """A calibrated pinhole camera with OpenCV distortion (see module docstring)."""

    name: str
    K: FloatArray
    dist: FloatArray
    resolution: tuple[int, int]
    T_base_cam: FloatArray
    role: str = "pose"
    pair: Any = None
    extra: dict[str, Any] = field(default_factory=dict)


def cam_K(cam: PerceptionCamera) -> FloatArray:
    """Camera matrix (3, 3) as float array."""
    return np.asarray(cam.K, dtype=float).reshape(3, 3)


def cam_dist(cam: PerceptionCamera) -> FloatArray:
    """Distortion ``k1 k2 p1 p2 k3`` (5,), zero-padded when shorter."""
    d = np.asarray(cam.dist if cam.dist is not None else [], dtype=float).ravel()
    out = np.zeros(max(5, d.size))
    out[: d.size] = d
    return out


def cam_T_base_cam(cam: PerceptionCamera) -> FloatArray:
    """Camera pose in the base frame (4, 4)."""
    return np.asarray(cam.T_base_cam, dtype=float).reshape(4, 4)


def cam_resolution(cam: PerceptionCamera) -> tuple[int, int]:
    """Image size (w, h) in pixels."""
    w, h = (int(v) for v in np.asarray(cam.resolution).ravel()[:2])
    return w, h


_PROJ_CACHE: dict[tuple[int, bytes], tuple[FloatArray, FloatArray, FloatArray]] = {}


def project_base(cam: PerceptionCamera, p_base: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Project base-frame points (n, 3) to pixels (n, 2); also return depths (n,) in m."""
    p_base = np.asarray(p_base, dtype=float).reshape(-1, 3)
    T_base_cam = cam_T_base_cam(cam)
    key = (id(cam), T_base_cam.tobytes())
    cached = _PROJ_CACHE.get(key)
    if cached is None:
        T_inv = np.asarray(np.linalg.inv(T_base_cam), dtype=np.float64)
        if len(_PROJ_CACHE) > 256:
            _PROJ_CACHE.clear()
        cached = (T_inv, cam_K(cam), cam_dist(cam))
        _PROJ_CACHE[key] = cached
    T_cam_base, K, dist = cached
    p_cam = p_base @ T_cam_base[:3, :3].T + T_cam_base[:3, 3]
    uv, _ = cv2.projectPoints(p_cam.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, dist)
    return np.asarray(uv, dtype=np.float64).reshape(-1, 2), np.asarray(p_cam[:, 2], np.float64)


def undistort_to_normalized(cam: PerceptionCamera, uv: FloatArray) -> FloatArray:
    """Pixels (n, 2) to normalised image coordinates (n, 2) (z = 1 in the camera frame)."""
    uv = np.asarray(uv, dtype=float).reshape(-1, 1, 2)
    xy = cv2.undistortPoints(
        uv, cam_K(cam), cam_dist(cam),
        criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12),
    )
    return np.asarray(xy, dtype=float).reshape(-1, 2)


def pixel_rays_base(cam: PerceptionCamera, uv: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Back-project pixels (n, 2): camera centre (3,) and unit ray directions (n, 3), base frame."""
    xy = undistort_to_normalized(cam, uv)
    d_cam = np.column_stack([xy, np.ones(len(xy))])
    d_cam /= np.linalg.norm(d_cam, axis=1, keepdims=True)
    T = cam_T_base_cam(cam)
    return T[:3, 3].copy(), d_cam @ T[:3, :3].T
