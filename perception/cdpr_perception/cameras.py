"""The camera perception uses, and projection helpers on it.

Perception works on the rig's own camera type, :class:`cdpr_calib.camera_model.CameraModel`
(``PerceptionCamera`` is that class): ``name``, ``role`` (``'pose'`` | ``'stereo'``), ``K``
(3, 3), ``dist`` and ``model`` (its lens, :mod:`cdpr_calib.lens`: radtan, rational or
equidistant), ``resolution`` (w, h) px and ``T_base_cam`` (4, 4). Every projection and
back-projection below goes through the camera's lens model, so the equidistant (fisheye)
cameras are measured exactly as the pinhole ones. :func:`simple_camera` builds one from the
few values the synthetic generators of :mod:`cdpr_perception.synthetic` have.

Pixels follow the OpenCV convention: the centre of the top-left pixel is (0, 0).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cdpr_calib.camera_model import CameraModel
from cdpr_calib.lens import RADTAN, RATIONAL
from cdpr_core.types import FloatArray

PerceptionCamera = CameraModel
"""What perception reads from a calibrated camera: the rig's :class:`CameraModel`."""


def simple_camera(name: str, K: FloatArray, dist: FloatArray, resolution: tuple[int, int],
                  T_base_cam: FloatArray, role: str = "pose", pair: dict[str, Any] | None = None,
                  model: str = "opencv") -> CameraModel:  # fmt: skip
    """A :class:`CameraModel` from its intrinsics and pose; a stereo camera without ``pair``
    gets ``{"index": 0, "side": "left"}``."""
    if role == "stereo" and pair is None:
        pair = {"index": 0, "side": "left"}
    return CameraModel(name, role, pair, model, resolution, K, dist, T_base_cam)


def cam_K(cam: PerceptionCamera) -> FloatArray:
    """Camera matrix (3, 3) as float array."""
    return np.asarray(cam.K, dtype=float).reshape(3, 3)


def cam_dist(cam: PerceptionCamera) -> FloatArray:
    """Distortion for OpenCV's pinhole functions (``projectPoints``, ``solvePnP``...):
    ``k1 k2 p1 p2 k3`` (5,) of a radtan camera, the 8 coefficients of a rational one.

    Raises
    ------
    ValueError
        For an equidistant camera, which those functions cannot model: use the camera's
        lens (:meth:`CameraModel.project_cam`, :func:`ideal_pixels`) instead.
    """
    if cam.lens not in (RADTAN, RATIONAL):
        raise ValueError(f"camera '{cam.name}': the {cam.model} lens has no OpenCV pinhole "
                         "distortion; project through the camera's lens model")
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


_ProjKey = tuple[str, bytes, bytes, bytes]
_PROJ_CACHE: dict[_ProjKey, FloatArray] = {}


def _cam_from_base(cam: PerceptionCamera) -> FloatArray:
    """``T_cam_base`` (4, 4), cached on the camera's pose, intrinsics and lens (values, not
    the object's identity: a camera whose K or distortion changed is not served stale)."""
    T_base_cam = cam_T_base_cam(cam)
    key = (cam.model, T_base_cam.tobytes(), cam_K(cam).tobytes(),
           np.asarray(cam.dist, float).tobytes())
    cached = _PROJ_CACHE.get(key)
    if cached is None:
        if len(_PROJ_CACHE) > 256:
            _PROJ_CACHE.clear()
        cached = np.asarray(np.linalg.inv(T_base_cam), dtype=np.float64)
        _PROJ_CACHE[key] = cached
    return cached


def project_base(cam: PerceptionCamera, p_base: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Project base-frame points (n, 3) to pixels (n, 2) through the camera's lens; also return
    depths (n,) in m (along the optical axis; pixels of points with depth <= 0 are
    meaningless)."""
    p_base = np.asarray(p_base, dtype=float).reshape(-1, 3)
    T_cam_base = _cam_from_base(cam)
    p_cam = p_base @ T_cam_base[:3, :3].T + T_cam_base[:3, 3]
    uv = cam.lens.project(p_cam, cam_K(cam), np.asarray(cam.dist, float))
    return np.asarray(uv, dtype=np.float64).reshape(-1, 2), np.asarray(p_cam[:, 2], np.float64)


def undistort_to_normalized(cam: PerceptionCamera, uv: FloatArray) -> FloatArray:
    """Pixels (n, 2) to normalised image coordinates (n, 2) (z = 1 in the camera frame)."""
    return cam.lens.undistort(np.asarray(uv, dtype=float).reshape(-1, 2), cam_K(cam),
                              np.asarray(cam.dist, float))


def ideal_pixels(cam: PerceptionCamera, uv: FloatArray) -> FloatArray:
    """Pixels (n, 2) of the same rays in the distortion-free pinhole camera with the same
    ``K``: what OpenCV's pinhole functions (PnP) take, with zero distortion, for any lens."""
    xy = undistort_to_normalized(cam, uv)
    K = cam_K(cam)
    return np.column_stack([K[0, 0] * xy[:, 0] + K[0, 1] * xy[:, 1] + K[0, 2],
                            K[1, 1] * xy[:, 1] + K[1, 2]])

