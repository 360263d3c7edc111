r"""Simulated plant ``catenary``: the robot with elastic catenary cables (the model-error plant).

The controller's D_a assumes inextensible parabolic cables; this plant is what a real robot
with heavy, elastic cables does. The winches set each cable's *unstretched* length
``L0_i`` (``L̇0 = r_c q̇``). At every step the pose is the static equilibrium of the platform
hanging on eight elastic catenaries (:mod:`cdpr_servo.cable_catenary`): for a trial pose each
cable's end forces (H_i, V_i) follow from its span and L0_i, and the pose solves the wrench
balance (eq. 20) by chord-Newton iterations from the previous pose (one finite-difference
Jacobian per step), falling back on ``scipy.optimize.root``.

The public interface matches :class:`cdpr_servo.plant.ModelPlant` (``T``, ``state``,
``time_s``, ``tension_min_N``, ``tension_max_N``, ``step``), so the closed loop can use either.
``state`` is a :class:`~cdpr_servo.cable_parabolic.CableState` filled from the catenary: the end
forces, tensions and tangents are the catenary's; ``length_m`` is the stretched arc length.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.optimize import root
from scipy.spatial.transform import Rotation

from cdpr_core.geometry import move_by_twist
from cdpr_core.types import FloatArray
from cdpr_servo.cable_catenary import (
    CatenaryError,
    catenary_profile,
    solve_catenary,
    unstretched_length,
)
from cdpr_servo.cable_parabolic import CableModelError, CableState, chord_geometry
from cdpr_servo.kinematics import massless_jacobian
from cdpr_servo.plant import PlantLimitError, PlantStepInfo, polyline_fractions
from cdpr_servo.robot import RobotModel
from cdpr_servo.statics import gravity_wrench

WRENCH_TOL_N = 1e-2
"""Equilibrium tolerance on the wrench residual, N and N m (1e-5 of CoGiRo's weight). The
catenary solves resolve the spans to ~1e-9 of the length, i.e. the forces to ~1e-3 N at
EA = 1e6 N, so a tighter tolerance would only chase round-off."""

CHORD_NEWTON_ITER = 12
"""Chord-Newton iterations before falling back on ``scipy.optimize.root``."""


class CatenaryPlant:
    """Elastic-catenary CDPR plant (module docstring).

    Parameters
    ----------
    robot : the robot (uses ``cable.EA_N`` and ``cable.rho0_kg_per_m``).
    T_base_platform : (4, 4) initial pose.
    theta_bx_N : (k,) initial horizontal tensions: the unstretched lengths are chosen so that
        the catenaries carry them at the initial pose (use the tension distribution). That
        state is within the parabolic model's error of a catenary equilibrium; the plant then
        settles to the exact one (the pose moves by a fraction of a millimetre).
    check_limits : raise :class:`PlantLimitError` when a tension leaves the limits.
    """

    def __init__(
        self,
        robot: RobotModel,
        T_base_platform: FloatArray,
        theta_bx_N: FloatArray,
        *,
        check_limits: bool = True,
    ) -> None:
        if robot.cable.rho0_kg_per_m <= 0:
            raise ValueError("the catenary plant needs a cable density rho0_kg_per_m > 0")
        self.robot = robot
        self.check_limits = check_limits
        self.time_s = 0.0
        self.T = np.array(T_base_platform, dtype=float)
        g = chord_geometry(robot, self.T)
        w, EA = robot.w_N_per_m, robot.cable.EA_N
        H = np.asarray(theta_bx_N, dtype=float)
        L0, V = zip(
            *(unstretched_length(g.Bx[i], -g.Bz[i], H[i], w, EA) for i in range(robot.n_cables)),
            strict=True,
        )
        self.L0 = np.array(L0)
        self.H, self.V = H.copy(), np.array(V)
        self._J: FloatArray | None = None
        self.tension_min_N = np.inf
        self.tension_max_N = -np.inf
        # the parabolic distribution is not exactly a catenary equilibrium: settle first
        self.initial_wrench_residual_N = float(np.max(np.abs(self._wrench(self.T))))
        self.equilibrate()
        self._check()

    # ---- statics ----------------------------------------------------------------------
    def _forces(self, T: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Solve every catenary at pose T; returns (H, V) (k,), updating the warm start."""
        g = chord_geometry(self.robot, T)
        w, EA = self.robot.w_N_per_m, self.robot.cable.EA_N
        H, V = np.empty(self.robot.n_cables), np.empty(self.robot.n_cables)
        for i in range(self.robot.n_cables):
            sol = solve_catenary(
                g.Bx[i], -g.Bz[i], self.L0[i], w, EA, seed=(self.H[i], self.V[i])
            )
            H[i], V[i] = sol.H_N, sol.V_N
        return H, V

    def _wrench(self, T: FloatArray) -> FloatArray:
        H, V = self._forces(T)
        g = chord_geometry(self.robot, T)
        w = self.robot.w_N_per_m
        # force of cable i on the platform at B: H toward A horizontally, (V - w L0) vertically
        f = -H[:, None] * g.x_cable_base
        f[:, 2] += V - w * self.L0
        EB = g.B_base - T[:3, 3]
        return np.concatenate([f.sum(axis=0), np.cross(EB, f).sum(axis=0)]) + gravity_wrench(
            self.robot, T
        )

    def _cable_state(self, T: FloatArray) -> CableState:
        H, V = self._forces(T)
        self.H, self.V = H, V
        g = chord_geometry(self.robot, T)
        w, EA = self.robot.w_N_per_m, self.robot.cable.EA_N
        k = self.robot.n_cables
        theta_A = -H[:, None] * g.x_cable_base
        theta_A[:, 2] += V
        theta_B = H[:, None] * g.x_cable_base
        theta_B[:, 2] += w * self.L0 - V
        tA, tB = np.linalg.norm(theta_A, axis=1), np.linalg.norm(theta_B, axis=1)
        arc = np.empty(k)
        for i in range(k):
            s = np.linspace(0.0, self.L0[i], 201)
            p = catenary_profile(H[i], V[i], self.L0[i], w, EA, s)
            arc[i] = float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))
        t = g.Bz / g.Bx
        return CableState(
            A_base=g.A_base,
            B_base=g.B_base,
            L_m=g.L_m,
            u_base=g.u_base,
            gamma_rad=g.gamma_rad,
            R_base_cable=g.R_base_cable,
            B_cable=np.stack([g.Bx, np.zeros(k), g.Bz], axis=-1),
            beta0_rad=np.arctan(t),
            alpha_rad=np.arctan2(-V, H),
            beta_rad=np.arctan2(w * self.L0 - V, H),
            theta_bx_N=H,
            r=w * g.L_m / H,
            length_m=arc,
            theta_A_base=theta_A,
            theta_B_base=theta_B,
            tension_A_N=tA,
            tension_B_N=tB,
            u_A_base=theta_A / tA[:, None],
        )

    def cable_polylines(self, n: int = 400) -> list[FloatArray]:
        """The plant's elastic catenaries now: one (m, 3) centreline per cable from A to B,
        base frame, m (``n`` samples of the unstretched length, half of them over the 30 %
        nearest A, where the stereo cameras look)."""
        g = chord_geometry(self.robot, self.T)
        w, EA = self.robot.w_N_per_m, self.robot.cable.EA_N
        out = []
        for i in range(self.robot.n_cables):
            s = self.L0[i] * (1.0 - polyline_fractions(n))  # measured from B
            xz = catenary_profile(self.H[i], self.V[i], self.L0[i], w, EA, s)
            p = g.B_base[i] - xz[:, :1] * g.x_cable_base[i] + xz[:, 1:] * np.array([0, 0, 1.0])
            out.append(np.asarray(p))
        return out

    def _check(self) -> None:
        tens = np.concatenate([self.state.tension_A_N, self.state.tension_B_N])
        self.tension_min_N = min(self.tension_min_N, float(np.min(tens)))
        self.tension_max_N = max(self.tension_max_N, float(np.max(tens)))
        if not self.check_limits:
            return
        t_min, t_max = (float(v) for v in self.robot.tension_limits_N)
        k = self.robot.n_cables
        for bad, word, lim in ((tens < t_min, "slack", t_min), (tens > t_max, "over", t_max)):
            if np.any(bad):
                i = int(np.flatnonzero(bad)[0])
                raise PlantLimitError(
                    f"cable {i % k + 1} {word}: tension at {'AB'[i // k]} {tens[i]:.1f} N "
                    f"beyond the limit {lim:.0f} N at t = {self.time_s:.2f} s (catenary plant)"
                )

    def _jacobian(self, fun: Callable[[FloatArray], FloatArray]) -> FloatArray:
        h = 1e-5  # m, rad: well above the catenary solves' round-off
        return np.column_stack([(fun(h * e) - fun(-h * e)) / (2 * h) for e in np.eye(6)])

    def _newton(
        self, fun: Callable[[FloatArray], FloatArray], J: FloatArray, x0: FloatArray
    ) -> FloatArray | None:
        """Damped chord-Newton iterations with a fixed Jacobian; None when they stall."""
        x = x0.copy()
        F = fun(x)
        for _ in range(CHORD_NEWTON_ITER):
            if np.max(np.abs(F)) * 1000.0 < WRENCH_TOL_N:
                return x
            dx = np.linalg.solve(J, F)
            for _halving in range(12):
                try:
                    F_new = fun(x - dx)
                except (CatenaryError, CableModelError):
                    dx = dx / 2
                    continue
                if np.linalg.norm(F_new) < np.linalg.norm(F):
                    break
                dx = dx / 2
            else:
                return None
            x, F = x - dx, F_new
        return x if np.max(np.abs(F)) * 1000.0 < WRENCH_TOL_N else None

    def _chord_newton(
        self, fun: Callable[[FloatArray], FloatArray], x0: FloatArray
    ) -> FloatArray | None:
        """Newton on the wrench balance, reusing the last step's Jacobian while it converges.

        The Jacobian (central differences, 12 equilibrium evaluations) changes little from
        one control period to the next; it is recomputed only when the iterations stall.
        """
        if self._J is not None:
            x = self._newton(fun, self._J, x0)
            if x is not None:
                return x
        self._J = self._jacobian(fun)
        return self._newton(fun, self._J, x0)

    def equilibrate(self, x0: FloatArray | None = None) -> float:
        """Solve the equilibrium at the current unstretched lengths; return the residual (N).

        ``x0`` (6,) is a first guess of the pose increment (δp m, δθ rad, base frame).
        """
        T0 = self.T
        x0 = np.zeros(6) if x0 is None else np.asarray(x0, dtype=float)

        def fun(x: FloatArray) -> FloatArray:
            return self._wrench(move_by_twist(T0, x)) / 1000.0

        try:
            x = self._chord_newton(fun, x0)
            if x is None:  # fall back on scipy's hybrid Powell method
                x = root(fun, np.zeros(6), method="hybr", options={"xtol": 1e-13}).x
            res = float(np.max(np.abs(fun(x)))) * 1000.0
        except (CatenaryError, CableModelError) as exc:
            raise PlantLimitError(
                f"catenary plant: no equilibrium at t = {self.time_s:.2f} s: {exc}"
            ) from None
        if not np.isfinite(res) or res > 10 * WRENCH_TOL_N:
            raise PlantLimitError(
                f"catenary plant: equilibrium not found at t = {self.time_s:.2f} s "
                f"(residual {res:.3g} N)"
            )
        self.T = move_by_twist(T0, x)
        self.state = self._cable_state(self.T)
        return res

    def step(self, qdot_rad_per_s: FloatArray, dt_s: float) -> PlantStepInfo:
        """Pay out ``r_c q̇ dt`` of unstretched cable per winch, then settle (quasi-static)."""
        qdot = np.asarray(qdot_rad_per_s, dtype=float)
        if qdot.shape != (self.robot.n_cables,) or not np.all(np.isfinite(qdot)):
            raise ValueError(f"winch rates must be finite, shape ({self.robot.n_cables},)")
        T_old = self.T
        dL0 = self.robot.drum_radius_m * qdot * dt_s
        self.L0 = self.L0 + dL0
        # first guess: the rigid-body motion that best matches the paid-out lengths
        x0 = np.asarray(np.linalg.lstsq(massless_jacobian(self.robot, self.T), dL0, rcond=None)[0],
                        dtype=float)
        res = self.equilibrate(x0)
        self.time_s += dt_s
        self._check()
        tw = np.concatenate(
            [
                (self.T[:3, 3] - T_old[:3, 3]) / dt_s,
                Rotation.from_matrix(self.T[:3, :3] @ T_old[:3, :3].T).as_rotvec() / dt_s,
            ]
        )
        return PlantStepInfo(twist_true=tw, projection_residual_m=0.0, projection_residual_N=res)
