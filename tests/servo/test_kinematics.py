"""D_a and its intermediate matrices against central finite differences ."""

from __future__ import annotations

import zlib

import numpy as np
import pytest

from cdpr_core.geometry import move_by_twist as move_along_twist
from cdpr_servo.cable_parabolic import cable_state, chord_geometry
from cdpr_servo.kinematics import (
    KinematicsError,
    kinematic_blocks,
    massless_jacobian,
    sagging_jacobian,
)
from cdpr_servo.robot import RobotModel, load_robot
from cdpr_servo.statics import platform_wrench_residual, tension_distribution

from .conftest import PAPER_PRESETS, random_feasible_poses

H_STEP = 1e-5  # s, at unit-order twists: O(h²) truncation ~1e-10, roundoff ~1e-11 relative


def _measure(robot: RobotModel, T: np.ndarray, H: np.ndarray):
    st = cable_state(robot, T, H)
    return st.u_A_base, st.tension_A_N


@pytest.mark.parametrize("preset", ["cogiro", *PAPER_PRESETS])
def test_D_a_matches_central_difference_of_length(preset: str) -> None:
    """(a) D_a τ = d/dt l(pose, ϑ_Bx) with ϑ_Bx moved by D_s τ, rel. err ≤ 1e-6, 100 poses."""
    robot = load_robot(preset)
    rng = np.random.default_rng(11)
    worst = 0.0
    for T, H in random_feasible_poses(robot, 100, seed=zlib.crc32(preset.encode())):
        u_A, tA = _measure(robot, T, H)
        D_a, D_s = sagging_jacobian(robot, T, u_A, tA)
        tau = rng.normal(size=6) * np.array([1, 1, 1, 0.3, 0.3, 0.3])
        Hd = D_s @ tau
        lp = cable_state(robot, move_along_twist(T, tau, H_STEP), H + H_STEP * Hd).length_m
        lm = cable_state(robot, move_along_twist(T, tau, -H_STEP), H - H_STEP * Hd).length_m
        fd = (lp - lm) / (2 * H_STEP)
        worst = max(worst, float(np.linalg.norm(fd - D_a @ tau) / np.linalg.norm(D_a @ tau)))
    assert worst <= 1e-6


def _residual_ratio(robot: RobotModel, moving_weight: bool) -> float:
    T = robot.task_pose([0.8, 0.4, 0.3], [0.05, 0.12, 0.2])
    H = tension_distribution(robot, T)
    u_A, tA = _measure(robot, T, H)
    _, D_s = sagging_jacobian(robot, T, u_A, tA, moving_weight=moving_weight)
    tau = np.array([0.1, -0.2, 0.15, 0.2, -0.1, 0.3])
    res = []
    for h in (4e-3, 2e-3):
        res.append(
            np.linalg.norm(
                platform_wrench_residual(robot, move_along_twist(T, tau, h), H + h * D_s @ tau)
            )
        )
    return float(res[0] / res[1])


def test_wrench_balance_second_order_with_moving_weight(cogiro: RobotModel) -> None:
    """(b) With the weight's turning moment in (32), the residual is O(h²): ratio ≈ 4.

    The paper's form (ẇ_Fe = 0) leaves an O(h) residual (ratio ≈ 2) on CoGiRo, whose centre
    of mass is 0.27 m from E; both agree when E is the centre of mass.
    """
    assert _residual_ratio(cogiro, moving_weight=True) == pytest.approx(4.0, rel=0.05)
    assert _residual_ratio(cogiro, moving_weight=False) == pytest.approx(2.0, rel=0.05)
    at_com = cogiro.model_copy(
        update={"platform": cogiro.platform.model_copy(update={"com_platform": [0.0, 0.0, 0.0]})}
    )
    assert _residual_ratio(at_com, moving_weight=False) == pytest.approx(4.0, rel=0.05)


@pytest.fixture(scope="module")
def blocks_case(cogiro: RobotModel):
    T = cogiro.task_pose([1.2, -0.7, 0.5], [0.1, -0.05, 0.25])
    H = tension_distribution(cogiro, T)
    u_A, tA = _measure(cogiro, T, H)
    return T, H, kinematic_blocks(cogiro, T, u_A, tA)


def _fd(f, T: np.ndarray, tau: np.ndarray, h: float = 1e-6) -> np.ndarray:
    return (f(move_along_twist(T, tau, h)) - f(move_along_twist(T, tau, -h))) / (2 * h)


@pytest.mark.parametrize("j", range(6))
def test_intermediate_matrices_against_finite_differences(
    cogiro: RobotModel, blocks_case, j: int
) -> None:
    """(c) D_L, D_u, D_γ, D_B, J_lτ, N4 and (W_τ, W_ϑ) hence D_s, one twist axis at a time."""
    T, H, blk = blocks_case
    tau = np.eye(6)[j]
    geo = lambda Tm: chord_geometry(cogiro, Tm)  # noqa: E731
    np.testing.assert_allclose(blk.D_L @ tau, _fd(lambda Tm: geo(Tm).L_m, T, tau), atol=1e-8)
    np.testing.assert_allclose(blk.D_u @ tau, _fd(lambda Tm: geo(Tm).u_base, T, tau), atol=1e-8)
    # unwrap-safe γ difference
    gp = geo(move_along_twist(T, tau, 1e-6)).gamma_rad
    gm = geo(move_along_twist(T, tau, -1e-6)).gamma_rad
    dgamma = np.angle(np.exp(1j * (gp - gm))) / 2e-6
    np.testing.assert_allclose(blk.D_gamma[:, 2, :] @ tau, dgamma, atol=1e-8)
    np.testing.assert_allclose(blk.D_gamma[:, :2, :] @ tau, 0.0, atol=0)

    def B_cable(Tm: np.ndarray) -> np.ndarray:
        g = geo(Tm)
        return np.stack([g.Bx, np.zeros_like(g.Bx), g.Bz], axis=1)

    np.testing.assert_allclose(blk.D_B @ tau, _fd(B_cable, T, tau), atol=1e-8)
    np.testing.assert_allclose(
        blk.J_l_tau @ tau, _fd(lambda Tm: cable_state(cogiro, Tm, H).length_m, T, tau),
        rtol=1e-6, atol=1e-9,
    )
    e = np.zeros(8)
    e[j % 8] = 1.0
    h = 0.1  # N; truncation (h/H)² ~ 1e-7 relative
    l_plus = cable_state(cogiro, T, H + h * e).length_m
    dl_dH = l_plus - cable_state(cogiro, T, H - h * e).length_m
    np.testing.assert_allclose(blk.N4 * e, dl_dH / (2 * h), rtol=1e-6, atol=1e-16)
    # wrench rate: d/dt residual(T(t), H + t Ḣ) = -(W_τ τ + W_ϑ Ḣ) for any Ḣ
    Hd = np.random.default_rng(j).normal(size=8) * 50
    fd_res = (
        platform_wrench_residual(cogiro, move_along_twist(T, tau, 1e-6), H + 1e-6 * Hd)
        - platform_wrench_residual(cogiro, move_along_twist(T, tau, -1e-6), H - 1e-6 * Hd)
    ) / 2e-6
    np.testing.assert_allclose(-(blk.W_tau @ tau + blk.W_theta @ Hd), fd_res, atol=2e-5)


def test_D_s_solves_equilibrium_rate(cogiro: RobotModel, blocks_case) -> None:
    T, H, blk = blocks_case
    u_A, tA = _measure(cogiro, T, H)
    _, D_s = sagging_jacobian(cogiro, T, u_A, tA)
    np.testing.assert_allclose(blk.W_tau + blk.W_theta @ D_s, 0.0, atol=1e-7)
    # replaceable: a custom solver (least squares with a bias toward cable 1) is used as given
    def biased(W_theta: np.ndarray, W_tau: np.ndarray) -> np.ndarray:
        D = np.linalg.lstsq(W_theta, -W_tau, rcond=None)[0]
        null = np.linalg.svd(W_theta)[2][6:].T
        return D + null @ np.ones((2, 6))

    _, D_s2 = sagging_jacobian(cogiro, T, u_A, tA, ds_solver=biased)
    assert not np.allclose(D_s2, D_s)
    np.testing.assert_allclose(blk.W_tau + blk.W_theta @ D_s2, 0.0, atol=1e-7)


@pytest.mark.parametrize("preset", ["cogiro", "paper-75x98x38.9"])
def test_massless_limit(preset: str) -> None:
    """(d) ρ0 → 0: D_a tends to the massless model, and equals it at ρ0 = 0."""
    robot = load_robot(preset)
    T = robot.task_pose([0.5, 0.5, 0.5], [0.0, 0.1, 0.2])
    errs = []
    for rho in (1e-1, 1e-2, 1e-3, 0.0):
        r = robot.with_cable(rho0_kg_per_m=rho)
        H = tension_distribution(r, T)
        u_A, tA = _measure(r, T, H)
        D_a, _ = sagging_jacobian(r, T, u_A, tA)
        errs.append(np.abs(D_a - massless_jacobian(r, T)).max())
    assert errs[-1] < 1e-12
    assert errs[0] > errs[1] > errs[2]  # shrinks with ρ0


def test_bad_measurements_are_reported(cogiro: RobotModel) -> None:
    T = cogiro.home_T_base_platform
    H = tension_distribution(cogiro, T)
    u_A, tA = _measure(cogiro, T, H)
    u_bad = u_A.copy()
    u_bad[2] = np.nan
    with pytest.raises(KinematicsError, match=r"cable\(s\) \[3\]"):
        sagging_jacobian(cogiro, T, u_bad, tA)
    t_bad = tA.copy()
    t_bad[5] = -10.0  # a slack reading gives ϑ_Bx ≤ 0
    with pytest.raises(KinematicsError, match=r"\[6\] slack"):
        sagging_jacobian(cogiro, T, u_A, t_bad)
    T_v = T.copy()
    T_v[:3, 3] = cogiro.A_base[4] - cogiro.B_platform[4] - np.array([0, 0, 2.0])
    with pytest.raises(KinematicsError, match="vertical"):
        sagging_jacobian(cogiro, T_v, u_A, tA)
    with pytest.raises(KinematicsError, match="shape|must be"):
        sagging_jacobian(cogiro, T, u_A[:7], tA)


def test_kernel_series_switch_matches_the_cable_model() -> None:
    from cdpr_servo import cable_parabolic, kinematics_kernel

    assert kinematics_kernel.SMALL_R == cable_parabolic.SMALL_R
