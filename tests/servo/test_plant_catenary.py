"""Elastic-catenary plant: equilibrium, rest, and agreement with the parabolic plant."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_core.geometry import move_by_twist
from cdpr_servo.cable_catenary import unstretched_length
from cdpr_servo.cable_parabolic import cable_state, chord_geometry
from cdpr_servo.kinematics import sagging_jacobian
from cdpr_servo.plant import ModelPlant
from cdpr_servo.plant_catenary import CatenaryPlant
from cdpr_servo.robot import RobotModel
from cdpr_servo.statics import tension_distribution


def _start(robot: RobotModel):
    T = robot.task_pose([0.5, 0.3, 0.2], [0.0, 0.05, 0.1])
    return T, tension_distribution(robot, T)


def test_settles_close_to_the_parabolic_equilibrium(cogiro: RobotModel) -> None:
    T, H = _start(cogiro)
    plant = CatenaryPlant(cogiro, T, H)
    assert np.linalg.norm(plant.T[:3, 3] - T[:3, 3]) < 2e-3  # m: elastic stretch + model error
    np.testing.assert_allclose(plant.state.theta_bx_N, H, rtol=0.05)
    # at rest with zero winch rates, the pose does not move
    T_before = plant.T.copy()
    info = plant.step(np.zeros(8), 0.1)
    np.testing.assert_allclose(plant.T, T_before, atol=1e-9)
    assert info.projection_residual_N < 1e-3


def test_catenary_and_parabolic_plants_move_alike(cogiro: RobotModel) -> None:
    """The same winch commands move both plants alike: the pose follows the 8 lengths."""
    robot = cogiro
    T, H = _start(robot)
    cat = CatenaryPlant(robot, T, H)
    par = ModelPlant(robot, cat.T, cable_state(robot, cat.T, cat.state.theta_bx_N).theta_bx_N,
                     check_limits=False)
    st = cat.state
    D_a, _ = sagging_jacobian(robot, cat.T, st.u_A_base, st.tension_A_N)
    tau = np.array([0.05, -0.03, 0.02, 0.0, 0.01, 0.02])
    qdot = D_a @ tau / robot.drum_radius_m
    for _ in range(5):
        cat.step(qdot, 0.2)
        par.step(qdot, 0.2)
    moved = np.linalg.norm(par.T[:3, 3] - T[:3, 3])
    assert moved > 0.05
    assert np.linalg.norm(cat.T[:3, 3] - par.T[:3, 3]) < 0.02 * moved


def test_wrench_jacobian_matches_central_differences(cogiro: RobotModel) -> None:
    T, H = _start(cogiro)
    plant = CatenaryPlant(cogiro, T, H)
    T1 = move_by_twist(plant.T, [0.01, -0.02, 0.015, 0.01, -0.02, 0.03])  # off equilibrium
    W, J, _, _ = plant.balance(T1)
    assert np.max(np.abs(W)) > 10.0  # N: a pose where the cables pull it back
    h = 1e-6  # m, rad
    fd = np.column_stack([(plant.balance(move_by_twist(T1, h * e))[0]
                           - plant.balance(move_by_twist(T1, -h * e))[0]) / (2 * h)
                          for e in np.eye(6)])
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-6 * np.max(np.abs(J)))


def test_newton_equilibria_match_the_reference_solver(cogiro: RobotModel) -> None:
    """The fast solve (all cables together, analytic Jacobian) and the first implementation
    (per-cable scipy roots, finite-difference Jacobian) settle on the same poses and
    tensions along random winch motions, within what the wrench tolerance allows; and the
    forces are the closed-form catenary inverse's at the spans of the pose found."""
    robot = cogiro
    T, H = _start(robot)
    fast = CatenaryPlant(robot, T, H)
    ref = CatenaryPlant(robot, T, H, equilibrium="reference")
    rng = np.random.default_rng(7)
    for _ in range(4):
        st = fast.state
        D_a, _ = sagging_jacobian(robot, fast.T, st.u_A_base, st.tension_A_N)
        tau = rng.normal(size=6) * np.array([0.05, 0.05, 0.05, 0.02, 0.02, 0.02])
        qdot = D_a @ tau / robot.drum_radius_m
        fast.step(qdot, 0.2)
        ref.step(qdot, 0.2)
        np.testing.assert_allclose(fast.L0, ref.L0, rtol=1e-12)
        # 2 x 1e-2 N of residual over the platform's stiffness (~1e5 N/m): well under 1e-6 m
        np.testing.assert_allclose(fast.T, ref.T, atol=1e-6)
        np.testing.assert_allclose(fast.state.tension_A_N, ref.state.tension_A_N, atol=0.05)
        np.testing.assert_allclose(fast.state.length_m, ref.state.length_m, atol=1e-8)
    g = chord_geometry(robot, fast.T)
    for i in range(robot.n_cables):
        L0, V = unstretched_length(g.Bx[i], -g.Bz[i], fast.H[i], robot.w_N_per_m,
                                   robot.cable.EA_N)
        assert L0 == pytest.approx(fast.L0[i], rel=1e-9)
        assert V == pytest.approx(fast.V[i], rel=1e-7)


def test_needs_a_heavy_cable(cogiro: RobotModel) -> None:
    T, H = _start(cogiro)
    with pytest.raises(ValueError, match="rho0"):
        CatenaryPlant(cogiro.with_cable(rho0_kg_per_m=0.0), T, H)


def test_closed_loop_with_sagging_model_converges_on_the_catenary_plant() -> None:
    """Model error (elastic catenary vs inextensible parabola) does not stop convergence."""
    from dataclasses import replace

    from cdpr_servo.closed_loop import SimConfig, run
    from cdpr_servo.measurement_noise import NoiseModel

    cfg = SimConfig(plant="catenary", noise=NoiseModel.none(), duration_s=50.0, period_s=0.2)
    res = run(cfg)
    assert res.summary["status"] == "completed"
    assert res.summary["final_translation_error_mm"] < 1.0
    # the same run on the parabolic plant for comparison: both converge
    res_model = run(replace(cfg, plant="model"))
    assert res_model.summary["final_translation_error_mm"] < 1.0
