"""Pose estimator for the servo loop: a GTSAM fixed-lag smoother over ``Pose3`` states.

One state ``X(k) = T_base_platform`` per control period. Factors:

- ``PriorFactorPose3(X(k), measured pose, Σ_meas)`` for every valid pose measurement, with the
  measurement's 6x6 covariance (base-frame ``(dθ, dt)``, ``Measurement`` convention) turned
  into GTSAM's body-frame ``(rotation, translation)`` tangent ordering;
- ``BetweenFactorPose3(X(k-1), X(k), ΔT, Σ_proc)`` from the twist **actually sent** during the
  period (the commanded twist of E in the base frame, integrated over the period as a constant
  twist: ``p' = p + v T``, ``R' = Exp(ω T) R``), expressed as a body-frame relative pose with
  the current estimate of ``R``. Its noise is ``σ_floor + σ_rel · |increment|`` per component
  (rotation and translation increments coupled through a lever length): the plant does not
  realise the commanded twist exactly when D̂_a is computed from noisy measurements, with an
  error proportional to the motion.

``gtsam.IncrementalFixedLagSmoother`` (iSAM2 inside) keeps ``lag_s`` seconds of states and
marginalises older ones into a linear prior, so information keeps accumulating while the
platform holds still: the estimate's error falls like ``σ_meas / sqrt(n)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
from gtsam.symbol_shorthand import X
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from cdpr_perception.measurement import Measurement

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SmootherOptions:
    """Settings of :class:`PoseSmoother` (SI).

    Attributes
    ----------
    lag_s : smoother window, s.
    process_rot_floor_rad, process_trans_floor_m : per-period process noise floor (1σ).
    process_rel : relative 1σ error of the realised increment w.r.t. the commanded one.
    process_lever_m : length coupling rotation and translation errors of the realised
        increment (a wrong D̂_a turns a translation command partly into a rotation): the
        rotation σ grows with ``|v| T / lever`` and the translation σ with ``lever |ω| T``.
    min_meas_sigma : floor on measurement sigmas (rad or m) so a noise-free sensor still
        gives a well-posed factor.
    """

    lag_s: float = 2.0
    process_rot_floor_rad: float = 1e-6
    process_trans_floor_m: float = 1e-6
    process_rel: float = 0.02
    process_lever_m: float = 1.0
    min_meas_sigma: float = 1e-6


def to_pose3(T: FloatArray) -> gtsam.Pose3:
    """4x4 matrix -> ``gtsam.Pose3``."""
    return gtsam.Pose3(np.asarray(T, dtype=float))


def from_pose3(P: gtsam.Pose3) -> FloatArray:
    """``gtsam.Pose3`` -> 4x4 matrix."""
    return np.asarray(P.matrix(), dtype=float)


def integrate_twist(T: FloatArray, twist_f: FloatArray, dt_s: float) -> FloatArray:
    """Move pose ``T`` (4, 4) by the base-frame twist (v of the origin, ω) held for ``dt_s``."""
    out = np.array(T, dtype=float)
    tw = np.asarray(twist_f, dtype=float)
    out[:3, :3] = Rotation.from_rotvec(tw[3:] * dt_s).as_matrix() @ out[:3, :3]
    out[:3, 3] = out[:3, 3] + tw[:3] * dt_s
    return out


def body_covariance(cov_base: FloatArray, R_base_body: FloatArray) -> FloatArray:
    """Base-frame ``(dθ, dt)`` 6x6 covariance -> GTSAM body-frame ``(rot, trans)`` one."""
    M = np.zeros((6, 6))
    M[:3, :3] = R_base_body.T
    M[3:, 3:] = R_base_body.T
    return M @ np.asarray(cov_base, dtype=float) @ M.T


class PoseSmoother:
    """Fixed-lag smoother of ``T_base_platform`` fed by noisy poses and commanded twists."""

    def __init__(self, options: SmootherOptions | None = None) -> None:
        self.options = options or SmootherOptions()
        params = gtsam.ISAM2Params()
        params.setFactorization("QR")
        self.smoother = gtsam.IncrementalFixedLagSmoother(self.options.lag_s, params)
        self.k = -1
        self.estimate: FloatArray | None = None

    def _meas_noise(self, meas: Measurement) -> gtsam.noiseModel.Base:
        assert meas.T_base_platform is not None
        floor = self.options.min_meas_sigma**2
        cov = meas.cov_pose if meas.cov_pose is not None else np.eye(6)
        cov = body_covariance(cov, meas.T_base_platform[:3, :3]) + floor * np.eye(6)
        return gtsam.noiseModel.Gaussian.Covariance(cov)

    def update(
        self,
        time_s: float,
        measurement: Measurement | None,
        twist_sent_f: FloatArray | None = None,
        dt_s: float = 0.0,
    ) -> FloatArray:
        """Add the motion sent since the last call and the new measurement; return T_est.

        Parameters
        ----------
        time_s : time of the new state, s.
        measurement : the new noisy measurement, or None / invalid pose (prediction only).
        twist_sent_f : (6,) twist of E in the base frame sent over the last period (ignored
            on the first call).
        dt_s : length of that period, s.

        Returns
        -------
        (4, 4) filtered ``T_base_platform``.

        Raises
        ------
        ValueError
            When the first call has no valid measurement.
        """
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        stamps = gtsam.FixedLagSmootherKeyTimestampMap()
        valid = measurement is not None and measurement.pose_valid
        k = self.k + 1
        if self.estimate is None:
            if not valid:
                raise ValueError("the smoother needs a valid pose measurement to start")
            assert measurement is not None and measurement.T_base_platform is not None
            initial = np.asarray(measurement.T_base_platform, dtype=float)
        else:
            tw = np.zeros(6) if twist_sent_f is None else np.asarray(twist_sent_f, dtype=float)
            predicted = integrate_twist(self.estimate, tw, dt_s)
            delta = to_pose3(self.estimate).between(to_pose3(predicted))
            o = self.options
            dv = float(np.linalg.norm(tw[:3])) * dt_s
            dw = float(np.linalg.norm(tw[3:])) * dt_s
            lever = o.process_lever_m
            rot_sig = o.process_rot_floor_rad + o.process_rel * (dw + dv / lever)
            tr_sig = o.process_trans_floor_m + o.process_rel * (dv + lever * dw)
            noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([rot_sig] * 3 + [tr_sig] * 3))
            graph.add(gtsam.BetweenFactorPose3(X(k - 1), X(k), delta, noise))
            initial = predicted
        if valid:
            assert measurement is not None and measurement.T_base_platform is not None
            graph.add(
                gtsam.PriorFactorPose3(
                    X(k), to_pose3(measurement.T_base_platform), self._meas_noise(measurement)
                )
            )
        values.insert(X(k), to_pose3(initial))
        stamps.insert((X(k), float(time_s)))
        self.smoother.update(graph, values, stamps)
        self.k = k
        self.estimate = from_pose3(self.smoother.calculateEstimatePose3(X(k)))
        return self.estimate

    def covariance(self) -> FloatArray:
        """Marginal 6x6 covariance of the latest state (GTSAM body (rot, trans) order)."""
        return np.asarray(self.smoother.marginalCovariance(X(self.k)), dtype=float)
