"""Projection of known target points through a camera, with analytic Jacobians.

The bundle adjustment's measurement function: a point ``p_body`` fixed in a rigid body (a
board, the platform, or the base itself) is seen by a camera. With the body's pose
``T_base_body`` and the camera's pose ``T_base_cam``,

    p_cam = T_base_cam^-1 @ T_base_body @ p_body,      uv = project(p_cam; intrinsics),

where ``project`` is OpenCV's pinhole model with distortion ``k1 k2 p1 p2 k3`` (pixel
convention of OpenCV: the centre of the top-left pixel is (0, 0)).

Intrinsics are a 9-vector ``(fx, fy, cx, cy, k1, k2, p1, p2, k3)``.

Pose Jacobians are with respect to GTSAM's local coordinates of ``Pose3`` at the current value:
a perturbation ``xi = (omega, v)`` (rotation first) acts on the right, ``T <- T @ Exp(xi)``
(to first order this is what ``gtsam.Pose3.retract`` does, whichever chart GTSAM was built with).
"""

from __future__ import annotations

import cv2
import numpy as np

from cdpr_core.geometry import skew
from cdpr_core.types import FloatArray

N_INTRINSICS = 9
INTRINSIC_NAMES = ("fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3")


def intrinsics_to_K_dist(intr: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Split a 9-vector of intrinsics into ``K`` (3, 3) and ``dist`` (5,)."""
    fx, fy, cx, cy = (float(v) for v in intr[:4])
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return K, np.asarray(intr[4:9], dtype=float).copy()


def K_dist_to_intrinsics(K: FloatArray, dist: FloatArray) -> FloatArray:
    """Pack ``K`` (3, 3) and ``dist`` (>= 5 values, k1 k2 p1 p2 k3 first) into the 9-vector."""
    d = np.zeros(5)
    dd = np.asarray(dist, dtype=float).ravel()[:5]
    d[: dd.size] = dd
    return np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], *d])


def project_cam(p_cam: FloatArray, intr: FloatArray) -> FloatArray:
    """Project camera-frame points ``p_cam`` (n, 3) [m] to pixels (n, 2)."""
    K, dist = intrinsics_to_K_dist(intr)
    uv, _ = cv2.projectPoints(
        np.ascontiguousarray(p_cam, dtype=float).reshape(-1, 1, 3),
        np.zeros(3),
        np.zeros(3),
        K,
        dist,
    )
    return np.asarray(uv, dtype=float).reshape(-1, 2)


def project_cam_with_jacobians(
    p_cam: FloatArray, intr: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Project ``p_cam`` (n, 3) and return ``uv`` (n, 2), d uv / d p_cam (n, 2, 3) and
    d uv / d intrinsics (n, 2, 9)."""
    K, dist = intrinsics_to_K_dist(intr)
    uv, J = cv2.projectPoints(
        np.ascontiguousarray(p_cam, dtype=float).reshape(-1, 1, 3),
        np.zeros(3),
        np.zeros(3),
        K,
        dist,
    )
    n = len(p_cam)
    J = J.reshape(n, 2, -1)
    # OpenCV's columns: rvec (3), tvec (3), f (2), c (2), dist (5).
    J_p = J[:, :, 3:6]
    J_intr = J[:, :, 6:15]
    return (
        np.asarray(uv, dtype=float).reshape(n, 2),
        np.ascontiguousarray(J_p, dtype=float),
        np.ascontiguousarray(J_intr, dtype=float),
    )


def transform_points(T: FloatArray, p: FloatArray) -> FloatArray:
    """Apply the 4x4 transform ``T`` to points ``p`` (n, 3)."""
    return p @ T[:3, :3].T + T[:3, 3]


def observation_jacobians(
    T_base_cam: FloatArray,
    T_base_body: FloatArray,
    p_body: FloatArray,
    intr: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Predicted pixels of body points and their Jacobians.

    Parameters
    ----------
    T_base_cam, T_base_body : (4, 4)
        Camera and body poses in the base frame.
    p_body : (n, 3)
        Points in the body frame [m].
    intr : (9,)
        Intrinsics ``(fx, fy, cx, cy, k1, k2, p1, p2, k3)``.

    Returns
    -------
    uv : (n, 2)
        Predicted pixels.
    J_cam : (n, 2, 6)
        d uv / d xi_cam, right perturbation of ``T_base_cam``, ``xi = (omega, v)``.
    J_body : (n, 2, 6)
        d uv / d xi_body, right perturbation of ``T_base_body``.
    J_intr : (n, 2, 9)
        d uv / d intrinsics.
    """
    R_b = T_base_body[:3, :3]
    R_c = T_base_cam[:3, :3]
    p_base = transform_points(T_base_body, p_body)
    p_cam = (p_base - T_base_cam[:3, 3]) @ R_c
    uv, J_p, J_intr = project_cam_with_jacobians(p_cam, intr)
    n = len(p_body)
    # camera: p_cam' = p_cam - omega x p_cam - v
    dpc_dcam = np.empty((n, 3, 6))
    dpc_dcam[:, :, :3] = skew(p_cam)
    dpc_dcam[:, :, 3:] = -np.eye(3)
    # body: p_base' = R_b (p_body + omega x p_body + v) + t_b, then p_cam = R_c^T (p_base - t_c)
    RcT_Rb = R_c.T @ R_b
    dpc_dbody = np.empty((n, 3, 6))
    dpc_dbody[:, :, :3] = -RcT_Rb @ skew(p_body)
    dpc_dbody[:, :, 3:] = RcT_Rb
    J_cam = J_p @ dpc_dcam
    J_body = J_p @ dpc_dbody
    return uv, J_cam, J_body, J_intr
