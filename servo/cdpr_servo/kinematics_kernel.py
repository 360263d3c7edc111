r"""Compiled kernel of :func:`cdpr_servo.kinematics.kinematic_blocks` (numba).

The closed-form products of ``kinematics`` (see its docstring and ``docs/model.md``), one cable
at a time in scalar arithmetic. numpy spends ~1 µs of call overhead per array operation and
the blocks need ~150 of them on (8, 3) arrays; compiled, the whole D_a takes a few µs, which
is what a 100 Hz+ controller and the closed-loop simulations need (``cdpr bench servo``).

Status codes per cable (``status`` output): 0 ok, 1 nearly vertical chord, 2 slack
(ϑ_Bx ≤ 0 from eq. 39). The Python wrapper turns them into :class:`KinematicsError`.
The kernel is compiled on first use and cached on disk (``cache=True``).
"""

from __future__ import annotations

import math

import numba
import numpy as np

SMALL_R = 1e-2  # keep equal to cable_parabolic.SMALL_R (checked in the tests)


@numba.njit(cache=True)
def _cross(a0: float, a1: float, a2: float, b0: float, b1: float, b2: float
           ) -> tuple[float, float, float]:  # fmt: skip
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@numba.njit(cache=True)
def _length_terms(Bx: float, Bz: float, L: float, H: float, w: float
                  ) -> tuple[float, float, float, float, float]:  # fmt: skip
    """l (eq. 7) and N1..N4 (eq. 8) of one cable; series in r below SMALL_R."""
    t = Bz / Bx
    r = w * L / H
    if r >= SMALL_R:
        k1, k2 = t + r / 2, t - r / 2
        c1, c2 = math.sqrt(1 + k1 * k1), math.sqrt(1 + k2 * k2)
        length = Bx * (c1 * k1 - c2 * k2 + math.asinh(k1) - math.asinh(k2)) / (2 * r)
        dc = (c1 - c2) / r
        g = -2 * length + (c1 + c2) * Bx
    else:
        q = 1 + t * t
        c0 = math.sqrt(q)
        c_1 = t / c0
        c_2 = q**-1.5
        c_3 = -3 * t * q**-2.5
        c_4 = (12 * t * t - 3) * q**-3.5
        length = Bx * (c0 + c_2 * r**2 / 24 + c_4 * r**4 / 1920)
        dc = c_1 + c_3 * r**2 / 24
        g = Bx * (c_2 * r**2 / 6 + c_4 * r**4 / 240)
    N1 = length / Bx - dc * Bz / Bx
    return length, N1, dc, g / (2 * L), -g / (2 * H)


@numba.njit(cache=True)
def blocks_kernel(
    A_base: np.ndarray,
    B_platform: np.ndarray,
    T: np.ndarray,
    u_A: np.ndarray,
    t_A: np.ndarray,
    w: float,
    weight_N: float,
    com_platform: np.ndarray,
    moving_weight: bool,
    min_horizontal: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
           np.ndarray, np.ndarray]:  # fmt: skip
    """J_lτ (k, 6), N4 (k,), W_τ (6, 6), W_ϑ (6, k), H (k,), r_B (k, 3), d (k, 3), status (k,).

    Inputs in SI, base frame: drawing points (k, 3), attachment points in the platform frame
    (k, 3), the pose (4, 4), measured unit tangents at A (k, 3) and tensions at A (k,).
    """
    k = A_base.shape[0]
    J = np.zeros((k, 6))
    N4 = np.zeros(k)
    W_tau = np.zeros((6, 6))
    W_theta = np.zeros((6, k))
    H_out = np.zeros(k)
    r_B_out = np.zeros((k, 3))
    d_out = np.zeros((k, 3))
    status = np.zeros(k, dtype=np.int64)
    # per-cable work buffers, allocated once
    r = np.zeros(3)
    u = np.zeros(3)
    S = np.zeros((3, 3))
    Sub = np.zeros((3, 3))
    M = np.zeros((3, 6))
    c1 = np.zeros(6)
    c2 = np.zeros(6)
    for i in range(k):
        for a in range(3):  # r_B = R B_e
            r[a] = T[a, 0] * B_platform[i, 0] + T[a, 1] * B_platform[i, 1] + \
                T[a, 2] * B_platform[i, 2]  # fmt: skip
        d0 = r[0] + T[0, 3] - A_base[i, 0]
        d1 = r[1] + T[1, 3] - A_base[i, 1]
        d2 = r[2] + T[2, 3] - A_base[i, 2]
        for a in range(3):
            r_B_out[i, a] = r[a]
        d_out[i, 0], d_out[i, 1], d_out[i, 2] = d0, d1, d2
        Bx = math.hypot(d0, d1)
        Bz = d2
        L = math.sqrt(Bx * Bx + Bz * Bz)
        if Bx < min_horizontal * L:
            status[i] = 1
            continue
        x0, x1 = d0 / Bx, d1 / Bx
        u[0], u[1], u[2] = d0 / L, d1 / L, d2 / L
        H = -t_A[i] * (x0 * u_A[i, 0] + x1 * u_A[i, 1])  # eq. (39)
        H_out[i] = H
        if H <= 0:
            status[i] = 2
            continue
        _, N1, N2, N3, n4 = _length_terms(Bx, Bz, L, H, w)
        N4[i] = n4
        # J_lτ = (a, r × a), a = N1 x_A + N2 z + N3 u
        a0, a1, a2 = N1 * x0 + N3 * u[0], N1 * x1 + N3 * u[1], N2 + N3 * u[2]
        ra = _cross(r[0], r[1], r[2], a0, a1, a2)
        J[i, 0], J[i, 1], J[i, 2] = a0, a1, a2
        J[i, 3], J[i, 4], J[i, 5] = ra[0], ra[1], ra[2]
        # W_ϑ column: (e, r × e), e = u / cos β0 = d / B_x
        e0, e1, e2 = d0 / Bx, d1 / Bx, d2 / Bx
        re = _cross(r[0], r[1], r[2], e0, e1, e2)
        W_theta[0, i], W_theta[1, i], W_theta[2, i] = e0, e1, e2
        W_theta[3, i], W_theta[4, i], W_theta[5, i] = re[0], re[1], re[2]
        # M = u c1ᵀ + z c2ᵀ + κ P (I, -[r]×), P = I - u uᵀ, and P [r]× = [r]× + u (r × u)ᵀ
        kap = H / Bx
        s1 = H * Bz / (L * Bx * Bx)
        b0, b1, b2 = -Bz * x0, -Bz * x1, Bx
        rb = _cross(r[0], r[1], r[2], b0, b1, b2)
        ru = _cross(r[0], r[1], r[2], u[0], u[1], u[2])
        c1[0], c1[1], c1[2], c1[3], c1[4], c1[5] = (
            s1 * b0, s1 * b1, s1 * b2, s1 * rb[0], s1 * rb[1], s1 * rb[2])  # fmt: skip
        hw = w / 2
        c2[0], c2[1], c2[2], c2[3], c2[4], c2[5] = (
            hw * u[0], hw * u[1], hw * u[2], hw * ru[0], hw * ru[1], hw * ru[2])  # fmt: skip
        S[0, 0], S[0, 1], S[0, 2] = 0.0, -r[2], r[1]
        S[1, 0], S[1, 1], S[1, 2] = r[2], 0.0, -r[0]
        S[2, 0], S[2, 1], S[2, 2] = -r[1], r[0], 0.0
        for a in range(3):
            for b in range(3):
                P_ab = (1.0 if a == b else 0.0) - u[a] * u[b]
                M[a, b] = kap * P_ab + u[a] * c1[b]
                M[a, 3 + b] = -kap * (S[a, b] + u[a] * ru[b]) + u[a] * c1[3 + b]
        for b in range(6):
            M[2, b] += c2[b]
        # bottom block: [r]× M + (0, [u_B]× [r]×), u_B = κ d + (w L / 2) z
        ub0, ub1, ub2 = kap * d0, kap * d1, kap * d2 + w * L / 2
        Sub[0, 0], Sub[0, 1], Sub[0, 2] = 0.0, -ub2, ub1
        Sub[1, 0], Sub[1, 1], Sub[1, 2] = ub2, 0.0, -ub0
        Sub[2, 0], Sub[2, 1], Sub[2, 2] = -ub1, ub0, 0.0
        for a in range(3):
            for b in range(6):
                W_tau[a, b] += M[a, b]
                acc = S[a, 0] * M[0, b] + S[a, 1] * M[1, b] + S[a, 2] * M[2, b]
                if b >= 3:
                    bb = b - 3
                    acc += Sub[a, 0] * S[0, bb] + Sub[a, 1] * S[1, bb] + Sub[a, 2] * S[2, bb]
                W_tau[3 + a, b] += acc
    if moving_weight:
        # D_Fe = [F_g]× [c]× with F_g = (0, 0, -m g), c = R com: rows (0, mg, 0), (-mg, 0, 0), 0
        c0 = T[0, 0] * com_platform[0] + T[0, 1] * com_platform[1] + T[0, 2] * com_platform[2]
        c1_ = T[1, 0] * com_platform[0] + T[1, 1] * com_platform[1] + T[1, 2] * com_platform[2]
        c2_ = T[2, 0] * com_platform[0] + T[2, 1] * com_platform[1] + T[2, 2] * com_platform[2]
        # row 0 of [F_g]× [c]× = mg * (row 1 of [c]×) = mg (c2, 0, -c0)
        W_tau[3, 3] -= weight_N * c2_
        W_tau[3, 5] -= -weight_N * c0
        # row 1 = -mg * (row 0 of [c]×) = -mg (0, -c2, c1)
        W_tau[4, 4] -= weight_N * c2_
        W_tau[4, 5] -= -weight_N * c1_
    return J, N4, W_tau, W_theta, H_out, r_B_out, d_out, status


@numba.njit(cache=True)
def min_norm_ds(W_theta: np.ndarray, W_tau: np.ndarray) -> tuple[np.ndarray, float]:
    """``D_s = −W_ϑᵀ (W_ϑ W_ϑᵀ)⁻¹ W_τ`` and the residual max |W_τ + W_ϑ D_s| (rank check)."""
    G = W_theta @ W_theta.T
    D_s = -(W_theta.T @ np.linalg.solve(G, W_tau))
    res = np.abs(W_tau + W_theta @ D_s).max()
    return D_s, res
