"""Lens models: OpenCV's projection against the closed-form model, analytic Jacobians
against central finite differences, and undistortion round trips over the whole image."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_calib.lens import (
    EQUIDISTANT,
    LENS_MODELS,
    RADTAN,
    RATIONAL,
    LensModel,
    LensModelError,
    camera_matrix,
    distort_radtan,
    lens_for_intrinsics,
    lens_model,
)

K = camera_matrix(900.0, 905.0, 640.3, 479.6)
DIST = {
    "radtan": np.array([-0.12, 0.025, 8e-4, -5e-4, -0.002]),
    "rational": np.array([0.3, -0.05, 6e-4, -4e-4, 0.01, 0.42, -0.04, 0.015]),
    "equidistant": np.array([-0.02, 0.004, -0.003, 0.0008]),
}


def _points(rng: np.random.Generator, n: int, half_angle_deg: float) -> np.ndarray:
    """Points in front of the camera within ``half_angle_deg`` of the axis, 2-9 m away."""
    th = np.deg2rad(half_angle_deg) * np.sqrt(rng.uniform(0.0, 1.0, n))
    ph = rng.uniform(0.0, 2 * np.pi, n)
    d = np.c_[np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)]
    return d * rng.uniform(2.0, 9.0, (n, 1))


def _closed_form(lens: LensModel, p: np.ndarray, dist: np.ndarray) -> np.ndarray:
    x, y = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
    if lens is EQUIDISTANT:
        r = np.hypot(x, y)
        th = np.arctan(r)
        k1, k2, k3, k4 = dist
        thd = th * (1 + k1 * th**2 + k2 * th**4 + k3 * th**6 + k4 * th**8)
        xd, yd = thd / r * x, thd / r * y
    elif lens is RATIONAL:
        k1, k2, p1, p2, k3, k4, k5, k6 = dist
        r2 = x * x + y * y
        rad = (1 + k1 * r2 + k2 * r2**2 + k3 * r2**3) / (1 + k4 * r2 + k5 * r2**2 + k6 * r2**3)
        xd = x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    else:
        xd, yd = distort_radtan(np.c_[x, y], dist).T
    return np.c_[K[0, 0] * xd + K[0, 2], K[1, 1] * yd + K[1, 2]]


@pytest.mark.parametrize("lens", LENS_MODELS, ids=lambda m: m.name)
def test_projection_matches_closed_form(lens: LensModel) -> None:
    p = _points(np.random.default_rng(0), 200, 55.0)
    np.testing.assert_allclose(lens.project(p, K, DIST[lens.name]),
                               _closed_form(lens, p, DIST[lens.name]), atol=1e-8)


@pytest.mark.parametrize("lens", LENS_MODELS, ids=lambda m: m.name)
def test_jacobians_match_central_differences(lens: LensModel) -> None:
    rng = np.random.default_rng(1)
    p = _points(rng, 30, 50.0)
    intr = lens.pack(K, DIST[lens.name])
    uv, J_p, J_i = lens.project_with_jacobians(p, K, DIST[lens.name])
    assert J_p.shape == (30, 2, 3) and J_i.shape == (30, 2, lens.n_intrinsics)

    def f(pp: np.ndarray, k: np.ndarray) -> np.ndarray:
        return lens.project(pp, *lens.split(k))

    np.testing.assert_allclose(uv, f(p, intr), atol=1e-12)
    for j in range(3):
        d = np.zeros(3)
        d[j] = 1e-6
        num = (f(p + d, intr) - f(p - d, intr)) / 2e-6
        assert np.abs(num - J_p[:, :, j]).max() < 1e-5 * max(np.abs(J_p[:, :, j]).max(), 1.0)
    for j in range(lens.n_intrinsics):
        h = 1e-6 * max(abs(intr[j]), 1.0)
        d = np.zeros(lens.n_intrinsics)
        d[j] = h
        num = (f(p, intr + d) - f(p, intr - d)) / (2 * h)
        assert np.abs(num - J_i[:, :, j]).max() < 1e-5 * max(np.abs(J_i[:, :, j]).max(), 1.0)


@pytest.mark.parametrize("lens", LENS_MODELS, ids=lambda m: m.name)
def test_undistort_round_trip_whole_image(lens: LensModel) -> None:
    u, v = np.meshgrid(np.linspace(-0.5, 1279.5, 41), np.linspace(-0.5, 959.5, 31))
    uv = np.c_[u.ravel(), v.ravel()]
    rays = lens.rays(uv, K, DIST[lens.name])
    np.testing.assert_allclose(np.linalg.norm(rays, axis=1), 1.0, atol=1e-12)
    assert np.all(rays[:, 2] > 0)
    assert np.abs(lens.project(5.0 * rays, K, DIST[lens.name]) - uv).max() < 1e-7


def test_equidistant_sees_wide_angles() -> None:
    """A 75 deg off-axis point: the equidistant lens keeps it near the image while a
    pinhole would put it 3.7 focal lengths out."""
    p = np.array([[np.sin(np.deg2rad(75.0)), 0.0, np.cos(np.deg2rad(75.0))]])
    u = EQUIDISTANT.project(p, K, np.zeros(4))[0, 0]
    assert u - K[0, 2] == pytest.approx(K[0, 0] * np.deg2rad(75.0), rel=1e-9)
    ray = EQUIDISTANT.rays(np.array([[u, K[1, 2]]]), K, np.zeros(4))
    np.testing.assert_allclose(ray[0], p[0], atol=1e-9)


def test_names_sizes_and_errors() -> None:
    assert lens_model("pinhole-equi") is EQUIDISTANT
    assert lens_model("FISHEYE") is EQUIDISTANT
    assert lens_model("opencv") is RADTAN and lens_model("radtan") is RADTAN
    assert lens_model("rational") is RATIONAL
    assert [lens_for_intrinsics(np.zeros(n)) for n in (9, 12, 8)] == [RADTAN, RATIONAL,
                                                                      EQUIDISTANT]
    with pytest.raises(LensModelError, match="unknown lens model 'kannala'"):
        lens_model("kannala")
    with pytest.raises(LensModelError, match="cam03.dist: the equidistant lens needs 4"):
        EQUIDISTANT.check_dist([0.1, 0.2, 0, 0, 0], "cam03.dist")
    with pytest.raises(LensModelError, match="12 intrinsics"):
        RATIONAL.split(np.zeros(9))
