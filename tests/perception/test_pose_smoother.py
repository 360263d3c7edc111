"""Fixed-lag smoother: fusing measurements with commanded motion reduces the error."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cdpr_perception import pose_fusion as F
from cdpr_perception.pose_smoother import PoseSmoother, increment_from_twist


def _trajectory(n, dt):
    twist = np.array([0.05, -0.02, 0.01, 0.0, 0.01, 0.02])
    Ts = [np.eye(4)]
    Ts[0][:3, 3] = [0.3, -0.2, 1.0]
    for _ in range(n - 1):
        Ts.append(Ts[-1] @ increment_from_twist(Ts[-1], twist, dt))
    return Ts, twist


def test_increment_from_twist_matches_finite_motion():
    T0 = np.eye(4)
    T0[:3, 3] = [1, 2, 3]
    tw = np.array([0.1, 0.0, -0.1, 0.0, 0.0, 0.3])
    T1 = T0 @ increment_from_twist(T0, tw, 0.5)
    np.testing.assert_allclose(T1[:3, 3], T0[:3, 3] + 0.05 * np.array([1, 0, -1]), atol=1e-12)
    np.testing.assert_allclose(F.pose_error_base(T0, T1)[:3], [0, 0, 0.15], atol=1e-12)


def test_smoother_reduces_error_and_bridges_gap():
    rng = np.random.default_rng(0)
    dt = 0.05
    Ts, twist = _trajectory(40, dt)
    sig = np.array([1e-4] * 3 + [1e-3] * 3)
    cov = np.diag(sig**2)
    sm = PoseSmoother(lag_s=0.5)
    raw, smooth = [], []
    for k, T in enumerate(Ts):
        xi = rng.normal(0, sig)
        Tm = T.copy()
        Tm[:3, :3] = Rotation.from_rotvec(-xi[:3]).as_matrix() @ T[:3, :3]
        Tm[:3, 3] = T[:3, 3] - xi[3:]
        inc = None if k == 0 else increment_from_twist(Ts[k - 1], twist, dt)
        meas = None if k == 25 else Tm  # one frame without a pose measurement
        out = sm.add_frame(k, k * dt, meas, None if meas is None else cov, inc,
                           np.eye(6) * 1e-10)
        e = F.pose_error_base(out.T_base_platform, T)
        if k > 5:
            raw.append(np.linalg.norm(F.pose_error_base(Tm, T)[3:]))
            smooth.append(np.linalg.norm(e[3:]))
        assert np.all(np.abs(e) < 5 * np.sqrt(np.diag(out.cov_pose))), k
    assert np.mean(smooth) < 0.6 * np.mean(raw)


def test_smoother_refuses_unpredictable_frame():
    sm = PoseSmoother()
    with pytest.raises(ValueError, match="frame 0"):
        sm.add_frame(0, 0.0, None, None)

