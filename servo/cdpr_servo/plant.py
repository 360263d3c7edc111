r"""Simulated plant ``model``: the parabolic inextensible robot driven by winch rates.

State: the platform pose ``T_base_platform`` and the horizontal cable tensions ``ϑ_Bx`` (k,).
The winches pay out cable at ``l̇_cmd = r_c q̇`` (q̇ held constant over a control period). At
the true state, the twist τ and the tension rates ϑ̇ that realise these length rates solve the
square (6 + k) system (k = 8: 14 × 14),

.. math::

    \begin{pmatrix} J_{l\tau} & \mathrm{diag}(N_4) \\ W_\tau & W_\vartheta \end{pmatrix}
    \begin{pmatrix} τ \\ \dot\vartheta \end{pmatrix} =
    \begin{pmatrix} r_c \dot q \\ 0 \end{pmatrix}

(``kinematic_blocks`` with the *true* tangents and tensions, ``moving_weight=True``: the
weight's moment about E turns with the platform). The state is integrated over the period
(explicit Euler or RK4, pose moved with the SE(3) exponential of scipy ``Rotation``), then
projected back onto the constraints — sagging lengths equal to the commanded ones (eq. 7) and
the platform wrench balance (eq. 20) — with chord-Newton iterations (Jacobian: the same 14 × 14
matrix, LU-factored once by scipy), so the plant does not drift.

A cable whose tension at either end leaves the limits stops the run with
:class:`PlantLimitError` naming the cable, its tension, the limit and the time.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.linalg import lu_factor, lu_solve
from scipy.spatial.transform import Rotation

from cdpr_core.types import FloatArray
from cdpr_servo.cable_parabolic import (
    CableModelError,
    CableState,
    cable_profile_base,
    cable_state,
)
from cdpr_servo.estimator import integrate_twist
from cdpr_servo.kinematics import KinematicsError, kinematic_blocks
from cdpr_servo.robot import RobotModel
from cdpr_servo.statics import wrench_residual_of_state as wrench_residual

PROJECTION_MAX_ITER = 12
"""Chord-Newton iterations allowed in the projection before the step is declared failed."""

LENGTH_TOL_M = 1e-11
"""Projection tolerance on |l - l_cmd|, m."""

WRENCH_TOL_KN = 1e-9
"""Projection tolerance on the wrench residual, kN (1e-6 N)."""

WRENCH_SCALE_N = 1000.0
"""Wrench residuals and tension unknowns are expressed in kN inside the projection."""


def polyline_fractions(n: int) -> FloatArray:
    """Fractions of a cable (0 at A, 1 at B) for ``n`` centreline samples, half of them over
    the first 30 %, where the stereo cameras look."""
    return np.unique(np.concatenate([np.linspace(0.0, 0.3, n // 2), np.linspace(0.3, 1.0, n // 2)]))


class PlantLimitError(RuntimeError):
    """A cable went slack or over its tension limit: the simulated run must stop."""


@dataclass
class PlantStepInfo:
    """What one plant step did.

    Attributes
    ----------
    twist_true : (6,) mean twist over the period (v_E, ω), base frame.
    projection_residual_m : max |l - l_cmd| after projection, m.
    projection_residual_N : max |wrench| after projection, N / N m.
    """

    twist_true: FloatArray
    projection_residual_m: float
    projection_residual_N: float


class ModelPlant:
    """Parabolic inextensible CDPR plant (module docstring).

    Parameters
    ----------
    robot : the robot.
    T_base_platform : (4, 4) initial pose.
    theta_bx_N : (k,) initial horizontal tensions (in equilibrium at that pose).
    integrator : ``"euler"`` or ``"rk4"`` predictor before the projection.
    check_limits : raise :class:`PlantLimitError` when a tension leaves the limits.
    """

    def __init__(
        self,
        robot: RobotModel,
        T_base_platform: FloatArray,
        theta_bx_N: FloatArray,
        *,
        integrator: Literal["euler", "rk4"] = "euler",
        check_limits: bool = True,
    ) -> None:
        self.robot = robot
        self.T = np.array(T_base_platform, dtype=float)
        self.H = np.array(theta_bx_N, dtype=float)
        self.integrator = integrator
        self.check_limits = check_limits
        self.time_s = 0.0
        self.state = cable_state(robot, self.T, self.H)
        self.l_cmd = self.state.length_m.copy()
        self.tension_min_N = float(np.min(self._tensions()))
        self.tension_max_N = float(np.max(self._tensions()))
        self._check()

    def _tensions(self) -> FloatArray:
        return np.concatenate([self.state.tension_A_N, self.state.tension_B_N])

    def cable_polylines(self, n: int = 400) -> list[FloatArray]:
        """The plant's cable centrelines now: one (m, 3) array per cable from A to B, base
        frame, m (the parabolic profiles, ``n`` samples, half of them over the first 30 % of
        the span, where the stereo cameras look)."""
        s = polyline_fractions(n)
        return [cable_profile_base(self.state, i, s) for i in range(self.robot.n_cables)]

    def _system(self, T: FloatArray, st: CableState) -> FloatArray:
        b = kinematic_blocks(self.robot, T, st.u_A_base, st.tension_A_N, moving_weight=True)
        k = self.robot.n_cables
        M = np.zeros((6 + k, 6 + k))
        M[:k, :6] = b.J_l_tau
        M[:k, 6:] = np.diag(b.N4)
        M[k:, :6] = b.W_tau
        M[k:, 6:] = b.W_theta
        return M

    def rates(
        self, T: FloatArray, st: CableState, ldot_m_per_s: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """True twist (6,) and ϑ̇_Bx (k,) for the length rates, and the 14x14 matrix."""
        M = self._system(T, st)
        rhs = np.concatenate([ldot_m_per_s, np.zeros(6)])
        x = np.linalg.solve(M, rhs)
        return x[:6], x[6:], M

    def _predict(self, ldot: FloatArray, dt: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        tw0, hd0, M0 = self.rates(self.T, self.state, ldot)
        if self.integrator == "euler":
            return integrate_twist(self.T, tw0, dt), self.H + hd0 * dt, M0
        if self.integrator != "rk4":
            raise ValueError(f"unknown integrator '{self.integrator}' (use 'euler' or 'rk4')")
        ks_tw, ks_hd = [tw0], [hd0]
        for c in (0.5, 0.5, 1.0):
            Tc = integrate_twist(self.T, ks_tw[-1], c * dt)
            Hc = self.H + ks_hd[-1] * c * dt
            tw, hd, _ = self.rates(Tc, cable_state(self.robot, Tc, Hc), ldot)
            ks_tw.append(tw)
            ks_hd.append(hd)
        w = np.array([1.0, 2.0, 2.0, 1.0]) / 6.0
        tw_m = sum(wi * t for wi, t in zip(w, ks_tw, strict=True))
        hd_m = sum(wi * h for wi, h in zip(w, ks_hd, strict=True))
        return integrate_twist(self.T, tw_m, dt), self.H + hd_m * dt, M0

    def _project(
        self, T0: FloatArray, H0: FloatArray, M: FloatArray
    ) -> tuple[FloatArray, FloatArray, CableState]:
        k = self.robot.n_cables

        def scaled(M: FloatArray) -> FloatArray:
            # unknowns: (δp m, δθ rad, base frame; δH kN); rows: l (m), wrench (kN).
            # W_tau, W_theta are minus the derivative of the wrench residual.
            J = M.copy()
            J[:, 6:] *= WRENCH_SCALE_N
            J[k:, :] *= -1.0 / WRENCH_SCALE_N
            return J

        def residual(T: FloatArray, H: FloatArray) -> tuple[FloatArray, CableState]:
            st = cable_state(self.robot, T, H)
            F = np.concatenate(
                [st.length_m - self.l_cmd, wrench_residual(self.robot, T, st) / WRENCH_SCALE_N]
            )
            return F, st

        # Newton iterations on the square system with the Jacobian refreshed only when the
        # contraction is poor (chord method): the start is within O(dt²) of the solution, so
        # 2-3 evaluations usually reach round-off (scipy's hybr/lm spend ~25 evaluations here).
        lu = lu_factor(scaled(M))
        T, H = T0, H0
        F, st = residual(T, H)
        prev = np.inf
        for it in range(PROJECTION_MAX_ITER + 1):
            if np.max(np.abs(F[:k])) < LENGTH_TOL_M and np.max(np.abs(F[k:])) < WRENCH_TOL_KN:
                return T, H, st
            if it == PROJECTION_MAX_ITER:
                break
            norm = float(np.max(np.abs(F)))
            if norm > 0.2 * prev:
                lu = lu_factor(scaled(self._system(T, st)))
            prev = norm
            dx = -lu_solve(lu, F)
            T = integrate_twist(T, dx[:6], 1.0)
            H = H + WRENCH_SCALE_N * dx[6:]
            if np.any(H <= 0):
                raise CableModelError("a horizontal tension became non-positive")
            F, st = residual(T, H)
        raise PlantLimitError(
            f"plant projection did not converge at t = {self.time_s:.2f} s "
            f"(residual {np.max(np.abs(F)):.2e})"
        )

    def _check(self) -> None:
        t_min, t_max = (float(v) for v in self.robot.tension_limits_N)
        tens = self._tensions()
        self.tension_min_N = min(self.tension_min_N, float(np.min(tens)))
        self.tension_max_N = max(self.tension_max_N, float(np.max(tens)))
        if not self.check_limits:
            return
        k = self.robot.n_cables
        low = np.flatnonzero(tens < t_min)
        if low.size:
            i = int(low[0])
            raise PlantLimitError(
                f"cable {i % k + 1} slack: tension at {'AB'[i // k]} {tens[i]:.1f} N below the "
                f"minimum {t_min:.0f} N at t = {self.time_s:.2f} s"
            )
        high = np.flatnonzero(tens > t_max)
        if high.size:
            i = int(high[0])
            raise PlantLimitError(
                f"cable {i % k + 1} over its limit: tension at {'AB'[i // k]} {tens[i]:.1f} N "
                f"above the maximum {t_max:.0f} N at t = {self.time_s:.2f} s"
            )

    def step(self, qdot_rad_per_s: FloatArray, dt_s: float) -> PlantStepInfo:
        """Hold the winch rates (k,) for ``dt_s`` seconds; return what the platform did.

        Raises
        ------
        PlantLimitError
            A cable went slack (tension below the lower limit, or no solution with positive
            horizontal tension) or over its upper limit.
        """
        qdot = np.asarray(qdot_rad_per_s, dtype=float)
        if qdot.shape != (self.robot.n_cables,) or not np.all(np.isfinite(qdot)):
            raise ValueError(f"winch rates must be finite, shape ({self.robot.n_cables},)")
        ldot = self.robot.drum_radius_m * qdot
        T_old = self.T
        self.l_cmd = self.l_cmd + ldot * dt_s
        try:
            T1, H1, M = self._predict(ldot, dt_s)
            T, H, st = self._project(T1, H1, M)
        except (CableModelError, KinematicsError, np.linalg.LinAlgError) as exc:
            raise PlantLimitError(
                f"plant has no equilibrium with positive tensions at t = {self.time_s:.2f} s "
                f"(a cable went slack): {exc}"
            ) from None
        self.T, self.H, self.state = T, H, st
        self.time_s += dt_s
        self._check()
        tw = np.concatenate(
            [
                (T[:3, 3] - T_old[:3, 3]) / dt_s,
                Rotation.from_matrix(T[:3, :3] @ T_old[:3, :3].T).as_rotvec() / dt_s,
            ]
        )
        return PlantStepInfo(
            twist_true=tw,
            projection_residual_m=float(np.max(np.abs(st.length_m - self.l_cmd))),
            projection_residual_N=float(np.max(np.abs(wrench_residual(self.robot, T, st)))),
        )
