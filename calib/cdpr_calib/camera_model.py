"""One camera of the rig: OpenCV pinhole model with k1 k2 p1 p2 k3 distortion and its pose.

Conventions
-----------
- Pixels follow OpenCV: the centre of the top-left pixel is (0, 0), ``u`` to the right,
  ``v`` down. The camera frame has ``z`` forward along the optical axis, ``x`` right, ``y`` down.
- ``T_base_cam`` maps camera coordinates to the base frame: ``p_base = T_base_cam @ p_cam``.
- Distortion ``dist = (k1, k2, p1, p2, k3)`` acts on normalised coordinates
  ``(x, y) = (X/Z, Y/Z)`` exactly as in ``cv2.projectPoints``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from cdpr_core.types import FloatArray

ROLES = ("pose", "stereo")
SIDES = ("left", "right")
MODELS = ("opencv",)


class CameraModelError(ValueError):
    """A camera description is invalid; the message names the camera and the field."""


def _as_matrix(value: Any, shape: tuple[int, ...], what: str) -> FloatArray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise CameraModelError(f"{what} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise CameraModelError(f"{what} must be finite")
    return arr


def distort_normalized(xy: FloatArray, dist: FloatArray) -> FloatArray:
    """Apply OpenCV's k1 k2 p1 p2 k3 distortion to normalised coordinates.

    Parameters
    ----------
    xy : (n, 2) undistorted normalised coordinates ``(X/Z, Y/Z)``.
    dist : (5,) ``k1, k2, p1, p2, k3``.

    Returns
    -------
    (n, 2) distorted normalised coordinates (multiply by K to get pixels).
    """
    k1, k2, p1, p2, k3 = (float(v) for v in dist)
    x = xy[:, 0]
    y = xy[:, 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return np.stack([xd, yd], axis=1)


def distort_jacobian(xy: FloatArray, dist: FloatArray) -> FloatArray:
    """Jacobian of :func:`distort_normalized` with respect to ``xy``, shape (n, 2, 2)."""
    k1, k2, p1, p2, k3 = (float(v) for v in dist)
    x = xy[:, 0]
    y = xy[:, 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    dradial_dr2 = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3)
    J = np.empty((len(xy), 2, 2))
    J[:, 0, 0] = radial + x * dradial_dr2 * 2.0 * x + 2.0 * p1 * y + p2 * 6.0 * x
    J[:, 0, 1] = x * dradial_dr2 * 2.0 * y + 2.0 * p1 * x + p2 * 2.0 * y
    J[:, 1, 0] = y * dradial_dr2 * 2.0 * x + p1 * 2.0 * x + 2.0 * p2 * y
    J[:, 1, 1] = radial + y * dradial_dr2 * 2.0 * y + p1 * 6.0 * y + 2.0 * p2 * x
    return J


@dataclass
class CameraModel:
    """A calibrated (or ground-truth) camera.

    Attributes
    ----------
    name : ``cam00`` .. ``cam11``.
    role : ``pose`` (watches the platform) or ``stereo`` (one side of a cable stereo pair).
    pair : ``None`` for pose cameras, else ``{"index": int, "side": "left" | "right"}``.
    model : ``opencv`` (k1 k2 p1 p2 k3).
    resolution : ``(w, h)`` in pixels.
    K : (3, 3) intrinsic matrix, pixels.
    dist : (5,) ``k1, k2, p1, p2, k3``.
    T_base_cam : (4, 4) camera pose in the base frame.
    cov_T_base_cam : optional (6, 6) covariance of ``T_base_cam`` over the base-frame left
        perturbation ``(dtheta (3, rad), dt (3, m))``: ``R_true = Exp(dtheta) R``,
        ``t_true = t + dt`` (same convention as the perception Measurement).
    cov_intrinsics : optional (9, 9) covariance over ``(fx, fy, cx, cy, k1, k2, p1, p2, k3)``
        in pixels and unitless distortion.
    """

    name: str
    role: str
    pair: dict[str, Any] | None
    model: str
    resolution: tuple[int, int]
    K: FloatArray
    dist: FloatArray
    T_base_cam: FloatArray
    cov_T_base_cam: FloatArray | None = None
    cov_intrinsics: FloatArray | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        where = f"camera '{self.name}'"
        if self.role not in ROLES:
            raise CameraModelError(
                f"{where}: field 'role' must be one of {ROLES}, got {self.role!r}"
            )
        if self.model not in MODELS:
            raise CameraModelError(
                f"{where}: field 'model' must be one of {MODELS}, got {self.model!r}"
            )
        if self.pair is not None:
            if not isinstance(self.pair, dict) or set(self.pair) != {"index", "side"}:
                raise CameraModelError(f"{where}: field 'pair' must be null or {{index, side}}")
            if self.pair["side"] not in SIDES:
                raise CameraModelError(f"{where}: field 'pair.side' must be left or right")
            self.pair = {"index": int(self.pair["index"]), "side": str(self.pair["side"])}
        if self.role == "stereo" and self.pair is None:
            raise CameraModelError(f"{where}: a stereo camera needs field 'pair'")
        try:
            w, h = (int(v) for v in self.resolution)
        except (TypeError, ValueError):
            raise CameraModelError(f"{where}: field 'resolution' must be [w, h]") from None
        if w <= 0 or h <= 0:
            raise CameraModelError(f"{where}: field 'resolution' must be positive")
        self.resolution = (w, h)
        try:
            self.K = _as_matrix(self.K, (3, 3), "K")
            self.dist = _as_matrix(self.dist, (5,), "dist")
            self.T_base_cam = _as_matrix(self.T_base_cam, (4, 4), "T_base_cam")
            if self.cov_T_base_cam is not None:
                self.cov_T_base_cam = _as_matrix(self.cov_T_base_cam, (6, 6), "cov_T_base_cam")
            if self.cov_intrinsics is not None:
                self.cov_intrinsics = _as_matrix(self.cov_intrinsics, (9, 9), "cov_intrinsics")
        except CameraModelError as exc:
            raise CameraModelError(f"{where}: field {exc}") from None
        R = self.T_base_cam[:3, :3]
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) <= 0:
            raise CameraModelError(f"{where}: field 'T_base_cam' has no rotation block")
        if not np.allclose(self.T_base_cam[3], [0, 0, 0, 1]):
            raise CameraModelError(f"{where}: field 'T_base_cam' last row must be [0, 0, 0, 1]")
        if self.K[0, 0] <= 0 or self.K[1, 1] <= 0 or not np.allclose(self.K[2], [0, 0, 1]):
            raise CameraModelError(f"{where}: field 'K' must have fx, fy > 0 and last row 0 0 1")

    # ---- geometry ---------------------------------------------------------------------
    @property
    def width(self) -> int:
        """Image width, px."""
        return self.resolution[0]

    @property
    def height(self) -> int:
        """Image height, px."""
        return self.resolution[1]

    @property
    def T_cam_base(self) -> FloatArray:
        """Inverse pose: maps base coordinates to the camera frame, (4, 4)."""
        T = np.eye(4)
        R = self.T_base_cam[:3, :3]
        T[:3, :3] = R.T
        T[:3, 3] = -R.T @ self.T_base_cam[:3, 3]
        return T

    @property
    def center_base(self) -> FloatArray:
        """Optical centre in the base frame, (3,), m."""
        return np.array(self.T_base_cam[:3, 3], dtype=float)

    def to_cam(self, p_base: FloatArray) -> FloatArray:
        """Transform points (n, 3) from the base frame to the camera frame."""
        T = self.T_cam_base
        return np.asarray(p_base, float) @ T[:3, :3].T + T[:3, 3]

    def points_in_front(self, p_base: FloatArray) -> NDArray[np.bool_]:
        """Boolean (n,) mask: True where the point has positive depth in the camera frame."""
        return np.asarray(self.to_cam(np.atleast_2d(p_base))[:, 2] > 0.0)

    def project(self, p_base: FloatArray) -> FloatArray:
        """Project base-frame points (n, 3) to pixels (n, 2) with ``cv2.projectPoints``.

        Points behind the camera give meaningless pixels: filter them with
        :meth:`points_in_front`.
        """
        p = np.ascontiguousarray(np.atleast_2d(np.asarray(p_base, dtype=float)))
        if p.shape[0] == 0:
            return np.zeros((0, 2))
        T = self.T_cam_base
        rvec, _ = cv2.Rodrigues(T[:3, :3])
        uv, _ = cv2.projectPoints(p.reshape(-1, 1, 3), rvec, T[:3, 3], self.K, self.dist)
        return np.asarray(uv.reshape(-1, 2), dtype=float)

    def project_cam(self, p_cam: FloatArray) -> FloatArray:
        """Project camera-frame points (n, 3) (z > 0) to pixels (n, 2)."""
        p = np.ascontiguousarray(np.atleast_2d(np.asarray(p_cam, dtype=float)))
        if p.shape[0] == 0:
            return np.zeros((0, 2))
        uv, _ = cv2.projectPoints(p.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), self.K, self.dist)
        return np.asarray(uv.reshape(-1, 2), dtype=float)

    def undistort_normalized(self, uv: FloatArray, newton_steps: int = 3) -> FloatArray:
        """Undistorted normalised coordinates (n, 2) of pixels (n, 2).

        Starts from ``cv2.undistortPoints`` (iterative, with termination criteria) and polishes
        with Newton steps on the forward model, so that re-projecting gives back ``uv`` to
        ~1e-9 px wherever the distortion is invertible (inside the image of a sane lens).
        """
        uv = np.ascontiguousarray(np.atleast_2d(np.asarray(uv, dtype=float)))
        if uv.shape[0] == 0:
            return np.zeros((0, 2))
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
        xy_cv = cv2.undistortPoints(
            uv.reshape(-1, 1, 2), self.K, self.dist, None, None, None, criteria
        )
        xy: FloatArray = np.asarray(xy_cv, dtype=np.float64).reshape(-1, 2)
        fx, fy = self.K[0, 0], self.K[1, 1]
        cx, cy, skew = self.K[0, 2], self.K[1, 2], self.K[0, 1]
        yd_t = (uv[:, 1] - cy) / fy
        xd_t = (uv[:, 0] - cx - skew * yd_t) / fx
        target = np.stack([xd_t, yd_t], axis=1)
        res = np.linalg.norm(distort_normalized(xy, self.dist) - target, axis=1)
        for _ in range(newton_steps):
            todo = res > 1e-13
            if not np.any(todo):
                break
            sub = xy[todo]
            r = distort_normalized(sub, self.dist) - target[todo]
            J = distort_jacobian(sub, self.dist)
            det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
            ok = np.abs(det) > 1e-12
            step = np.zeros_like(sub)
            step[ok] = np.linalg.solve(J[ok], r[ok][:, :, None])[:, :, 0]
            cand = sub - step
            new_res = np.linalg.norm(distort_normalized(cand, self.dist) - target[todo], axis=1)
            better = new_res < res[todo]
            idx = np.flatnonzero(todo)[better]
            xy[idx] = cand[better]
            res[idx] = new_res[better]
        return xy

    def pixel_rays_cam(self, uv: FloatArray) -> FloatArray:
        """Unit viewing rays (n, 3) in the camera frame of pixels ``uv`` (n, 2)."""
        xy = self.undistort_normalized(uv)
        rays = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
        return np.asarray(rays / np.linalg.norm(rays, axis=1, keepdims=True))

    def pixel_rays_base(self, uv: FloatArray) -> FloatArray:
        """Unit viewing rays (n, 3) in the base frame (directions; origin :attr:`center_base`)."""
        return np.asarray(self.pixel_rays_cam(uv) @ self.T_base_cam[:3, :3].T)

    def in_image(self, uv: FloatArray, margin_px: float = 0.0) -> NDArray[np.bool_]:
        """Mask (n,) of pixels inside the image (OpenCV convention: [-0.5, w-0.5))."""
        uv = np.atleast_2d(uv)
        w, h = self.resolution
        return np.asarray(
            (uv[:, 0] >= -0.5 + margin_px)
            & (uv[:, 0] < w - 0.5 - margin_px)
            & (uv[:, 1] >= -0.5 + margin_px)
            & (uv[:, 1] < h - 0.5 - margin_px)
        )

    def scaled(self, factor: float) -> CameraModel:
        """The same camera with its resolution scaled by ``factor`` (OpenCV pixel convention).

        ``u' = factor (u + 0.5) - 0.5``; the new resolution is rounded, and the covariances
        are dropped.
        """
        if not factor > 0:
            raise CameraModelError(f"camera '{self.name}': scale factor must be > 0")
        w, h = self.resolution
        K = self.K.copy()
        K[0, 0] *= factor
        K[1, 1] *= factor
        K[0, 1] *= factor
        K[0, 2] = factor * (K[0, 2] + 0.5) - 0.5
        K[1, 2] = factor * (K[1, 2] + 0.5) - 0.5
        new_res = (max(1, round(w * factor)), max(1, round(h * factor)))
        return replace(
            self,
            K=K,
            resolution=new_res,
            cov_T_base_cam=None,
            cov_intrinsics=None,
            extra=dict(self.extra),
        )
