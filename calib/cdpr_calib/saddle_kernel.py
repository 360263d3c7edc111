"""Compiled per-corner iteration of :func:`cdpr_calib.saddle_refine.refine_saddles` and the
per-corner :func:`cdpr_calib.saddle_refine.symmetry_score` (numba, ``nogil``, cached on disk).

The same damped Gauss-Newton iteration as the module's numpy formulation (same residuals, same
central-difference Jacobian 0.5 px either side, same damping schedule and stopping rules), run
corner by corner on the image in place: no float copy of the image, no per-iteration array
overhead, and the GIL released so that detection threads run in parallel. Compiled on first
use and cached (``cache=True``); :func:`warm_up` compiles at a chosen time.
"""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray


@numba.njit(cache=True, nogil=True, inline="always")
def _bilinear(img: NDArray[np.generic], x: float, y: float) -> float:  # pragma: no cover
    """Bilinear interpolant of ``img`` at ``(x, y)`` px, clamped to the image."""
    h, w = img.shape
    if x < 0.0:
        x = 0.0
    elif x > w - 1.000001:
        x = w - 1.000001
    if y < 0.0:
        y = 0.0
    elif y > h - 1.000001:
        y = h - 1.000001
    x0 = int(np.floor(x))
    y0 = int(np.floor(y))
    fx = x - x0
    fy = y - y0
    a = float(img[y0, x0])
    b = float(img[y0, x0 + 1])
    c = float(img[y0 + 1, x0])
    d = float(img[y0 + 1, x0 + 1])
    top = a + fx * (b - a)
    bot = c + fx * (d - c)
    return top + fy * (bot - top)


@numba.njit(cache=True, nogil=True)
def _normal_equations(img: NDArray[np.generic], qx: float, qy: float, dx: NDArray[np.float64],
                      dy: NDArray[np.float64], w: NDArray[np.float64]
                      ) -> tuple[float, float, float, float, float, float]:  # pragma: no cover
    """Cost, ``J^T J`` (h00, h01, h11) and ``J^T r`` (g0, g1) of one corner at ``(qx, qy)``."""
    cost = h00 = h01 = h11 = g0 = g1 = 0.0
    for k in range(dx.shape[0]):
        ox, oy, wk = dx[k], dy[k], w[k]
        r = wk * (_bilinear(img, qx + ox, qy + oy) - _bilinear(img, qx - ox, qy - oy))
        gx = wk * (_bilinear(img, qx + ox + 0.5, qy + oy) - _bilinear(img, qx + ox - 0.5, qy + oy)
                   - _bilinear(img, qx - ox + 0.5, qy - oy)
                   + _bilinear(img, qx - ox - 0.5, qy - oy))
        gy = wk * (_bilinear(img, qx + ox, qy + oy + 0.5) - _bilinear(img, qx + ox, qy + oy - 0.5)
                   - _bilinear(img, qx - ox, qy - oy + 0.5)
                   + _bilinear(img, qx - ox, qy - oy - 0.5))
        cost += r * r
        h00 += gx * gx
        h01 += gx * gy
        h11 += gy * gy
        g0 += gx * r
        g1 += gy * r
    return cost, h00, h01, h11, g0, g1


@numba.njit(cache=True, nogil=True)
def refine_kernel(img: NDArray[np.generic], uv: NDArray[np.float64],
                  radius: NDArray[np.int64], max_iterations: int, step_tol_px: float,
                  max_step_px: float, max_shift_frac: float
                  ) -> NDArray[np.float64]:  # pragma: no cover - compiled
    """Refined corners (n, 2) px of the starts ``uv`` (n, 2) with disc radii ``radius`` (n,)
    (see :func:`cdpr_calib.saddle_refine.refine_saddles`)."""
    n = uv.shape[0]
    out = uv.copy()
    for k in range(n):
        rad = radius[k]
        if rad < 1:
            continue
        # half-disc offsets and weights (same order as saddle_refine._offsets)
        m = 0
        for iy in range(-rad, rad + 1):
            for ix in range(-rad, rad + 1):
                if (iy > 0 or (iy == 0 and ix > 0)) and ix * ix + iy * iy <= rad * rad:
                    m += 1
        dx = np.empty(m)
        dy = np.empty(m)
        w = np.empty(m)
        j = 0
        s2 = 4.0 * (0.6 * rad) ** 2
        for iy in range(-rad, rad + 1):
            for ix in range(-rad, rad + 1):
                if (iy > 0 or (iy == 0 and ix > 0)) and ix * ix + iy * iy <= rad * rad:
                    dx[j] = ix
                    dy[j] = iy
                    w[j] = np.exp(-(ix * ix + iy * iy) / s2)
                    j += 1
        x0, y0 = uv[k, 0], uv[k, 1]
        qx, qy = x0, y0
        cost, h00, h01, h11, g0, g1 = _normal_equations(img, qx, qy, dx, dy, w)
        lam = 1e-3
        for _ in range(max_iterations):
            scale = max(0.5 * (h00 + h11), 1e-12)
            a00 = h00 + lam * scale
            a11 = h11 + lam * scale
            det = a00 * a11 - h01 * h01
            if det == 0.0:
                break
            sx = -(a11 * g0 - h01 * g1) / det
            sy = -(a00 * g1 - h01 * g0) / det
            norm = np.sqrt(sx * sx + sy * sy)
            if norm > max_step_px:
                sx *= max_step_px / norm
                sy *= max_step_px / norm
            nx, ny = qx + sx, qy + sy
            c2, n00, n01, n11, ng0, ng1 = _normal_equations(img, nx, ny, dx, dy, w)
            if c2 <= cost:
                qx, qy = nx, ny
                cost, h00, h01, h11, g0, g1 = c2, n00, n01, n11, ng0, ng1
                lam = max(lam / 3.0, 1e-7)
                if norm < step_tol_px:
                    break
            else:
                lam *= 4.0
                if lam > 1e6:
                    break
        if np.sqrt((qx - x0) ** 2 + (qy - y0) ** 2) <= max_shift_frac * rad:
            out[k, 0] = qx
            out[k, 1] = qy
    return out


@numba.njit(cache=True, nogil=True)
def symmetry_kernel(img: NDArray[np.generic], uv: NDArray[np.float64],
                    dx: NDArray[np.float64], dy: NDArray[np.float64],
                    w: NDArray[np.float64]) -> NDArray[np.float64]:  # pragma: no cover
    """:func:`cdpr_calib.saddle_refine.symmetry_score` (n,) of the points ``uv`` (n, 2) on
    the half-disc offsets ``(dx, dy)`` (m,) with weights ``w`` (m,), read from the image in
    place: the cost over the weighted variance of the disc's grey values."""
    n = uv.shape[0]
    m = dx.shape[0]
    out = np.empty(n)
    vp = np.empty(m)
    vm = np.empty(m)
    for k in range(n):
        qx, qy = uv[k, 0], uv[k, 1]
        sp = 0.0
        sm = 0.0
        for i in range(m):
            vp[i] = _bilinear(img, qx + dx[i], qy + dy[i])
            vm[i] = _bilinear(img, qx - dx[i], qy - dy[i])
            sp += vp[i]
            sm += vm[i]
        mean = 0.5 * (sp / m + sm / m)
        var = 0.0
        cost = 0.0
        for i in range(m):
            w2 = w[i] * w[i]
            var += w2 * ((vp[i] - mean) ** 2 + (vm[i] - mean) ** 2)
            cost += w2 * (vp[i] - vm[i]) ** 2
        out[k] = cost / max(var, 1e-12)
    return out


def warm_up() -> None:
    """Compile (or load from the cache) the kernels for 8-bit and float64 images."""
    uv = np.array([[4.0, 4.0]])
    r = np.array([2], np.int64)
    d = np.array([1.0])
    for img in (np.zeros((9, 9), np.uint8), np.zeros((9, 9), np.float64)):
        refine_kernel(img, uv, r, 1, 1e-5, 0.5, 0.5)
        symmetry_kernel(img, uv, d, d, d)
        symmetry_kernel(img[:, :8], uv, d, d, d)  # a crop of an image (not contiguous)
