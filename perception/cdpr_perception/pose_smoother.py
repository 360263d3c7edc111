"""Fixed-lag smoothing of the platform pose over frames (GTSAM IncrementalFixedLagSmoother).

Variables ``X_k = T_base_platform`` at frame k. Each frame's fused pose enters as a prior
factor with its marginal covariance: the per-frame projection factors involve only ``X_k``
(the landmarks are constants), so that prior is the exact Gaussian summary of them at the
linearisation point. Between consecutive frames, an optional ``BetweenFactorPose3`` carries the
commanded motion ``T_k^-1 T_k+1`` (platform-frame increment) with its covariance, so a frame
without a measurement is predicted and a noisy one is smoothed. Covariances in and out use the
measurement convention of :mod:`cdpr_perception.measurement`.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from cdpr_core.geometry import cov_base_from_body as cov_base_from_gtsam_right
from cdpr_core.geometry import cov_body_from_base as cov_gtsam_right_from_base
from cdpr_core.geometry import move_by_twist
from cdpr_core.types import FloatArray


def _X(k: int) -> int:
    return int(gtsam.symbol("x", int(k)))


def increment_from_twist(T_base_platform: FloatArray, twist_base: FloatArray,
                         dt_s: float) -> FloatArray:
    """Platform-frame increment ``T_k^-1 T_k+1`` (4, 4) of a constant base-frame twist
    ``(v_E (3, m/s), omega (3, rad/s))`` applied for ``dt_s`` (E moves by v dt, the frame turns
    by Exp(omega dt) about E)."""
    T1 = move_by_twist(T_base_platform, twist_base, dt_s)
    return np.linalg.inv(T_base_platform) @ T1


@dataclass
class SmoothedPose:
    """Current smoothed estimate of the latest frame."""

    frame: int
    T_base_platform: FloatArray
    cov_pose: FloatArray


class PoseSmoother:
    """Fixed-lag smoother over frames.

    Parameters
    ----------
    lag_s : smoother window (s); older variables are marginalised.
    factorization : iSAM2's linear solver, ``"CHOLESKY"`` (GTSAM's default) or ``"QR"``
        (slower, but robust when tight between-factors make the system nearly indeterminate,
        as in the servo loop's estimator).
    """

    def __init__(self, lag_s: float = 1.0, factorization: str = "CHOLESKY") -> None:
        params = gtsam.ISAM2Params()
        params.setFactorization(factorization)
        self._smoother = gtsam.IncrementalFixedLagSmoother(float(lag_s), params)
        self._last: int | None = None
        self._last_T: FloatArray | None = None

    def add_frame(
        self,
        frame: int,
        time_s: float,
        T_meas: FloatArray | None,
        cov_meas: FloatArray | None,
        increment: FloatArray | None = None,
        cov_increment: FloatArray | None = None,
    ) -> SmoothedPose:
        """Add frame ``frame`` at ``time_s`` (increasing).

        Parameters
        ----------
        T_meas, cov_meas : fused pose (4, 4) and its measurement-convention covariance (6, 6),
            or None when the frame has no pose measurement.
        increment, cov_increment : commanded ``T_prev^-1 T_this`` (4, 4) and its covariance
            (6, 6) over the platform-frame (GTSAM right) tangent; needed when ``T_meas`` is None.

        Raises ValueError when the frame can neither be measured nor predicted.
        """
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        stamps = gtsam.FixedLagSmootherKeyTimestampMap()
        key = _X(frame)
        have_between = increment is not None and self._last is not None
        if T_meas is None and not have_between:
            raise ValueError(f"frame {frame}: no pose measurement and no motion to predict from")
        if T_meas is not None:
            if cov_meas is None:
                raise ValueError(f"frame {frame}: pose measurement without covariance")
            cov_body = cov_gtsam_right_from_base(T_meas, np.asarray(cov_meas, float))
            graph.add(gtsam.PriorFactorPose3(key, gtsam.Pose3(T_meas),
                                             gtsam.noiseModel.Gaussian.Covariance(cov_body)))
            guess = np.asarray(T_meas, float)
        if have_between:
            assert increment is not None and self._last_T is not None
            assert self._last is not None
            cov_inc = np.eye(6) * 1e-6 if cov_increment is None else np.asarray(cov_increment)
            graph.add(gtsam.BetweenFactorPose3(
                _X(self._last), key, gtsam.Pose3(increment),
                gtsam.noiseModel.Gaussian.Covariance(cov_inc)))
            # the prediction is the better linearisation point: the measurement may be far
            # off (noise), and iSAM2 relinearises only above its threshold
            guess = self._last_T @ increment
        values.insert(key, gtsam.Pose3(guess))
        stamps.insert((key, float(time_s)))
        self._smoother.update(graph, values, stamps)
        est = self._smoother.calculateEstimate()
        T = est.atPose3(key).matrix()
        cov = cov_base_from_gtsam_right(T, self._smoother.marginalCovariance(key))
        self._last, self._last_T = frame, T
        return SmoothedPose(frame, T, cov)
