"""Analytic Jacobians of the BA measurement function against central finite differences, for
every lens model."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from cdpr_calib.lens import EQUIDISTANT, RADTAN, RATIONAL, LensModel
from cdpr_calib.projection import observation_jacobians, project_cam

INTR = {
    RADTAN: np.array([800, 810, 320, 240, -0.2, 0.1, 1e-3, -2e-3, -0.02]),
    RATIONAL: np.array([800, 810, 320, 240, 0.3, -0.05, 1e-3, -2e-3, 0.01, 0.45, -0.03, 0.01]),
    EQUIDISTANT: np.array([500, 505, 320, 240, -0.02, 0.005, -0.002, 0.0004]),
}


@pytest.mark.parametrize(("seed", "lens"), [(0, RADTAN), (1, RADTAN), (0, RATIONAL),
                                            (0, EQUIDISTANT)],
                         ids=lambda v: getattr(v, "name", str(v)))  # fmt: skip
def test_observation_jacobians_match_central_differences(seed: int, lens: LensModel) -> None:
    rng = np.random.default_rng(seed)
    T_c = gtsam.Pose3(gtsam.Rot3.Rodrigues(*rng.normal(0, 0.5, 3)), rng.normal(0, 1, 3))
    T_b = gtsam.Pose3(
        T_c.rotation(), T_c.translation() + T_c.rotation().matrix() @ np.array([0, 0, 4.0])
    ).compose(gtsam.Pose3(gtsam.Rot3.Rodrigues(*rng.normal(0, 0.3, 3)), np.zeros(3)))
    p = rng.normal(0, 0.4, size=(20, 3))
    intr = INTR[lens]
    uv, J_c, J_b, J_i = observation_jacobians(T_c.matrix(), T_b.matrix(), p, intr, lens)
    assert J_i.shape == (20, 2, lens.n_intrinsics)
    assert np.allclose(
        uv,
        project_cam(
            (p @ T_b.rotation().matrix().T + T_b.translation() - T_c.translation())
            @ T_c.rotation().matrix(),
            intr,
            lens,
        ),
    )

    def f(Tc: gtsam.Pose3, Tb: gtsam.Pose3, k: np.ndarray) -> np.ndarray:
        return observation_jacobians(Tc.matrix(), Tb.matrix(), p, k, lens)[0]

    h = 1e-6
    for j in range(6):
        d = np.zeros(6)
        d[j] = h
        num_c = (f(T_c.retract(d), T_b, intr) - f(T_c.retract(-d), T_b, intr)) / (2 * h)
        num_b = (f(T_c, T_b.retract(d), intr) - f(T_c, T_b.retract(-d), intr)) / (2 * h)
        scale = max(np.abs(J_c[:, :, j]).max(), 1.0)
        assert np.abs(num_c - J_c[:, :, j]).max() < 1e-5 * scale
        assert np.abs(num_b - J_b[:, :, j]).max() < 1e-5 * max(np.abs(J_b[:, :, j]).max(), 1.0)
    for j in range(lens.n_intrinsics):
        hj = 1e-6 * max(abs(intr[j]), 1.0)
        d = np.zeros(lens.n_intrinsics)
        d[j] = hj
        num = (f(T_c, T_b, intr + d) - f(T_c, T_b, intr - d)) / (2 * hj)
        assert np.abs(num - J_i[:, :, j]).max() < 1e-5 * max(np.abs(J_i[:, :, j]).max(), 1.0)
