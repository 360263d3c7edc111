r"""Instantaneous inverse kinematics with sagging cables: D_a (paper eqs. 8–34).

Everything is computed from *measured* quantities only: the platform pose ``T_base_platform``,
the cable tangents ``u_A_base`` at the drawing points and the tensions ``|ϑ_A|`` there, plus the
constant parameters (A_i, B_i, ρ0). The fixed frame f is the base frame b. The twist
``τ = (v_E, ω)`` is the linear velocity of the platform-frame origin E and the angular velocity,
both in the base frame.

Per cable (k cables), with ``r_B = R_e B_i^e`` (= EB_i), chord ``d = B − A``, ``L = |d|``,
``u = d / L`` and the horizontal tension ``H = ϑ_Bx`` recovered by eq. (39):

- D_Bf = (I₃, −[r_B]×) (15); D_L = uᵀ D_Bf (11); D_u = (I − u uᵀ) D_Bf / L (12)
- D_0 = (−u_y, u_x, 0) / (u_x² + u_y²) (13); D_γ = z D_0 D_u (14)
- D_B = R_Ab ([d]× D_γ + D_Bf) (17)
- D_f = H sin β0 u (−B_z, 0, B_x) / B_x² (27); D_u1 = D_f D_B + (H / cos β0) D_u;
  D_u2 = u / cos β0; D_uρ = (w/2) z D_L (28–29)
- D_τ = (D_uρ + D_u1 ; −[u_B]× D_EB + [r_B]× (D_uρ + D_u1)), D_ϑ = (D_u2 ; [r_B]× D_u2) (31)
  with D_EB = (0₃, −[r_B]×) (23) and u_B the (non-unit) force at B of eq. (6).

Equilibrium rate (32): ``(Σ D_τ − D_Fe) τ + D_ϑ ϑ̇_Bx = 0``. The paper assumes the external
wrench constant (``D_Fe = 0``, eq. 21). That is exact only when E is the centre of mass: the
weight's moment about E, ``c × F_g`` with ``c = R com_platform``, turns with the platform at
rate ``(ω × c) × F_g = [F_g]× [c]× ω``. ``moving_weight=True`` (default) includes it as
``D_Fe = ((0, 0), (0, [F_g]× [c]×))``; ``moving_weight=False`` is the paper's form.

Then ``D_s = −D_ϑ⁺ (Σ D_τ − D_Fe)`` (33; the minimum-norm tension rate, replaceable through
``ds_solver``) and ``D_a`` stacks ``D_i = N_i (D_B; D_L; D_si)`` (8–10), i.e.
``D_a = J_lτ + diag(N4) D_s`` with ``J_lτ,i = N1 D_B,x + N2 D_B,z + N3 D_L``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cdpr_core.geometry import skew
from cdpr_core.types import FloatArray
from cdpr_servo.cable_parabolic import (
    MIN_HORIZONTAL_FRACTION,
    CableModelError,
    chord_geometry,
)
from cdpr_servo.kinematics_kernel import blocks_kernel, min_norm_ds
from cdpr_servo.robot import RobotModel

DsSolver = Callable[[FloatArray, FloatArray], FloatArray]
"""``(W_theta (6, k), W_tau (6, 6)) -> D_s (k, 6)`` solving ``W_tau + W_theta D_s = 0``."""


class KinematicsError(ValueError):
    """D_a cannot be formed from these measurements (vertical or slack cable, bad input)."""


def cross_rows(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise cross product of two (k, 3) arrays (``numpy.cross`` costs ~10x more here)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def pinv_ds_solver(W_theta: FloatArray, W_tau: FloatArray) -> FloatArray:
    """The paper's choice (33): ``D_s = −W_theta⁺ W_tau`` (minimum-norm tension rate).

    For the full-row-rank 6 x k D_ϑ of a non-degenerate pose, ``W⁺ = Wᵀ (W Wᵀ)⁻¹``: one 6 x 6
    solve instead of an SVD. A rank-deficient D_ϑ falls back on ``numpy.linalg.pinv``.
    """
    try:
        D_s, res = min_norm_ds(W_theta, W_tau)
        # accept when the equilibrium rate is solved to round-off (full row rank)
        if res <= 1e-9 * max(1.0, float(np.abs(W_tau).max())):
            return np.asarray(D_s)
    except np.linalg.LinAlgError:
        pass
    return np.asarray(-np.linalg.pinv(W_theta) @ W_tau)


@dataclass(frozen=True)
class KinematicBlocks:
    """The linear maps of eqs. (8) and (32) at one state.

    ``l̇ = J_l_tau τ + N4 ∘ ϑ̇_Bx`` and ``W_tau τ + W_theta ϑ̇_Bx = 0``.

    Attributes
    ----------
    J_l_tau : (k, 6) m per unit twist, the length rate at constant ϑ_Bx.
    N4 : (k,) m/N, ∂l/∂ϑ_Bx.
    W_tau : (6, 6) Σ D_τi − D_Fe.
    W_theta : (6, k) D_ϑ.
    theta_bx_N : (k,) ϑ_Bx used (from eq. 39).

    The paper's intermediate matrices D_L (k, 6), D_u (k, 3, 6), D_γ (k, 3, 6) and
    D_B (k, 3, 6) are available as properties, computed on demand.
    """

    J_l_tau: FloatArray
    N4: FloatArray
    W_tau: FloatArray
    W_theta: FloatArray
    theta_bx_N: FloatArray
    r_B_base: FloatArray  # (k, 3) EB_i = R_e B_i^e
    d_base: FloatArray  # (k, 3) chord B - A

    @property
    def L_m(self) -> FloatArray:
        """(k,) chord lengths, m."""
        return np.asarray(np.linalg.norm(self.d_base, axis=1))

    @property
    def u_base(self) -> FloatArray:
        """(k, 3) unit chords from A to B."""
        return np.asarray(self.d_base / self.L_m[:, None])

    @property
    def R_base_cable(self) -> FloatArray:
        """(k, 3, 3) cable-plane frames F_Ai (columns x_Ai, y_Ai, z) in the base frame."""
        d = self.d_base
        Bx = np.hypot(d[:, 0], d[:, 1])
        R = np.zeros((len(d), 3, 3))
        R[:, 0, 0], R[:, 1, 0] = d[:, 0] / Bx, d[:, 1] / Bx
        R[:, 0, 1], R[:, 1, 1] = -d[:, 1] / Bx, d[:, 0] / Bx
        R[:, 2, 2] = 1.0
        return R

    @property
    def _D_Bf(self) -> FloatArray:
        k = len(self.L_m)
        return np.concatenate([np.broadcast_to(np.eye(3), (k, 3, 3)), -skew(self.r_B_base)], axis=2)

    @property
    def D_L(self) -> FloatArray:
        """(k, 6) eq. (11): L̇_i = D_Li τ."""
        return np.concatenate([self.u_base, cross_rows(self.r_B_base, self.u_base)], axis=1)

    @property
    def D_u(self) -> FloatArray:
        """(k, 3, 6) eq. (12): u̇_i = D_ui τ."""
        u = self.u_base
        P = np.eye(3) - u[:, :, None] * u[:, None, :]
        return np.asarray(P @ self._D_Bf / self.L_m[:, None, None])

    @property
    def D_gamma(self) -> FloatArray:
        """(k, 3, 6) eq. (14): Ω_Ai = D_γi τ (about z only)."""
        u = self.u_base
        D_0 = np.stack([-u[:, 1], u[:, 0], np.zeros(len(u))], axis=1)
        D_0 /= (u[:, 0] ** 2 + u[:, 1] ** 2)[:, None]
        gamma_dot = np.einsum("ki,kij->kj", D_0, self.D_u)
        out = np.zeros((len(u), 3, 6))
        out[:, 2, :] = gamma_dot
        return out

    @property
    def D_B(self) -> FloatArray:
        """(k, 3, 6) eq. (17): the velocity of B_i in the rotating cable frame F_Ai."""
        R_cable_base = np.transpose(self.R_base_cable, (0, 2, 1))
        return np.asarray(R_cable_base @ (skew(self.d_base) @ self.D_gamma + self._D_Bf))


def _validate(robot: RobotModel, u_A: FloatArray, tA: FloatArray) -> None:
    k = robot.n_cables
    if u_A.shape != (k, 3) or tA.shape != (k,):
        raise KinematicsError(
            f"u_A_base must be ({k}, 3) and tension_A_N ({k},), got {u_A.shape} and {tA.shape}"
        )
    if not (np.isfinite(u_A).all() and np.isfinite(tA).all()):
        finite = np.isfinite(u_A).all(axis=1) & np.isfinite(tA)
        raise KinematicsError(f"non-finite tangent or tension for cable(s) {_ids(~finite)}")
    norm2 = (u_A * u_A).sum(axis=1)
    if norm2.max() > 1 + 4e-6 or norm2.min() < 1 - 4e-6:
        raise KinematicsError("u_A_base rows must be unit vectors")


def _ids(mask: NDArray[np.bool_]) -> list[int]:
    return [int(i) + 1 for i in np.flatnonzero(mask)]


def _outer_sum(a: FloatArray, b: FloatArray) -> FloatArray:
    """Σ_i a_i b_iᵀ for (k, m) and (k, n) arrays -> (m, n)."""
    return np.asarray(a.T @ b)


def kinematic_blocks(
    robot: RobotModel,
    T_base_platform: FloatArray,
    u_A_base: FloatArray,
    tension_A_N: FloatArray,
    *,
    moving_weight: bool = True,
) -> KinematicBlocks:
    """Form the blocks of eqs. (8) and (32) from measurements.

    The products of the paper's matrices are evaluated in closed form, one cable at a time in
    a compiled kernel (:mod:`cdpr_servo.kinematics_kernel`; ``bench servo`` times it):

    - ``D_Bf`` applied to τ is ``v + ω × r_B``, so a row ``aᵀ D_Bf`` is ``(a, r_B × a)``;
    - the γ̇ term of D_B (eq. 17) only moves B along y_Ai, which N_i ignores (N_i has a 0 there),
      so ``J_lτ,i = (a_i, r_B × a_i)`` with ``a_i = N1 x_Ai + N2 z + N3 u_i``;
    - ``D_u1 + D_uρ = u c1ᵀ + z c2ᵀ + (H / B_x) (I − u uᵀ) D_Bf`` with
      ``c1 = (H sin β0 / B_x²) (b, r_B × b)``, ``b = −B_z x_Ai + B_x z``,
      ``c2 = (w / 2) (u, r_B × u)`` (eqs. 27–29).

    The intermediate matrices themselves are properties of the result, each checked against
    finite differences in the tests.

    Parameters
    ----------
    robot : constant parameters (A_i, B_i, ρ0, platform mass and centre of mass).
    T_base_platform : (4, 4) measured pose.
    u_A_base : (k, 3) measured unit direction of the cable force at each A_i, base frame.
    tension_A_N : (k,) measured tension at each A_i, N.
    moving_weight : include the turning moment of the weight about E (module docstring).

    Raises
    ------
    KinematicsError
        Vertical cable (γ undefined), slack cable (ϑ_Bx ≤ 0 from eq. 39), bad shapes or NaN.
    """
    u_A = np.asarray(u_A_base, dtype=float)
    tA = np.asarray(tension_A_N, dtype=float)
    _validate(robot, u_A, tA)
    T = np.asarray(T_base_platform, dtype=float)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise KinematicsError("T_base_platform must be a finite 4x4 matrix")
    J_l_tau, N4, W_tau, W_theta, H, r_B, d, status = blocks_kernel(
        robot.A_base, robot.B_platform, T, u_A, tA, robot.w_N_per_m, robot.weight_N,
        robot.com_platform, moving_weight, MIN_HORIZONTAL_FRACTION,
    )
    if status.any():
        if (status == 1).any():
            raise KinematicsError(
                f"cable(s) {_ids(status == 1)} nearly vertical: the cable plane and γ are "
                "undefined"
            )
        raise KinematicsError(
            f"cable(s) {_ids(status == 2)} slack: measured tangent and tension give ϑ_Bx ≤ 0"
        )
    return KinematicBlocks(
        J_l_tau=J_l_tau, N4=N4, W_tau=W_tau, W_theta=W_theta, theta_bx_N=H, r_B_base=r_B, d_base=d
    )


def sagging_jacobian(
    robot: RobotModel,
    T_base_platform: FloatArray,
    u_A_base: FloatArray,
    tension_A_N: FloatArray,
    *,
    moving_weight: bool = True,
    ds_solver: DsSolver | None = None,
) -> tuple[FloatArray, FloatArray]:
    """D_a (k, 6) and D_s (k, 6) of eqs. (10) and (33) from measurements.

    ``l̇ = D_a τ`` (m/s) and ``ϑ̇_Bx = D_s τ`` (N/s) for a twist τ = (v_E, ω) in the base
    frame. ``ds_solver`` replaces the pseudo-inverse of eq. (33).
    """
    blocks = kinematic_blocks(
        robot, T_base_platform, u_A_base, tension_A_N, moving_weight=moving_weight
    )
    solver = ds_solver or pinv_ds_solver
    D_s = solver(blocks.W_theta, blocks.W_tau)
    D_a = blocks.J_l_tau + blocks.N4[:, None] * D_s
    return np.asarray(D_a), np.asarray(D_s)


def massless_jacobian(robot: RobotModel, T_base_platform: FloatArray) -> FloatArray:
    """The massless-cable model of the paper's ref. [11]: row i = D_Li = u_iᵀ (I₃, −[r_B]×).

    Returns (k, 6), m per unit twist.
    """
    T = np.asarray(T_base_platform, dtype=float)
    try:
        g = chord_geometry(robot, T)
    except CableModelError as exc:
        raise KinematicsError(str(exc)) from None
    r_B = g.B_base - T[:3, 3]
    return np.concatenate([g.u_base, cross_rows(r_B, g.u_base)], axis=1)
