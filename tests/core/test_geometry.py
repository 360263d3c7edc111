"""cdpr_core.geometry: known values, GTSAM's own maps, and finite differences of the charts."""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cdpr_core.geometry import (
    cov_base_from_body,
    cov_base_from_inverse_body,
    cov_body_from_base,
    look_at,
    move_by_twist,
    pose_error_base,
    retract_base,
    rotation_angle,
    rotation_translation_error,
    skew,
)


def _pose(rng: np.random.Generator) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
    T[:3, 3] = rng.normal(size=3) * 3.0
    return T


def test_skew_known_values_cross_product_and_gtsam_hat() -> None:
    np.testing.assert_array_equal(skew([1.0, 2.0, 3.0]), [[0, -3, 2], [3, 0, -1], [-2, 1, 0]])
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    S = skew(a)
    assert S.shape == (5, 3, 3)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", S, b), np.cross(a, b), atol=1e-14)
    np.testing.assert_allclose(S[2], gtsam.Rot3.Hat(a[2]), atol=0)
    assert skew(rng.normal(size=(2, 4, 3))).shape == (2, 4, 3, 3)
    with pytest.raises(ValueError, match="3 components"):
        skew([1.0, 2.0])


def test_move_by_twist_known_values() -> None:
    T = np.eye(4)
    T[:3, 3] = [1.0, 2.0, 3.0]
    out = move_by_twist(T, [0.1, 0.0, -0.2, 0.0, 0.0, math.pi / 2], 2.0)
    np.testing.assert_allclose(out[:3, 3], [1.2, 2.0, 2.6], atol=1e-15)
    # a quarter turn per second about z for 2 s: half a turn, about the origin (not the base's)
    np.testing.assert_allclose(out[:3, :3], np.diag([-1.0, -1.0, 1.0]), atol=1e-15)
    np.testing.assert_array_equal(out[3], [0, 0, 0, 1])


def test_move_by_twist_is_the_flow_of_the_twist() -> None:
    """d/dt of the moved pose at 0 is (v, [w]x R): central differences."""
    rng = np.random.default_rng(1)
    T, tw = _pose(rng), rng.normal(size=6)
    h = 1e-6
    dT = (move_by_twist(T, tw, h) - move_by_twist(T, tw, -h)) / (2 * h)
    np.testing.assert_allclose(dT[:3, 3], tw[:3], atol=1e-8)
    np.testing.assert_allclose(dT[:3, :3], skew(tw[3:]) @ T[:3, :3], atol=1e-8)
    # constant twist: two half steps make one step
    np.testing.assert_allclose(
        move_by_twist(move_by_twist(T, tw, 0.3), tw, 0.3), move_by_twist(T, tw, 0.6), atol=1e-12
    )


def test_retract_base_and_pose_error_are_inverse() -> None:
    rng = np.random.default_rng(2)
    for _ in range(20):
        T, T2 = _pose(rng), _pose(rng)
        xi = pose_error_base(T, T2)
        np.testing.assert_allclose(retract_base(T, xi), T2, atol=1e-12)
        d = rng.normal(size=6) * 0.3
        np.testing.assert_allclose(pose_error_base(T, retract_base(T, d)), d, atol=1e-12)
    xi = np.array([0.01, 0.02, 0.03, 0.4, 0.5, 0.6])
    T = _pose(rng)
    np.testing.assert_allclose(
        retract_base(T, xi), move_by_twist(T, np.concatenate([xi[3:], xi[:3]])), atol=0
    )


def test_rotation_errors_known_values() -> None:
    R = Rotation.from_rotvec([0.0, 0.0, 0.3]).as_matrix()
    assert rotation_angle(R) == pytest.approx(0.3, abs=1e-15)
    assert rotation_angle(np.eye(3)) == 0.0
    Ta, Tb = np.eye(4), np.eye(4)
    Tb[:3, :3] = R
    Tb[:3, 3] = [0.3, 0.4, 0.0]
    r, t = rotation_translation_error(Ta, Tb)
    assert r == pytest.approx(0.3, abs=1e-15) and t == pytest.approx(0.5, abs=1e-15)
    rng = np.random.default_rng(3)
    T1, T2 = _pose(rng), _pose(rng)
    e = pose_error_base(T1, T2)
    r, t = rotation_translation_error(T1, T2)
    assert r == pytest.approx(np.linalg.norm(e[:3]), abs=1e-12)
    assert t == pytest.approx(np.linalg.norm(e[3:]), abs=1e-12)


def _jacobian(f, x0: np.ndarray, h: float = 1e-6) -> np.ndarray:
    cols = []
    for i in range(x0.size):
        d = np.zeros_like(x0)
        d[i] = h
        cols.append((f(x0 + d) - f(x0 - d)) / (2 * h))
    return np.column_stack(cols)


def test_cov_transports_match_the_finite_difference_jacobians() -> None:
    """Each transport is J C J^T with J the derivative of the base error w.r.t. the chart."""
    rng = np.random.default_rng(4)
    T = _pose(rng)
    A = rng.normal(size=(6, 6))
    C = A @ A.T
    P = gtsam.Pose3(T)
    # body chart of T: T' = T Exp(xi_body), GTSAM's retract
    J_body = _jacobian(lambda x: pose_error_base(T, P.retract(x).matrix()), np.zeros(6))
    np.testing.assert_allclose(cov_base_from_body(T, C), J_body @ C @ J_body.T, atol=1e-7)
    np.testing.assert_allclose(cov_body_from_base(T, cov_base_from_body(T, C)), C, atol=1e-12)
    # body chart of the inverse: T^-1' = T^-1 Exp(eta)
    Y = P.inverse()
    J_inv = _jacobian(
        lambda x: pose_error_base(T, Y.retract(x).inverse().matrix()), np.zeros(6)
    )
    np.testing.assert_allclose(cov_base_from_inverse_body(T, C), J_inv @ C @ J_inv.T, atol=1e-6)


def test_look_at_axes() -> None:
    eye, target = np.array([5.0, 0.0, 2.0]), np.array([0.0, 0.0, 2.0])
    T = look_at(eye, target)
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-15)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, 2], [-1.0, 0.0, 0.0], atol=1e-15)  # looks along -x
    np.testing.assert_allclose(R[:, 1], [0.0, 0.0, -1.0], atol=1e-15)  # image y down = base -z
    np.testing.assert_allclose(T[:3, 3], eye)
    # the target projects on the optical axis
    p_cam = np.linalg.inv(T) @ np.append(target, 1.0)
    np.testing.assert_allclose(p_cam[:3], [0.0, 0.0, 5.0], atol=1e-14)
    # x_hint: camera x is the hint made orthogonal to the axis
    Th = look_at(eye, target, x_hint=[0.0, 1.0, 1.0])
    np.testing.assert_allclose(Th[:3, 0], [0.0, 1.0, 1.0] / np.sqrt(2), atol=1e-15)
    # looking straight down: the up vector is parallel to the axis, x falls back to base x
    Td = look_at([0.0, 0.0, 5.0], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(Td[:3, 0], [1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(Td[:3, 2], [0.0, 0.0, -1.0], atol=1e-15)
    with pytest.raises(ValueError, match="same point"):
        look_at(eye, eye)
