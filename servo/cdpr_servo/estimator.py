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

The graph is kept by :class:`cdpr_perception.pose_smoother.PoseSmoother` (the project's one
fixed-lag smoother, ``gtsam.IncrementalFixedLagSmoother`` with iSAM2 inside, QR factorisation
here): it keeps ``lag_s`` seconds of states and marginalises older ones into a linear prior, so
information keeps accumulating while the platform holds still: the estimate's error falls like
``σ_meas / sqrt(n)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cdpr_core.geometry import move_by_twist as integrate_twist
from cdpr_core.types import FloatArray
from cdpr_perception.measurement import Measurement
from cdpr_perception.pose_smoother import PoseSmoother as FrameSmoother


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


class PoseSmoother:
    """Fixed-lag smoother of ``T_base_platform`` fed by noisy poses and commanded twists.

    A thin adapter over :class:`cdpr_perception.pose_smoother.PoseSmoother` (the project's one
    GTSAM fixed-lag smoother): this class turns the twist sent over a control period into the
    platform-frame increment and its motion-dependent covariance (module docstring).
    """

    def __init__(self, options: SmootherOptions | None = None) -> None:
        self.options = options or SmootherOptions()
        self._smoother = FrameSmoother(self.options.lag_s, factorization="QR")
        self.k = -1
        self.estimate: FloatArray | None = None
        self._cov_base: FloatArray | None = None

    def _increment_covariance(self, tw: FloatArray, dt_s: float) -> FloatArray:
        o = self.options
        dv = float(np.linalg.norm(tw[:3])) * dt_s
        dw = float(np.linalg.norm(tw[3:])) * dt_s
        lever = o.process_lever_m
        rot_sig = o.process_rot_floor_rad + o.process_rel * (dw + dv / lever)
        tr_sig = o.process_trans_floor_m + o.process_rel * (dv + lever * dw)
        return np.diag(np.array([rot_sig] * 3 + [tr_sig] * 3) ** 2)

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
        valid = measurement is not None and measurement.pose_valid
        if self.estimate is None and not valid:
            raise ValueError("the smoother needs a valid pose measurement to start")
        increment = cov_increment = None
        if self.estimate is not None:
            tw = np.zeros(6) if twist_sent_f is None else np.asarray(twist_sent_f, dtype=float)
            increment = np.linalg.inv(self.estimate) @ integrate_twist(self.estimate, tw, dt_s)
            cov_increment = self._increment_covariance(tw, dt_s)
        T_meas = cov_meas = None
        if valid:
            assert measurement is not None and measurement.T_base_platform is not None
            T_meas = np.asarray(measurement.T_base_platform, dtype=float)
            cov = measurement.cov_pose if measurement.cov_pose is not None else np.eye(6)
            cov_meas = np.asarray(cov, dtype=float) + self.options.min_meas_sigma**2 * np.eye(6)
        self.k += 1
        out = self._smoother.add_frame(
            self.k, float(time_s), T_meas, cov_meas, increment, cov_increment
        )
        self.estimate = out.T_base_platform
        self._cov_base = out.cov_pose
        return self.estimate

    def covariance(self) -> FloatArray:
        """Marginal 6x6 covariance of the latest state (``Measurement`` convention: base-frame
        (δθ, δt))."""
        if self._cov_base is None:
            raise ValueError("no state yet")
        return self._cov_base
