"""Elastic catenary: Jacobian, solve/inverse round trip, parabolic limit, spurious root."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_servo.cable_catenary import (
    CatenaryError,
    catenary_profile,
    catenary_span,
    catenary_span_dL0,
    solve_catenaries,
    solve_catenary,
    unstretched_length,
)
from cdpr_servo.cable_parabolic import cable_state
from cdpr_servo.robot import RobotModel
from cdpr_servo.statics import tension_distribution

W = 0.98  # N/m
EA = 1.0e6  # N


def test_span_jacobian_matches_central_differences() -> None:
    H, V, L0 = 320.0, 150.0, 10.2
    _, J = catenary_span(H, V, L0, W, EA)
    for j, step in enumerate([1e-3, 1e-3]):
        e = np.zeros(2)
        e[j] = step
        plus = catenary_span(H + e[0], V + e[1], L0, W, EA)[0]
        minus = catenary_span(H - e[0], V - e[1], L0, W, EA)[0]
        np.testing.assert_allclose(J[:, j], (plus - minus) / (2 * step), rtol=1e-7)
    h = 1e-4
    fd = (catenary_span(H, V, L0 + h, W, EA)[0] - catenary_span(H, V, L0 - h, W, EA)[0]) / (2 * h)
    np.testing.assert_allclose(catenary_span_dL0(H, V, L0, W, EA), fd, rtol=1e-7)


def test_solve_and_inverse_round_trip_and_profile_ends() -> None:
    x, z, H = 8.5, 3.7, 300.0
    L0, V = unstretched_length(x, z, H, W, EA)
    sol = solve_catenary(x, z, L0, W, EA)
    assert sol.H_N == pytest.approx(H, rel=1e-9)
    assert sol.V_N == pytest.approx(V, rel=1e-9)
    ends = catenary_profile(sol.H_N, sol.V_N, L0, W, EA, np.array([0.0, L0]))
    np.testing.assert_allclose(ends[0], [0, 0], atol=1e-12)
    np.testing.assert_allclose(ends[1], [x, z], atol=1e-9)


def test_rigid_catenary_tends_to_the_parabola(cogiro: RobotModel) -> None:
    """EA → ∞: the catenary through the parabolic cable's ends with L0 = l has (nearly) its H.

    The parabola is the shallow-sag approximation: the relative difference in H is O(r²)
    with r = w L / H ≈ 0.03 on CoGiRo.
    """
    T = cogiro.task_pose([2, 1, 1], [0.0, 0.17, 0.35])
    st = cable_state(cogiro, T, tension_distribution(cogiro, T))
    w = cogiro.w_N_per_m
    for i in range(cogiro.n_cables):
        sol = solve_catenary(st.B_cable[i, 0], -st.B_cable[i, 2], st.length_m[i], w, 1e13)
        assert sol.H_N == pytest.approx(st.theta_bx_N[i], rel=5 * st.r[i] ** 2)
        assert sol.V_N == pytest.approx(st.theta_A_base[i, 2], rel=5 * st.r[i] ** 2)


def test_spurious_negative_root_is_avoided() -> None:
    """A seed with the wrong sign of sag still converges to the physical root H > 0."""
    x, z, H = 8.5, 3.7, 300.0
    L0, V = unstretched_length(x, z, H, W, EA)
    sol = solve_catenary(x, z, L0, W, EA, seed=(5.0, -400.0))
    assert sol.H_N == pytest.approx(H, rel=1e-8)
    with pytest.raises(CatenaryError, match="need x > 0"):
        solve_catenary(-1.0, 3.7, L0, W, EA)


def _random_cables(rng: np.random.Generator, k: int) -> tuple[np.ndarray, ...]:
    """k catenaries of known forces: spans, unstretched lengths and (H, V) from the inverse."""
    x = rng.uniform(2.0, 14.0, k)
    z = rng.uniform(-1.0, 5.0, k)
    H = rng.uniform(100.0, 3000.0, k)
    L0, V = np.array([unstretched_length(x[i], z[i], H[i], W, EA) for i in range(k)]).T
    return x, z, L0, H, V


def test_batched_solve_matches_the_one_by_one_solve_and_the_inverse() -> None:
    """All cables together from warm starts (a few % off) give the forces of the closed-form
    inverse and of solve_catenary; a seed that is no use falls back on the latter."""
    rng = np.random.default_rng(3)
    x, z, L0, H, V = _random_cables(rng, 40)
    seed_H = H * rng.uniform(0.9, 1.1, H.size)
    seed_V = V + rng.uniform(-30.0, 30.0, V.size)
    seed_H[:3] = [np.nan, -5.0, 1e-3 * H[2]]  # not finite, negative, far off
    seed_V[3] = -400.0  # the wrong sign of sag
    sol = solve_catenaries(x, z, L0, W, EA, seed_H, seed_V)
    np.testing.assert_allclose(sol.H_N, H, rtol=1e-8)
    np.testing.assert_allclose(sol.V_N, V, rtol=1e-8, atol=1e-6)
    assert np.all(sol.residual_m <= 1e-9 * L0)
    for i in range(x.size):
        one = solve_catenary(x[i], z[i], L0[i], W, EA, seed=(H[i], V[i]))
        assert sol.H_N[i] == pytest.approx(one.H_N, rel=1e-9)
        assert sol.V_N[i] == pytest.approx(one.V_N, rel=1e-9, abs=1e-6)
        np.testing.assert_allclose(sol.J_span[i], catenary_span(one.H_N, one.V_N, L0[i], W, EA)[1],
                                   rtol=1e-6)
    with pytest.raises(CatenaryError, match="cable 2"):
        solve_catenaries(np.array([1.0, -1.0]), z[:2], L0[:2], W, EA, H[:2], V[:2])
