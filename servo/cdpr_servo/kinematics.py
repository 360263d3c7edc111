r"""Instantaneous inverse kinematics with sagging cables: D_a (paper eqs. 8–34, DESIGN §5.2).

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

from cdpr_servo.cable_parabolic import (
    MIN_HORIZONTAL_FRACTION,
    CableModelError,
    chord_geometry,
    length_terms,
)
from cdpr_servo.robot import GRAVITY_M_PER_S2, RobotModel

FloatArray = NDArray[np.float64]

DsSolver = Callable[[FloatArray, FloatArray], FloatArray]
"""``(W_theta (6, k), W_tau (6, 6)) -> D_s (k, 6)`` solving ``W_tau + W_theta D_s = 0``."""


class KinematicsError(ValueError):
    """D_a cannot be formed from these measurements (vertical or slack cable, bad input)."""


def skew(v: FloatArray) -> FloatArray:
    """Cross-product matrices: (..., 3) -> (..., 3, 3) with ``skew(a) @ b = a × b``."""
    v = np.asarray(v, dtype=float)
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def pinv_ds_solver(W_theta: FloatArray, W_tau: FloatArray) -> FloatArray:
    """The paper's choice (33): ``D_s = −W_theta⁺ W_tau`` (minimum-norm tension rate)."""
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
    """

    J_l_tau: FloatArray
    N4: FloatArray
    W_tau: FloatArray
    W_theta: FloatArray
    theta_bx_N: FloatArray
    D_L: FloatArray  # (k, 6)
    D_u: FloatArray  # (k, 3, 6)
    D_gamma: FloatArray  # (k, 3, 6)
    D_B: FloatArray  # (k, 3, 6)


def _validate(robot: RobotModel, u_A_base: FloatArray, tension_A_N: FloatArray) -> None:
    k = robot.n_cables
    u = np.asarray(u_A_base, dtype=float)
    t = np.asarray(tension_A_N, dtype=float)
    if u.shape != (k, 3) or t.shape != (k,):
        raise KinematicsError(
            f"u_A_base must be ({k}, 3) and tension_A_N ({k},), got {u.shape} and {t.shape}"
        )
    bad = ~(np.all(np.isfinite(u), axis=1) & np.isfinite(t))
    if np.any(bad):
        raise KinematicsError(f"non-finite tangent or tension for cable(s) {_ids(bad)}")
    if np.any(np.abs(np.linalg.norm(u, axis=1) - 1) > 1e-6):
        raise KinematicsError("u_A_base rows must be unit vectors")


def _ids(mask: NDArray[np.bool_]) -> list[int]:
    return [int(i) + 1 for i in np.flatnonzero(mask)]


def kinematic_blocks(
    robot: RobotModel,
    T_base_platform: FloatArray,
    u_A_base: FloatArray,
    tension_A_N: FloatArray,
    *,
    moving_weight: bool = True,
) -> KinematicBlocks:
    """Form the blocks of eqs. (8) and (32) from measurements.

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
    _validate(robot, u_A_base, tension_A_N)
    T = np.asarray(T_base_platform, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise KinematicsError("T_base_platform must be a finite 4x4 matrix")
    try:
        g = chord_geometry(robot, T)
    except CableModelError as exc:
        raise KinematicsError(str(exc)) from None
    k = robot.n_cables
    w = robot.w_N_per_m
    u_A = np.asarray(u_A_base, dtype=float)
    tA = np.asarray(tension_A_N, dtype=float)
    # eq. (39): ϑ_B = -|ϑ_A| u_A + w L z ; H = x_A · ϑ_B
    theta_B = -tA[:, None] * u_A
    theta_B[:, 2] += w * g.L_m
    H = np.einsum("ij,ij->i", g.x_cable_base, theta_B)
    if np.any(H <= 0):
        raise KinematicsError(
            f"cable(s) {_ids(H <= 0)} slack: measured tangent and tension give ϑ_Bx ≤ 0"
        )
    u = g.u_base
    L = g.L_m
    Bx, Bz = g.Bx, g.Bz
    horiz2 = u[:, 0] ** 2 + u[:, 1] ** 2
    if np.any(horiz2 < MIN_HORIZONTAL_FRACTION**2):
        raise KinematicsError(f"cable(s) {_ids(horiz2 < MIN_HORIZONTAL_FRACTION**2)} vertical")
    r_B = g.B_base - T[:3, 3]  # EB_i = R_e B_i^e, (k, 3)
    I3 = np.broadcast_to(np.eye(3), (k, 3, 3))
    S_rB = skew(r_B)
    D_Bf = np.concatenate([I3, -S_rB], axis=2)  # (k, 3, 6)
    D_L = np.einsum("ki,kij->kj", u, D_Bf)  # (k, 6)
    P_perp = I3 - u[:, :, None] * u[:, None, :]
    D_u = P_perp @ D_Bf / L[:, None, None]  # (k, 3, 6)
    D_0 = np.stack([-u[:, 1], u[:, 0], np.zeros(k)], axis=1) / horiz2[:, None]  # (k, 3)
    z = np.array([0.0, 0.0, 1.0])
    gamma_dot = np.einsum("ki,kij->kj", D_0, D_u)  # (k, 6)
    D_gamma = z[None, :, None] * gamma_dot[:, None, :]  # (k, 3, 6)
    R_cable_base = np.transpose(g.R_base_cable, (0, 2, 1))
    D_B = R_cable_base @ (skew(g.d_base) @ D_gamma + D_Bf)  # (k, 3, 6)

    terms = length_terms(Bx, Bz, L, H, w)
    J_l_tau = (
        terms.N1[:, None] * D_B[:, 0, :]
        + terms.N2[:, None] * D_B[:, 2, :]
        + terms.N3[:, None] * D_L
    )

    cos_b0 = Bx / L
    sin_b0 = Bz / L
    row = np.stack([-Bz, np.zeros(k), Bx], axis=1)  # (k, 3)
    D_f = (H * sin_b0 / Bx**2)[:, None, None] * u[:, :, None] * row[:, None, :]  # (k, 3, 3)
    D_u1 = D_f @ D_B + (H / cos_b0)[:, None, None] * D_u
    D_u2 = u / cos_b0[:, None]  # (k, 3)
    D_urho = (w / 2) * z[None, :, None] * D_L[:, None, :]
    u_B = (H / cos_b0)[:, None] * u + (w * L / 2)[:, None] * z  # eq. (6), non-unit
    D_EB = np.concatenate([np.zeros((k, 3, 3)), -S_rB], axis=2)
    dUB = D_urho + D_u1
    D_tau = np.concatenate([dUB, -skew(u_B) @ D_EB + S_rB @ dUB], axis=1)  # (k, 6, 6)
    D_theta = np.concatenate([D_u2, np.cross(r_B, D_u2)], axis=1)  # (k, 6)

    W_tau = D_tau.sum(axis=0)
    if moving_weight:
        F_g = np.array([0.0, 0.0, -robot.platform.mass_kg * GRAVITY_M_PER_S2])
        c = T[:3, :3] @ robot.com_platform
        D_Fe = np.zeros((6, 6))
        D_Fe[3:, 3:] = skew(F_g) @ skew(c)
        W_tau = W_tau - D_Fe
    return KinematicBlocks(
        J_l_tau=J_l_tau,
        N4=terms.N4,
        W_tau=W_tau,
        W_theta=D_theta.T.copy(),
        theta_bx_N=H,
        D_L=D_L,
        D_u=D_u,
        D_gamma=D_gamma,
        D_B=D_B,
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
    return np.concatenate([g.u_base, np.cross(r_B, g.u_base)], axis=1)
