"""Plant `model`: the parabolic inextensible robot realises what the exact model commands."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_servo.estimator import integrate_twist
from cdpr_servo.kinematics import sagging_jacobian
from cdpr_servo.plant import ModelPlant, PlantLimitError, wrench_residual
from cdpr_servo.robot import RobotModel
from cdpr_servo.statics import platform_wrench_residual, tension_distribution

TWIST = np.array([0.1, -0.05, 0.03, 0.01, 0.02, -0.03])


def _plant(robot: RobotModel, **kw: object) -> ModelPlant:
    T = robot.task_pose([0.3, 0.2, 0.1], [0.05, 0.0, 0.1])
    return ModelPlant(robot, T, tension_distribution(robot, T, method="centroid"), **kw)  # type: ignore[arg-type]


def test_square_system_returns_the_commanded_twist_and_Ds_tension_rate(
    cogiro: RobotModel,
) -> None:
    p = _plant(cogiro)
    st = p.state
    D_a, D_s = sagging_jacobian(cogiro, p.T, st.u_A_base, st.tension_A_N)
    tw, hd, M = p.rates(p.T, st, D_a @ TWIST)
    assert M.shape == (14, 14)
    np.testing.assert_allclose(tw, TWIST, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(hd, D_s @ TWIST, rtol=1e-8, atol=1e-9)


def test_wrench_residual_matches_statics(cogiro: RobotModel) -> None:
    p = _plant(cogiro)
    H = p.H * 1.1
    from cdpr_servo.cable_parabolic import cable_state

    np.testing.assert_allclose(
        wrench_residual(cogiro, p.T, cable_state(cogiro, p.T, H)),
        platform_wrench_residual(cogiro, p.T, H),
        atol=1e-10,
    )


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_plant_realises_commanded_twist_to_first_order_in_dt(
    cogiro: RobotModel, integrator: str
) -> None:
    errs = []
    for dt in (0.02, 0.01):
        p = _plant(cogiro, integrator=integrator)
        st = p.state
        D_a, _ = sagging_jacobian(cogiro, p.T, st.u_A_base, st.tension_A_N)
        info = p.step(D_a @ TWIST / cogiro.drum_radius_m, dt)
        errs.append(np.linalg.norm(info.twist_true - TWIST))
        assert info.projection_residual_m < 1e-10
        assert info.projection_residual_N < 1e-5
    assert errs[1] < 1e-3 * np.linalg.norm(TWIST)
    assert errs[0] / errs[1] == pytest.approx(2.0, rel=0.15)


def test_no_drift_along_a_motion(cogiro: RobotModel) -> None:
    p = _plant(cogiro)
    T_cmd = p.T.copy()
    for _ in range(30):
        st = p.state
        D_a, _ = sagging_jacobian(cogiro, p.T, st.u_A_base, st.tension_A_N)
        p.step(D_a @ TWIST / cogiro.drum_radius_m, 0.05)
        T_cmd = integrate_twist(T_cmd, TWIST, 0.05)
        np.testing.assert_allclose(p.state.length_m, p.l_cmd, atol=1e-10)
        assert np.max(np.abs(platform_wrench_residual(cogiro, p.T, p.H))) < 1e-5
    # 1.5 s at ~0.12 m/s: the realised path stays within 1 mm of the commanded one
    assert np.linalg.norm(p.T[:3, 3] - T_cmd[:3, 3]) < 1e-3
    zero = p.T.copy()
    p.step(np.zeros(8), 0.1)
    np.testing.assert_allclose(p.T, zero, atol=1e-10)


def test_slack_cable_stops_with_a_clear_message(cogiro: RobotModel) -> None:
    p = _plant(cogiro)
    q = np.zeros(8)
    q[2] = 0.01 / cogiro.drum_radius_m  # pay out 1 cm/s on cable 3 only
    with pytest.raises(PlantLimitError, match=r"cable 3 slack|slack"):
        for _ in range(50):
            p.step(q, 0.1)
    assert p.tension_min_N < 300.0


def test_over_limit_cable_stops_with_a_clear_message(cogiro: RobotModel) -> None:
    p = _plant(cogiro)
    t_hi = float(np.max(p.state.tension_A_N))
    low_limit = cogiro.model_copy(update={"tension_limits_N": [100.0, t_hi + 20.0]})
    q = np.full(8, -0.01 / cogiro.drum_radius_m)  # reel in every cable: the platform rises
    p2 = _plant(low_limit)
    with pytest.raises(PlantLimitError, match=r"cable \d over its limit: tension at A"):
        for _ in range(200):
            p2.step(q, 0.1)
    assert p2.tension_max_N > t_hi + 20.0


def test_non_finite_rates_are_refused(cogiro: RobotModel) -> None:
    p = _plant(cogiro)
    with pytest.raises(ValueError, match="finite"):
        p.step(np.full(8, np.nan), 0.1)
