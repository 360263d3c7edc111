"""Lens models behind one interface: pinhole-radtan, OpenCV rational, pinhole-equidistant.

Every model maps a point ``p_cam = (X, Y, Z)`` of the camera frame (``z`` forward, ``x``
right, ``y`` down, ``Z > 0``) to a pixel ``uv`` (OpenCV convention: the centre of the top-left
pixel is (0, 0)) through the normalised coordinates ``(x, y) = (X / Z, Y / Z)``, a distortion
``(x, y) -> (x_d, y_d)`` and the camera matrix::

    u = fx x_d + cx,     v = fy y_d + cy.

The distortions are exactly OpenCV's:

``radtan`` (``dist = k1 k2 p1 p2 k3``, ``cv2.projectPoints``; Kalibr's ``pinhole-radtan`` has
    ``k1 k2 p1 p2`` and ``k3 = 0``; COLMAP ``OPENCV``)
``rational`` (``dist = k1 k2 p1 p2 k3 k4 k5 k6``, ``cv2.projectPoints`` with eight coefficients;
    COLMAP ``FULL_OPENCV``): radial factor ``(1 + k1 r^2 + k2 r^4 + k3 r^6) / (1 + k4 r^2 +
    k5 r^4 + k6 r^6)``
``equidistant`` (``dist = k1 k2 k3 k4``, ``cv2.fisheye.projectPoints``; Kalibr's
    ``pinhole-equi``, COLMAP ``OPENCV_FISHEYE``): with ``r = |(x, y)|`` and ``theta =
    atan(r)``, ``theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8)``
    and ``(x_d, y_d) = (theta_d / r) (x, y)``.

Intrinsics as one vector (the bundle adjustment's unknowns): ``(fx, fy, cx, cy, *dist)``, 9, 12
and 8 values. Jacobians are OpenCV's (``projectPoints`` returns them); the tests check them
against central finite differences. Undistortion starts from OpenCV's ``undistortPoints`` (or
``fisheye.undistortPoints``) and is polished by Newton steps on the forward model, so that
re-projecting gives the pixel back to ~1e-9 px wherever the lens is invertible.

The skew ``K[0, 1]`` is not part of the models (OpenCV's projection ignores it); a camera
matrix is read through ``fx, fy, cx, cy`` only.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import cv2
import numpy as np

from cdpr_core.types import FloatArray

_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)


class LensModelError(ValueError):
    """Unknown lens model name or distortion of the wrong size."""


def camera_matrix(fx: float, fy: float, cx: float, cy: float) -> FloatArray:
    """The (3, 3) camera matrix of ``fx fy cx cy`` [px] (no skew)."""
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def distort_radtan(xy: FloatArray, dist: FloatArray) -> FloatArray:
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


def distort_radtan_jacobian(xy: FloatArray, dist: FloatArray) -> FloatArray:
    """Jacobian of :func:`distort_radtan` with respect to ``xy``, shape (n, 2, 2)."""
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


def _points(p: FloatArray, cols: int) -> FloatArray:
    return np.ascontiguousarray(np.asarray(p, dtype=np.float64).reshape(-1, cols))


class LensModel(ABC):
    """One lens model (see the module docstring); instances are stateless singletons.

    Attributes
    ----------
    name : canonical name (``radtan``, ``rational``, ``equidistant``).
    rig_model : the value of the ``model`` field in ``rig.yaml`` (``opencv`` for radtan).
    dist_names : names of the distortion coefficients, in order.
    kalibr : Kalibr's ``camera_model`` / ``distortion_model`` pair, or None.
    colmap : COLMAP camera model name.
    """

    name: ClassVar[str]
    rig_model: ClassVar[str]
    dist_names: ClassVar[tuple[str, ...]]
    kalibr: ClassVar[tuple[str, str] | None]
    colmap: ClassVar[str]

    @property
    def n_dist(self) -> int:
        """Number of distortion coefficients."""
        return len(self.dist_names)

    @property
    def n_intrinsics(self) -> int:
        """Length of the intrinsics vector ``(fx, fy, cx, cy, *dist)``."""
        return 4 + self.n_dist

    @property
    def intrinsic_names(self) -> tuple[str, ...]:
        """Names of the intrinsics vector's entries."""
        return ("fx", "fy", "cx", "cy", *self.dist_names)

    def check_dist(self, dist: object, where: str = "dist") -> FloatArray:
        """``dist`` as a finite (n_dist,) float array, or :class:`LensModelError` naming
        ``where``, the model and the sizes."""
        d = np.asarray(dist, dtype=float).ravel()
        if d.size != self.n_dist:
            raise LensModelError(
                f"{where}: the {self.rig_model} lens needs {self.n_dist} distortion "
                f"coefficients ({' '.join(self.dist_names)}), got {d.size}"
            )
        if not np.all(np.isfinite(d)):
            raise LensModelError(f"{where}: distortion coefficients must be finite")
        return d

    def split(self, intr: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Intrinsics vector -> ``K`` (3, 3) and ``dist`` (n_dist,)."""
        intr = np.asarray(intr, dtype=float).ravel()
        if intr.size != self.n_intrinsics:
            raise LensModelError(
                f"the {self.rig_model} lens has {self.n_intrinsics} intrinsics "
                f"({' '.join(self.intrinsic_names)}), got {intr.size}"
            )
        return camera_matrix(*(float(v) for v in intr[:4])), intr[4:].copy()

    def pack(self, K: FloatArray, dist: FloatArray) -> FloatArray:
        """``K`` (3, 3) and ``dist`` -> intrinsics vector (n_intrinsics,)."""
        K = np.asarray(K, dtype=float)
        return np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], *self.check_dist(dist)])

    @abstractmethod
    def project(self, p_cam: FloatArray, K: FloatArray, dist: FloatArray) -> FloatArray:
        """Pixels (n, 2) of camera-frame points ``p_cam`` (n, 3) [m], ``Z > 0``."""

    def project_with_jacobians(
        self, p_cam: FloatArray, K: FloatArray, dist: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Pixels (n, 2), d uv / d p_cam (n, 2, 3) [px / m] and d uv / d intrinsics
        (n, 2, n_intrinsics) in the order ``(fx, fy, cx, cy, *dist)``."""
        p = _points(p_cam, 3)
        if len(p) == 0:
            return np.zeros((0, 2)), np.zeros((0, 2, 3)), np.zeros((0, 2, self.n_intrinsics))
        return self._project_with_jacobians(p, np.asarray(K, float), np.asarray(dist, float))

    @abstractmethod
    def _project_with_jacobians(
        self, p: FloatArray, K: FloatArray, dist: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """:meth:`project_with_jacobians` of n >= 1 points (n, 3)."""

    @abstractmethod
    def _undistort_start(self, uv: FloatArray, K: FloatArray, dist: FloatArray) -> FloatArray:
        """OpenCV's undistortion of pixels (n, 2) to normalised coordinates (n, 2)."""

    def undistort(self, uv: FloatArray, K: FloatArray, dist: FloatArray,
                  newton_steps: int = 3) -> FloatArray:
        """Normalised coordinates ``(X/Z, Y/Z)`` (n, 2) of pixels ``uv`` (n, 2).

        OpenCV's undistortion polished by Newton steps on :meth:`project` (a step is kept only
        where it lowers the reprojection error).
        """
        uv = _points(uv, 2)
        if len(uv) == 0:
            return np.zeros((0, 2))
        xy = self._undistort_start(uv, K, dist)
        res = self._residual(xy, uv, K, dist)
        for _ in range(newton_steps):
            todo = np.flatnonzero(np.linalg.norm(res, axis=1) > 1e-9)
            if todo.size == 0:
                break
            p = np.column_stack([xy[todo], np.ones(todo.size)])
            _, J_p, _ = self.project_with_jacobians(p, K, dist)
            J = J_p[:, :, :2]  # Z = 1: d uv / d (x, y)
            det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
            ok = np.abs(det) > 1e-12
            step = np.zeros((todo.size, 2))
            step[ok] = np.linalg.solve(J[ok], res[todo][ok][:, :, None])[:, :, 0]
            cand = xy[todo] - step
            new_res = self._residual(cand, uv[todo], K, dist)
            better = np.linalg.norm(new_res, axis=1) < np.linalg.norm(res[todo], axis=1)
            xy[todo[better]] = cand[better]
            res[todo[better]] = new_res[better]
        return xy

    def _residual(self, xy: FloatArray, uv: FloatArray, K: FloatArray,
                  dist: FloatArray) -> FloatArray:
        return self.project(np.column_stack([xy, np.ones(len(xy))]), K, dist) - uv

    def rays(self, uv: FloatArray, K: FloatArray, dist: FloatArray) -> FloatArray:
        """Unit viewing rays (n, 3) in the camera frame of pixels ``uv`` (n, 2)."""
        xy = self.undistort(uv, K, dist)
        r = np.column_stack([xy, np.ones(len(xy))])
        return np.asarray(r / np.linalg.norm(r, axis=1, keepdims=True))


class _OpenCVPinhole(LensModel):
    """radtan and rational: ``cv2.projectPoints`` with 5 or 8 coefficients."""

    def project(self, p_cam: FloatArray, K: FloatArray, dist: FloatArray) -> FloatArray:
        p = _points(p_cam, 3)
        if len(p) == 0:
            return np.zeros((0, 2))
        uv, _ = cv2.projectPoints(p.reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                  np.asarray(K, float), np.asarray(dist, float))
        return np.asarray(uv, dtype=np.float64).reshape(-1, 2)

    def _project_with_jacobians(
        self, p: FloatArray, K: FloatArray, dist: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        n = len(p)
        uv, J = cv2.projectPoints(p.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, dist)
        J = J.reshape(n, 2, -1)
        # OpenCV's columns: rvec (3), tvec (3), f (2), c (2), dist (n_dist).
        return (
            np.asarray(uv, dtype=np.float64).reshape(n, 2),
            np.ascontiguousarray(J[:, :, 3:6], dtype=np.float64),
            np.ascontiguousarray(J[:, :, 6 : 6 + self.n_intrinsics], dtype=np.float64),
        )

    def _undistort_start(self, uv: FloatArray, K: FloatArray, dist: FloatArray) -> FloatArray:
        xy = cv2.undistortPoints(uv.reshape(-1, 1, 2), np.asarray(K, float),
                                 np.asarray(dist, float), None, None, None, _UNDISTORT_CRITERIA)
        return np.asarray(xy, dtype=np.float64).reshape(-1, 2)


class RadTan(_OpenCVPinhole):
    """Pinhole with OpenCV's radial-tangential distortion ``k1 k2 p1 p2 k3``."""

    name = "radtan"
    rig_model = "opencv"
    dist_names = ("k1", "k2", "p1", "p2", "k3")
    kalibr = ("pinhole", "radtan")
    colmap = "OPENCV"

    def undistort(self, uv: FloatArray, K: FloatArray, dist: FloatArray,
                  newton_steps: int = 3) -> FloatArray:
        """Normalised coordinates (n, 2) of pixels (n, 2) (see :meth:`LensModel.undistort`);
        the Newton steps use the closed-form distortion Jacobian and honour the skew of
        ``K``."""
        uv = _points(uv, 2)
        if len(uv) == 0:
            return np.zeros((0, 2))
        K = np.asarray(K, dtype=float)
        dist = np.asarray(dist, dtype=float)
        xy = self._undistort_start(uv, K, dist)
        fx, fy = K[0, 0], K[1, 1]
        cx, cy, skew = K[0, 2], K[1, 2], K[0, 1]
        yd_t = (uv[:, 1] - cy) / fy
        xd_t = (uv[:, 0] - cx - skew * yd_t) / fx
        target = np.stack([xd_t, yd_t], axis=1)
        res = np.linalg.norm(distort_radtan(xy, dist) - target, axis=1)
        for _ in range(newton_steps):
            todo = res > 1e-13
            if not np.any(todo):
                break
            sub = xy[todo]
            r = distort_radtan(sub, dist) - target[todo]
            J = distort_radtan_jacobian(sub, dist)
            det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
            ok = np.abs(det) > 1e-12
            step = np.zeros_like(sub)
            step[ok] = np.linalg.solve(J[ok], r[ok][:, :, None])[:, :, 0]
            cand = sub - step
            new_res = np.linalg.norm(distort_radtan(cand, dist) - target[todo], axis=1)
            better = new_res < res[todo]
            idx = np.flatnonzero(todo)[better]
            xy[idx] = cand[better]
            res[idx] = new_res[better]
        return xy


class Rational(_OpenCVPinhole):
    """Pinhole with OpenCV's rational distortion ``k1 k2 p1 p2 k3 k4 k5 k6``."""

    name = "rational"
    rig_model = "rational"
    dist_names = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")
    kalibr = None
    colmap = "FULL_OPENCV"


class Equidistant(LensModel):
    """Pinhole-equidistant (OpenCV fisheye, Kalibr ``pinhole-equi``), ``k1 k2 k3 k4``."""

    name = "equidistant"
    rig_model = "equidistant"
    dist_names = ("k1", "k2", "k3", "k4")
    kalibr = ("pinhole", "equidistant")
    colmap = "OPENCV_FISHEYE"

    def project(self, p_cam: FloatArray, K: FloatArray, dist: FloatArray) -> FloatArray:
        return self.project_with_jacobians(p_cam, K, dist)[0]

    def _project_with_jacobians(
        self, p: FloatArray, K: FloatArray, dist: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        n = len(p)
        Kc = camera_matrix(K[0][0], K[1][1], K[0][2], K[1][2])
        uv, J = cv2.fisheye.projectPoints(p.reshape(-1, 1, 3), np.zeros((1, 1, 3)),
                                          np.zeros((1, 1, 3)), Kc, dist)
        J = np.asarray(J, dtype=np.float64).reshape(n, 2, 15)
        # OpenCV's columns: f (2), c (2), k (4), rvec (3), tvec (3), alpha (1).
        return (
            np.asarray(uv, dtype=np.float64).reshape(n, 2),
            np.ascontiguousarray(J[:, :, 11:14]),
            np.ascontiguousarray(J[:, :, 0:8]),
        )

    def _undistort_start(self, uv: FloatArray, K: FloatArray, dist: FloatArray) -> FloatArray:
        Kc = camera_matrix(K[0][0], K[1][1], K[0][2], K[1][2])
        xy = cv2.fisheye.undistortPoints(uv.reshape(-1, 1, 2), Kc, np.asarray(dist, float),
                                         criteria=_UNDISTORT_CRITERIA)
        return np.asarray(xy, dtype=np.float64).reshape(-1, 2)


RADTAN = RadTan()
RATIONAL = Rational()
EQUIDISTANT = Equidistant()
LENS_MODELS: tuple[LensModel, ...] = (RADTAN, RATIONAL, EQUIDISTANT)

ALIASES: dict[str, LensModel] = {
    "opencv": RADTAN,
    "radtan": RADTAN,
    "pinhole-radtan": RADTAN,
    "rational": RATIONAL,
    "opencv-rational": RATIONAL,
    "full_opencv": RATIONAL,
    "equidistant": EQUIDISTANT,
    "equi": EQUIDISTANT,
    "fisheye": EQUIDISTANT,
    "pinhole-equi": EQUIDISTANT,
    "opencv_fisheye": EQUIDISTANT,
}
"""Accepted spellings of each model (lower case) in files and on the command line."""

RIG_MODELS = tuple(m.rig_model for m in LENS_MODELS)
"""Canonical ``model`` values of ``rig.yaml``."""


def lens_model(name: str | LensModel) -> LensModel:
    """The lens model called ``name`` (any of :data:`ALIASES`, case-insensitive).

    Raises
    ------
    LensModelError
        Unknown name; the message lists the accepted ones.
    """
    if isinstance(name, LensModel):
        return name
    model = ALIASES.get(str(name).strip().lower())
    if model is None:
        raise LensModelError(
            f"unknown lens model {name!r}; use one of {', '.join(sorted(ALIASES))}"
        )
    return model


def lens_for_intrinsics(intr: FloatArray) -> LensModel:
    """The model whose intrinsics vector has the length of ``intr`` (9, 12 or 8)."""
    n = int(np.asarray(intr).size)
    for m in LENS_MODELS:
        if m.n_intrinsics == n:
            return m
    raise LensModelError(f"no lens model has {n} intrinsics (radtan 9, rational 12, "
                         "equidistant 8)")


__all__ = [
    "ALIASES",
    "EQUIDISTANT",
    "LENS_MODELS",
    "RADTAN",
    "RATIONAL",
    "RIG_MODELS",
    "Equidistant",
    "LensModel",
    "LensModelError",
    "RadTan",
    "Rational",
    "camera_matrix",
    "distort_radtan",
    "distort_radtan_jacobian",
    "lens_for_intrinsics",
    "lens_model",
]
