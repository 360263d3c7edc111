"""Per-camera intrinsics initialisation (``cv2.calibrateCamera``, ``cv2.fisheye.calibrate`` for
the equidistant lens) and single-view board poses (PnP), both on the detections of one
camera."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from .lens import EQUIDISTANT, RADTAN, RATIONAL, LensModel, camera_matrix, lens_for_intrinsics
from .observations import BoardDetection, FloatArray, TargetLayout
from .projection import K_dist_to_intrinsics, intrinsics_to_K_dist

COVERAGE_GRID = (8, 6)
FISHEYE_FOCAL_FRACTIONS = (0.5, 0.4, 0.6, 0.3)
"""Initial focal lengths of ``cv2.fisheye.calibrate``, as fractions of the larger image side."""


class IntrinsicsInitError(ValueError):
    """A camera has too few views, or too little coverage, to estimate its intrinsics."""


class LowCoverageError(IntrinsicsInitError):
    """The board corners cover less of the image than ``min_coverage``: the full lens model
    is poorly determined from this camera alone (``coverage``: the fraction)."""

    def __init__(self, message: str, coverage: float) -> None:
        super().__init__(message)
        self.coverage = coverage


@dataclass
class IntrinsicsInitOptions:
    """Requirements for estimating one camera's intrinsics from its board views.

    Attributes
    ----------
    min_views : int
        Views (one board in one frame) with at least ``min_corners_per_view`` corners.
    min_corners_per_view : int
    min_coverage : float
        Fraction of the cells of a ``COVERAGE_GRID`` over the image that hold a corner.
    max_views : int
        At most this many views go to ``calibrateCamera`` (spread over the set).
    max_rms_px : float
        ``calibrateCamera`` must fit the views to this RMS [px]; above it, the views whose
        own RMS is above the ``keep_quantile`` of the views' are dropped and it runs again, at
        most ``max_retries`` times. A few views whose initial pose is far off (close, partial
        views of a distorted lens) can make its Levenberg-Marquardt diverge for all: on the
        projection-only cogiro-12 scene with the 10 x 8 wand a stereo camera's focal length
        came out 38 000 px off at 38 px RMS, and 0.06 px off once its worst quarter of the
        views was dropped.
    keep_quantile : float
    max_retries : int
    """

    min_views: int = 4
    min_corners_per_view: int = 8
    min_coverage: float = 0.25
    max_views: int = 40
    max_rms_px: float = 2.0
    keep_quantile: float = 0.75
    max_retries: int = 3


def coverage_fraction(pixels: FloatArray, resolution: tuple[int, int]) -> float:
    """Fraction of the ``COVERAGE_GRID`` cells of the image that contain a corner."""
    w, h = resolution
    gx, gy = COVERAGE_GRID
    if len(pixels) == 0:
        return 0.0
    ix = np.clip((pixels[:, 0] / w * gx).astype(int), 0, gx - 1)
    iy = np.clip((pixels[:, 1] / h * gy).astype(int), 0, gy - 1)
    return float(len(set(zip(ix.tolist(), iy.tolist(), strict=True)))) / (gx * gy)


def calibrate_intrinsics(
    camera: str,
    detections: list[BoardDetection],
    layout: TargetLayout,
    resolution: tuple[int, int],
    options: IntrinsicsInitOptions | None = None,
    *,
    reduced: bool = False,
    lens: LensModel = RADTAN,
) -> tuple[FloatArray, float]:
    """Intrinsics of one camera by ``cv2.calibrateCamera`` from its board views
    (``CALIB_RATIONAL_MODEL`` for the rational lens, ``cv2.fisheye.calibrate`` for the
    equidistant one).

    Parameters
    ----------
    camera : str
    detections : list[BoardDetection]
        This camera's detections (any board).
    layout : TargetLayout
    resolution : (w, h)
    options : IntrinsicsInitOptions, optional
    reduced : bool
        Skip the coverage requirement and fit a reduced lens model (``k1, k2``; no
        tangential terms, no ``k3``) that few, central views determine: an initial value for a
        bundle adjustment that estimates the full model with the help of other cameras.
    lens : LensModel
        The camera's lens model (radtan by default).

    Returns
    -------
    intrinsics : (lens.n_intrinsics,)
    rms_px : float
        RMS reprojection error of OpenCV's fit.

    Raises
    ------
    IntrinsicsInitError
        Too few views, or :class:`LowCoverageError` (too little image coverage; not with
        ``reduced``); the message names the camera and the numbers.
    """
    opts = options or IntrinsicsInitOptions()
    views = [d for d in detections if len(d.corner_ids) >= opts.min_corners_per_view]
    # a static camera sees a fixed board the same way in every frame: one view of it is enough
    best_fixed: dict[str, BoardDetection] = {}
    for d in views:
        if d.board in layout.fixed:
            if d.board not in best_fixed or len(d.corner_ids) > len(best_fixed[d.board].corner_ids):
                best_fixed[d.board] = d
    views = [d for d in views if d.board not in layout.fixed] + list(best_fixed.values())
    if len(views) < opts.min_views:
        raise IntrinsicsInitError(
            f"{camera}: {len(views)} usable board views (>= {opts.min_corners_per_view} corners), "
            f"at least {opts.min_views} needed to estimate its intrinsics "
            "(add views, or give --init with known intrinsics)"
        )
    allpix = np.concatenate([d.pixels for d in views])
    cov = coverage_fraction(allpix, resolution)
    if cov < opts.min_coverage and not reduced:
        raise LowCoverageError(
            f"{camera}: board corners cover {cov:.0%} of the image "
            f"(at least {opts.min_coverage:.0%} needed to estimate its intrinsics alone)", cov
        )
    if len(views) > opts.max_views:
        # keep the views with most corners among an even spread over the sequence
        idx = np.linspace(0, len(views) - 1, opts.max_views).round().astype(int)
        views = [views[i] for i in sorted(set(idx.tolist()))]
    w, h = resolution
    f0 = 0.8 * max(w, h)
    flags = cv2.CALIB_USE_INTRINSIC_GUESS
    if reduced:
        flags |= cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST
    crit = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100, 1e-10)
    for attempt in range(opts.max_retries + 1):
        obj = [layout.board_points[d.board][d.corner_ids].astype(np.float32) for d in views]
        img = [d.pixels.astype(np.float32) for d in views]
        # a fresh guess each attempt: calibrateCamera overwrites the array it is given
        K0 = np.array([[f0, 0, (w - 1) / 2], [0, f0, (h - 1) / 2], [0, 0, 1]])
        try:
            if lens is EQUIDISTANT:
                rms, K, dist, per_view = _fisheye_calibrate(obj, img, (w, h), K0, crit)
            else:
                rms, K, dist, _, _, _, _, per_view = cv2.calibrateCameraExtended(  # type: ignore[assignment]
                    obj, img, (w, h), K0, np.zeros(lens.n_dist),
                    flags=flags | (cv2.CALIB_RATIONAL_MODEL if lens is RATIONAL else 0),
                    criteria=crit,
                )
        except cv2.error as exc:
            raise IntrinsicsInitError(f"{camera}: calibrateCamera failed ({exc.msg})") from exc
        per_view = np.asarray(per_view, dtype=float).ravel()
        keep = per_view <= np.quantile(per_view, opts.keep_quantile)
        if rms <= opts.max_rms_px or attempt == opts.max_retries or keep.sum() < opts.min_views:
            break
        views = [d for d, k in zip(views, keep, strict=True) if k]
    d_out = np.asarray(dist, dtype=float).ravel()
    if lens is RADTAN:
        intr = K_dist_to_intrinsics(np.asarray(K, dtype=float), d_out)
    else:
        intr = lens.pack(np.asarray(K, dtype=float), d_out[: lens.n_dist])
    if not np.all(np.isfinite(intr)) or intr[0] <= 0 or intr[1] <= 0:
        raise IntrinsicsInitError(f"{camera}: calibrateCamera gave invalid intrinsics {intr}")
    return intr, float(rms)


def _fisheye_calibrate(
    obj: list[NDArray[np.float32]], img: list[NDArray[np.float32]], size: tuple[int, int],
    K0: FloatArray, crit: tuple[int, int, float],
) -> tuple[float, FloatArray, FloatArray, FloatArray]:
    """``cv2.fisheye.calibrate`` (no skew, extrinsics recomputed at each step) with the
    per-view RMS [px] that ``calibrateCameraExtended`` gives for the pinhole lenses.

    Its initial board poses come from undistorting the corners with the initial ``K``: a
    focal length far off leaves too few corners undistortable (the cogiro-12 stereo cameras
    with a 128 deg equidistant lens failed from ``0.8 max(w, h)``, and from ``0.3 max(w, h)``,
    and converged from 0.4-0.6), so the focal lengths ``FISHEYE_FOCAL_FRACTIONS x max(w, h)``
    are tried in turn, then ``K0``'s; the first fit under 2 px RMS is kept, else the best.
    """
    o = [np.asarray(p, np.float64).reshape(-1, 1, 3) for p in obj]
    i = [np.asarray(p, np.float64).reshape(-1, 1, 2) for p in img]
    flags = (cv2.fisheye.CALIB_USE_INTRINSIC_GUESS | cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC
             | cv2.fisheye.CALIB_FIX_SKEW)
    best: tuple[float, Any, Any, Any, Any] | None = None
    last_error: cv2.error | None = None
    for f0 in [fr * max(size) for fr in FISHEYE_FOCAL_FRACTIONS] + [float(K0[0, 0])]:
        K_init = K0.copy()
        K_init[0, 0] = K_init[1, 1] = f0
        try:
            fit = cv2.fisheye.calibrate(o, i, size, K_init, np.zeros(4), None, None, flags,
                                        crit)
        except cv2.error as exc:
            last_error = exc
            continue
        if np.isfinite(fit[0]) and (best is None or fit[0] < best[0]):
            best = fit
        if best is not None and best[0] <= 2.0:
            break
    if best is None:
        assert last_error is not None
        raise last_error
    rms, K, D, rvecs, tvecs = best
    per_view = np.array([
        np.sqrt(np.mean(np.sum((cv2.fisheye.projectPoints(p, r, t, K, D)[0] - q) ** 2,
                               axis=2)))
        for p, q, r, t in zip(o, i, rvecs, tvecs, strict=True)
    ])
    return float(rms), np.asarray(K, float), np.asarray(D, float).ravel(), per_view


def solve_pnp(
    p_obj: FloatArray, pixels: FloatArray, intr: FloatArray
) -> tuple[FloatArray, float, float] | None:
    """Pose ``T_cam_obj`` (4, 4) of a rigid point set from its pixels.

    Planar point sets use IPPE (both solutions are kept and the one with the lower
    reprojection error wins; the ratio of the two errors tells how ambiguous it was), others
    SQPnP; then Levenberg–Marquardt refinement.

    Returns
    -------
    (T_cam_obj, rms_px, ambiguity) or None
        ``ambiguity`` = best error / second error (near 1: ambiguous). None when PnP fails.
    """
    lens = lens_for_intrinsics(intr)
    K, dist = intrinsics_to_K_dist(intr, lens)
    obj = np.ascontiguousarray(p_obj, dtype=float).reshape(-1, 1, 3)
    if lens is not RADTAN:
        # other lenses: PnP on the undistorted pixels of an ideal pinhole camera with K
        xy = lens.undistort(pixels, K, dist)
        pixels_lens = pixels
        pixels = xy * np.diag(K)[:2] + K[:2, 2]
        K, dist = camera_matrix(*intr[:4]), np.zeros(5)
    img = np.ascontiguousarray(pixels, dtype=float).reshape(-1, 1, 2)
    if len(obj) < 4:
        return None
    centered = p_obj - p_obj.mean(axis=0)
    sv = np.linalg.svd(centered, compute_uv=False)
    planar = sv[2] < 1e-6 * max(sv[0], 1e-12)
    try:
        # IPPE accepts any coplanar points (not only z = 0) and returns both solutions
        flag = cv2.SOLVEPNP_IPPE if planar else cv2.SOLVEPNP_SQPNP
        n, rvecs, tvecs, errs = cv2.solvePnPGeneric(obj, img, K, dist, flags=flag)
    except cv2.error:
        return None
    if n == 0:
        return None
    errs_a = np.asarray(errs, dtype=float).ravel()
    order = np.argsort(errs_a)
    best = int(order[0])
    ambiguity = float(errs_a[best] / errs_a[order[1]]) if n > 1 and errs_a[order[1]] > 0 else 0.0
    rvec = np.asarray(rvecs[best], dtype=float).reshape(3, 1)
    tvec = np.asarray(tvecs[best], dtype=float).reshape(3, 1)
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, dist, rvec, tvec)
    T_cam_obj = np.eye(4)
    T_cam_obj[:3, :3] = cv2.Rodrigues(rvec)[0]
    T_cam_obj[:3, 3] = np.asarray(tvec).ravel()
    if lens is RADTAN:
        uv, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
    else:
        uv = lens.project(p_obj @ T_cam_obj[:3, :3].T + T_cam_obj[:3, 3], *lens.split(intr))
        pixels = pixels_lens
    rms = float(np.sqrt(np.mean(np.sum((uv.reshape(-1, 2) - pixels) ** 2, axis=1))))
    if not np.all(np.isfinite(T_cam_obj)):
        return None
    return T_cam_obj, rms, ambiguity


__all__ = [
    "IntrinsicsInitError",
    "LowCoverageError",
    "IntrinsicsInitOptions",
    "calibrate_intrinsics",
    "coverage_fraction",
    "solve_pnp",
    "intrinsics_to_K_dist",
]
