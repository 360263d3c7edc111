"""One camera of the rig: its lens model, intrinsics and pose, used by calibration, perception
and the renderer alike.

Conventions
-----------
- Pixels follow OpenCV: the centre of the top-left pixel is (0, 0), ``u`` to the right,
  ``v`` down. The camera frame has ``z`` forward along the optical axis, ``x`` right, ``y`` down.
- ``T_base_cam`` maps camera coordinates to the base frame: ``p_base = T_base_cam @ p_cam``.
- ``model`` names the lens (:mod:`cdpr_calib.lens`): ``opencv`` (radtan, ``dist = k1 k2 p1
  p2 k3``), ``rational`` (``k1 k2 p1 p2 k3 k4 k5 k6``) or ``equidistant`` (fisheye, ``k1 k2 k3
  k4``); the aliases of :data:`cdpr_calib.lens.ALIASES` (``radtan``, ``fisheye``,
  ``pinhole-equi`` ...) are accepted and stored under these names. Each acts on normalised
  coordinates ``(x, y) = (X/Z, Y/Z)`` exactly as OpenCV's ``projectPoints`` or
  ``fisheye.projectPoints``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from cdpr_core.types import FloatArray

from .lens import (
    RIG_MODELS,
    LensModel,
    LensModelError,
    distort_radtan,
    distort_radtan_jacobian,
    lens_model,
)

ROLES = ("pose", "stereo")
SIDES = ("left", "right")
MODELS = RIG_MODELS


class CameraModelError(ValueError):
    """A camera description is invalid; the message names the camera and the field."""


def _as_matrix(value: Any, shape: tuple[int, ...], what: str) -> FloatArray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise CameraModelError(f"{what} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise CameraModelError(f"{what} must be finite")
    return arr


distort_normalized = distort_radtan
"""OpenCV's k1 k2 p1 p2 k3 distortion of normalised coordinates (:func:`cdpr_calib.lens.
distort_radtan`)."""
distort_jacobian = distort_radtan_jacobian
"""Jacobian (n, 2, 2) of :func:`distort_normalized` with respect to the coordinates."""


@dataclass
class CameraModel:
    """A calibrated (or ground-truth) camera.

    Attributes
    ----------
    name : ``cam00`` .. ``cam11``.
    role : ``pose`` (watches the platform) or ``stereo`` (one side of a cable stereo pair).
    pair : ``None`` for pose cameras, else ``{"index": int, "side": "left" | "right"}``.
    model : lens model, ``opencv`` (radtan), ``rational`` or ``equidistant`` (aliases are
        stored under these names).
    resolution : ``(w, h)`` in pixels.
    K : (3, 3) intrinsic matrix, pixels.
    dist : (n_dist,) distortion of the lens model (5, 8 or 4 values, see :mod:`cdpr_calib.lens`).
    T_base_cam : (4, 4) camera pose in the base frame.
    cov_T_base_cam : optional (6, 6) covariance of ``T_base_cam`` over the base-frame left
        perturbation ``(dtheta (3, rad), dt (3, m))``: ``R_true = Exp(dtheta) R``,
        ``t_true = t + dt`` (same convention as the perception Measurement).
    cov_intrinsics : optional covariance over the intrinsics vector ``(fx, fy, cx, cy, *dist)``
        (:attr:`intrinsics`; 9 x 9 for radtan) in pixels and unitless distortion.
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
        try:
            self.model = lens_model(self.model).rig_model
        except LensModelError as exc:
            raise CameraModelError(f"{where}: field 'model': {exc}") from None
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
            n_dist = self.lens.n_dist
            self.dist = _as_matrix(np.asarray(self.dist, dtype=float).ravel(), (n_dist,),
                                   f"'dist' ({self.model} lens: "
                                   f"{' '.join(self.lens.dist_names)})")
            self.T_base_cam = _as_matrix(self.T_base_cam, (4, 4), "T_base_cam")
            if self.cov_T_base_cam is not None:
                self.cov_T_base_cam = _as_matrix(self.cov_T_base_cam, (6, 6), "cov_T_base_cam")
            if self.cov_intrinsics is not None:
                n = self.lens.n_intrinsics
                self.cov_intrinsics = _as_matrix(self.cov_intrinsics, (n, n), "cov_intrinsics")
        except CameraModelError as exc:
            raise CameraModelError(f"{where}: field {exc}") from None
        R = self.T_base_cam[:3, :3]
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) <= 0:
            raise CameraModelError(f"{where}: field 'T_base_cam' has no rotation block")
        if not np.allclose(self.T_base_cam[3], [0, 0, 0, 1]):
            raise CameraModelError(f"{where}: field 'T_base_cam' last row must be [0, 0, 0, 1]")
        if self.K[0, 0] <= 0 or self.K[1, 1] <= 0 or not np.allclose(self.K[2], [0, 0, 1]):
            raise CameraModelError(f"{where}: field 'K' must have fx, fy > 0 and last row 0 0 1")

    # ---- lens ---------------------------------------------------------------------------
    @property
    def lens(self) -> LensModel:
        """The lens model (:mod:`cdpr_calib.lens`)."""
        return lens_model(self.model)

    @property
    def intrinsics(self) -> FloatArray:
        """Intrinsics vector ``(fx, fy, cx, cy, *dist)`` (:attr:`LensModel.n_intrinsics`,)."""
        return self.lens.pack(self.K, self.dist)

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
        """Project base-frame points (n, 3) to pixels (n, 2) through the lens model.

        Points behind the camera give meaningless pixels: filter them with
        :meth:`points_in_front`.
        """
        p = np.atleast_2d(np.asarray(p_base, dtype=float))
        if p.shape[0] == 0:
            return np.zeros((0, 2))
        return self.project_cam(self.to_cam(p))

    def project_cam(self, p_cam: FloatArray) -> FloatArray:
        """Project camera-frame points (n, 3) (z > 0) to pixels (n, 2)."""
        p = np.ascontiguousarray(np.atleast_2d(np.asarray(p_cam, dtype=float)))
        if p.shape[0] == 0:
            return np.zeros((0, 2))
        return self.lens.project(p, self.K, self.dist)

    def project_cam_with_jacobians(
        self, p_cam: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Pixels (n, 2) of camera-frame points (n, 3), with d uv / d p_cam (n, 2, 3) and
        d uv / d :attr:`intrinsics` (n, 2, n_intrinsics)."""
        return self.lens.project_with_jacobians(np.atleast_2d(p_cam), self.K, self.dist)

    def undistort_normalized(self, uv: FloatArray, newton_steps: int = 3) -> FloatArray:
        """Undistorted normalised coordinates (n, 2) of pixels (n, 2).

        Starts from OpenCV's ``undistortPoints`` (``fisheye.undistortPoints`` for the
        equidistant lens; iterative, with termination criteria) and polishes with Newton steps
        on the forward model, so that re-projecting gives back ``uv`` to ~1e-9 px wherever the
        distortion is invertible (inside the image of a sane lens).
        """
        return self.lens.undistort(uv, self.K, self.dist, newton_steps)

    def pixel_rays_cam(self, uv: FloatArray) -> FloatArray:
        """Unit viewing rays (n, 3) in the camera frame of pixels ``uv`` (n, 2)."""
        return self.lens.rays(uv, self.K, self.dist)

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
