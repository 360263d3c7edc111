"""Sub-pixel chessboard saddles by point symmetry, batched over corners.

A chessboard X-junction is point-symmetric about its centre whatever the angle between its
lines, the perspective (locally affine at the scale of the disc) and any point-symmetric PSF,
so the saddle ``q`` minimises

.. math::

    E(q) = \\sum_{d \\in D} w(d)^2 \\, (I(q + d) - I(q - d))^2

over a half disc ``D`` of offsets (the other half gives the same terms), with Gaussian
weights ``w`` and ``I`` the bilinear interpolant of the image. Every corner is an independent
2-parameter problem, solved by a damped Gauss-Newton iteration on its 2 x 2 normal equations
(the kind of iteration ``cv2.cornerSubPix`` runs per corner in C), compiled with numba
(:mod:`cdpr_calib.saddle_kernel`); the Jacobian is the interpolant's central difference 0.5 px
either side (smooth across the bilinear interpolant's kinks at pixel boundaries). The
tests check each corner's result against ``scipy.optimize.least_squares`` (LM) on the same
residuals and Jacobian (:func:`_residuals_jacobian`). Stacking the corners into one
``least_squares`` call instead builds a dense ``(n m, 2 n)`` Jacobian: ~200x slower for a
board of 100 corners.

On rendered full-resolution cogiro-12 images it takes ChArUco corners from 0.32 px RMS
(``cornerSubPix``, median 0.094) to 0.039 px RMS (median 0.028).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from cdpr_calib.targets import BoardSpec
from cdpr_core.types import FloatArray


@dataclass(frozen=True)
class SaddleRefineOptions:
    """Options of :func:`refine_saddles`.

    Attributes
    ----------
    max_iterations : damped Gauss-Newton iterations at most.
    step_tol_px : a corner whose step is below this (px) has converged.
    max_step_px : a single step is clipped to this length (px).
    max_shift_frac : a corner that moved more than this fraction of the radius keeps its
        initial value (it left its saddle's basin).
    """

    max_iterations: int = 30
    step_tol_px: float = 1e-5
    max_step_px: float = 0.5
    max_shift_frac: float = 0.5


def _offsets(radius: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Half-disc offsets ``(dx, dy)`` (m,) of radius ``radius`` px and their weights (m,)."""
    r = np.arange(-radius, radius + 1, dtype=np.float64)
    dx, dy = np.meshgrid(r, r)
    half = ((dy > 0) | ((dy == 0) & (dx > 0))) & (dx**2 + dy**2 <= radius * radius)
    dx, dy = dx[half], dy[half]
    w = np.exp(-(dx**2 + dy**2) / (4.0 * (0.6 * radius) ** 2))
    return dx, dy, w


def _bilinear_with_gradient(img: FloatArray, x: FloatArray, y: FloatArray
                            ) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Bilinear interpolant of ``img`` (h, w) at pixel coordinates ``(x, y)`` (any shape) and
    its exact derivatives along x and y (coordinates clamped to the image)."""
    h, w = img.shape
    x = np.clip(x, 0.0, w - 1.000001)
    y = np.clip(y, 0.0, h - 1.000001)
    x0 = np.floor(x).astype(np.intp)
    y0 = np.floor(y).astype(np.intp)
    fx, fy = x - x0, y - y0
    flat = img.ravel()
    i00 = y0 * w + x0
    a, b = flat[i00], flat[i00 + 1]
    c, d = flat[i00 + w], flat[i00 + w + 1]
    top = a + fx * (b - a)
    bot = c + fx * (d - c)
    val = top + fy * (bot - top)
    gx = (1.0 - fy) * (b - a) + fy * (d - c)
    gy = bot - top
    return val, gx, gy


def _residuals_jacobian(img: FloatArray, q: FloatArray, dx: FloatArray, dy: FloatArray,
                        w: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Symmetry residuals (n, m) at corners ``q`` (n, 2) and their Jacobian (n, m, 2) by
    central differences of the interpolant 0.5 px either side (the derivative of the image
    box-filtered over one pixel: smooth across the interpolant's kinks at pixel boundaries,
    where the exact piecewise derivative stalls the iteration on small discs)."""
    x, y = q[:, :1], q[:, 1:]
    vp, _, _ = _bilinear_with_gradient(img, x + dx, y + dy)
    vm, _, _ = _bilinear_with_gradient(img, x - dx, y - dy)
    r = (vp - vm) * w

    def s(ox: FloatArray | float, oy: FloatArray | float) -> FloatArray:
        return _bilinear_with_gradient(img, x + ox, y + oy)[0]

    gx = s(dx + 0.5, dy) - s(dx - 0.5, dy) - s(-dx + 0.5, -dy) + s(-dx - 0.5, -dy)
    gy = s(dx, dy + 0.5) - s(dx, dy - 0.5) - s(-dx, -dy + 0.5) + s(-dx, -dy - 0.5)
    return r, np.stack([gx * w, gy * w], axis=-1)


def symmetry_cost(gray: NDArray[np.generic], uv: FloatArray, radius: int) -> FloatArray:
    """Point-symmetry cost ``E`` (n,) of the module docstring at the points ``uv`` (n, 2),
    px, OpenCV pixel convention."""
    img = np.asarray(gray, np.float64)
    dx, dy, w = _offsets(int(radius))
    r, _ = _residuals_jacobian(img, np.asarray(uv, np.float64).reshape(-1, 2), dx, dy, w)
    return np.asarray(np.sum(r * r, axis=1), np.float64)


def symmetry_score(gray: NDArray[np.generic], uv: FloatArray, radius: int) -> FloatArray:
    """Normalised asymmetry (n,) at the points ``uv`` (n, 2): the symmetry cost ``E`` of the
    module docstring over the weighted variance of the disc's grey values (both halves),
    ``E / sum_d w^2 ((I(q+d) - m)^2 + (I(q-d) - m)^2)``.

    0 for a perfectly point-symmetric neighbourhood, ~1 for an unrelated one (e.g. a point
    that converged onto a marker's bits); scale- and contrast-free.
    """
    from cdpr_calib.saddle_kernel import symmetry_kernel

    q = np.ascontiguousarray(np.asarray(uv, np.float64).reshape(-1, 2))
    if len(q) == 0:
        return np.zeros(0)
    img = np.asarray(gray)
    if img.ndim != 2:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    if img.dtype not in (np.uint8, np.float64):
        img = img.astype(np.float64)
    dx, dy, w = _offsets(int(radius))
    # compiled, on the image in place (the same bilinear interpolant, clamped to the image)
    return np.asarray(symmetry_kernel(img, q, dx, dy, w), np.float64)


def refine_saddles(gray: NDArray[np.generic], uv: FloatArray,
                   radius: int | NDArray[np.integer],
                   options: SaddleRefineOptions | None = None) -> FloatArray:
    """Refine chessboard saddles by point symmetry (see module docstring).

    Parameters
    ----------
    gray : (h, w) image (8-bit, or any real dtype: converted to float64).
    uv : (n, 2) initial corners (px, OpenCV convention: centre of the top-left pixel is
        (0, 0)), within ~1 px of the saddle.
    radius : disc radius (px), one for all corners or one each (n,); it should not reach
        beyond the squares around the corner.
    options : iteration options.

    Returns
    -------
    (n, 2) refined corners, px. A corner whose refinement moved more than
    ``options.max_shift_frac * radius`` keeps its initial value, as does one with a radius
    below 1.

    Notes
    -----
    The iteration runs corner by corner in a compiled kernel
    (:func:`cdpr_calib.saddle_kernel.refine_kernel`, the GIL released) on the image in place.
    """
    from cdpr_calib.saddle_kernel import refine_kernel

    opt = options or SaddleRefineOptions()
    uv = np.ascontiguousarray(np.asarray(uv, np.float64).reshape(-1, 2))
    n = len(uv)
    rad = np.broadcast_to(np.asarray(radius, np.int64), (n,)).copy()
    if n == 0:
        return uv.copy()
    img = np.asarray(gray)
    if img.ndim != 2:
        raise ValueError(f"refine_saddles needs a (h, w) grey image, got shape {img.shape}")
    if img.dtype != np.uint8:
        img = img.astype(np.float64)
    if img.shape[0] < 2 or img.shape[1] < 2:
        return uv.copy()
    return np.asarray(refine_kernel(np.ascontiguousarray(img), uv, rad, int(opt.max_iterations),
                                    float(opt.step_tol_px), float(opt.max_step_px),
                                    float(opt.max_shift_frac)), np.float64)


def is_saddle(gray: NDArray[np.generic], uv: FloatArray) -> NDArray[np.bool_]:
    """Whether the image smoothed with sigma = 1 px has a saddle (Hessian determinant < 0) at
    the pixel nearest each point of ``uv`` (n, 2); points within 4 px of the border: False."""
    uv = np.asarray(uv, np.float64).reshape(-1, 2)
    out = np.zeros(len(uv), dtype=bool)
    if len(uv) == 0:
        return out
    h, w = gray.shape[:2]
    xi = np.round(uv[:, 0]).astype(np.intp)
    yi = np.round(uv[:, 1]).astype(np.intp)
    ok = (xi >= 4) & (yi >= 4) & (xi < w - 4) & (yi < h - 4)
    if not ok.any():
        return out
    x0, y0 = int(xi[ok].min()) - 4, int(yi[ok].min()) - 4
    x1, y1 = int(xi[ok].max()) + 5, int(yi[ok].max()) + 5
    p = cv2.GaussianBlur(np.asarray(gray[y0:y1, x0:x1], np.float32), (9, 9), 1.0,
                         borderType=cv2.BORDER_REPLICATE)
    cx, cy = xi[ok] - x0, yi[ok] - y0
    c = p[cy, cx]
    dxx = p[cy, cx + 1] + p[cy, cx - 1] - 2 * c
    dyy = p[cy + 1, cx] + p[cy - 1, cx] - 2 * c
    dxy = 0.25 * (p[cy + 1, cx + 1] + p[cy - 1, cx - 1] - p[cy + 1, cx - 1] - p[cy - 1, cx + 1])
    out[ok] = dxx * dyy - dxy * dxy < 0
    return out


def saddle_radius(spacing_px: float, spec: BoardSpec, lo: int = 2, hi: int = 8,
                  rule: str = "margin") -> int:
    """Symmetry-disc radius (px) for a board whose corners are ``spacing_px`` apart in the
    image, in ``[lo, hi]``. ``rule="margin"``: the white margin between a saddle and the
    markers plus 1 px, at most a quarter of the spacing (the markers' bits beyond the margin
    are not symmetric). ``rule="border"``: the margin plus the markers' black border (one bit
    wide; the two marker squares of a saddle are point images of each other up to their
    bits) minus 0.5 px."""
    margin = 0.5 * (spec.square_m - spec.marker_m) / spec.square_m * spacing_px
    if rule == "border":
        bits = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec.dictionary)).markerSize
        border = spec.marker_m / (bits + 2) / spec.square_m * spacing_px
        return int(np.clip(np.floor(margin + border - 0.5), lo, hi))
    return int(np.clip(round(min(margin + 1.0, 0.25 * spacing_px)), lo, hi))


def min_spacing_px(uv: np.ndarray) -> float:
    """Smallest distance (px) between the corners ``uv`` (n, 2); inf for fewer than 2."""
    if len(uv) < 2:
        return float("inf")
    d = np.linalg.norm(uv[:, None, :] - uv[None, :, :], axis=2)
    d[d == 0] = np.inf
    return float(np.min(d))
