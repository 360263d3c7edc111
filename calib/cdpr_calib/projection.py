"""Projection of known target points through a camera, with analytic Jacobians.

The bundle adjustment's measurement function: a point ``p_body`` fixed in a rigid body (a
board, the platform, or the base itself) is seen by a camera. With the body's pose
``T_base_body`` and the camera's pose ``T_base_cam``,

    p_cam = T_base_cam^-1 @ T_base_body @ p_body,      uv = project(p_cam; intrinsics),

where ``project`` is the camera's lens model (:mod:`cdpr_calib.lens`: radtan, rational or
equidistant, each exactly OpenCV's; pixel convention of OpenCV: the centre of the top-left
pixel is (0, 0)).

Intrinsics are the lens model's vector ``(fx, fy, cx, cy, *dist)``: 9 values for radtan
``(fx, fy, cx, cy, k1, k2, p1, p2, k3)`` (the default everywhere), 12 for rational, 8 for
equidistant.

Pose Jacobians are with respect to GTSAM's local coordinates of ``Pose3`` at the current value:
a perturbation ``xi = (omega, v)`` (rotation first) acts on the right, ``T <- T @ Exp(xi)``
(to first order this is what ``gtsam.Pose3.retract`` does, whichever chart GTSAM was built with).
"""

from __future__ import annotations

import numpy as np

from cdpr_core.geometry import skew
from cdpr_core.types import FloatArray

from .lens import RADTAN, LensModel, lens_for_intrinsics

N_INTRINSICS = RADTAN.n_intrinsics
"""Length of the radtan intrinsics vector (other lenses: :attr:`LensModel.n_intrinsics`)."""
INTRINSIC_NAMES = RADTAN.intrinsic_names


def intrinsics_to_K_dist(
    intr: FloatArray, lens: LensModel | None = None
) -> tuple[FloatArray, FloatArray]:
    """Split an intrinsics vector into ``K`` (3, 3) and ``dist`` (n_dist,); without ``lens``
    the model is the one with that many intrinsics (9 radtan, 12 rational, 8 equidistant)."""
    return (lens or lens_for_intrinsics(intr)).split(intr)


def K_dist_to_intrinsics(
    K: FloatArray, dist: FloatArray, lens: LensModel | None = None
) -> FloatArray:
    """Pack ``K`` (3, 3) and ``dist`` into the intrinsics vector of ``lens``; without ``lens``
    the radtan 9-vector (``dist`` zero-padded or cut to ``k1 k2 p1 p2 k3``)."""
    if lens is not None:
        return lens.pack(K, dist)
    d = np.zeros(5)
    dd = np.asarray(dist, dtype=float).ravel()[:5]
    d[: dd.size] = dd
    return np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], *d])


def project_cam(p_cam: FloatArray, intr: FloatArray, lens: LensModel = RADTAN) -> FloatArray:
    """Project camera-frame points ``p_cam`` (n, 3) [m] to pixels (n, 2)."""
    return lens.project(p_cam, *lens.split(intr))


def project_cam_with_jacobians(
    p_cam: FloatArray, intr: FloatArray, lens: LensModel = RADTAN
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Project ``p_cam`` (n, 3) and return ``uv`` (n, 2), d uv / d p_cam (n, 2, 3) and
    d uv / d intrinsics (n, 2, lens.n_intrinsics)."""
    return lens.project_with_jacobians(p_cam, *lens.split(intr))


def transform_points(T: FloatArray, p: FloatArray) -> FloatArray:
    """Apply the 4x4 transform ``T`` to points ``p`` (n, 3)."""
    return p @ T[:3, :3].T + T[:3, 3]


def observation_jacobians(
    T_base_cam: FloatArray,
    T_base_body: FloatArray,
    p_body: FloatArray,
    intr: FloatArray,
    lens: LensModel = RADTAN,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Predicted pixels of body points and their Jacobians.

    Parameters
    ----------
    T_base_cam, T_base_body : (4, 4)
        Camera and body poses in the base frame.
    p_body : (n, 3)
        Points in the body frame [m].
    intr : (lens.n_intrinsics,)
        Intrinsics ``(fx, fy, cx, cy, *dist)`` of ``lens``.
    lens : LensModel
        The camera's lens model (radtan by default).

    Returns
    -------
    uv : (n, 2)
        Predicted pixels.
    J_cam : (n, 2, 6)
        d uv / d xi_cam, right perturbation of ``T_base_cam``, ``xi = (omega, v)``.
    J_body : (n, 2, 6)
        d uv / d xi_body, right perturbation of ``T_base_body``.
    J_intr : (n, 2, lens.n_intrinsics)
        d uv / d intrinsics.
    """
    R_b = T_base_body[:3, :3]
    R_c = T_base_cam[:3, :3]
    p_base = transform_points(T_base_body, p_body)
    p_cam = (p_base - T_base_cam[:3, 3]) @ R_c
    uv, J_p, J_intr = project_cam_with_jacobians(p_cam, intr, lens)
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
