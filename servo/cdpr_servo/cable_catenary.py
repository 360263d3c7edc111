r"""Elastic catenary (Irvine, *Cable Structures*, 1981): the reference model of a heavy cable.

Coordinates of one cable in its vertical plane, origin at the lower end B, the far end A at
horizontal span ``x > 0`` and height ``z``; unstretched length ``L0``, weight per unstretched
length ``w = ρ0 g``, axial stiffness ``EA``. ``H > 0`` and ``V`` are the horizontal and vertical
components of the force applied on the cable at A (pulling toward A and up). Then

.. math::

    x = \frac{H L_0}{EA} + \frac{H}{w}\left[\operatorname{asinh}\frac{V}{H}
        - \operatorname{asinh}\frac{V - w L_0}{H}\right]

    z = \frac{V L_0}{EA} - \frac{w L_0^2}{2 EA} + \frac{H}{w}\left[\sqrt{1 + (V/H)^2}
        - \sqrt{1 + ((V - w L_0)/H)^2}\right]

Relation to the parabolic model of :mod:`cdpr_servo.cable_parabolic` (frame at A, x toward B):
``x = B_x``, ``z = −B_z``, the same H, ``V = ϑ_Az = −H tan α``, and for ``EA → ∞`` and small sag
``L0 → l`` of eq. (7). The Newton solve is seeded from that parabolic solution and keeps
``H > 0`` (a spurious root with H < 0 exists).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq, root

from cdpr_core.types import FloatArray


class CatenaryError(ValueError):
    """The catenary equations have no physical solution for these inputs."""


@dataclass(frozen=True)
class CatenarySolution:
    """Forces at A of one elastic catenary: H > 0 and V (N), and the fit residual (m)."""

    H_N: float
    V_N: float
    residual_m: float


def catenary_span(
    H: float | FloatArray, V: float | FloatArray, L0: float | FloatArray, w: float, EA: float
) -> tuple[FloatArray, FloatArray]:
    """Span (x, z) of A relative to B and its Jacobian with respect to (H, V).

    ``H``, ``V``, ``L0`` are floats, or (k,) arrays for k cables at once.

    Returns
    -------
    xz : (2,) m; (2, k) for arrays.
    J : (2, 2) ∂(x, z)/∂(H, V), m/N; (2, 2, k) for arrays.
    """
    a, b = V / H, (V - w * L0) / H
    sa, sb = np.sqrt(1 + a * a), np.sqrt(1 + b * b)
    x = H * L0 / EA + (H / w) * (np.arcsinh(a) - np.arcsinh(b))
    z = V * L0 / EA - w * L0**2 / (2 * EA) + (H / w) * (sa - sb)
    # derivatives: d asinh(a)/dH = -a/(H sa), d sqrt(1+a²)/dH = -a²/(H sa)
    dx_dH = L0 / EA + (np.arcsinh(a) - np.arcsinh(b)) / w + (1 / w) * (-a / sa + b / sb)
    dx_dV = (1 / w) * (1 / sa - 1 / sb)
    dz_dH = (sa - sb) / w + (1 / w) * (-a * a / sa + b * b / sb)
    dz_dV = L0 / EA + (1 / w) * (a / sa - b / sb)
    return np.array([x, z]), np.array([[dx_dH, dx_dV], [dz_dH, dz_dV]])


def catenary_span_dL0(H: float, V: float, L0: float, w: float, EA: float) -> FloatArray:
    """∂(x, z)/∂L0 at constant (H, V), (2,) (the cable paid out at the B end)."""
    b = (V - w * L0) / H
    sb = np.sqrt(1 + b * b)
    return np.array([H / EA + 1 / sb, V / EA - w * L0 / EA + b / sb])


def parabolic_seed(x: float, z: float, L0: float, w: float, EA: float) -> tuple[float, float]:
    """Initial (H, V) from the shallow elastic parabola whose length matches ``L0``.

    The geometric length of a shallow parabola of chord L and span x is
    ``L + x r² cos³β0 / 24`` with ``r = w L / H``; the stretched length of the cable is about
    ``L0 (1 + H / (EA cos β0))``. Their difference increases monotonically with H, so its root
    is unique (found by ``brentq``). Then ``V = H z / x + w L0 / 2``.
    """
    L = float(np.hypot(x, z))
    c = x / L

    def mismatch(H: float) -> float:
        return L0 * (1 + H / (EA * c)) - (L + x * (w * L / H) ** 2 * c**3 / 24)

    lo, hi = np.log(1e-6 * w * L), np.log(1e3 * EA)  # solve in log H: the range is wide
    if mismatch(np.exp(lo)) > 0 or mismatch(np.exp(hi)) < 0:
        raise CatenaryError(
            f"no shallow-parabola seed for span ({x:.4f}, {z:.4f}) m, L0={L0:.4f} m"
        )
    H = float(np.exp(brentq(lambda u: mismatch(np.exp(u)), lo, hi, xtol=1e-14)))
    return H, H * z / x + w * L0 / 2


def solve_catenary(
    x: float,
    z: float,
    L0: float,
    w: float,
    EA: float,
    seed: tuple[float, float] | None = None,
    tol_m: float = 1e-10,
) -> CatenarySolution:
    """Forces (H, V) at A that give the span (x, z) to an unstretched length L0.

    ``seed`` (H, V) is tried first, then the parabolic seed. H is solved as ``log H``, so the
    iteration never reaches the spurious root with H < 0.

    Raises
    ------
    CatenaryError
        When no seed converges.
    """
    if x <= 0 or L0 <= 0 or w <= 0 or EA <= 0:
        raise CatenaryError(f"need x > 0, L0 > 0, w > 0, EA > 0; got {x=}, {L0=}, {w=}, {EA=}")
    def seeds() -> Iterator[tuple[float, float]]:
        if seed is not None:
            yield seed
        yield parabolic_seed(x, z, L0, w, EA)  # the fallback, always tried last

    target = np.array([x, z])
    res = float("inf")
    for H0, V0 in seeds():
        if not (np.isfinite(H0) and H0 > 0 and np.isfinite(V0)):
            continue
        scale = max(H0, 1.0)

        def fun(p: FloatArray, scale: float = scale) -> tuple[FloatArray, FloatArray]:
            H = scale * np.exp(p[0])  # keeps H > 0 throughout: no spurious H < 0 root
            xz, J = catenary_span(H, scale * p[1], L0, w, EA)
            return xz - target, J * np.array([H, scale])

        sol = root(fun, np.array([0.0, V0 / scale]), jac=True, method="hybr",
                   options={"xtol": 1e-14})
        H, V = float(scale * np.exp(sol.x[0])), float(scale * sol.x[1])
        res = float(np.linalg.norm(fun(sol.x)[0]))
        if np.isfinite(res) and res <= max(tol_m, 1e-9 * L0):
            return CatenarySolution(H_N=H, V_N=V, residual_m=res)
    raise CatenaryError(
        f"elastic catenary did not converge (span x={x:.4f} m, z={z:.4f} m, L0={L0:.4f} m): "
        f"residual {res:.3g} m"
    )


@dataclass(frozen=True)
class CatenarySolutions:
    """Forces at A of k elastic catenaries solved together (:func:`solve_catenaries`).

    Attributes
    ----------
    H_N, V_N : (k,) horizontal (> 0) and vertical force components at A, N.
    J_span : (k, 2, 2) ∂(x, z)/∂(H, V) at the solution, m/N (:func:`catenary_span`): the
        sensitivity of the forces to the spans is its inverse.
    residual_m : (k,) span residuals, m.
    """

    H_N: FloatArray
    V_N: FloatArray
    J_span: FloatArray
    residual_m: FloatArray


BATCH_NEWTON_ITER = 25
"""Newton iterations of :func:`solve_catenaries` before a cable falls back on
:func:`solve_catenary`."""


def solve_catenaries(
    x: FloatArray,
    z: FloatArray,
    L0: FloatArray,
    w: float,
    EA: float,
    seed_H: FloatArray,
    seed_V: FloatArray,
    tol_m: float = 1e-10,
) -> CatenarySolutions:
    """:func:`solve_catenary` for k cables at once, warm-started from (``seed_H``, ``seed_V``).

    Newton's method on ``(log H, V)`` with the analytic Jacobian, vectorised over the cables
    (the plant solves eight catenaries per wrench evaluation: one ``scipy.optimize.root`` per
    cable costs more in call overhead than the arithmetic). Each cable is iterated until its
    span residual is below 1e-3 of :func:`solve_catenary`'s tolerance ``max(tol_m, 1e-9 L0)``;
    a cable that does not get there in :data:`BATCH_NEWTON_ITER` iterations (a poor seed) is
    solved by :func:`solve_catenary`, seeded the same way, so the two give the same forces to
    that tolerance.

    Parameters
    ----------
    x, z : (k,) spans of A relative to B, m (``x > 0``).
    L0 : (k,) unstretched lengths, m.
    w, EA : weight per unstretched length (N/m) and axial stiffness (N).
    seed_H, seed_V : (k,) first guesses of the forces at A, N (``seed_H > 0``).
    tol_m : absolute span tolerance, m.

    Raises
    ------
    CatenaryError
        When a cable has no solution (:func:`solve_catenary`).
    """
    x, z, L0 = (np.asarray(a, dtype=float) for a in (x, z, L0))
    if np.any(x <= 0) or np.any(L0 <= 0) or w <= 0 or EA <= 0:
        bad = np.flatnonzero((x <= 0) | (L0 <= 0))
        i = int(bad[0]) if bad.size else 0
        raise CatenaryError(f"need x > 0, L0 > 0, w > 0, EA > 0; got cable {i + 1}: "
                            f"x={x[i]}, L0={L0[i]}, {w=}, {EA=}")
    tol = np.maximum(tol_m, 1e-9 * L0)
    H = np.array(seed_H, dtype=float)
    V = np.array(seed_V, dtype=float)
    bad_seed = ~(np.isfinite(H) & (H > 0) & np.isfinite(V))
    H[bad_seed], V[bad_seed] = 1.0, 0.0  # solved by the fallback below
    target = np.stack([x, z], axis=-1)
    active = ~bad_seed
    with np.errstate(all="ignore"):
        xz, J = catenary_span(H, V, L0, w, EA)
        r = xz.T - target
        for _ in range(BATCH_NEWTON_ITER):
            res = np.hypot(r[:, 0], r[:, 1])
            active &= ~(res <= 1e-3 * tol) & np.isfinite(res)
            if not np.any(active):
                break
            # Newton step in (u = log H, V): ∂(x, z)/∂u = H ∂(x, z)/∂H
            a, b = J[0, 0] * H, J[0, 1]
            c, d = J[1, 0] * H, J[1, 1]
            det = a * d - b * c
            du = -(d * r[:, 0] - b * r[:, 1]) / det
            dV = -(-c * r[:, 0] + a * r[:, 1]) / det
            du = np.clip(du, -1.0, 1.0)  # at most a factor e on H per step
            H = np.where(active, H * np.exp(du), H)
            V = np.where(active, V + dV, V)
            xz, J = catenary_span(H, V, L0, w, EA)
            r = xz.T - target
        res = np.hypot(r[:, 0], r[:, 1])
    J = np.moveaxis(np.asarray(J, dtype=float), -1, 0)  # (k, 2, 2)
    for j in np.flatnonzero(~(res <= tol)):  # not converged (or a bad seed): one by one
        seed = (float(seed_H[j]), float(seed_V[j]))
        sol = solve_catenary(float(x[j]), float(z[j]), float(L0[j]), w, EA,
                             seed=seed if not bad_seed[j] else None, tol_m=tol_m)
        H[j], V[j], res[j] = sol.H_N, sol.V_N, sol.residual_m
        J[j] = catenary_span(sol.H_N, sol.V_N, float(L0[j]), w, EA)[1]
    return CatenarySolutions(H_N=H, V_N=V, J_span=J, residual_m=res)


def unstretched_length(
    x: float, z: float, H: float, w: float, EA: float, V_seed: float | None = None
) -> tuple[float, float]:
    """Unstretched length L0 and V at A for a given span (x, z) and horizontal force H.

    The inverse kinematics of a catenary cable when its horizontal tension is prescribed
    (e.g. by a tension distribution). Returns ``(L0, V)``.
    """
    L = float(np.hypot(x, z))
    V0 = V_seed if V_seed is not None else H * z / x + w * L / 2
    target = np.array([x, z])

    def fun(p: FloatArray) -> tuple[FloatArray, FloatArray]:
        L0, V = p
        xz, J = catenary_span(H, V, L0, w, EA)
        dxz = catenary_span_dL0(H, V, L0, w, EA)
        return xz - target, np.array([[dxz[0], J[0, 1]], [dxz[1], J[1, 1]]])

    sol = root(fun, np.array([L, V0]), jac=True, method="hybr", options={"xtol": 1e-14})
    res = float(np.linalg.norm(fun(sol.x)[0]))
    if res > 1e-9 * L:
        raise CatenaryError(f"no unstretched length gives span ({x:.4f}, {z:.4f}) m at H={H:.1f} N")
    return float(sol.x[0]), float(sol.x[1])


def catenary_profile(
    H: float | FloatArray, V: float | FloatArray, L0: float | FloatArray, w: float, EA: float,
    s: FloatArray,
) -> FloatArray:
    """Points of the catenary at unstretched arc coordinates ``s`` (n,) measured from B.

    Returns (n, 2): horizontal and vertical coordinates from B, m (A is at ``s = L0``).
    ``H``, ``V``, ``L0`` (k, 1) with ``s`` (k, n) give k cables at once, (k, n, 2).
    """
    s = np.asarray(s, dtype=float)
    Vs = V - w * (L0 - s)  # vertical force component at s
    Vb = V - w * L0
    x = H * s / EA + (H / w) * (np.arcsinh(Vs / H) - np.arcsinh(Vb / H))
    z = (Vb * s + w * s**2 / 2) / EA + (H / w) * (np.sqrt(1 + (Vs / H) ** 2)
                                                 - np.sqrt(1 + (Vb / H) ** 2))
    return np.stack([x, z], axis=-1)
