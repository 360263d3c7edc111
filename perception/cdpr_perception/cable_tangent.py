"""Cable tangent at the drawing point from stereo images: ridge detection and 3D curve fit.

Pipeline for cable i seen by the cameras of its stereo pair:

1. **ROI**: the cable predicted from the robot model and the last pose (a parabola in the
   vertical plane through A_i, :class:`CableCurve`, from the caller's
   :class:`~cdpr_perception.cable_prior.CablePrior`) is projected into each image over the first
   ``fit_length_m`` of horizontal span; the ROI is a band of ``half_width_px`` around it.
2. **Ridge** (Steger): Gaussian derivatives of the image (scale ``sigma_px``), the normal is the
   Hessian eigenvector of largest |eigenvalue|, the sub-pixel centre is the zero of the first
   derivative along it, ``t = -(g . n) / (n^T H n)``, kept when within half a pixel of the pixel
   centre and when the curvature has the cable's polarity (dark on bright or bright on dark).
3. **3D fit**: the sagging cable in its vertical plane through the known A_i:
   ``P(x) = A + x h(gamma) + (a x + c x^2) z`` (x horizontal span from A, the paper's parabola
   eq. 2 with ``a = tan(alpha)``, ``c = r / (2 B_x)``), parameters ``(gamma, a, c)`` fitted by
   robust least squares to the normal distances of the ridge points of every camera from the
   projected curve. The tangent at A is ``t_A = normalize(h + a z)`` and, as the parabolic model
   defines it (the force of the cable at A points away from B, ``-H t_A``), ``u_A = -t_A``.
4. **Covariance**: ``sigma^2 (J^T J)^-1`` of the fit (sigma from the residuals, inflated by the
   correlation length of the smoothed ridge), mapped to ``tangent_basis(u_A)``.

The straight-line baseline fits a 2D line to each image's ridge points over the first
``baseline_length_m``, back-projects it to a plane through the camera centre, and intersects
the planes of the pair.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares
from scipy.spatial import cKDTree

from cdpr_core.types import FloatArray
from cdpr_perception.cameras import (
    PerceptionCamera,
    cam_K,
    cam_resolution,
    cam_T_base_cam,
    project_base,
    undistort_to_normalized,
)
from cdpr_perception.measurement import CableObservation, tangent_basis
from cdpr_perception.ridge_kernel import (
    abs_peaks,
    profile_derivatives,
    ridge_peaks,
    sample_profiles,
)

Z_UP = np.array([0.0, 0.0, 1.0])


@dataclass
class CableCurve:
    """A sagging cable near its drawing point: ``P(x) = A + x h(gamma) + (a x + c x^2) z``.

    Attributes
    ----------
    A_base : (3,) drawing point, base frame, m.
    gamma : azimuth of the cable plane (rad), ``h = (cos, sin, 0)`` points from A toward B.
    a : slope ``dz/dx`` at A (= tan alpha).
    c : curvature coefficient (1/m), ``r / (2 B_x)`` for the parabola.
    """

    A_base: FloatArray
    gamma: float
    a: float
    c: float

    def points(self, x: FloatArray) -> FloatArray:
        """Points (n, 3), base frame, at horizontal spans x (n,) m."""
        x = np.asarray(x, float)
        h = np.array([np.cos(self.gamma), np.sin(self.gamma), 0.0])
        return self.A_base + np.outer(x, h) + np.outer(self.a * x + self.c * x**2, Z_UP)

    def tangent_A(self) -> FloatArray:
        """Unit tangent (3,) at A pointing toward B."""
        t = np.array([np.cos(self.gamma), np.sin(self.gamma), self.a])
        return t / np.linalg.norm(t)

    def u_A(self) -> FloatArray:
        """Unit direction of the cable force at A: ``-tangent_A``."""
        return -self.tangent_A()


def u_A_from_params(gamma: float, a: float) -> FloatArray:
    """``u_A`` (3,) of the curve parameters."""
    t = np.array([np.cos(gamma), np.sin(gamma), a])
    return -t / np.linalg.norm(t)


# --------------------------------------------------------------------------- ridge detection


@functools.lru_cache(maxsize=64)
def _gauss_kernels(sigma: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Smoothing, first and second Gaussian derivative correlation kernels (cached: callers
    must not modify them)."""
    r = int(np.ceil(4 * sigma))
    x = np.arange(-r, r + 1, dtype=float)
    g = np.exp(-0.5 * (x / sigma) ** 2)
    g /= g.sum()
    g1 = -x / sigma**2 * g
    g2 = (x**2 / sigma**4 - 1 / sigma**2) * g
    # exact moments: g1 has sum(x g1) = 1, g2 has sum(x^2 g2)/2 = 1
    g1 /= -np.sum(x * g1)
    g2 /= np.sum(x**2 * g2) / 2
    return g, -g1, g2  # correlation kernels (cv2.sepFilter2D correlates)


@dataclass
class RidgePoints:
    """Sub-pixel ridge points in one image: ``uv`` (n, 2), unit normals (n, 2), strength (n,)
    (|second derivative across the ridge|, grey levels / px^2)."""

    uv: FloatArray
    normal: FloatArray
    strength: FloatArray

    @property
    def n(self) -> int:
        """Number of points."""
        return len(self.uv)


def detect_ridge(
    image: NDArray[np.uint8],
    roi_uv: FloatArray,
    half_width_px: float,
    sigma_px: float,
    polarity: str = "auto",
    min_strength_frac: float = 0.25,
    min_strength: float = 1.0,
    tile_px: float = 96.0,
) -> RidgePoints:
    """Steger ridge points inside a band of ``half_width_px`` around the polyline ``roi_uv``.

    Parameters
    ----------
    image : grey image (h, w) uint8 (colour is converted).
    roi_uv : (m, 2) polyline of the predicted cable, px.
    sigma_px : Gaussian scale (about the cable's half width / sqrt(3), >= 0.8).
    polarity : ``'dark'`` (dark cable on bright background), ``'bright'`` or ``'auto'``.
    min_strength_frac : keep points with strength >= this fraction of the band's 95th percentile.
    min_strength : and >= this absolute curvature (grey levels / px^2): a blank ROI has none.
    tile_px : the band is filtered in tiles of this length along the polyline.
    """
    img = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    h, w = img.shape
    pad = half_width_px + 4 * sigma_px + 2
    lo = np.floor(np.min(roi_uv, axis=0) - pad).astype(int)
    hi = np.ceil(np.max(roi_uv, axis=0) + pad).astype(int)
    x0, y0 = max(lo[0], 0), max(lo[1], 0)
    x1, y1 = min(hi[0], w - 1), min(hi[1], h - 1)
    empty = RidgePoints(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))
    if x1 - x0 < 3 or y1 - y0 < 3:
        return empty
    g0, g1, g2 = (k.astype(np.float32) for k in _gauss_kernels(sigma_px))
    mask = np.zeros((y1 - y0 + 1, x1 - x0 + 1), np.uint8)
    pts = np.round((roi_uv - [x0, y0]) * 16).astype(np.int32).reshape(-1, 1, 2)
    cv2.polylines(mask, [pts], False, 255, thickness=max(1, int(round(2 * half_width_px))),
                  shift=4)
    # filter tiles along the polyline (the band is thin, its bounding box is not); every band
    # pixel is claimed by exactly one tile
    fpad = int(np.ceil(4 * sigma_px)) + 1
    seg_len = np.linalg.norm(np.diff(roi_uv, axis=0), axis=1)
    cut = np.searchsorted(np.cumsum(seg_len), np.arange(tile_px, seg_len.sum(), tile_px))
    bounds = np.unique(np.concatenate([[0], cut + 1, [len(roi_uv) - 1]]))
    parts: list[tuple[NDArray[np.int64], ...]] = []
    for s0, s1 in zip(bounds[:-1], bounds[1:], strict=True):
        seg = roi_uv[s0 : s1 + 1] - [x0, y0]
        bx0 = max(int(np.floor(seg[:, 0].min() - half_width_px - 1)), 0)
        by0 = max(int(np.floor(seg[:, 1].min() - half_width_px - 1)), 0)
        bx1 = min(int(np.ceil(seg[:, 0].max() + half_width_px + 1)), mask.shape[1] - 1)
        by1 = min(int(np.ceil(seg[:, 1].max() + half_width_px + 1)), mask.shape[0] - 1)
        sub = mask[by0 : by1 + 1, bx0 : bx1 + 1]
        ty, tx = np.nonzero(sub)
        if len(tx) == 0:
            continue
        sub[ty, tx] = 0  # claimed
        gx0, gy0 = bx0 + x0 - fpad, by0 + y0 - fpad
        cx0, cy0 = max(gx0, 0), max(gy0, 0)
        cx1, cy1 = min(bx1 + x0 + fpad, w - 1), min(by1 + y0 + fpad, h - 1)
        crop = img[cy0 : cy1 + 1, cx0 : cx1 + 1].astype(np.float32)
        filt = [cv2.sepFilter2D(crop, cv2.CV_32F, kx, ky, borderType=cv2.BORDER_REPLICATE)
                for kx, ky in ((g1, g0), (g0, g1), (g2, g0), (g0, g2), (g1, g1))]
        yy, xx = ty + by0 + y0 - cy0, tx + bx0 + x0 - cx0
        parts.append((tx + bx0, ty + by0, *(f[yy, xx] for f in filt)))
    if not parts:
        return empty
    xs, ys, rx_, ry_, rxx_, ryy_, rxy_ = (np.concatenate([p[k] for p in parts])
                                          for k in range(7))
    a, b, c = rxx_.astype(float), rxy_.astype(float), ryy_.astype(float)
    gx, gy = rx_.astype(float), ry_.astype(float)
    # eigen-decomposition of [[a, b], [b, c]]
    tr, dif = (a + c) / 2, np.sqrt(((a - c) / 2) ** 2 + b**2)
    l1, l2 = tr + dif, tr - dif
    lam = np.where(np.abs(l1) >= np.abs(l2), l1, l2)
    nx, ny = b, lam - a
    alt = np.hypot(nx, ny) < 1e-12
    nx = np.where(alt, lam - c, nx)
    ny = np.where(alt, b, ny)
    nn = np.hypot(nx, ny)
    nn[nn == 0] = 1
    nx, ny = nx / nn, ny / nn
    strength = np.abs(lam)
    strong = strength >= max(min_strength, float(np.percentile(strength, 80)))
    if not strong.any():
        return empty
    if polarity == "auto":
        polarity = "dark" if np.median(lam[strong]) > 0 else "bright"
    sign_ok = lam > 0 if polarity == "dark" else lam < 0
    denom = a * nx**2 + 2 * b * nx * ny + c * ny**2
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -(gx * nx + gy * ny) / denom
    ok = sign_ok & np.isfinite(t) & (np.abs(t * nx) <= 0.5) & (np.abs(t * ny) <= 0.5)
    ok &= strength >= min_strength
    if not ok.any():
        return empty
    thr = min_strength_frac * np.percentile(strength[ok], 95)
    ok &= strength >= thr
    uv = np.column_stack([xs[ok] + t[ok] * nx[ok] + x0, ys[ok] + t[ok] * ny[ok] + y0])
    return RidgePoints(uv.astype(float), np.column_stack([nx[ok], ny[ok]]).astype(float),
                       strength[ok].astype(float))


# --------------------------------------------------------------------------- sparse ridge


def sample_cross_sections(
    image: NDArray[np.uint8],
    centres_uv: FloatArray,
    normals_uv: FloatArray,
    half_length_px: int,
    along_px: int = 2,
) -> FloatArray:
    """Grey profiles (n, 2 half_length_px + 1) across the cable, bilinear, at 1 px steps.

    Profile k samples ``centres_uv[k] + s normals_uv[k]`` for ``s = -half_length_px ..
    half_length_px`` and averages ``2 along_px + 1`` parallel lines 1 px apart along the
    tangent (a box filter along the ridge). Samples outside the image are clamped to its edge.
    Compiled (:func:`cdpr_perception.ridge_kernel.sample_profiles`).

    Parameters
    ----------
    image : grey image (h, w) uint8.
    centres_uv : (n, 2) profile centres, px (OpenCV convention).
    normals_uv : (n, 2) unit directions of the profiles, px.
    """
    return np.asarray(sample_profiles(np.ascontiguousarray(image, np.uint8),
                                      np.ascontiguousarray(centres_uv, np.float64),
                                      np.ascontiguousarray(normals_uv, np.float64),
                                      int(half_length_px), int(along_px)))


@dataclass
class RidgeProfiles:
    """1-D ridge positions on cross-section profiles: ``offset_px`` (n,) from the profile
    centre along its direction (sub-pixel), ``strength`` (n,) |second derivative| (grey /
    px^2), ``ok`` (n,) bool, and the polarity used (``'dark'`` | ``'bright'``)."""

    offset_px: FloatArray
    strength: FloatArray
    ok: NDArray[np.bool_]
    polarity: str


def locate_ridge_1d(
    profiles: FloatArray,
    sigma_px: float,
    search_px: float,
    polarity: str = "auto",
    min_strength: float = 1.0,
    min_strength_frac: float = 0.3,
) -> RidgeProfiles:
    """Sub-pixel ridge on each profile (row) of ``profiles`` (n, m), samples 1 px apart with
    the centre at column ``m // 2``.

    The profile is correlated with the first and second Gaussian derivatives (scale
    ``sigma_px``); the ridge is the sample within ``search_px`` of the centre with the largest
    second derivative of the cable's polarity (positive for a dark cable), refined by one
    Newton step on the first derivative, ``t = -g'/g''`` (Steger's 1-D condition), moved to
    the neighbouring sample when ``|t| > 0.5``. Kept (``ok``) when the refined ``|t| <= 0.6``
    (a centre half-way between two samples may be just beyond 0.5 from both),
    the curvature has the polarity and the strength is at least
    ``max(min_strength, min_strength_frac * median strength of the profiles)``.
    """
    n, m = profiles.shape
    _, k1, k2 = _gauss_kernels(sigma_px)
    r = (len(k1) - 1) // 2
    c = m // 2
    lo = max(r, c - int(np.floor(search_px)))
    hi = min(m - 1 - r, c + int(np.floor(search_px)))
    empty = RidgeProfiles(np.zeros(n), np.zeros(n), np.zeros(n, bool),
                          "dark" if polarity == "auto" else polarity)
    if n == 0 or hi - lo < 2:
        return empty
    # (n, K): correlations centred on columns lo..hi (compiled)
    d1, d2 = profile_derivatives(np.ascontiguousarray(profiles, np.float64), k1, k2, lo, hi)
    if polarity == "auto":
        polarity = "dark" if np.median(abs_peaks(d2)) > 0 else "bright"
    # per row: argmax of the signed d2, Newton step, neighbour move, acceptance (compiled)
    j2, t2, strength, ok = ridge_peaks(d1, d2, polarity == "dark")
    if ok.any():
        thr = max(min_strength, min_strength_frac * float(np.median(strength[ok])))
        ok &= strength >= thr
    offset = np.where(ok, lo + j2 + np.where(ok, t2, 0.0) - c, 0.0)
    return RidgeProfiles(offset.astype(float), np.abs(strength).astype(float), ok, polarity)


def sparse_ridge(
    image: NDArray[np.uint8],
    cam: PerceptionCamera,
    prior: CableCurve,
    x_lo: float,
    x_hi: float,
    n_stations: int,
    half_width_px: float,
    sigma_px: float,
    polarity: str = "auto",
    along_px: int = 2,
) -> tuple[RidgePoints, FloatArray]:
    """Ridge points on ``n_stations`` cross-sections of the projected prior.

    The prior is projected at spans uniformly spread over ``[x_lo, x_hi]`` (m); at each
    station a profile perpendicular to the projected curve (``2 half_width_px`` long plus the
    filter support) is sampled (:func:`sample_cross_sections`) and its ridge located
    (:func:`locate_ridge_1d`). Returns the ridge points (pixels (k, 2), the profile directions
    as normals, strengths) and their stations' spans x (k,) m.
    """
    empty = RidgePoints(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0)), np.zeros(0)
    x = np.linspace(x_lo, x_hi, n_stations)
    dx = 1e-3
    uv3, depth = project_base(cam, prior.points(np.concatenate([x, x - dx, x + dx])))
    n = len(x)
    uv, uvm, uvp = uv3[:n], uv3[n : 2 * n], uv3[2 * n :]
    tang = uvp - uvm
    tl = np.linalg.norm(tang, axis=1)
    w, h = cam_resolution(cam)
    r = int(np.ceil(4 * sigma_px)) + 1
    half = int(np.ceil(half_width_px)) + r + 1
    margin = half + along_px + 1
    inside = ((depth[:n] > 0) & (tl > 1e-9) & (uv[:, 0] >= margin) & (uv[:, 0] <= w - 1 - margin)
              & (uv[:, 1] >= margin) & (uv[:, 1] <= h - 1 - margin))
    if inside.sum() < 2:
        return empty
    x, uv, tang, tl = x[inside], uv[inside], tang[inside], tl[inside]
    nrm = np.column_stack([-tang[:, 1], tang[:, 0]]) / tl[:, None]
    img: NDArray[np.uint8] = (image if image.ndim == 2
                              else np.asarray(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), np.uint8))
    prof = sample_cross_sections(img, uv, nrm, half, along_px)
    rp = locate_ridge_1d(prof, sigma_px, half_width_px, polarity)
    ok = rp.ok
    pts = uv[ok] + rp.offset_px[ok, None] * nrm[ok]
    return RidgePoints(pts, nrm[ok], rp.strength[ok]), x[ok]


def sparse_ridges_camera(
    image: NDArray[np.uint8],
    cam: PerceptionCamera,
    priors: Sequence[CableCurve],
    x_lo: float,
    x_hi: float,
    n_stations: int,
    cfg: TangentConfig,
    diameter_m: float | None,
) -> list[tuple[RidgePoints, FloatArray]]:
    """:func:`sparse_ridge` of several cables in one camera, each with its
    :func:`_camera_scale` (``cfg``, ``diameter_m``): one projection of all the stations and
    one sampling pass (profiles of the longest length, each cable's located on its own
    central part: the same samples, so the same points as :func:`sparse_ridge`)."""
    k = len(priors)
    if k == 0:
        return []
    x = np.linspace(x_lo, x_hi, n_stations)
    n, dx = len(x), 1e-3
    xs = np.concatenate([x, x - dx, x + dx, [0.5 * (x_lo + x_hi)]])
    L = 3 * n + 1
    uv_all, depth_all = project_base(cam, np.concatenate([p.points(xs) for p in priors]))
    f = float(np.mean(np.diag(cam_K(cam))[:2]))
    w, h = cam_resolution(cam)
    img: NDArray[np.uint8] = (image if image.ndim == 2
                              else np.asarray(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), np.uint8))
    per: list[tuple[float, float, int, FloatArray, FloatArray, FloatArray]] = []
    for j in range(k):
        uv3, depth = uv_all[j * L : (j + 1) * L], depth_all[j * L : (j + 1) * L]
        sigma, half_w = cfg.sigma_px, cfg.half_width_px
        if diameter_m is not None:
            hw = 0.5 * f * diameter_m / max(float(depth[-1]), 0.1)
            sigma, half_w = max(sigma, hw / np.sqrt(3.0)), max(half_w, hw + 4)
        uv, tang = uv3[:n], uv3[2 * n : 3 * n] - uv3[n : 2 * n]
        tl = np.linalg.norm(tang, axis=1)
        half = int(np.ceil(half_w)) + int(np.ceil(4 * sigma)) + 2
        margin = half + cfg.along_px + 1
        inside = ((depth[:n] > 0) & (tl > 1e-9) & (uv[:, 0] >= margin)
                  & (uv[:, 0] <= w - 1 - margin) & (uv[:, 1] >= margin)
                  & (uv[:, 1] <= h - 1 - margin))
        if inside.sum() < 2:
            inside[:] = False
        nrm = np.column_stack([-tang[inside, 1], tang[inside, 0]]) / tl[inside, None]
        per.append((sigma, half_w, half, x[inside], uv[inside], nrm))
    H = max(pp[2] for pp in per)
    cen = np.concatenate([pp[4] for pp in per])
    out: list[tuple[RidgePoints, FloatArray]] = []
    empty = RidgePoints(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0)), np.zeros(0)
    if len(cen) == 0:
        return [empty] * k
    prof = sample_cross_sections(img, cen, np.concatenate([pp[5] for pp in per]), H,
                                 cfg.along_px)
    row = 0
    for sigma, half_w, half, xk, uv, nrm in per:
        m = len(xk)
        if m == 0:
            out.append(empty)
            continue
        rp = locate_ridge_1d(prof[row : row + m, H - half : H + half + 1], sigma, half_w,
                             cfg.polarity)
        row += m
        ok = rp.ok
        out.append((RidgePoints(uv[ok] + rp.offset_px[ok, None] * nrm[ok], nrm[ok],
                                rp.strength[ok]), xk[ok]))
    return out


# --------------------------------------------------------------------------- 3D fit


@dataclass
class CableFit:
    """Result of fitting one cable."""

    curve: CableCurve
    cov_params: FloatArray
    u_A_base: FloatArray
    cov_tangent: FloatArray
    rms_px: float
    n_points: int
    n_cameras: int


def _assign_x(cam: PerceptionCamera, curve: CableCurve, uv: FloatArray, x_lo: float,
              x_hi: float, n: int = 300) -> tuple[FloatArray, FloatArray]:
    """Span x (k,) of each ridge point's nearest sample of the projected curve, and the pixel
    distance (k,) to that sample."""
    xs = np.linspace(x_lo, x_hi, n)
    proj, _ = project_base(cam, curve.points(xs))
    dist, j = cKDTree(proj).query(uv)
    j = np.asarray(j)
    # refine x by projecting onto the local segment
    j0 = np.clip(j, 0, n - 2)
    seg = proj[j0 + 1] - proj[j0]
    lam = np.einsum("ij,ij->i", uv - proj[j0], seg) / np.maximum(np.sum(seg**2, 1), 1e-12)
    lam = np.clip(lam, -1.0, 2.0)
    x = xs[j0] + lam * (xs[1] - xs[0])
    return x, np.asarray(dist, float)


CurveData = list[tuple[PerceptionCamera, FloatArray, FloatArray, FloatArray]]
"""Per camera: (camera, ridge pixels (n, 2), unit normals (n, 2), spans x (n,) m)."""


def _curve_params(p: FloatArray, c_fixed: float | None) -> tuple[float, float, float]:
    return float(p[0]), float(p[1]), float(p[2]) if c_fixed is None else float(c_fixed)


def curve_residuals(p: FloatArray, data: CurveData, A_base: FloatArray,
                    c_fixed: float | None = None) -> FloatArray:
    """Normal distances (m,) px of the ridge points from the projected curve
    ``(gamma, a, c) = p`` (or ``(gamma, a)`` with ``c = c_fixed``)."""
    cur = CableCurve(A_base, *_curve_params(p, c_fixed))
    out = []
    for cam, uv, nrm, x in data:
        proj, _ = project_base(cam, cur.points(x))
        out.append(np.einsum("ij,ij->i", uv - proj, nrm))
    return np.concatenate(out)


def curve_jacobian(p: FloatArray, data: CurveData, A_base: FloatArray,
                   c_fixed: float | None = None) -> FloatArray:
    """Analytic Jacobian (m, len(p)) of :func:`curve_residuals`: ``-n^T J_proj R dP/dp`` with
    ``J_proj`` the derivative of the projection wrt the camera-frame point (OpenCV's
    ``projectPoints`` Jacobian wrt the translation, at zero pose)."""
    g, a, c = _curve_params(p, c_fixed)
    cur = CableCurve(A_base, g, a, c)
    rows = []
    for cam, _uv, nrm, x in data:
        T_cb = np.linalg.inv(cam_T_base_cam(cam))
        P = cur.points(x)
        p_cam = P @ T_cb[:3, :3].T + T_cb[:3, 3]
        Jt = cam.project_cam_with_jacobians(p_cam)[1]  # d uv / d p_cam (n, 2, 3)
        dP = np.zeros((len(x), 3, 3))
        dP[:, 0, 0] = -np.sin(g) * x
        dP[:, 1, 0] = np.cos(g) * x
        dP[:, 2, 1] = x
        dP[:, 2, 2] = x**2
        nJ = np.einsum("ni,nij->nj", nrm, Jt) @ T_cb[:3, :3]  # (n, 3): n^T J_proj R
        rows.append(-np.einsum("nj,njl->nl", nJ, dP))
    J = np.concatenate(rows)
    return J[:, : len(p)]


def fit_cable_curve(
    cams: Sequence[PerceptionCamera],
    ridges: Sequence[RidgePoints],
    prior: CableCurve,
    x_range_m: tuple[float, float],
    gate_px: float = 6.0,
    fit_curvature: bool = True,
    corr_px: float = 1.0,
    max_points_per_camera: int = 400,
) -> CableFit | None:
    """Fit ``(gamma, a, c)`` (or ``(gamma, a)``) to the ridge points of several cameras.

    Parameters
    ----------
    cams, ridges : one ridge point set per camera.
    prior : initial curve (from the robot model and the last pose).
    x_range_m : span interval (m) of the cable used.
    gate_px : ridge points further than this from the prior's projection are ignored.
    corr_px : correlation length of neighbouring ridge points (px); the covariance is inflated
        by it (the points are not independent after Gaussian smoothing).
    max_points_per_camera : ridge points are thinned uniformly along the cable beyond this
        (the covariance accounts for the points actually used).

    Returns None when fewer than 10 points are usable.
    """
    A = prior.A_base
    data = []
    strides = []
    for cam, rp in zip(cams, ridges, strict=True):
        if rp.n == 0:
            continue
        x, d = _assign_x(cam, prior, rp.uv, *x_range_m)
        m = (d < gate_px) & (x >= x_range_m[0]) & (x <= x_range_m[1])
        idx = np.flatnonzero(m)
        stride = 1
        if len(idx) > max_points_per_camera:  # uniform thinning along the ridge
            stride = int(np.ceil(len(idx) / max_points_per_camera))
            idx = idx[np.argsort(x[idx])][::stride]
        strides.append(stride)
        if len(idx) >= 5:
            data.append((cam, rp.uv[idx], rp.normal[idx], x[idx]))
    n_pts = sum(len(d[1]) for d in data)
    if n_pts < 10:
        return None

    c_fixed = None if fit_curvature else prior.c

    def curve_of(p: FloatArray) -> CableCurve:
        return CableCurve(A, float(p[0]), float(p[1]), float(p[2]) if fit_curvature else prior.c)

    p0 = np.array([prior.gamma, prior.a, prior.c] if fit_curvature else [prior.gamma, prior.a])
    opts: dict[str, Any] = dict(method="trf", loss="huber", f_scale=0.5,
                                x_scale=np.array([1e-3, 1e-3, 1e-4])[: len(p0)])
    sol = least_squares(curve_residuals, p0, jac=curve_jacobian, args=(data, A, c_fixed),
                        ftol=1e-6, xtol=1e-6, max_nfev=20, **opts)
    # re-assign spans on the fitted curve and refit once (the points slide along the curve)
    cur = curve_of(sol.x)
    data = [(cam, uv, nrm, _assign_x(cam, cur, uv, *x_range_m)[0]) for cam, uv, nrm, _ in data]
    sol = least_squares(curve_residuals, sol.x, jac=curve_jacobian, args=(data, A, c_fixed),
                        max_nfev=10, **opts)
    return _fit_result(sol.x, data, prior, fit_curvature,
                       max(1.0, corr_px / max(min(strides), 1)))


def _fit_result(p: FloatArray, data: CurveData, prior: CableCurve, fit_curvature: bool,
                corr_factor: float, prob: _CurveProblem | _CablePart | None = None
                ) -> CableFit | None:
    """Covariance and tangent of the solved parameters ``p``: ``s^2 (J^T J)^-1`` over the
    inliers (|r| < 3 robust sigma), ``s^2`` from their residuals times ``corr_factor``
    (``prob``: the problem of ``data``, to reuse its last evaluation)."""
    A = prior.A_base
    c_fixed = None if fit_curvature else prior.c
    if prob is None:
        r = curve_residuals(p, data, A, c_fixed)
        J = curve_jacobian(p, data, A, c_fixed)
    else:
        r, J = prob.fun(p), prob.jac(p)
    inl = np.abs(r) < max(3 * 1.4826 * np.median(np.abs(r)), 1e-6)
    dof = max(int(inl.sum()) - len(p), 1)
    s2 = float(np.sum(r[inl] ** 2) / dof) * corr_factor
    J = J[inl]
    try:
        cov_p = s2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return None
    cur = CableCurve(A, float(p[0]), float(p[1]), float(p[2]) if fit_curvature else prior.c)
    u = cur.u_A()
    # Jacobian of u_A wrt (gamma, a) by central differences, into the tangent basis
    E = tangent_basis(u)
    Ju = np.zeros((3, len(p)))
    for k in range(2):
        d = np.zeros(2)
        d[k] = 1e-7
        Ju[:, k] = (u_A_from_params(p[0] + d[0], p[1] + d[1])
                    - u_A_from_params(p[0] - d[0], p[1] - d[1])) / 2e-7
    cov_t = E @ Ju @ cov_p @ Ju.T @ E.T
    rms = float(np.sqrt(np.mean(r[inl] ** 2)))
    cov_full = np.zeros((3, 3))
    cov_full[: len(p), : len(p)] = cov_p
    return CableFit(cur, cov_full, u, cov_t, rms, int(inl.sum()), len(data))


def _curve_rows(R: NDArray[np.floating[Any]], t: NDArray[np.floating[Any]],
                cam: PerceptionCamera, A: FloatArray, cg: Any, sg: Any, a: Any, c: Any,
                uv: FloatArray, nrm: FloatArray, x: FloatArray
                ) -> tuple[FloatArray, FloatArray]:
    """Residuals (n,) px and Jacobian (n, 3) wrt ``(gamma, a, c)`` of n ridge points in one
    camera (``p_cam = R p_base + t``, the camera's lens model): one projection call
    (``cv2.projectPoints`` or ``cv2.fisheye.projectPoints``). ``A`` (3,) or (n, 3),
    ``cg = cos(gamma)``, ``sg``, ``a``, ``c``: scalars or (n,)
    (one value per point: several cables at once)."""
    P = A + np.column_stack([cg * x, sg * x, a * x + c * x**2])
    p_cam = P @ R.T + t
    proj, J_p, _ = cam.project_cam_with_jacobians(p_cam)
    r = np.einsum("ij,ij->i", uv - proj, nrm)
    nJ = np.einsum("ni,nij->nj", nrm, J_p) @ R
    J = np.column_stack([nJ[:, 0] * sg * x - nJ[:, 1] * cg * x, -nJ[:, 2] * x,
                         -nJ[:, 2] * x**2])
    return r, J


class _CachedProblem:
    """Residuals and Jacobian computed together (:meth:`_evaluate`) and kept for the last
    parameters: scipy asks for ``jac`` at the point whose ``fun`` it has just evaluated."""

    def __init__(self) -> None:
        self._key: bytes | None = None
        self._r = np.zeros(0)
        self._J = np.zeros((0, 0))

    def _evaluate(self, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        raise NotImplementedError

    def _eval(self, p: FloatArray) -> None:
        key = np.asarray(p, float).tobytes()
        if key != self._key:
            self._r, self._J = self._evaluate(p)
            self._key = key

    def fun(self, p: FloatArray) -> FloatArray:
        """Residuals (m,) px."""
        self._eval(p)
        return self._r

    def jac(self, p: FloatArray) -> FloatArray:
        """Jacobian (m, len(p))."""
        self._eval(p)
        return self._J


class _CurveProblem(_CachedProblem):
    """Residuals and Jacobian of :func:`curve_residuals` / :func:`curve_jacobian` from one
    ``cv2.projectPoints`` call per camera and evaluation (:func:`_curve_rows`)."""

    def __init__(self, data: CurveData, A_base: FloatArray, c_fixed: float | None) -> None:
        super().__init__()
        self.A, self.c_fixed = A_base, c_fixed
        self.cams = []
        for cam, uv, nrm, x in data:
            T_cb = np.linalg.inv(cam_T_base_cam(cam))
            self.cams.append((T_cb[:3, :3].copy(), T_cb[:3, 3].copy(), cam, uv, nrm, x))

    def _evaluate(self, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        g, a, c = _curve_params(p, self.c_fixed)
        cg, sg = np.cos(g), np.sin(g)
        rs, Js = [], []
        for R, t, cam, uv, nrm, x in self.cams:
            r, J = _curve_rows(R, t, cam, self.A, cg, sg, a, c, uv, nrm, x)
            rs.append(r)
            Js.append(J[:, : len(p)])
        return np.concatenate(rs), np.concatenate(Js)


def _split(r: FloatArray, data: CurveData) -> list[FloatArray]:
    """Stacked residuals (m,) split per camera of ``data``."""
    return np.split(r, np.cumsum([len(d[3]) for d in data])[:-1])


def _drop_outliers(r: FloatArray, data: CurveData) -> CurveData | None:
    """``data`` without its outliers (another edge, a partly hidden cable): the points whose
    residual (``r`` (m,) px, stacked as in ``data``) is beyond ``max(4 robust sigma, 0.25 px)``,
    then the cameras left with fewer than 5 points. None when no point is an outlier."""
    thr = max(4 * 1.4826 * float(np.median(np.abs(r))), 0.25)
    keep = [np.abs(rc) < thr for rc in _split(r, data)]
    if all(k.all() for k in keep):
        return None
    return [(c, uv[k], nrm[k], x[k]) for (c, uv, nrm, x), k in zip(data, keep, strict=True)
            if k.sum() >= 5]


def _slide_spans(data: CurveData, cur: CableCurve) -> CurveData:
    """Move each point's span x to its foot on the projected curve ``cur`` (one Newton step
    along the projected tangent)."""
    out = []
    dx = 1e-3
    for cam, uv, nrm, x in data:
        n = len(x)
        pr, _ = project_base(cam, cur.points(np.concatenate([x, x - dx, x + dx])))
        du = (pr[2 * n :] - pr[n : 2 * n]) / (2 * dx)  # d uv / dx (n, 2)
        step = np.einsum("ij,ij->i", uv - pr[:n], du) / np.maximum(np.sum(du**2, 1), 1e-12)
        out.append((cam, uv, nrm, x + step))
    return out


def fit_cable_curve_sparse(
    cams: Sequence[PerceptionCamera],
    ridges: Sequence[RidgePoints],
    spans: Sequence[FloatArray],
    prior: CableCurve,
    fit_curvature: bool = True,
    corr_px: float = 1.0,
    max_nfev: int = 8,
    ftol: float = 1e-6,
    slide: bool = False,
    robust_loss: bool = False,
) -> CableFit | None:
    """Fit ``(gamma, a, c)`` to ridge points whose spans are known (:func:`sparse_ridge`
    stations): no nearest-point search, same model and covariance as :func:`fit_cable_curve`.

    The points are already gated (within the profile search window of the prior). Default:
    Levenberg-Marquardt from the prior (``max_nfev``, ``ftol``), points beyond
    ``max(4 robust sigma, 0.25 px)`` dropped and the fit repeated once; ``robust_loss``: a
    Huber loss (trf) instead, ~2x slower, no better on rendered sets. ``slide``: move the
    spans to the fitted curve's foot points (:func:`_slide_spans`) and re-solve (no
    measurable gain: the residual is taken along the normal). ``corr_px`` is the correlation
    length of neighbouring points (stations far apart: 1, independent). Returns None when
    fewer than 10 points are usable.
    """
    A = prior.A_base
    c_fixed = None if fit_curvature else prior.c
    data: CurveData = []
    for cam, rp, x in zip(cams, ridges, spans, strict=True):
        # the sparse points' offsets from the prior are bounded by the profile search
        # window (their distance along the normal from the prior's projection at x)
        if rp.n >= 5:
            data.append((cam, rp.uv, rp.normal, x))
    if sum(len(d[1]) for d in data) < 10:
        return None
    p0 = np.array([prior.gamma, prior.a, prior.c] if fit_curvature else [prior.gamma, prior.a])
    x_scale = np.array([1e-3, 1e-3, 1e-4])[: len(p0)]
    prob = _CurveProblem(data, A, c_fixed)
    if robust_loss:
        sol = least_squares(prob.fun, p0, jac=prob.jac, max_nfev=max_nfev, ftol=ftol,
                            method="trf", loss="huber", f_scale=0.5, x_scale=x_scale)
    else:
        sol = least_squares(prob.fun, p0, jac=prob.jac, max_nfev=max_nfev, ftol=ftol,
                            method="lm", x_scale=x_scale)
        # outliers (another edge, a partly hidden cable): drop beyond max(4 robust sigma,
        # 0.25 px), re-solve
        kept = _drop_outliers(sol.fun, data)
        if kept is not None:
            data = kept
            if sum(len(d[1]) for d in data) < 10:
                return None
            prob = _CurveProblem(data, A, c_fixed)
            sol = least_squares(prob.fun, sol.x, jac=prob.jac, max_nfev=max_nfev, ftol=ftol,
                                method="lm", x_scale=x_scale)
    if slide:
        data = _slide_spans(data, CableCurve(A, *_curve_params(sol.x, c_fixed)))
        prob = _CurveProblem(data, A, c_fixed)
        sol = least_squares(prob.fun, sol.x, jac=prob.jac, max_nfev=max(2, max_nfev // 2),
                            ftol=ftol, method="trf", x_scale=x_scale)
    return _fit_result(sol.x, data, prior, fit_curvature, max(1.0, corr_px), prob)


class _JointProblem(_CachedProblem):
    """Several cables' curve problems stacked: residuals (cable-major order, each cable's
    cameras in order) and a block-diagonal Jacobian (each cable's 3 parameters see only its
    own points), evaluated with one ``cv2.projectPoints`` call per camera for all the cables
    it sees."""

    def __init__(self, datas: Sequence[CurveData], A_bases: Sequence[FloatArray]) -> None:
        super().__init__()
        groups: dict[int, list[tuple[Any, ...]]] = {}
        row = 0
        self.rows = [0]
        for j, (data, A) in enumerate(zip(datas, A_bases, strict=True)):
            for cam, uv, nrm, x in data:
                n = len(x)
                groups.setdefault(id(cam), []).append(
                    (cam, j, np.arange(row, row + n), uv, nrm, x, np.broadcast_to(A, (n, 3))))
                row += n
            self.rows.append(row)
        self.m, self.k = row, len(datas)
        self.groups = []
        for items in groups.values():
            T_cb = np.linalg.inv(cam_T_base_cam(items[0][0]))
            self.groups.append((
                T_cb[:3, :3].copy(), T_cb[:3, 3].copy(), items[0][0],
                np.concatenate([np.full(len(it[5]), it[1]) for it in items]),
                np.concatenate([it[2] for it in items]),
                np.concatenate([it[3] for it in items]), np.concatenate([it[4] for it in items]),
                np.concatenate([it[5] for it in items]), np.concatenate([it[6] for it in items])))

    def _evaluate(self, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        P3 = np.asarray(p, float).reshape(-1, 3)
        r = np.zeros(self.m)
        J = np.zeros((self.m, 3 * self.k))
        for R, t, cam, cj, rows, uv, nrm, x, A in self.groups:
            g, a, c = P3[cj, 0], P3[cj, 1], P3[cj, 2]
            r_cam, J_cam = _curve_rows(R, t, cam, A, np.cos(g), np.sin(g), a, c, uv, nrm, x)
            r[rows] = r_cam
            for k in range(3):
                J[rows, 3 * cj + k] = J_cam[:, k]
        return r, J

    def part(self, j: int) -> _CablePart:
        """Cable j's residuals and Jacobian at the last evaluated parameters."""
        rows = slice(self.rows[j], self.rows[j + 1])
        return _CablePart(self._r[rows], self._J[rows, 3 * j : 3 * j + 3])


@dataclass
class _CablePart:
    """Residuals (n,) and Jacobian (n, 3) of one cable, as a problem for :func:`_fit_result`
    (evaluated already: the parameters passed are ignored)."""

    r: FloatArray
    J: FloatArray

    def fun(self, p: FloatArray) -> FloatArray:
        """Residuals (n,) px."""
        return self.r

    def jac(self, p: FloatArray) -> FloatArray:
        """Jacobian (n, 3)."""
        return self.J


def fit_cables_sparse(
    items: Sequence[tuple[Sequence[PerceptionCamera], Sequence[RidgePoints],
                          Sequence[FloatArray], CableCurve]],
    max_nfev: int = 8,
    ftol: float = 1e-6,
) -> list[CableFit | None]:
    """:func:`fit_cable_curve_sparse` (default options) of several cables in ONE
    Levenberg-Marquardt solve over the stacked parameters ``(gamma_i, a_i, c_i)`` (the
    problems are independent: block-diagonal Jacobian; one solver call instead of one per
    cable). ``items``: per cable (cameras, ridge points, spans, prior). Outliers are removed
    per cable as in :func:`fit_cable_curve_sparse` and the joint solve repeated once.
    """
    out: list[CableFit | None] = [None] * len(items)
    datas: dict[int, CurveData] = {}
    for i, (cams, ridges, spans, _prior) in enumerate(items):
        data = [(c, rp.uv, rp.normal, x) for c, rp, x in zip(cams, ridges, spans, strict=True)
                if rp.n >= 5]
        if sum(len(d[1]) for d in data) >= 10:
            datas[i] = data
    if not datas:
        return out
    idx = sorted(datas)
    x_scale = np.tile([1e-3, 1e-3, 1e-4], len(idx))

    def solve(p0: FloatArray) -> tuple[FloatArray, _JointProblem, FloatArray]:
        joint = _JointProblem([datas[i] for i in idx], [items[i][3].A_base for i in idx])
        sol = least_squares(joint.fun, p0, jac=joint.jac, method="lm", x_scale=x_scale,
                            max_nfev=max_nfev * len(idx), ftol=ftol)
        joint.fun(sol.x)  # the parts below are read at the solution
        return np.asarray(sol.x), joint, np.asarray(sol.fun)

    p0 = np.concatenate([[items[i][3].gamma, items[i][3].a, items[i][3].c] for i in idx])
    p, joint, r = solve(p0)
    rows = np.concatenate([[0], np.cumsum([sum(len(d[3]) for d in datas[i]) for i in idx])])
    changed = False
    for j, i in enumerate(idx):
        kept = _drop_outliers(r[rows[j] : rows[j + 1]], datas[i])
        if kept is not None:
            changed = True
            datas[i] = kept
    if changed:
        bad = [i for i in idx if sum(len(d[1]) for d in datas[i]) < 10]
        keep_j = [j for j, i in enumerate(idx) if i not in bad]
        idx = [idx[j] for j in keep_j]
        if not idx:
            return out
        x_scale = np.tile([1e-3, 1e-3, 1e-4], len(idx))
        p = np.concatenate([p[3 * j : 3 * j + 3] for j in keep_j])
        p, joint, r = solve(p)
    for j, i in enumerate(idx):
        out[i] = _fit_result(p[3 * j : 3 * j + 3], datas[i], items[i][3], True, 1.0,
                             joint.part(j))
    return out


def straight_line_tangent(
    cams: Sequence[PerceptionCamera],
    ridges: Sequence[RidgePoints],
    prior: CableCurve,
    length_m: float = 0.5,
    x_start_m: float = 0.0,
    gate_px: float = 6.0,
    spans: Sequence[FloatArray] | None = None,
) -> FloatArray | None:
    """Baseline: 2D line per image over the first ``length_m`` of span, back-projected planes
    intersected. Returns ``u_A`` (3,) oriented as the cable force at A (``docs/model.md``), or
    None. ``spans``: the points' known spans x (m) per camera (sparse path; their offsets are
    already gated), else each point's span is that of its nearest sample of the projected
    prior."""
    normals = []
    for k, (cam, rp) in enumerate(zip(cams, ridges, strict=True)):
        if rp.n == 0:
            continue
        if spans is None:
            x, d = _assign_x(cam, prior, rp.uv, x_start_m, x_start_m + length_m)
        else:
            x, d = spans[k], np.zeros(rp.n)
        m = (d < gate_px) & (x >= x_start_m) & (x <= x_start_m + length_m)
        if m.sum() < 5:
            continue
        xy = undistort_to_normalized(cam, rp.uv[m])
        c = xy.mean(axis=0)
        _, vecs = np.linalg.eigh(np.cov((xy - c).T))
        nrm2 = vecs[:, 0]  # line normal in normalised coordinates (smallest eigenvalue)
        line = np.array([nrm2[0], nrm2[1], -nrm2 @ c])  # l . (x, y, 1) = 0
        n_cam = line / np.linalg.norm(line)
        normals.append(cam_T_base_cam(cam)[:3, :3] @ n_cam)
    if len(normals) < 2:
        return None
    d = np.cross(normals[0], normals[1])
    if np.linalg.norm(d) < 1e-9:
        return None
    d /= np.linalg.norm(d)
    if d @ prior.tangent_A() < 0:
        d = -d
    return -d


# --------------------------------------------------------------------------- per cable


@dataclass
class TangentConfig:
    """Tuning of the cable tangent measurement."""

    fit_length_m: float = 2.0
    x_start_m: float = 0.05
    half_width_px: float = 6.0
    sigma_px: float = 1.5
    polarity: str = "auto"
    baseline_length_m: float = 0.5
    min_points: int = 30
    model_sigma_deg: float = 0.001
    model_sigma_px: float = 0.08
    """Per-axis 1-sigma ``max(model_sigma_deg, model_sigma_px / f)`` (f: the smallest focal
    length of the cameras used, px) added to the fit's tangent covariance for what the fit
    cannot see: the cable's departure from the parabola (elastic catenary), the drawing
    point's position, the rendering of the centreline (on rendered cogiro-12 sets the fit's own
    sigma is ~0.0004 deg while the errors are ~0.001 deg mean at full resolution)."""
    method: str = "sparse"
    """``'sparse'``: ridge on ``n_stations`` cross-sections of the predicted curve per camera
    (:func:`sparse_ridge`, :func:`fit_cable_curve_sparse`), falling back to ``'full'`` (2-D
    Steger filtering of the whole band, :func:`detect_ridge`, :func:`fit_cable_curve`) when it
    does not give a measurement; ``'full'``: the full path only."""
    n_stations: int = 32
    along_px: int = 1
    """Each cross-section averages ``2 along_px + 1`` parallel profiles 1 px apart."""
    min_points_sparse: int = 12
    """Fewest ridge points per camera on the sparse path."""


@dataclass
class CableResult:
    """Measurement of one cable plus the baseline and diagnostics."""

    observation: CableObservation
    baseline_u_A_base: FloatArray | None
    fit: CableFit | None
    n_ridge: list[int]


def roi_polyline(cam: PerceptionCamera, prior: CableCurve, x_lo: float, x_hi: float,
                 n: int = 40) -> FloatArray | None:
    """Projected prior over ``[x_lo, x_hi]`` clipped to the image (k, 2), or None when fewer
    than 2 samples fall inside the image in front of the camera."""
    uv, depth = project_base(cam, prior.points(np.linspace(x_lo, x_hi, n)))
    w, h = cam_resolution(cam)
    m = (depth > 0) & (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & \
        (uv[:, 1] <= h - 1)
    if m.sum() < 2:
        return None
    return uv[m]


def prior_samples(priors: Sequence[CableCurve], x_lo: float, x_hi: float,
                  n: int = 40) -> FloatArray:
    """Points (k n, 3), base frame, of every prior at n spans over ``[x_lo, x_hi]``."""
    x = np.linspace(x_lo, x_hi, n)
    return np.concatenate([p.points(x) for p in priors]) if priors else np.zeros((0, 3))


def projected_lengths_px(cam: PerceptionCamera, priors: Sequence[CableCurve], x_lo: float,
                         x_hi: float, n: int = 40,
                         samples_base: FloatArray | None = None) -> FloatArray:
    """Length (k,) px of each prior's :func:`roi_polyline` in this camera (0 when None), from
    one projection of all the priors (``samples_base``: their :func:`prior_samples`, to share
    between cameras)."""
    if not priors:
        return np.zeros(0)
    if samples_base is None:
        samples_base = prior_samples(priors, x_lo, x_hi, n)
    uv, depth = project_base(cam, samples_base)
    w, h = cam_resolution(cam)
    m = ((depth > 0) & (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0)
         & (uv[:, 1] <= h - 1)).reshape(len(priors), n)
    uv = uv.reshape(len(priors), n, 2)
    seg = np.sqrt(np.sum(np.diff(uv, axis=1) ** 2, axis=2))  # (k, n-1)
    out = np.where(m.all(axis=1), seg.sum(axis=1), 0.0)
    for i in np.flatnonzero(~m.all(axis=1) & (m.sum(axis=1) >= 2)):  # partly outside
        out[i] = float(np.sum(np.linalg.norm(np.diff(uv[i][m[i]], axis=0), axis=1)))
    return out


def _camera_scale(cam: PerceptionCamera, prior: CableCurve, cfg: TangentConfig, x_lo: float,
                  x_hi: float, diameter_m: float | None) -> tuple[float, float]:
    """Ridge scale and band half width (px) for this camera (see :func:`measure_cable`)."""
    sigma, half = cfg.sigma_px, cfg.half_width_px
    if diameter_m is not None:
        _, z = project_base(cam, prior.points(np.array([0.5 * (x_lo + x_hi)])))
        f = float(np.mean(np.diag(cam_K(cam))[:2]))
        hw = 0.5 * f * diameter_m / max(float(z[0]), 0.1)
        sigma, half = max(sigma, hw / np.sqrt(3.0)), max(half, hw + 4)
    return sigma, half


def _accept(fit: CableFit | None, cams: Sequence[PerceptionCamera], prior: CableCurve,
            cfg: TangentConfig) -> tuple[CableObservation, bool]:
    """Observation of a fit (with the model floor) or None with the reason; and whether it
    was accepted."""
    if fit is None or fit.n_points < cfg.min_points:
        return CableObservation(None, None, "curve fit failed: too few points"), False
    ang = np.degrees(np.arccos(np.clip(fit.u_A_base @ prior.u_A(), -1, 1)))
    if ang > 5.0:
        return CableObservation(
            None, None, f"fitted tangent {ang:.1f} deg from the prediction: rejected"), False
    f_min = min(float(np.mean(np.diag(cam_K(c))[:2])) for c in cams)
    floor = max(np.radians(cfg.model_sigma_deg), cfg.model_sigma_px / f_min)
    cov = fit.cov_tangent + np.eye(2) * floor**2
    return CableObservation(fit.u_A_base, cov, ""), True


def measure_cables_sparse(
    jobs: Sequence[tuple[Sequence[PerceptionCamera], Sequence[NDArray[np.uint8] | None],
                         CableCurve]],
    cfg: TangentConfig | None = None,
    baseline: bool = True,
    diameter_m: float | None = None,
) -> list[CableResult]:
    """The sparse path for several cables: per cable and camera ``cfg.n_stations``
    cross-sections of the predicted curve (:func:`sparse_ridge`) over the fitted span, then
    all cables fitted in one solve (:func:`fit_cables_sparse`). ``jobs``: per cable (cameras,
    their images or None, prior); a camera (the same object) must have the same image in
    every job: the ridges of all its cables are found in one pass
    (:func:`sparse_ridges_camera`). Each observation is None with a reason when it fails (no
    fallback here, see :func:`measure_cable`)."""
    cfg = cfg or TangentConfig()
    x_lo, x_hi = cfg.x_start_m, cfg.x_start_m + cfg.fit_length_m
    # ridges per camera for all the cables it sees (one projection and sampling pass)
    by_cam: dict[int, list[tuple[int, int]]] = {}
    for jj, (cams, images, _prior) in enumerate(jobs):
        for kk, (cam, img) in enumerate(zip(cams, images, strict=True)):
            if img is not None:
                by_cam.setdefault(id(cam), []).append((jj, kk))
    found: dict[tuple[int, int], tuple[RidgePoints, FloatArray]] = {}
    for pairs in by_cam.values():
        jj, kk = pairs[0]
        cam, img = jobs[jj][0][kk], jobs[jj][1][kk]
        assert img is not None
        res = sparse_ridges_camera(img, cam, [jobs[j][2] for j, _ in pairs], x_lo, x_hi,
                                   cfg.n_stations, cfg, diameter_m)
        found.update(zip(pairs, res, strict=True))
    staged = []
    items = []
    for jj, (cams, images, prior) in enumerate(jobs):
        ridges: list[RidgePoints] = []
        spans: list[FloatArray] = []
        reasons, counts = [], []
        for kk, (cam, img) in enumerate(zip(cams, images, strict=True)):
            rp, x = RidgePoints(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0)), np.zeros(0)
            if img is None:
                reasons.append(f"{cam.name}: no image")
            else:
                rp, x = found[(jj, kk)]
                if rp.n < cfg.min_points_sparse:
                    reasons.append(f"{cam.name}: {rp.n} ridge points on {cfg.n_stations} "
                                   "cross-sections")
            ridges.append(rp)
            spans.append(x)
            counts.append(rp.n)
        base = (straight_line_tangent(cams, ridges, prior, cfg.baseline_length_m, 0.0,
                                      spans=spans) if baseline else None)
        good = [k for k, rp in enumerate(ridges) if rp.n >= cfg.min_points_sparse]
        staged.append((reasons, counts, base, good))
        items.append(([cams[k] for k in good], [ridges[k] for k in good],
                      [spans[k] for k in good], prior) if len(good) >= 2 else
                     ([], [], [], prior))
    fits = fit_cables_sparse(items)
    results = []
    for (cams, _, prior), (reasons, counts, base, good), fit in zip(jobs, staged, fits,
                                                                    strict=True):
        if len(good) < 2:
            results.append(CableResult(CableObservation(None, None, "; ".join(reasons)
                                                         or "not seen"), base, None, counts))
            continue
        obs, _ = _accept(fit, [cams[k] for k in good], prior, cfg)
        results.append(CableResult(obs, base, fit, counts))
    return results


def measure_cable_sparse(
    cams: Sequence[PerceptionCamera],
    images: Sequence[NDArray[np.uint8] | None],
    prior: CableCurve,
    cfg: TangentConfig | None = None,
    baseline: bool = True,
    diameter_m: float | None = None,
) -> CableResult:
    """:func:`measure_cables_sparse` of one cable (:func:`measure_cable` on the sparse path
    only, no fallback)."""
    return measure_cables_sparse([(cams, images, prior)], cfg, baseline, diameter_m)[0]


def measure_cable(
    cams: Sequence[PerceptionCamera],
    images: Sequence[NDArray[np.uint8] | None],
    prior: CableCurve,
    cfg: TangentConfig | None = None,
    baseline: bool = True,
    diameter_m: float | None = None,
) -> CableResult:
    """Measure one cable's ``u_A`` from the images of its stereo pair (None entries: missing).

    Returns a :class:`CableResult` whose observation has ``u_A_base=None`` and a reason when
    the cable is not seen well enough; ``baseline`` also runs the straight-line fit. With the
    cable ``diameter_m``, each camera's ridge scale and band follow the cable's imaged half
    width ``hw = f d / (2 Z)``: ``sigma = max(cfg.sigma_px, hw / sqrt(3))`` (Steger's condition
    for a bar profile) and ``half_width = max(cfg.half_width_px, 2 hw + 3)``.
    """
    cfg = cfg or TangentConfig()
    if cfg.method == "sparse":
        res = measure_cable_sparse(cams, images, prior, cfg, baseline, diameter_m)
        if res.observation.u_A_base is not None:
            return res
    elif cfg.method != "full":
        raise ValueError(f"TangentConfig.method must be 'sparse' or 'full', not {cfg.method!r}")
    x_lo, x_hi = cfg.x_start_m, cfg.x_start_m + cfg.fit_length_m
    ridges: list[RidgePoints] = []
    reasons = []
    counts = []
    for cam, img in zip(cams, images, strict=True):
        empty = RidgePoints(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))
        if img is None:
            reasons.append(f"{cam.name}: no image")
            ridges.append(empty)
            counts.append(0)
            continue
        roi = roi_polyline(cam, prior, x_lo, x_hi)
        if roi is None:
            reasons.append(f"{cam.name}: predicted cable outside the image")
            ridges.append(empty)
            counts.append(0)
            continue
        sigma, half = _camera_scale(cam, prior, cfg, x_lo, x_hi, diameter_m)
        rp = detect_ridge(img, roi, half, sigma, cfg.polarity)
        ridges.append(rp)
        counts.append(rp.n)
        if rp.n < cfg.min_points:
            reasons.append(f"{cam.name}: {rp.n} ridge points in the ROI")
    base = (straight_line_tangent(cams, ridges, prior, cfg.baseline_length_m, 0.0)
            if baseline else None)
    good = [k for k, rp in enumerate(ridges) if rp.n >= cfg.min_points]
    if len(good) < 2:
        return CableResult(CableObservation(None, None, "; ".join(reasons) or "not seen"),
                           base, None, counts)
    fit = fit_cable_curve([cams[k] for k in good], [ridges[k] for k in good], prior,
                          (x_lo, x_hi), gate_px=cfg.half_width_px + 2,
                          corr_px=2.0 * cfg.sigma_px)
    obs, _ = _accept(fit, [cams[k] for k in good], prior, cfg)
    return CableResult(obs, base, fit, counts)
