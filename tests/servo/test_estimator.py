"""GTSAM fixed-lag smoother for the loop, on data with known truth."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_core.geometry import rotation_translation_error
from cdpr_servo.estimator import PoseSmoother, SmootherOptions, integrate_twist
from cdpr_servo.measurement_noise import NoiseModel, NoisySensor
from cdpr_servo.robot import pose_matrix

U = np.tile([0.0, 0.6, 0.8], (8, 1))
TENS = np.full(8, 800.0)


def _errors(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    dr, dt = rotation_translation_error(T_est, T_true)
    return dt, dr


def test_static_pose_error_follows_cramer_rao_bound() -> None:
    """Static platform: the estimate's RMS error reaches σ/sqrt(n) (the CRB), far below raw."""
    T_true = pose_matrix(np.array([1.0, -0.5, 2.0]), np.array([0.1, 0.2, -0.3]))
    model = NoiseModel()
    n = 150
    est_t, est_r, raw_t = [], [], []
    for seed in range(12):
        sensor = NoisySensor(model, seed)
        sm = PoseSmoother(SmootherOptions(lag_s=1.0))
        for k in range(n):
            s = sensor.sample(k, T_true, U, TENS)
            T_est = sm.update(0.1 * k, s.measurement, np.zeros(6), 0.1)
        assert s.measurement.T_base_platform is not None
        raw_t.append(_errors(s.measurement.T_base_platform, T_true)[0])
        e = _errors(T_est, T_true)
        est_t.append(e[0])
        est_r.append(e[1])
    crb_t = np.sqrt(3 * model.translation_axis_variance_m2 / n)
    crb_r = np.sqrt(3 * model.rotation_axis_variance_rad2 / n)
    rms_t = np.sqrt(np.mean(np.square(est_t)))
    rms_r = np.sqrt(np.mean(np.square(est_r)))
    assert 0.6 * crb_t < rms_t < 1.5 * crb_t
    assert 0.6 * crb_r < rms_r < 1.5 * crb_r
    assert np.mean(est_t) < np.mean(raw_t) / 5


def test_moving_platform_tracks_with_commanded_twist() -> None:
    """Between factors from the twist actually applied keep the estimate on the true path."""
    rng = np.random.default_rng(4)
    T = pose_matrix(np.zeros(3), np.zeros(3))
    sensor = NoisySensor(NoiseModel(), 11)
    sm = PoseSmoother()
    dt = 0.1
    tw = np.zeros(6)
    errs = []
    for k in range(200):
        T = integrate_twist(T, tw, dt)
        T_est = sm.update(dt * k, sensor.sample(k, T, U, TENS).measurement, tw, dt)
        errs.append(_errors(T_est, T)[0])
        tw = np.r_[0.05 * np.sin(0.05 * k + rng.normal(size=3) * 0.0), 0.02, -0.01, 0.03]
    assert np.mean(errs[-50:]) < 0.005
    assert sm.covariance().shape == (6, 6)


def test_lost_measurement_predicts_and_first_needs_a_pose() -> None:
    sm = PoseSmoother()
    with pytest.raises(ValueError, match="valid pose"):
        sm.update(0.0, None)
    T = pose_matrix(np.array([1.0, 0, 0]), np.zeros(3))
    s = NoisySensor(NoiseModel.none(), 0).sample(0, T, U, TENS)
    sm.update(0.0, s.measurement)
    out = sm.update(0.1, None, np.array([1.0, 0, 0, 0, 0, 0]), 0.1)
    np.testing.assert_allclose(out[:3, 3], [1.1, 0, 0], atol=1e-6)


def test_noisy_measurements_do_not_set_the_linearisation_point() -> None:
    """Regression: the shared frame smoother used to linearise each new state at its noisy
    measurement; after marginalisation (lag 2 s) those points are frozen, and with the tight
    between-factors of a platform holding still the estimate drifted to 13 mm after 1000
    samples of the paper's noise. Linearised at the prediction it keeps averaging (1.5 mm)."""
    from cdpr_servo.cable_parabolic import cable_state
    from cdpr_servo.measurement_noise import NoiseModel, NoisySensor
    from cdpr_servo.robot import load_robot
    from cdpr_servo.statics import tension_distribution

    robot = load_robot("cogiro")
    T = robot.home_T_base_platform
    st = cable_state(robot, T, tension_distribution(robot, T))
    sensor = NoisySensor(NoiseModel(), 0)
    sm = PoseSmoother()
    for k in range(1000):
        meas = sensor.sample(k * 100_000_000, T, st.u_A_base, st.tension_A_N).measurement
        est = sm.update(0.1 * k, meas, np.zeros(6), 0.1)
    assert np.linalg.norm(est[:3, 3] - T[:3, 3]) < 5e-3
