"""SO(3) and SE(3) helpers shared by calibration, perception and the servo.

Poses are 4x4 homogeneous matrices ``T_a_b`` mapping frame ``b`` to frame ``a``. The project
perturbs a pose in the **base frame** (a left perturbation about the body origin)::

    R' = Exp(dtheta) R,      t' = t + dt

with ``dtheta`` a base-frame rotation vector [rad] and ``dt`` a base-frame displacement of the
origin [m]. Two orderings of that 6-vector appear, and each has its own function:

- the servo's twist ``(v, omega)``, translation first (the paper's velocity screw):
  :func:`move_by_twist`;
- the measurement convention ``xi = (dtheta, dt)``, rotation first (the covariance of
  ``Measurement.T_base_platform`` and of a camera's extrinsics): :func:`retract_base`,
  :func:`pose_error_base`, and the covariance transports below.

GTSAM's ``Pose3`` uses the right (body-frame) chart ``T' = T Exp(xi_body)``, ``xi_body =
(omega, v)``; :func:`cov_base_from_body` and :func:`cov_body_from_base` convert covariances
between the two, :func:`cov_base_from_inverse_body` converts that of the inverse pose's chart.
Rotations go through scipy's ``Rotation`` (``Exp``, ``Log``, angles).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.spatial.transform import Rotation

from cdpr_core.types import FloatArray


def skew(v: ArrayLike) -> FloatArray:
    """Cross-product matrices ``[v]x`` with ``skew(a) @ b == a x b``.

    Parameters
    ----------
    v : array_like, (..., 3)
        One vector (3,) or a stack of them (n, 3) (any leading shape).

    Returns
    -------
    FloatArray, (..., 3, 3)
        ``(3, 3)`` for one vector, ``(n, 3, 3)`` for ``(n, 3)``.
    """
    a = np.asarray(v, dtype=float)
    if a.shape[-1:] != (3,):
        raise ValueError(f"skew needs vectors of 3 components, got shape {a.shape}")
    out = np.zeros((*a.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2] = -a[..., 2], a[..., 1]
    out[..., 1, 0], out[..., 1, 2] = a[..., 2], -a[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -a[..., 1], a[..., 0]
    return out


def rotation_angle(R: ArrayLike) -> float:
    """Angle [rad] of the rotation matrix ``R`` (3, 3), in [0, pi]."""
    return float(Rotation.from_matrix(np.asarray(R, dtype=float)).magnitude())


def move_by_twist(T: ArrayLike, twist_base: ArrayLike, dt_s: float = 1.0) -> FloatArray:
    """Pose after a constant base-frame twist held for ``dt_s``.

    Parameters
    ----------
    T : array_like, (4, 4)
        ``T_base_body``.
    twist_base : array_like, (6,)
        ``(v, omega)``: velocity of the body origin [m/s] and angular velocity [rad/s], both
        in the base frame (translation first, the servo's convention).
    dt_s : float
        Duration [s]; 1 makes ``twist_base`` a displacement ``(dt [m], dtheta [rad])``.

    Returns
    -------
    FloatArray, (4, 4)
        ``T'`` with ``R' = Exp(omega dt_s) R`` (a turn about the origin) and
        ``t' = t + v dt_s``.
    """
    T = np.asarray(T, dtype=float)
    tw = np.asarray(twist_base, dtype=float).reshape(6)
    out = np.array(T, dtype=float)
    out[:3, :3] = Rotation.from_rotvec(tw[3:] * dt_s).as_matrix() @ T[:3, :3]
    out[:3, 3] = T[:3, 3] + tw[:3] * dt_s
    return out


def retract_base(T: ArrayLike, xi: ArrayLike) -> FloatArray:
    """Base-frame retraction ``T' = (Exp(dtheta) R, t + dt)`` of ``xi = (dtheta, dt)`` (6,).

    Rotation first (the measurement convention); the inverse of :func:`pose_error_base`:
    ``retract_base(T, pose_error_base(T, T2)) == T2``.
    """
    x = np.asarray(xi, dtype=float).reshape(6)
    return move_by_twist(T, np.concatenate([x[3:], x[:3]]))


def pose_error_base(T_est: ArrayLike, T_true: ArrayLike) -> FloatArray:
    """Base-frame error ``xi = (dtheta, dt)`` (6,) with ``R_true = Exp(dtheta) R_est`` and
    ``t_true = t_est + dt`` [rad, m]: the chart of the project's pose covariances."""
    Te = np.asarray(T_est, dtype=float)
    Tt = np.asarray(T_true, dtype=float)
    dtheta = Rotation.from_matrix(Tt[:3, :3] @ Te[:3, :3].T).as_rotvec()
    return np.concatenate([dtheta, Tt[:3, 3] - Te[:3, 3]])


def rotation_translation_error(T_est: ArrayLike, T_true: ArrayLike) -> tuple[float, float]:
    """Rotation error [rad] (angle of ``R_est^T R_true``) and distance between the origins [m].

    The scalar summary of :func:`pose_error_base`: the angle is the norm of its ``dtheta``,
    the distance the norm of its ``dt``.
    """
    Te = np.asarray(T_est, dtype=float)
    Tt = np.asarray(T_true, dtype=float)
    return rotation_angle(Te[:3, :3].T @ Tt[:3, :3]), float(np.linalg.norm(Te[:3, 3] - Tt[:3, 3]))


def _blockdiag_R(R: FloatArray) -> FloatArray:
    A = np.zeros((6, 6))
    A[:3, :3] = R
    A[3:, 3:] = R
    return A


def cov_base_from_body(T: ArrayLike, cov_body: ArrayLike) -> FloatArray:
    """Base-frame covariance (6, 6) over ``(dtheta, dt)`` from a body-frame one.

    ``cov_body`` is over GTSAM's right chart of ``T`` (``T' = T Exp(omega, v)``, rotation
    first); to first order ``dtheta = R omega`` and ``dt = R v``, so the covariance is
    transported by ``blockdiag(R, R)``.
    """
    A = _blockdiag_R(np.asarray(T, dtype=float)[:3, :3])
    return A @ np.asarray(cov_body, dtype=float) @ A.T


def cov_body_from_base(T: ArrayLike, cov_base: ArrayLike) -> FloatArray:
    """Inverse of :func:`cov_base_from_body`: GTSAM right-chart covariance (6, 6) of ``T``."""
    A = _blockdiag_R(np.asarray(T, dtype=float)[:3, :3].T)
    return A @ np.asarray(cov_base, dtype=float) @ A.T


def cov_base_from_inverse_body(T: ArrayLike, cov_eta: ArrayLike) -> FloatArray:
    """Base-frame covariance (6, 6) of ``T`` from that of its inverse's right chart.

    ``cov_eta`` is the covariance of ``eta = (omega, v)`` with ``T^-1' = T^-1 Exp(eta)`` (a
    pose estimated as ``Y = T^-1``, e.g. ``T_platform_base``). To first order
    ``dtheta = -omega`` and ``dt = [t]x omega - v``; the signs cancel in the covariance, which
    is ``M cov_eta M^T`` with ``M = [[I, 0], [-[t]x, I]]``.
    """
    M = np.eye(6)
    M[3:, :3] = -skew(np.asarray(T, dtype=float)[:3, 3])
    return M @ np.asarray(cov_eta, dtype=float) @ M.T


def look_at(
    eye: ArrayLike,
    target: ArrayLike,
    *,
    up: ArrayLike = (0.0, 0.0, 1.0),
    x_hint: ArrayLike | None = None,
) -> FloatArray:
    """``T_base_cam`` (4, 4) of a camera at ``eye`` [m] whose optical axis points at ``target``.

    OpenCV camera axes: ``z`` forward, ``x`` right, ``y`` down in the image.

    Parameters
    ----------
    eye, target : array_like, (3,)
        Camera centre and the point it looks at, base frame [m].
    up : array_like, (3,)
        Base-frame up direction (default ``+z``): ``x = z x up`` (normalised), so ``up``
        appears upward in the image. When the optical axis is parallel to ``up`` the camera's
        ``x`` is the base ``x`` made orthogonal to the axis.
    x_hint : array_like, (3,), optional
        When given, the camera ``x`` axis is the component of ``x_hint`` orthogonal to the
        optical axis instead (``up`` is then unused).

    Returns
    -------
    FloatArray, (4, 4)
        A proper rigid transform (``det R = +1``).
    """
    eye_ = np.asarray(eye, dtype=float).reshape(3)
    z = np.asarray(target, dtype=float).reshape(3) - eye_
    nz = float(np.linalg.norm(z))
    if nz == 0.0:
        raise ValueError("look_at: eye and target are the same point")
    z = z / nz
    if x_hint is None:
        x = np.cross(z, np.asarray(up, dtype=float).reshape(3))
        if float(np.linalg.norm(x)) < 1e-6:
            x_hint = (1.0, 0.0, 0.0)
    if x_hint is not None:
        h = np.asarray(x_hint, dtype=float).reshape(3)
        x = h - z * float(h @ z)
    nx = float(np.linalg.norm(x))
    if nx < 1e-12:
        raise ValueError("look_at: x_hint is parallel to the optical axis")
    x = x / nx
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = eye_
    return T


__all__ = [
    "cov_base_from_body",
    "cov_base_from_inverse_body",
    "cov_body_from_base",
    "look_at",
    "move_by_twist",
    "pose_error_base",
    "retract_base",
    "rotation_angle",
    "rotation_translation_error",
    "skew",
]
