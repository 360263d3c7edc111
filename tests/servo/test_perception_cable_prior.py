"""The robot's cable prior for perception: curves of the parabolic model, tension reuse."""

from __future__ import annotations

import copy
import pickle
from pathlib import Path

import numpy as np
import pytest
import yaml

from cdpr_perception.cable_prior import CablePrior
from cdpr_perception.cable_tangent import CableCurve
from cdpr_servo.cable_parabolic import cable_profile_base, cable_state
from cdpr_servo.perception_cable_prior import (
    RobotCablePrior,
    curve_of_state,
    priors_of_robot,
    priors_of_set,
)
from cdpr_servo.robot import RobotModel, robot_to_dict
from cdpr_servo.statics import (
    InfeasiblePoseError,
    equilibrium_system,
    platform_wrench_residual,
    tension_distribution,
)


def _as_arrays(curves: list[CableCurve]) -> list[np.ndarray]:
    """Each curve as (A_base x y z, gamma, a, c)."""
    return [np.array([*c.A_base, c.gamma, c.a, c.c]) for c in curves]


def _curves_with(robot: RobotModel, T: np.ndarray, H: np.ndarray) -> list[np.ndarray]:
    """The curves of the parabolic model at pose T with the horizontal tensions H."""
    st = cable_state(robot, T, H)
    return _as_arrays([curve_of_state(st, i) for i in range(robot.n_cables)])


def test_curve_is_the_parabolic_profile(cogiro: RobotModel) -> None:
    T = cogiro.task_pose([0.5, -0.3, 0.2], [0.0, 0.05, 0.1])
    st = cable_state(cogiro, T, tension_distribution(cogiro, T))
    for i in range(cogiro.n_cables):
        cur = curve_of_state(st, i)
        np.testing.assert_allclose(cur.u_A(), st.u_A_base[i], atol=1e-12)
        s = np.linspace(0, 1, 5)
        np.testing.assert_allclose(cur.points(s * st.B_cable[i, 0]),
                                   cable_profile_base(st, i, s), atol=1e-9)


def test_prior_reuses_the_tensions_of_a_near_pose_only(cogiro: RobotModel) -> None:
    prior: CablePrior = RobotCablePrior(cogiro, tension_reuse_m=0.05)
    assert prior.n_cables == 8 and prior.diameter_m == cogiro.cable.diameter_m
    T0 = cogiro.task_pose([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    H0 = tension_distribution(cogiro, T0)
    for a, b in zip(_as_arrays(prior.curves(T0)), _curves_with(cogiro, T0, H0), strict=True):
        np.testing.assert_array_equal(a, b)
    near = cogiro.task_pose([0.03, 0.0, 0.0], [0.0, 0.0, 0.0])  # 3 cm: H0 corrected
    far = cogiro.task_pose([0.3, 0.0, 0.0], [0.0, 0.0, 0.0])  # 30 cm: recomputed
    H_far = tension_distribution(cogiro, far)
    assert np.abs(H_far - H0).max() > 1.0  # the two tension sets differ visibly
    W, b_near = equilibrium_system(cogiro, near)
    H_corr = H0 + np.linalg.lstsq(W, b_near - W @ H0, rcond=None)[0]
    for a, b in zip(_as_arrays(prior.curves(near)), _curves_with(cogiro, near, H_corr),
                    strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    for a, b in zip(_as_arrays(prior.curves(far)), _curves_with(cogiro, far, H_far),
                    strict=True):
        np.testing.assert_array_equal(a, b)
    # 0: recomputed as soon as the pose moved more than 1 mm
    exact = RobotCablePrior(cogiro, tension_reuse_m=0.0)
    exact.curves(T0)
    H_near = tension_distribution(cogiro, near)
    for a, b in zip(_as_arrays(exact.curves(near)), _curves_with(cogiro, near, H_near),
                    strict=True):
        np.testing.assert_array_equal(a, b)


def test_reused_tensions_hold_the_platform_at_the_new_pose(cogiro: RobotModel) -> None:
    """Within the reuse distance the tensions of the last full distribution are moved to the
    new pose's equilibrium: the platform's wrench balance holds there (to 1e-9 of its weight,
    where the stale tensions leave a visible residual), and the sag follows a fresh
    distribution far closer than the stale tensions do (20 cm away: within 0.3 %, the stale
    ones 4 % off)."""
    prior = RobotCablePrior(cogiro, tension_reuse_m=0.5)
    T0 = cogiro.task_pose([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    H0 = tension_distribution(cogiro, T0)
    prior.curves(T0)
    weight = cogiro.platform.mass_kg * 9.81
    for dp, drot in (([0.2, 0.0, 0.0], [0.0, 0.0, 0.0]), ([0.1, -0.12, 0.08], [0.0, 0.02, 0.03])):
        T = cogiro.task_pose(dp, drot)
        H = prior.theta_bx(T)
        H_fresh = tension_distribution(cogiro, T)
        assert np.abs(platform_wrench_residual(cogiro, T, H)).max() < 1e-9 * weight
        assert np.abs(platform_wrench_residual(cogiro, T, H0)).max() > 1e-3 * weight
        stale, corrected = np.abs(H0 / H_fresh - 1).max(), np.abs(H / H_fresh - 1).max()
        assert corrected < 3e-3 and stale > 10 * corrected, (stale, corrected)
    assert prior._H_cache is not None and np.array_equal(prior._H_cache[1], H0)  # no re-solve


def test_infeasible_pose_raises(cogiro: RobotModel) -> None:
    T = cogiro.task_pose([6.5, 0, -1.0], [0, 0, 0])
    with pytest.raises(InfeasiblePoseError):
        RobotCablePrior(cogiro).curves(T)


def test_prior_copies_and_pickles_with_its_own_cache(cogiro: RobotModel) -> None:
    prior = RobotCablePrior(cogiro)
    T = cogiro.home_T_base_platform
    want = _as_arrays(prior.curves(T))
    for other in (copy.deepcopy(prior), pickle.loads(pickle.dumps(prior))):
        for a, b in zip(_as_arrays(other.curves(T)), want, strict=True):
            np.testing.assert_array_equal(a, b)
    fresh = copy.deepcopy(RobotCablePrior(cogiro))
    assert fresh._H_cache is None


def test_priors_of_a_set(cogiro: RobotModel, tmp_path: Path) -> None:
    got = priors_of_set(tmp_path)
    assert got.cables is None and got.home_T_base_platform is None
    assert got.warnings == (f"{tmp_path} has no robot.yaml: cable tangents disabled",)
    (tmp_path / "robot.yaml").write_text("name: broken\n")
    got = priors_of_set(tmp_path)
    assert got.cables is None and len(got.warnings) == 1
    assert "robot.yaml" in got.warnings[0]
    assert got.warnings[0].endswith(": cable tangents disabled")
    (tmp_path / "robot.yaml").write_text(yaml.safe_dump(robot_to_dict(cogiro)))
    got = priors_of_set(tmp_path)
    assert got.warnings == () and isinstance(got.cables, RobotCablePrior)
    np.testing.assert_array_equal(got.home_T_base_platform, cogiro.home_T_base_platform)
    assert priors_of_robot(cogiro).cables is not None
