"""Parabolic hefty cable (eqs. 1–7): profile, slopes, forces, length, inverse of eq. (39)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad

from cdpr_servo.cable_parabolic import (
    CableModelError,
    cable_profile_base,
    cable_state,
    length_terms,
    theta_bx_from_sensors,
)
from cdpr_servo.robot import RobotModel
from cdpr_servo.statics import tension_distribution


@pytest.fixture(scope="module")
def state(cogiro: RobotModel):
    T = cogiro.task_pose([2, 1, 1], [0.0, 0.17, 0.35])
    return cogiro, T, cable_state(cogiro, T, tension_distribution(cogiro, T))


def test_profile_ends_and_slopes(state) -> None:
    robot, _, st = state
    for i in range(robot.n_cables):
        ends = cable_profile_base(st, i, np.array([0.0, 1.0]))
        np.testing.assert_allclose(ends[0], st.A_base[i], atol=1e-12)
        np.testing.assert_allclose(ends[1], st.B_base[i], atol=1e-12)
        # numerical slope dz/dx at both ends against tan(alpha), tan(beta) (eq. 4)
        eps = 1e-6
        p = cable_profile_base(st, i, np.array([0.0, eps, 1 - eps, 1.0]))
        Bx = st.B_cable[i, 0]
        slope_A = (p[1, 2] - p[0, 2]) / (eps * Bx)
        slope_B = (p[3, 2] - p[2, 2]) / (eps * Bx)
        assert slope_A == pytest.approx(np.tan(st.alpha_rad[i]), abs=1e-5)
        assert slope_B == pytest.approx(np.tan(st.beta_rad[i]), abs=1e-5)
        # the cable sags below its chord
        mid = cable_profile_base(st, i, np.array([0.5]))[0]
        chord_mid = 0.5 * (st.A_base[i] + st.B_base[i])
        assert mid[2] < chord_mid[2]


def test_length_equals_arc_length_of_profile(state) -> None:
    robot, _, st = state
    for i in range(robot.n_cables):
        Bx, Bz, r = st.B_cable[i, 0], st.B_cable[i, 2], st.r[i]

        def ds(x: float, Bx: float = Bx, Bz: float = Bz, r: float = r) -> float:
            slope = Bz / Bx + r * (2 * x - Bx) / (2 * Bx)
            return float(np.sqrt(1 + slope**2))

        arc = quad(ds, 0, Bx, epsabs=1e-13, epsrel=1e-13)[0]
        assert st.length_m[i] == pytest.approx(arc, rel=1e-12)
        assert st.length_m[i] > st.L_m[i]


def test_forces_balance_cable_weight_and_point_along_tangents(state) -> None:
    robot, _, st = state
    w = robot.w_N_per_m
    total = st.theta_A_base + st.theta_B_base
    np.testing.assert_allclose(total[:, :2], 0, atol=1e-9)
    np.testing.assert_allclose(total[:, 2], w * st.L_m, rtol=1e-12)
    for i in range(robot.n_cables):
        tA = st.R_base_cable[i].T @ st.theta_A_base[i]
        tB = st.R_base_cable[i].T @ st.theta_B_base[i]
        assert abs(tA[1]) < 1e-9 and abs(tB[1]) < 1e-9  # in the cable plane
        assert tB[0] == pytest.approx(st.theta_bx_N[i])
        assert tA[0] == pytest.approx(-st.theta_bx_N[i])
        assert tB[2] / tB[0] == pytest.approx(np.tan(st.beta_rad[i]))
        assert tA[2] / tA[0] == pytest.approx(np.tan(st.alpha_rad[i]))
    # u_A points away from B (toward the pulley side) and is a unit vector
    np.testing.assert_allclose(np.linalg.norm(st.u_A_base, axis=1), 1.0)
    horiz = np.einsum("ij,ij->i", st.u_A_base[:, :2], st.u_base[:, :2])
    assert np.all(horiz < 0)


def test_theta_bx_from_sensors_inverts_eq39(state) -> None:
    robot, T, st = state
    H = theta_bx_from_sensors(robot, T, st.u_A_base, st.tension_A_N)
    np.testing.assert_allclose(H, st.theta_bx_N, rtol=1e-12)


def test_length_series_matches_exact_form_at_switch() -> None:
    Bx, Bz, L = np.array([9.0]), np.array([-3.5]), np.hypot(9.0, 3.5) * np.ones(1)
    w = 1.0
    # r just above and below the switch value give continuous l and N's
    H_hi = w * L / 0.0100001
    H_lo = w * L / 0.0099999
    a, b = length_terms(Bx, Bz, L, H_hi, w), length_terms(Bx, Bz, L, H_lo, w)
    for name in ["length_m", "N1", "N2"]:
        assert getattr(a, name)[0] == pytest.approx(getattr(b, name)[0], rel=1e-6)
    for name in ["N3", "N4"]:
        assert getattr(a, name)[0] == pytest.approx(getattr(b, name)[0], rel=1e-3)


def test_slack_and_vertical_cables_are_reported(cogiro: RobotModel) -> None:
    T = cogiro.home_T_base_platform
    H = tension_distribution(cogiro, T)
    H_bad = H.copy()
    H_bad[3] = 0.0
    with pytest.raises(CableModelError, match=r"\[4\] slack"):
        cable_state(cogiro, T, H_bad)
    H_bad[3] = np.nan
    with pytest.raises(CableModelError, match="slack or invalid"):
        cable_state(cogiro, T, H_bad)
    # put the platform right under A_1 so that cable 1 is vertical
    T_v = T.copy()
    T_v[:3, 3] = cogiro.A_base[0] - cogiro.B_platform[0] - np.array([0, 0, 2.0])
    with pytest.raises(CableModelError, match=r"cable\(s\) \[1\] nearly vertical"):
        cable_state(cogiro, T_v, H)
