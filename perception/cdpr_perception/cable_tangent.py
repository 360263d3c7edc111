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

The steps live in modules of their own: the curve type in :mod:`cdpr_perception.cable_curve`,
the ridge detectors in :mod:`cdpr_perception.cable_ridge`, the fits in
:mod:`cdpr_perception.cable_fit`, the baseline in :mod:`cdpr_perception.cable_baseline`; this
module measures a cable (ROI, detector, fit, acceptance) and re-exports their names.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cdpr_core.types import FloatArray
from cdpr_perception.cable_baseline import straight_line_tangent
from cdpr_perception.cable_curve import Z_UP, CableCurve, u_A_from_params
from cdpr_perception.cable_fit import (
    CableFit,
    CurveData,
    curve_jacobian,
    curve_residuals,
    fit_cable_curve,
    fit_cable_curve_sparse,
    fit_cables_sparse,
)
from cdpr_perception.cable_ridge import (
    RidgePoints,
    RidgeProfiles,
    detect_ridge,
    locate_ridge_1d,
    project_stations,
    sample_cross_sections,
    sparse_ridge,
    sparse_ridges_camera,
    station_lengths_px,
    station_points,
    station_spans,
)
from cdpr_perception.cameras import PerceptionCamera, cam_K, cam_resolution, project_base
from cdpr_perception.measurement import CableObservation

__all__ = [
    "Z_UP",
    "CableCurve",
    "u_A_from_params",
    "RidgePoints",
    "RidgeProfiles",
    "detect_ridge",
    "locate_ridge_1d",
    "sample_cross_sections",
    "sparse_ridge",
    "sparse_ridges_camera",
    "station_spans",
    "station_points",
    "project_stations",
    "station_lengths_px",
    "CableFit",
    "CurveData",
    "curve_residuals",
    "curve_jacobian",
    "fit_cable_curve",
    "fit_cable_curve_sparse",
    "fit_cables_sparse",
    "straight_line_tangent",
    "TangentConfig",
    "CableResult",
    "roi_polyline",
    "prior_samples",
    "projected_lengths_px",
    "measure_cables_sparse",
    "measure_cable_sparse",
    "measure_cable",
]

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
    stations: Mapping[tuple[int, int], tuple[FloatArray, FloatArray]] | None = None,
) -> list[CableResult]:
    """The sparse path for several cables: per cable and camera ``cfg.n_stations``
    cross-sections of the predicted curve (:func:`sparse_ridge`) over the fitted span, then
    all cables fitted in one solve (:func:`fit_cables_sparse`). ``jobs``: per cable (cameras,
    their images or None, prior); a camera (the same object) must have the same image in
    every job: the ridges of all its cables are found in one pass
    (:func:`sparse_ridges_camera`). ``stations``: the projected stations
    (:func:`project_stations`, one prior's (L, 2) pixels and (L,) depths) keyed by
    ``(id(camera), id(prior))``, where the caller has them already (all or none of a
    camera's). Each observation is None with a reason when it fails (no fallback here, see
    :func:`measure_cable`)."""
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
        cam_priors = [jobs[j][2] for j, _ in pairs]
        given = None
        if stations is not None and all((id(cam), id(p)) in stations for p in cam_priors):
            given = (np.stack([stations[(id(cam), id(p))][0] for p in cam_priors]),
                     np.stack([stations[(id(cam), id(p))][1] for p in cam_priors]))
        res = sparse_ridges_camera(img, cam, cam_priors, x_lo, x_hi, cfg.n_stations, cfg,
                                   diameter_m, stations=given)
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
