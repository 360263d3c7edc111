r"""Simulated plant ``catenary``: the robot with elastic catenary cables (the model-error plant).

The controller's D_a assumes inextensible parabolic cables; this plant is what a real robot
with heavy, elastic cables does. The winches set each cable's *unstretched* length
``L0_i`` (``L̇0 = r_c q̇``). At every step the pose is the static equilibrium of the platform
hanging on eight elastic catenaries (:mod:`cdpr_servo.cable_catenary`): for a trial pose each
cable's end forces (H_i, V_i) follow from its span and L0_i, and the pose solves the wrench
balance (eq. 20) by Newton's method from the previous pose.

Each Newton iteration solves the eight catenaries together (:func:`solve_catenaries`,
warm-started from the last forces) and differentiates the wrench analytically: the spans move
with the attachment points, the forces follow through the inverse of each catenary's span
Jacobian (implicit function theorem), and the wrench through the forces, the cable planes and
the lever arms (:meth:`CatenaryPlant.balance`). It converges in two or three iterations per
control period. ``equilibrium="reference"`` keeps the first implementation (one
``scipy.optimize.root`` per cable, chord-Newton on a central-difference Jacobian): the same
equilibria to the stated tolerances, ~20 times slower; the tests compare the two.

The public interface matches :class:`cdpr_servo.plant.ModelPlant` (``T``, ``state``,
``time_s``, ``tension_min_N``, ``tension_max_N``, ``step``), so the closed loop can use either.
``state`` is a :class:`~cdpr_servo.cable_parabolic.CableState` filled from the catenary: the end
forces, tensions and tangents are the catenary's; ``length_m`` is the stretched arc length.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal

import numpy as np
from scipy.optimize import root
from scipy.spatial.transform import Rotation

from cdpr_core.geometry import move_by_twist, skew
from cdpr_core.types import FloatArray
from cdpr_servo.cable_catenary import (
    CatenaryError,
    catenary_profile,
    solve_catenaries,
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
"""Newton iterations before falling back on ``scipy.optimize.root``."""

Equilibrium = Literal["newton", "reference"]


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
    equilibrium : ``"newton"`` (analytic Jacobian, all cables together) or ``"reference"``
        (the first implementation, per-cable ``scipy.optimize.root`` and a finite-difference
        Jacobian; kept to check the fast one against).
    """

    def __init__(
        self,
        robot: RobotModel,
        T_base_platform: FloatArray,
        theta_bx_N: FloatArray,
        *,
        check_limits: bool = True,
        equilibrium: Equilibrium = "newton",
    ) -> None:
        if robot.cable.rho0_kg_per_m <= 0:
            raise ValueError("the catenary plant needs a cable density rho0_kg_per_m > 0")
        if equilibrium not in ("newton", "reference"):
            raise ValueError(f"equilibrium must be 'newton' or 'reference', got {equilibrium!r}")
        self.robot = robot
        self.equilibrium = equilibrium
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
        self.initial_wrench_residual_N = float(np.max(np.abs(
            self.balance(self.T)[0] if equilibrium == "newton" else self._wrench(self.T))))
        self.equilibrate()
        self._check()

    # ---- statics ----------------------------------------------------------------------
    def balance(self, T: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Wrench on the platform at pose T and its Jacobian, with the cables' end forces.

        The catenaries are solved together from the current forces (the warm start, left
        unchanged). With ``B_i`` moved by the twist ``(δp, δθ)`` (base frame, about the
        platform origin E) as ``δB_i = δp + δθ × (B_i − E)``, the spans ``(B_x, −B_z)`` move
        with ``B_i``, the forces by ``δ(H, V) = J_span⁻¹ δ(span)``, and the force of cable i
        on the platform ``f_i = −H x_A + (V − w L0) e_z`` through H, V and the horizontal
        direction ``x_A`` of the cable plane; the moments ``(B_i − E) × f_i`` also through
        the lever arm, and the weight's moment through the turned centre of mass.

        Parameters
        ----------
        T : (4, 4) ``T_base_platform``.

        Returns
        -------
        W : (6,) sum of the cable wrenches and the weight at E, base frame, (N, N m).
        J : (6, 6) ∂W/∂(δp, δθ) for a base-frame twist applied to T
            (:func:`cdpr_core.geometry.move_by_twist`), N/m and N/rad (N m/m, N m/rad below).
        H, V : (k,) forces at A of the catenaries, N.
        """
        robot = self.robot
        g = chord_geometry(robot, T)
        w, EA = robot.w_N_per_m, robot.cable.EA_N
        sol = solve_catenaries(g.Bx, -g.Bz, self.L0, w, EA, self.H, self.V)
        H, V = sol.H_N, sol.V_N
        xA = g.x_cable_base  # (k, 3): horizontal, from A toward B
        f = -H[:, None] * xA
        f[:, 2] += V - w * self.L0
        r = g.B_base - T[:3, 3]
        Wg = gravity_wrench(robot, T)
        W = np.concatenate([f.sum(axis=0), np.cross(r, f).sum(axis=0)]) + Wg
        k = robot.n_cables
        G = np.zeros((k, 3, 6))  # ∂B_i/∂(δp, δθ)
        G[:, :, :3] = np.eye(3)
        G[:, :, 3:] = -skew(r)
        d_span = np.stack([np.einsum("ki,kij->kj", xA, G), -G[:, 2, :]], axis=1)  # (k, 2, 6)
        dHV = np.linalg.solve(sol.J_span, d_span)  # (k, 2, 6)
        P = np.zeros((k, 3, 3))  # ∂x_A/∂B: horizontal, normal to x_A, over the span
        P[:, :2, :2] = np.eye(2) - xA[:, :2, None] * xA[:, None, :2]
        dxA = P @ G / g.Bx[:, None, None]
        df = -xA[:, :, None] * dHV[:, None, 0, :] - H[:, None, None] * dxA
        df[:, 2, :] += dHV[:, 1, :]
        dm = skew(r) @ df
        dm[:, :, 3:] += skew(f) @ skew(r)
        J = np.concatenate([df.sum(axis=0), dm.sum(axis=0)])
        c = T[:3, :3] @ robot.com_platform
        J[3:, 3:] += skew(Wg[:3]) @ skew(c)
        return W, J, H, V

    def _newton_equilibrium(
        self, T0: FloatArray, x0: FloatArray
    ) -> tuple[FloatArray, float] | None:
        """Damped Newton on the wrench balance from ``move_by_twist(T0, x0)``: the pose and
        its residual (N), or None when it stalls. Keeps the forces of the accepted iterates
        (the warm start)."""
        T = move_by_twist(T0, x0)
        W, J, H, V = self.balance(T)
        for _ in range(CHORD_NEWTON_ITER):
            if np.max(np.abs(W)) < WRENCH_TOL_N:
                self.H, self.V = H, V
                return T, float(np.max(np.abs(W)))

            def balance_at(dx: FloatArray, T_now: FloatArray = T) -> tuple[FloatArray, Any]:
                T_new = move_by_twist(T_now, -dx)
                W_new, J_new, H_new, V_new = self.balance(T_new)
                return W_new, (T_new, J_new, H_new, V_new)

            step = _halving_step(balance_at, np.linalg.solve(J, W), float(np.linalg.norm(W)))
            if step is None:
                return None
            W, (T, J, H, V) = step
            self.H, self.V = H, V
        return (T, float(np.max(np.abs(W)))) if np.max(np.abs(W)) < WRENCH_TOL_N else None

    def _forces(self, T: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Solve every catenary at pose T one by one (the reference); returns (H, V) (k,)."""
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
        H, V = self.H, self.V  # the forces of the equilibrium at T
        g = chord_geometry(self.robot, T)
        w, EA = self.robot.w_N_per_m, self.robot.cable.EA_N
        k = self.robot.n_cables
        theta_A = -H[:, None] * g.x_cable_base
        theta_A[:, 2] += V
        theta_B = H[:, None] * g.x_cable_base
        theta_B[:, 2] += w * self.L0 - V
        tA, tB = np.linalg.norm(theta_A, axis=1), np.linalg.norm(theta_B, axis=1)
        s = np.linspace(0.0, self.L0, 201, axis=1)  # (k, 201)
        p = catenary_profile(H[:, None], V[:, None], self.L0[:, None], w, EA, s)
        arc = np.sum(np.linalg.norm(np.diff(p, axis=1), axis=2), axis=1)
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

            def residual_at(dx: FloatArray, x_now: FloatArray = x) -> tuple[FloatArray, Any]:
                return fun(x_now - dx), x_now - dx

            step = _halving_step(residual_at, np.linalg.solve(J, F), float(np.linalg.norm(F)))
            if step is None:
                return None
            F, x = step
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
            found = self._newton_equilibrium(T0, x0) if self.equilibrium == "newton" else None
            if found is not None:
                T, res = found
            else:
                x = self._chord_newton(fun, x0) if self.equilibrium == "reference" else None
                if x is None:  # fall back on scipy's hybrid Powell method
                    x = root(fun, np.zeros(6), method="hybr", options={"xtol": 1e-13}).x
                T = move_by_twist(T0, x)
                H, V = self._forces(T)  # the forces of the solution, not of the last trial
                res = float(np.max(np.abs(fun(x)))) * 1000.0
                self.H, self.V = H, V
        except (CatenaryError, CableModelError) as exc:
            raise PlantLimitError(
                f"catenary plant: no equilibrium at t = {self.time_s:.2f} s: {exc}"
            ) from None
        if not np.isfinite(res) or res > 10 * WRENCH_TOL_N:
            raise PlantLimitError(
                f"catenary plant: equilibrium not found at t = {self.time_s:.2f} s "
                f"(residual {res:.3g} N)"
            )
        self.T = T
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


def _halving_step(evaluate: Callable[[Any], tuple[Any, Any]], dx: Any, residual_norm: float
                  ) -> tuple[Any, Any] | None:  # fmt: skip
    """The damped Newton step of both solvers: ``evaluate(dx)`` (the new residual and what
    goes with it) for ``dx`` halved up to 12 times until the model can be evaluated there and
    the residual's norm drops below ``residual_norm``; None when it never does."""
    for _halving in range(12):
        try:
            residual, rest = evaluate(dx)
        except (CatenaryError, CableModelError):
            dx = dx / 2
            continue
        if np.linalg.norm(residual) < residual_norm:
            return residual, rest
        dx = dx / 2
    return None
