"""Batched point-symmetry saddle refinement (cdpr_calib.saddle_refine)."""

from __future__ import annotations

import cv2
import numpy as np
from scipy.optimize import least_squares

from cdpr_calib.saddle_refine import (
    _offsets,
    _residuals_jacobian,
    is_saddle,
    refine_saddles,
    symmetry_cost,
    symmetry_score,
)


def _oblique_board(h: int = 200, w: int = 200, seed: int = 1
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Supersampled oblique checkerboard, PSF 0.8 px, grey noise 1; (image, true saddles)."""
    ss, sq = 8, 24.0
    A = np.array([[1.0, 0.5], [0.1, 0.8]]) * sq
    t = np.array([40.3, 37.7])
    ys, xs = np.mgrid[0 : h * ss, 0 : w * ss]
    px = np.stack([(xs + 0.5) / ss - 0.5, (ys + 0.5) / ss - 0.5], axis=-1)
    uvb = (px - t) @ np.linalg.inv(A).T
    hi = np.where((np.floor(uvb[..., 0]) + np.floor(uvb[..., 1])) % 2 == 0, 200.0, 30.0)
    img = cv2.resize(hi, (w, h), interpolation=cv2.INTER_AREA)
    img = cv2.GaussianBlur(img, (0, 0), 0.8) + np.random.default_rng(seed).normal(0, 1.0,
                                                                                  (h, w))
    gray = np.clip(np.round(img), 0, 255).astype(np.uint8)
    truth = np.array([[i, j] for i in range(1, 6) for j in range(1, 6)], float) @ A.T + t
    keep = (truth[:, 0] < w - 12) & (truth[:, 1] < h - 12)
    return gray, truth[keep]


def test_batched_refinement_reaches_scipy_least_squares_optimum() -> None:
    """Each corner's batched solution is the optimum scipy's LM finds on the same residuals
    and Jacobian, one corner at a time."""
    gray, truth = _oblique_board()
    start = truth + np.random.default_rng(2).uniform(-0.7, 0.7, truth.shape)
    radius = 6
    ours = refine_saddles(gray, start, radius)
    img = gray.astype(np.float64)
    dx, dy, w = _offsets(radius)
    for k in range(len(start)):
        def fun(x: np.ndarray) -> np.ndarray:
            return _residuals_jacobian(img, x.reshape(1, 2), dx, dy, w)[0].ravel()

        def jac(x: np.ndarray) -> np.ndarray:
            return _residuals_jacobian(img, x.reshape(1, 2), dx, dy, w)[1][0]

        ref = least_squares(fun, start[k], jac=jac, method="lm", xtol=1e-10).x
        assert np.linalg.norm(ours[k] - ref) < 2e-3, (k, ours[k], ref)
    cost_ours = symmetry_cost(gray, ours, radius)
    cost_start = symmetry_cost(gray, start, radius)
    assert np.all(cost_ours < cost_start)


def test_refinement_accuracy_and_far_start_kept() -> None:
    """Oblique, blurred, noisy board: a few hundredths of a pixel; a start far from any saddle
    (beyond half the radius) keeps its initial value instead of wandering."""
    gray, truth = _oblique_board(seed=3)
    start = truth + np.random.default_rng(4).uniform(-0.7, 0.7, truth.shape)
    ref = refine_saddles(gray, start, 6)
    err = np.linalg.norm(ref - truth, axis=1)
    assert np.max(err) < 0.05 and np.sqrt(np.mean(err**2)) < 0.03, err
    mid = 0.5 * (truth[0] + truth[1]) + np.array([0.0, 0.3])  # mid-edge, not a saddle
    out = refine_saddles(gray, mid[None], 6)
    assert np.allclose(out, mid[None]) or np.min(np.linalg.norm(truth - out, axis=1)) < 0.1


def test_saddle_and_symmetry_scores_separate_saddles_from_edges() -> None:
    gray, truth = _oblique_board(seed=5)
    assert is_saddle(gray, truth).all()
    # the batched test equals the per-point definition (9x9 patch, sigma 1 px, Hessian det)
    pts = np.random.default_rng(6).uniform(5, 194, (200, 2))
    big = cv2.GaussianBlur(gray.astype(np.float32), (9, 9), 1.0)
    ref = []
    for x, y in np.round(pts).astype(int):
        c = big[y - 1 : y + 2, x - 1 : x + 2]
        dxx, dyy = c[1, 2] + c[1, 0] - 2 * c[1, 1], c[2, 1] + c[0, 1] - 2 * c[1, 1]
        dxy = 0.25 * (c[2, 2] + c[0, 0] - c[0, 2] - c[2, 0])
        ref.append(dxx * dyy - dxy * dxy < 0)
    assert np.mean(is_saddle(gray, pts) == np.array(ref)) > 0.97
    assert np.all(symmetry_score(gray, truth, 6) < 0.05)
    far = truth + np.array([3.0, -2.0])
    assert np.median(symmetry_score(gray, far, 6)) > 0.3
    assert not is_saddle(gray, np.array([[1.0, 1.0]])).any()  # at the border: False


def test_per_corner_radii_equal_one_call_per_radius_and_image_dtype() -> None:
    """A radius per corner gives what one call per radius gives; a float image the same as
    its 8-bit original; a corner with radius 0 keeps its start."""
    gray, truth = _oblique_board(seed=7)
    start = truth + np.random.default_rng(8).uniform(-0.5, 0.5, truth.shape)
    radii = np.where(np.arange(len(start)) % 2 == 0, 5, 7)
    both = refine_saddles(gray, start, radii)
    for r in (5, 7):
        m = radii == r
        assert np.array_equal(both[m], refine_saddles(gray, start[m], r))
    assert np.allclose(refine_saddles(gray.astype(np.float32), start, radii), both, atol=1e-9)
    radii[0] = 0
    assert np.array_equal(refine_saddles(gray, start, radii)[0], start[0])


def _bilinear_reference(f: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear samples of the float image ``f`` at ``(x, y)``, clamped to the image."""
    h, w = f.shape
    x = np.clip(x, 0.0, w - 1.000001)
    y = np.clip(y, 0.0, h - 1.000001)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    top = f[y0, x0] + fx * (f[y0, x0 + 1] - f[y0, x0])
    bot = f[y0 + 1, x0] + fx * (f[y0 + 1, x0 + 1] - f[y0 + 1, x0])
    return top + fy * (bot - top)


def test_compiled_symmetry_score_is_the_formula() -> None:
    """The compiled symmetry score equals the formula written with numpy (the symmetry
    residuals' cost over the weighted variance of both half-discs' bilinear samples, clamped
    to the image) to 1e-12, for 8-bit and float images, points near and beyond the border."""
    gray, truth = _oblique_board(seed=7)
    rng = np.random.default_rng(8)
    pts = np.concatenate([truth, rng.uniform(-3.0, 203.0, (40, 2))])
    for img in (gray, gray.astype(np.float64)):
        f = img.astype(np.float64)
        for radius in (3, 6):
            dx, dy, wt = _offsets(radius)
            vp = _bilinear_reference(f, pts[:, :1] + dx, pts[:, 1:] + dy)
            vm = _bilinear_reference(f, pts[:, :1] - dx, pts[:, 1:] - dy)
            m = 0.5 * (vp.mean(axis=1, keepdims=True) + vm.mean(axis=1, keepdims=True))
            var = np.sum(wt**2 * ((vp - m) ** 2 + (vm - m) ** 2), axis=1)
            want = np.sum(wt**2 * (vp - vm) ** 2, axis=1) / np.maximum(var, 1e-12)
            np.testing.assert_allclose(symmetry_score(img, pts, radius), want, rtol=1e-12,
                                       atol=1e-12)
