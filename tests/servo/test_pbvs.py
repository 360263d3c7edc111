"""PBVS law (eqs. 35-37): interaction matrices against finite differences, law behaviour."""

from __future__ import annotations

import math
from typing import cast

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cdpr_servo.pbvs import (
    AdaptiveGain,
    Feature,
    PBVSOptions,
    ServoInputError,
    interaction_matrix,
    pose_feature,
    rotation_interaction,
    servo_twist,
    twist_transform,
    winch_rates,
)
from cdpr_servo.robot import pose_matrix


def _random_pose(rng: np.random.Generator, angle: float = 1.0) -> np.ndarray:
    return pose_matrix(rng.normal(size=3), rng.normal(size=3) * angle / math.sqrt(3))


def _move_body(T: np.ndarray, twist_body: np.ndarray, h: float) -> np.ndarray:
    out = T.copy()
    out[:3, :3] = T[:3, :3] @ Rotation.from_rotvec(twist_body[3:] * h).as_matrix()
    out[:3, 3] = T[:3, 3] + T[:3, :3] @ twist_body[:3] * h
    return out


@pytest.mark.parametrize("seed", range(5))
def test_rotation_interaction_matches_finite_differences(seed: int) -> None:
    rng = np.random.default_rng(seed)
    R0 = Rotation.from_rotvec(rng.normal(size=3) * 0.8)
    w = rng.normal(size=3)
    h = 1e-6

    def s_w(t: float) -> np.ndarray:
        return (Rotation.from_rotvec(-w * t) * R0).as_rotvec()

    fd = (s_w(h) - s_w(-h)) / (2 * h)
    an = -rotation_interaction(R0.as_rotvec()) @ w
    np.testing.assert_allclose(an, fd, atol=1e-7)


def test_rotation_interaction_small_angle_is_identity() -> None:
    np.testing.assert_allclose(rotation_interaction(np.zeros(3)), np.eye(3))
    np.testing.assert_allclose(rotation_interaction(np.array([1e-9, 0, 0])), np.eye(3), atol=1e-8)


@pytest.mark.parametrize("feature", ["paper", "straight"])
@pytest.mark.parametrize("seed", range(4))
def test_interaction_matrix_matches_finite_differences(feature: str, seed: int) -> None:
    feat = cast(Feature, feature)
    rng = np.random.default_rng(10 + seed)
    T, Ts = _random_pose(rng), _random_pose(rng)
    tw = rng.normal(size=6)
    h = 1e-6
    fd = (
        pose_feature(_move_body(T, tw, h), Ts, feat) - pose_feature(_move_body(T, tw, -h), Ts, feat)
    ) / (2 * h)
    s = pose_feature(T, Ts, feat)
    L = interaction_matrix(s, T, Ts, feat)
    np.testing.assert_allclose(L @ tw, fd, atol=1e-6)


def test_twist_transform_gives_velocity_of_E() -> None:
    rng = np.random.default_rng(3)
    T_f_m = _random_pose(rng)
    T_e_m = _random_pose(rng, 0.5)
    T_m_e = np.linalg.inv(T_e_m)
    tw_m = rng.normal(size=6)
    h = 1e-6
    Tp = _move_body(T_f_m, tw_m, h) @ T_m_e
    Tm = _move_body(T_f_m, tw_m, -h) @ T_m_e
    v_E = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
    w_f = Rotation.from_matrix(Tp[:3, :3] @ Tm[:3, :3].T).as_rotvec() / (2 * h)
    np.testing.assert_allclose(twist_transform(T_f_m, T_e_m) @ tw_m, np.r_[v_E, w_f], atol=1e-6)


@pytest.mark.parametrize("feature", ["paper", "straight"])
def test_law_gives_exponential_decrease(feature: str) -> None:
    rng = np.random.default_rng(5)
    T, Ts = _random_pose(rng), _random_pose(rng)
    opts = PBVSOptions(
        gain=0.7,
        feature=cast(Feature, feature),
        max_linear_speed_m_per_s=None,
        max_angular_speed_rad_per_s=None,
    )
    cmd = servo_twist(T, Ts, np.eye(4), opts)
    L = interaction_matrix(cmd.s, T, Ts, cast(Feature, feature))
    np.testing.assert_allclose(L @ cmd.twist_m, -0.7 * cmd.s, atol=1e-10)


def _path(feature: str) -> np.ndarray:
    T = pose_matrix(np.zeros(3), np.zeros(3))
    Ts = pose_matrix(np.array([2.0, 1.0, 1.0]), np.array([0.0, 0.6, 0.9]))
    opts = PBVSOptions(
        gain=1.0,
        feature=cast(Feature, feature),
        max_linear_speed_m_per_s=None,
        max_angular_speed_rad_per_s=None,
    )
    pts = []
    for _ in range(2000):
        cmd = servo_twist(T, Ts, np.eye(4), opts)
        T = _move_body(T, cmd.twist_m, 0.005)
        pts.append(T[:3, 3].copy())
    return np.array(pts)


def _deviation(pts: np.ndarray, goal: np.ndarray) -> float:
    d = goal / np.linalg.norm(goal)
    rel = pts - np.outer(pts @ d, d)
    return float(np.max(np.linalg.norm(rel, axis=1)))


def test_straight_feature_moves_on_a_line_and_paper_feature_does_not() -> None:
    goal = np.array([2.0, 1.0, 1.0])
    straight, paper = _path("straight"), _path("paper")
    np.testing.assert_allclose(straight[-1], goal, atol=1e-3)
    np.testing.assert_allclose(paper[-1], goal, atol=1e-3)
    assert _deviation(straight, goal) < 1e-3
    assert _deviation(paper, goal) > 0.05


def test_adaptive_gain_limits_and_slope() -> None:
    g = AdaptiveGain(gain_at_zero=4.0, gain_at_infinity=0.4, slope_at_zero=30.0)
    assert g(0.0) == pytest.approx(4.0)
    assert g(1e3) == pytest.approx(0.4)
    h = 1e-7
    assert (g(h) - g(0.0)) / h == pytest.approx(-30.0, rel=1e-4)
    opts = PBVSOptions(adaptive=g)
    assert opts.gain_for(0.0) == pytest.approx(4.0)


def test_saturations_keep_direction() -> None:
    rng = np.random.default_rng(8)
    T, Ts = _random_pose(rng), pose_matrix(np.array([5.0, 0, 0]), np.zeros(3))
    free = servo_twist(
        T,
        Ts,
        np.eye(4),
        PBVSOptions(gain=1.0, max_linear_speed_m_per_s=None, max_angular_speed_rad_per_s=None),
    )
    sat = servo_twist(
        T,
        Ts,
        np.eye(4),
        PBVSOptions(gain=1.0, max_linear_speed_m_per_s=0.1, max_angular_speed_rad_per_s=0.05),
    )
    assert sat.saturated_twist
    assert np.linalg.norm(sat.twist_f[:3]) <= 0.1 + 1e-12
    assert np.linalg.norm(sat.twist_f[3:]) <= 0.05 + 1e-12
    ratio = free.twist_f / sat.twist_f
    np.testing.assert_allclose(ratio, ratio[0])
    D_a = rng.normal(size=(8, 6))
    opts = PBVSOptions(gain=1.0, max_winch_rate_rad_per_s=0.2)
    cmd = winch_rates(servo_twist(T, Ts, np.eye(4), opts), D_a, 0.1, opts)
    assert cmd.saturated_winch
    assert np.max(np.abs(cmd.qdot_rad_per_s)) == pytest.approx(0.2)
    np.testing.assert_allclose(D_a @ cmd.twist_f / 0.1, cmd.qdot_rad_per_s)


def test_non_finite_inputs_are_refused() -> None:
    T = np.eye(4)
    bad = T.copy()
    bad[0, 3] = np.nan
    with pytest.raises(ServoInputError, match="current pose"):
        servo_twist(bad, T, np.eye(4), PBVSOptions())
    cmd = servo_twist(T, T, np.eye(4), PBVSOptions())
    assert cmd.converged
    with pytest.raises(ServoInputError, match="D_a"):
        winch_rates(cmd, np.full((8, 6), np.nan), 0.1, PBVSOptions())
