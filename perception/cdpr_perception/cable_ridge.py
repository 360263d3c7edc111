"""Cable ridges in one image: Steger's detector on a band, or on sparse cross-sections.

- :func:`detect_ridge` (the full path): Gaussian derivatives of the image (scale
  ``sigma_px``) in a band around the projected prior; the normal is the Hessian eigenvector of
  largest |eigenvalue|, the sub-pixel centre the zero of the first derivative along it,
  ``t = -(g . n) / (n^T H n)``, kept within half a pixel of the pixel centre and when the
  curvature has the cable's polarity (dark on bright or bright on dark).
- :func:`sparse_ridge`, :func:`sparse_ridges_camera` (the sparse path): the same 1-D condition
  on ``n_stations`` profiles across the projected prior (:func:`sample_cross_sections`,
  :func:`locate_ridge_1d`), each point with its station's span.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np
from numpy.typing import NDArray

from cdpr_core.types import FloatArray
from cdpr_perception.cable_curve import CableCurve
from cdpr_perception.cameras import (
    PerceptionCamera,
    cam_K,
    cam_resolution,
    project_base,
)
from cdpr_perception.ridge_kernel import (
    abs_peaks,
    profile_derivatives,
    ridge_peaks,
    sample_profiles,
)

if TYPE_CHECKING:
    from cdpr_perception.cable_tangent import TangentConfig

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


def station_spans(x_lo: float, x_hi: float, n_stations: int) -> FloatArray:
    """Spans (3 n + 1,) m the sparse path projects per cable: the ``n`` stations spread
    uniformly over ``[x_lo, x_hi]``, the same 1 mm before and after (the projected tangent),
    and the middle (the cable's depth, for its imaged width)."""
    x = np.linspace(x_lo, x_hi, n_stations)
    return np.concatenate([x, x - 1e-3, x + 1e-3, [0.5 * (x_lo + x_hi)]])


def station_points(priors: Sequence[CableCurve], x_lo: float, x_hi: float,
                   n_stations: int) -> FloatArray:
    """Base-frame points (k (3 n + 1), 3) of every prior at its :func:`station_spans`, in
    prior order (the same for every camera)."""
    xs = station_spans(x_lo, x_hi, n_stations)
    if not priors:
        return np.zeros((0, 3))
    return np.concatenate([p.points(xs) for p in priors])


def project_stations(cam: PerceptionCamera, priors: Sequence[CableCurve], x_lo: float,
                     x_hi: float, n_stations: int, points_base: FloatArray | None = None
                     ) -> tuple[FloatArray, FloatArray]:
    """Pixels (k, 3 n + 1, 2) and depths (k, 3 n + 1) m of every prior's
    :func:`station_spans` in one camera (one projection call); ``points_base``: their
    :func:`station_points`, to share between cameras."""
    L = 3 * int(n_stations) + 1
    if not priors:
        return np.zeros((0, L, 2)), np.zeros((0, L))
    if points_base is None:
        points_base = station_points(priors, x_lo, x_hi, n_stations)
    uv, depth = project_base(cam, points_base)
    return uv.reshape(len(priors), L, 2), depth.reshape(len(priors), L)


def station_lengths_px(cam: PerceptionCamera, uv: FloatArray, depth: FloatArray,
                       n_stations: int) -> FloatArray:
    """Length (k,) px of each prior's projected stations (:func:`project_stations`' ``uv``
    (k, L, 2), ``depth`` (k, L); its first ``n_stations`` columns) inside the image, in front
    of the camera: the polyline through them (through those inside when some are not; 0
    with fewer than 2)."""
    w, h = cam_resolution(cam)
    q, z = uv[:, :n_stations], depth[:, :n_stations]
    m = (z > 0) & (q[..., 0] >= 0) & (q[..., 0] <= w - 1) & (q[..., 1] >= 0) & \
        (q[..., 1] <= h - 1)
    seg = np.sqrt(np.sum(np.diff(q, axis=1) ** 2, axis=2))
    out = np.where(m.all(axis=1), seg.sum(axis=1), 0.0)
    for i in np.flatnonzero(~m.all(axis=1) & (m.sum(axis=1) >= 2)):  # partly outside
        out[i] = float(np.sum(np.linalg.norm(np.diff(q[i][m[i]], axis=0), axis=1)))
    return np.asarray(out, np.float64)


def sparse_ridges_camera(
    image: NDArray[np.uint8],
    cam: PerceptionCamera,
    priors: Sequence[CableCurve],
    x_lo: float,
    x_hi: float,
    n_stations: int,
    cfg: TangentConfig,
    diameter_m: float | None,
    stations: tuple[FloatArray, FloatArray] | None = None,
) -> list[tuple[RidgePoints, FloatArray]]:
    """:func:`sparse_ridge` of several cables in one camera, each with its
    :func:`_camera_scale` (``cfg``, ``diameter_m``): one projection of all the stations and
    one sampling pass (profiles of the longest length, each cable's located on its own
    central part: the same samples, so the same points as :func:`sparse_ridge`).
    ``stations``: the priors' :func:`project_stations` in this camera when the caller has
    them already."""
    k = len(priors)
    if k == 0:
        return []
    x = np.linspace(x_lo, x_hi, n_stations)
    n = len(x)
    L = 3 * n + 1
    if stations is None:
        stations = project_stations(cam, priors, x_lo, x_hi, n_stations)
    uv_all = stations[0].reshape(k * L, 2)
    depth_all = stations[1].reshape(k * L)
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

