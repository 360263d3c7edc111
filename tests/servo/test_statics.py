"""Tension distribution and static equilibrium (eqs. 18–20)."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_servo.cable_parabolic import cable_state
from cdpr_servo.robot import RobotModel, euler_xyz_deg_to_rotvec
from cdpr_servo.statics import (
    InfeasiblePoseError,
    equilibrium_system,
    platform_wrench_residual,
    tension_distribution,
)


@pytest.mark.parametrize("method", ["min_norm", "centroid"])
def test_distribution_balances_platform_within_limits(cogiro: RobotModel, method: str) -> None:
    lo, hi = cogiro.tension_limits_N
    for T in [
        cogiro.home_T_base_platform,
        cogiro.task_pose([2, 1, 1], euler_xyz_deg_to_rotvec([0, 10, 20])),
    ]:
        H = tension_distribution(cogiro, T, method=method)
        assert np.linalg.norm(platform_wrench_residual(cogiro, T, H)) < 1e-8
        st = cable_state(cogiro, T, H)
        for t in (st.tension_A_N, st.tension_B_N):
            assert np.all(t >= lo - 1e-6) and np.all(t <= hi + 1e-6)


def test_min_norm_respects_its_floor_and_is_smallest(cogiro: RobotModel) -> None:
    T = cogiro.home_T_base_platform
    H_min = tension_distribution(cogiro, T, method="min_norm")
    H_c = tension_distribution(cogiro, T, method="centroid")
    st = cable_state(cogiro, T, H_min)
    assert np.min(np.minimum(st.tension_A_N, st.tension_B_N)) >= 200 - 1e-6
    assert np.linalg.norm(H_min) <= np.linalg.norm(H_c) + 1e-9


def test_equilibrium_system_is_the_wrench_residual(cogiro: RobotModel) -> None:
    T = cogiro.task_pose([1.0, -0.5, 0.3], [0.1, 0.0, 0.2])
    W, b = equilibrium_system(cogiro, T)
    rng = np.random.default_rng(3)
    H = rng.uniform(200, 600, 8)
    np.testing.assert_allclose(W @ H - b, platform_wrench_residual(cogiro, T, H), atol=1e-9)


def test_infeasible_pose_names_the_pose(cogiro: RobotModel) -> None:
    T = cogiro.task_pose([6.5, 0, -1.0], [0, 0, 0])  # far outside the workspace
    with pytest.raises(InfeasiblePoseError, match=r"position \(6\.500"):
        tension_distribution(cogiro, T)
