"""The robot's cable prior for perception (:class:`cdpr_perception.cable_prior.CablePrior`).

Perception measures each cable's tangent starting from its predicted shape at the platform
pose; the prediction needs the robot's statics and the parabolic cable model, which live
here, above perception. :class:`RobotCablePrior` adapts a
:class:`~cdpr_servo.robot.RobotModel` to perception's protocol; :func:`priors_of_set` reads a
set's ``robot.yaml`` into the :class:`~cdpr_perception.cable_prior.PerceptionPriors` the
perception drivers (``perceive_set``, ``iter_measurements``, ``run_perception_bench``) take.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cdpr_core.types import FloatArray
from cdpr_perception.cable_prior import PerceptionPriors
from cdpr_perception.cable_tangent import CableCurve
from cdpr_servo.cable_parabolic import CableState, cable_state
from cdpr_servo.robot import RobotFileError, RobotModel, load_robot
from cdpr_servo.statics import (
    equilibrium_system,
    horizontal_tension_bounds,
    tension_distribution,
)


def curve_of_state(state: CableState, i: int) -> CableCurve:
    """Perception's curve of cable ``i`` (0-based) of a parabolic cable state.

    ``P(x) = A + x h(gamma) + (a x + c x^2) z`` with ``a = tan(alpha)`` (the slope at A) and
    ``c = r / (2 B_x)`` (paper eq. 2), base frame, m.
    """
    Bx = float(state.B_cable[i, 0])
    return CableCurve(
        np.asarray(state.A_base[i], np.float64),
        float(state.gamma_rad[i]),
        float(np.tan(state.alpha_rad[i])),
        float(state.r[i] / (2 * Bx)),
    )


class RobotCablePrior:
    """The parabolic cables of a robot at a pose, with a tension distribution of the pose.

    Parameters
    ----------
    robot : the robot (drawing points, attachment points, cable weight and diameter).
    tension_reuse_m : within this distance of the pose of the last full
        :func:`tension_distribution` (a linear and a quadratic programme, 2.5-6 ms), and
        rotation-matrix entries within a tenth of it, the curves take that distribution
        corrected to the new pose's equilibrium instead, ``H = H_0 + W^+ (b - W H_0)``
        (:func:`equilibrium_system`, ~0.3 ms: the least change of ``H_0`` that holds the
        platform at the new pose), as long as it stays within the tension bounds. It only
        sets the prior sag, which the fit estimates (the real distribution of a redundant
        robot is unknown anyway), but a sag too far off moves the far cross-sections off the
        cable (reusing ``H_0`` as it was, 0.15 m away, put one tangent in 240 0.02 deg off on
        the full-resolution sequence). On the paper's task (cogiro) the corrected
        distribution is within 0.05 % of a fresh one 5 cm away and 0.4 % at 0.5 m, where
        ``H_0`` as it was is 1.2 % and 10 % off. 0: recomputed when the pose moved more than
        1 mm.

    Notes
    -----
    The reuse cache is state: each perception processor works on its own copy of the prior
    (``FrameProcessor`` deep-copies it), so two processors do not share it.
    """

    def __init__(self, robot: RobotModel, tension_reuse_m: float = 0.5) -> None:
        self.robot = robot
        self.tension_reuse_m = float(tension_reuse_m)
        self._H_cache: tuple[FloatArray, FloatArray] | None = None

    @property
    def n_cables(self) -> int:
        """Number of cables k."""
        return int(self.robot.n_cables)

    @property
    def diameter_m(self) -> float:
        """Cable diameter, m."""
        return float(self.robot.cable.diameter_m)

    def theta_bx(self, T_base_platform: FloatArray) -> FloatArray:
        """Horizontal tensions (k,) N at a pose (4, 4): the cached ones of a pose within
        ``tension_reuse_m`` corrected to this pose's equilibrium (when within the tension
        bounds), else :func:`tension_distribution` (which then becomes the cached one).

        Raises
        ------
        InfeasiblePoseError
            No tension distribution holds the platform at this pose.
        """
        T = T_base_platform
        if self._H_cache is not None:
            T0 = self._H_cache[0]
            tol = self.tension_reuse_m
            if (np.linalg.norm(T0[:3, 3] - T[:3, 3]) <= max(tol, 1e-3)
                    and np.abs(T0[:3, :3] - T[:3, :3]).max() <= max(tol / 10, 1e-3)):
                if np.array_equal(T0, T):
                    return self._H_cache[1]
                H = self._corrected(self._H_cache[1], T)
                if H is not None:
                    return H
        H = np.asarray(tension_distribution(self.robot, T), dtype=np.float64)
        self._H_cache = (np.array(T), H)
        return H

    def _corrected(self, H0: FloatArray, T: FloatArray) -> FloatArray | None:
        """``H0`` moved to the equilibrium at ``T`` by the least change, ``H0 + W^+ (b - W
        H0)``; None when that leaves the bounds of :func:`tension_distribution`'s
        ``min_norm`` (end tensions within twice the lower limit and the upper limit)."""
        W, b = equilibrium_system(self.robot, T)
        H = H0 + np.linalg.lstsq(W, b - W @ H0, rcond=None)[0]
        t_min, t_max = (float(v) for v in self.robot.tension_limits_N)
        lo, hi = horizontal_tension_bounds(self.robot, T,
                                           min(2.0 * t_min, 0.5 * (t_min + t_max)), t_max)
        if not (np.all(np.isfinite(H)) and np.all(H >= lo) and np.all(H <= hi)):
            return None
        return np.asarray(H, dtype=np.float64)

    def curves(self, T_base_platform: FloatArray) -> list[CableCurve]:
        """The k predicted cables at a pose (4, 4), base frame, in cable order.

        Raises
        ------
        InfeasiblePoseError, CableModelError
            No tension distribution at this pose, or a slack or vertical cable.
        """
        state = cable_state(self.robot, T_base_platform, self.theta_bx(T_base_platform))
        return [curve_of_state(state, i) for i in range(self.n_cables)]


def priors_of_robot(robot: RobotModel, tension_reuse_m: float = 0.5) -> PerceptionPriors:
    """The perception priors of a robot: its cables and its home pose."""
    return PerceptionPriors(RobotCablePrior(robot, tension_reuse_m),
                            np.asarray(robot.home_T_base_platform, dtype=np.float64))


def priors_of_set(set_dir: str | Path, tension_reuse_m: float = 0.5) -> PerceptionPriors:
    """The perception priors of an image set from its ``robot.yaml``.

    Never raises for a bad robot file: a set without ``robot.yaml``, or with one that does not
    load, gives no priors and a warning saying why ("...: cable tangents disabled").
    """
    path = Path(set_dir) / "robot.yaml"
    if not path.is_file():
        return PerceptionPriors(warnings=(f"{set_dir} has no robot.yaml: cable tangents "
                                          "disabled",))
    try:
        robot = load_robot(path)
    except RobotFileError as exc:
        return PerceptionPriors(warnings=(f"{exc}: cable tangents disabled",))
    return priors_of_robot(robot, tension_reuse_m)
