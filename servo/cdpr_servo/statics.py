r"""Platform statics with parabolic cables (paper eqs. 18–20) and tension distribution.

The wrench at the reference point E (platform-frame origin), base frame, of cable i is
``(f_i, EB_i × f_i)`` with ``f_i = -ϑ_Bi`` (eq. 18–19), and the platform weight acts at the
centre of mass. Because ``ϑ_Bi = H_i d_i / B_xi + (w L_i / 2) z`` is affine in the horizontal
tensions ``H = ϑ_Bx``, equilibrium (eq. 20) is the linear system

.. math::  W(T) H = b(T),\qquad W_{:,i} = -\begin{pmatrix} d_i / B_{xi} \\
           EB_i \times d_i / B_{xi}\end{pmatrix}

with ``b`` collecting the weight of the platform and the vertical half-weights of the cables.
The tension limits at both cable ends map to bounds on each ``H_i`` (the end tensions grow
monotonically with H for a cable that descends from A to B), so the feasible set is a polytope
of dimension k − 6.

Distributions offered (``method``):

- ``"min_norm"`` (default): minimum ‖H‖₂ subject to equilibrium and every end tension within
  ``[floor_N, max]``; ``floor_N`` defaults to twice the lower limit, so no cable starts at its
  limit. It keeps the cables as light as possible (largest sag).
- ``"centroid"``: the centroid of the feasible polytope (k − 6 = 2) — tensions far from both
  limits, the most robust starting point for a plant whose internal-force mode is stiff.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from scipy.optimize import linprog, minimize
from scipy.spatial import ConvexHull, HalfspaceIntersection
from scipy.spatial.transform import Rotation

from cdpr_core.types import FloatArray
from cdpr_servo.cable_parabolic import CableState, cable_state, chord_geometry
from cdpr_servo.kinematics import cross_rows
from cdpr_servo.robot import GRAVITY_M_PER_S2, RobotModel


class InfeasiblePoseError(ValueError):
    """No tension distribution within the limits holds the platform at this pose."""


def describe_pose(T_base_platform: FloatArray) -> str:
    """Human-readable pose: position in m and rotation vector in degrees."""
    T = np.asarray(T_base_platform, dtype=float)
    rv = np.degrees(Rotation.from_matrix(T[:3, :3]).as_rotvec())
    p = T[:3, 3]
    return (
        f"position ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m, "
        f"rotvec ({rv[0]:.2f}, {rv[1]:.2f}, {rv[2]:.2f}) deg"
    )


def gravity_wrench(robot: RobotModel, T_base_platform: FloatArray) -> FloatArray:
    """Weight of the platform as a wrench at E in the base frame, (6,) = (force N, moment N m)."""
    T = np.asarray(T_base_platform, dtype=float)
    F = np.array([0.0, 0.0, -robot.platform.mass_kg * GRAVITY_M_PER_S2])
    c = T[:3, :3] @ robot.com_platform
    return np.concatenate([F, np.cross(c, F)])


def platform_wrench_residual(
    robot: RobotModel, T_base_platform: FloatArray, theta_bx_N: FloatArray
) -> FloatArray:
    """Sum of the cable wrenches and the weight at E, base frame, (6,) in (N, N m); eq. (20).

    Zero when the platform is in static equilibrium.
    """
    return wrench_residual_of_state(
        robot, T_base_platform, cable_state(robot, T_base_platform, theta_bx_N)
    )


def wrench_residual_of_state(
    robot: RobotModel, T_base_platform: FloatArray, state: CableState
) -> FloatArray:
    """:func:`platform_wrench_residual` for an already evaluated cable state, (6,)."""
    T = np.asarray(T_base_platform, dtype=float)
    f = -state.theta_B_base
    EB = state.B_base - T[:3, 3]
    cable = np.concatenate([f.sum(axis=0), cross_rows(EB, f).sum(axis=0)])
    return np.asarray(cable + gravity_wrench(robot, T))


def equilibrium_system(
    robot: RobotModel, T_base_platform: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """The affine equilibrium ``W H = b`` at a pose: W (6, k), b (6,)."""
    T = np.asarray(T_base_platform, dtype=float)
    g = chord_geometry(robot, T)
    w = robot.w_N_per_m
    EB = g.B_base - T[:3, 3]
    dir_ = g.d_base / g.Bx[:, None]
    W = -np.concatenate([dir_.T, np.cross(EB, dir_).T], axis=0)
    z = np.array([0.0, 0.0, 1.0])
    half = (w * g.L_m / 2)[:, None] * z  # ϑ_B's weight part; the platform gets its negative
    cable_const = -np.concatenate([half.sum(axis=0), np.cross(EB, half).sum(axis=0)])
    b = -(cable_const + gravity_wrench(robot, T))
    return W, b


def horizontal_tension_bounds(
    robot: RobotModel, T_base_platform: FloatArray, floor_N: float, ceiling_N: float
) -> tuple[FloatArray, FloatArray]:
    """Bounds on H_i such that both end tensions lie in ``[floor_N, ceiling_N]``.

    With ``t = tan β0`` and ``h = w L / 2``, the end tensions are
    ``|ϑ_A|² = H² + (H t − h)²`` and ``|ϑ_B|² = H² + (H t + h)²``; each bound is the positive
    root of the quadratic ``(1 + t²) H² ± 2 t h H + h² − T² = 0``.
    """
    g = chord_geometry(robot, T_base_platform)
    t = g.Bz / g.Bx
    h = robot.w_N_per_m * g.L_m / 2
    a = 1 + t**2

    def root(T_lim: float, sign: float) -> FloatArray:
        bq = sign * 2 * t * h
        disc = bq**2 - 4 * a * (h**2 - T_lim**2)
        return np.asarray((-bq + np.sqrt(np.maximum(disc, 0.0))) / (2 * a))

    lo = np.maximum(root(floor_N, -1.0), root(floor_N, +1.0))
    hi = np.minimum(root(ceiling_N, -1.0), root(ceiling_N, +1.0))
    return lo, hi


def _polytope_parametrisation(
    W: FloatArray, b: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """H = H_p + N z: particular (least-norm) solution and an orthonormal null-space basis."""
    H_p = np.asarray(np.linalg.lstsq(W, b, rcond=None)[0], dtype=float)
    _, sv, Vt = np.linalg.svd(W)
    rank = int(np.sum(sv > sv[0] * 1e-10))
    return H_p, np.asarray(Vt[rank:].T, dtype=float)


def tension_distribution(
    robot: RobotModel,
    T_base_platform: FloatArray,
    method: Literal["min_norm", "centroid"] = "min_norm",
    floor_N: float | None = None,
) -> FloatArray:
    """Horizontal tensions ϑ_Bx (k,) that hold the platform at a pose within the limits.

    Parameters
    ----------
    robot : the robot.
    T_base_platform : (4, 4) pose.
    method : ``"min_norm"`` or ``"centroid"`` (module docstring).
    floor_N : lowest end tension allowed for ``min_norm``; default twice the lower limit
        (capped below the upper limit).

    Raises
    ------
    InfeasiblePoseError
        No distribution exists (the message names the pose and the binding limits).
    """
    T = np.asarray(T_base_platform, dtype=float)
    t_min, t_max = (float(v) for v in robot.tension_limits_N)
    W, b = equilibrium_system(robot, T)
    floor: float = t_min
    if method != "centroid":
        floor = float(floor_N) if floor_N is not None else 2.0 * t_min
    floor = float(np.minimum(floor, 0.5 * (t_min + t_max)))
    lo, hi = horizontal_tension_bounds(robot, T, floor, t_max)
    H_p, N = _polytope_parametrisation(W, b)
    if np.linalg.norm(W @ H_p - b) > 1e-6 * max(1.0, float(np.linalg.norm(b))):
        raise InfeasiblePoseError(
            f"no cable tensions balance the platform at {describe_pose(T)} "
            "(the cable wrenches do not span the required wrench)"
        )
    # feasibility and Chebyshev centre in z: lo <= H_p + N z <= hi
    A_ub = np.vstack([N, -N])
    b_ub = np.concatenate([hi - H_p, H_p - lo])
    norms = np.linalg.norm(A_ub, axis=1)
    nz = N.shape[1]
    res = linprog(
        c=np.concatenate([np.zeros(nz), [-1.0]]),
        A_ub=np.hstack([A_ub, norms[:, None]]),
        b_ub=b_ub,
        bounds=[(None, None)] * nz + [(0, None)],
        method="highs",
    )
    if res.status != 0 or res.x[-1] <= 1e-9:
        raise InfeasiblePoseError(
            f"pose outside the wrench-feasible workspace: no tensions within "
            f"[{floor:.0f}, {t_max:.0f}] N hold the platform at {describe_pose(T)}"
        )
    z_c = np.asarray(res.x[:nz])
    if method == "centroid":
        if nz == 2:
            hs = HalfspaceIntersection(np.hstack([A_ub, -b_ub[:, None]]), z_c)
            hull = ConvexHull(hs.intersections)
            pts = hs.intersections[hull.vertices]
            # polygon centroid (vertices of a 2D hull are in counter-clockwise order)
            x, y = pts[:, 0], pts[:, 1]
            x1, y1 = np.roll(x, -1), np.roll(y, -1)
            cross = x * y1 - x1 * y
            area = cross.sum() / 2
            z_c = np.array([((x + x1) * cross).sum(), ((y + y1) * cross).sum()]) / (6 * area)
        return np.asarray(H_p + N @ z_c)
    if method != "min_norm":
        raise ValueError(f"unknown tension distribution method '{method}'")
    cons = {"type": "ineq", "fun": lambda z: b_ub - A_ub @ z, "jac": lambda z: -A_ub}
    opt = minimize(
        lambda z: float(np.sum((H_p + N @ z) ** 2)),
        z_c,
        jac=lambda z: 2 * N.T @ (H_p + N @ z),
        constraints=[cons],
        method="SLSQP",
        options={"ftol": 1e-12, "maxiter": 200},
    )
    z = opt.x if np.all(A_ub @ opt.x <= b_ub + 1e-6) else z_c
    return np.asarray(H_p + N @ z)
