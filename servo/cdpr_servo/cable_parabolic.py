r"""Parabolic model of an inextensible hefty cable (paper §II, eqs. 1–7).

Cable i runs from its drawing point A_i (base frame) to its attachment point B_i on the
platform. It lies in the vertical plane Π_i through A_i and B_i, with the cable frame
``F_Ai``: origin A_i, ``x_Ai`` horizontal toward B_i, ``z_Ai`` up (= base z), ``y_Ai = z × x``.
With ``H = ϑ_Bx`` the horizontal component of the cable force (the same at both ends),
``L`` the chord |A_iB_i| and ``w = ρ0 g``, the sag parameter is ``r = w L / H`` and

.. math::

    z(x) = -\frac{r}{2 B_x} x (B_x - x) + x \tan\beta_0, \qquad
    \tan\beta = \tan\beta_0 + r/2, \quad \tan\alpha = \tan\beta_0 - r/2

    \vartheta_B = \frac{H}{\cos\beta_0} \underline u + \frac{w L}{2} z_A, \qquad
    \vartheta_A = -\frac{H}{\cos\beta_0} \underline u + \frac{w L}{2} z_A

    l = \frac{B_x}{2 r} \left(c_1 k_1 - c_2 k_2 + \ln\frac{c_1 + k_1}{c_2 + k_2}\right),
    \quad k_{1,2} = \tan\beta_0 \pm r/2, \; c_{1,2} = \sqrt{1 + k_{1,2}^2}

``ϑ_B`` is the force applied *by the platform on the cable* at B (the cable pulls the platform
with ``-ϑ_B``, eq. 18); ``ϑ_A`` is the force applied on the cable at A. Vision measures the unit
direction ``u_A = ϑ_A / |ϑ_A|``: at A it points away from B (toward the pulley) and tilts up
by the slope angle α of the profile at A.

For small ``r`` (light or very taut cables) eq. (7) and the derivatives of eq. (8) lose
precision to cancellation; they are evaluated with their Taylor series in ``r`` below
``SMALL_R`` (truncation error O(r⁴) relative), so the massless limit ``ρ0 → 0`` is exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cdpr_core.types import FloatArray
from cdpr_servo.robot import RobotModel

SMALL_R = 1e-2
"""Below this sag parameter r the series forms of eqs. (7)–(8) are used."""

MIN_HORIZONTAL_FRACTION = 1e-3
"""A cable whose horizontal span is below this fraction of its chord is 'vertical'."""


class CableModelError(ValueError):
    """The cable model cannot be evaluated (vertical or slack cable, bad shape)."""


@dataclass(frozen=True)
class CableState:
    """State of all k cables at one pose (arrays over cables; SI; base frame unless stated).

    Attributes
    ----------
    A_base, B_base : (k, 3) drawing and attachment points, m.
    L_m : (k,) chord length |A_i B_i|, m (the massless cable length).
    u_base : (k, 3) unit chord direction from A_i to B_i.
    gamma_rad : (k,) azimuth of the cable plane, eq. (1).
    R_base_cable : (k, 3, 3) rotation of F_Ai in base (columns x_Ai, y_Ai, z_Ai).
    B_cable : (k, 3) B_i in F_Ai: (B_x > 0, 0, B_z), m.
    beta0_rad, alpha_rad, beta_rad : (k,) chord, A-end and B-end slope angles, rad.
    theta_bx_N : (k,) horizontal cable force H = ϑ_Bx, N.
    r : (k,) sag parameter w L / H.
    length_m : (k,) sagging cable length l, eq. (7), m.
    theta_A_base, theta_B_base : (k, 3) cable end forces, eq. (5), N.
    tension_A_N, tension_B_N : (k,) their norms, N.
    u_A_base : (k, 3) unit direction of ϑ_A (what vision measures).
    """

    A_base: FloatArray
    B_base: FloatArray
    L_m: FloatArray
    u_base: FloatArray
    gamma_rad: FloatArray
    R_base_cable: FloatArray
    B_cable: FloatArray
    beta0_rad: FloatArray
    alpha_rad: FloatArray
    beta_rad: FloatArray
    theta_bx_N: FloatArray
    r: FloatArray
    length_m: FloatArray
    theta_A_base: FloatArray
    theta_B_base: FloatArray
    tension_A_N: FloatArray
    tension_B_N: FloatArray
    u_A_base: FloatArray

    @property
    def dbeta_rad(self) -> FloatArray:
        """β_i − β0_i (Table II), rad."""
        return self.beta_rad - self.beta0_rad


def attachment_points_base(robot: RobotModel, T_base_platform: FloatArray) -> FloatArray:
    """B_i in the base frame, (k, 3), m: ``R B_platform + t`` (eq. 38)."""
    T = np.asarray(T_base_platform, dtype=float)
    if T.shape != (4, 4):
        raise CableModelError(f"T_base_platform must be 4x4, got shape {T.shape}")
    return robot.B_platform @ T[:3, :3].T + T[:3, 3]


@dataclass(frozen=True)
class ChordGeometry:
    """Pose-only geometry of the chords (no tension needed), arrays over k cables."""

    A_base: FloatArray
    B_base: FloatArray
    d_base: FloatArray  # B - A, (k, 3)
    L_m: FloatArray
    u_base: FloatArray
    Bx: FloatArray
    Bz: FloatArray
    gamma_rad: FloatArray
    R_base_cable: FloatArray
    x_cable_base: FloatArray  # (k, 3) horizontal unit toward B


def chord_geometry(robot: RobotModel, T_base_platform: FloatArray) -> ChordGeometry:
    """Chord, cable-plane frame and B in that frame at a pose.

    Raises
    ------
    CableModelError
        When a cable is (nearly) vertical: its cable plane, hence γ_i (eq. 1), is undefined.
    """
    A = robot.A_base
    B = attachment_points_base(robot, T_base_platform)
    d = B - A
    L = np.linalg.norm(d, axis=1)
    Bx = np.hypot(d[:, 0], d[:, 1])
    vertical = Bx < MIN_HORIZONTAL_FRACTION * L
    if np.any(vertical):
        idx = [int(i) + 1 for i in np.flatnonzero(vertical)]
        raise CableModelError(
            f"cable(s) {idx} nearly vertical (horizontal span < {MIN_HORIZONTAL_FRACTION:g} of "
            "the chord): the cable plane and γ (eq. 1) are undefined"
        )
    gamma = np.arctan2(d[:, 1], d[:, 0])
    c, s = np.cos(gamma), np.sin(gamma)
    zeros, ones = np.zeros_like(c), np.ones_like(c)
    R = np.stack(
        [
            np.stack([c, -s, zeros], axis=-1),
            np.stack([s, c, zeros], axis=-1),
            np.stack([zeros, zeros, ones], axis=-1),
        ],
        axis=1,
    )  # rows of R; R[:, :, 0] = x_A
    x_A = np.stack([c, s, zeros], axis=-1)
    return ChordGeometry(
        A_base=A,
        B_base=B,
        d_base=d,
        L_m=L,
        u_base=d / L[:, None],
        Bx=Bx,
        Bz=d[:, 2],
        gamma_rad=gamma,
        R_base_cable=R,
        x_cable_base=x_A,
    )


@dataclass(frozen=True)
class LengthTerms:
    """Eq. (7) and the coefficients N_i1..N_i4 of eq. (8), arrays over cables."""

    length_m: FloatArray
    N1: FloatArray  # ∂l/∂B_x
    N2: FloatArray  # ∂l/∂B_z
    N3: FloatArray  # ∂l/∂L (L as an independent variable)
    N4: FloatArray  # ∂l/∂ϑ_Bx


def length_terms(
    Bx: FloatArray, Bz: FloatArray, L: FloatArray, H: FloatArray, w: float
) -> LengthTerms:
    """Sagging length l (eq. 7) and its partial derivatives N1..N4 (eq. 8, with the
    erratum of ``docs/model.md``).

    Parameters
    ----------
    Bx, Bz : (k,) B in the cable frame, m (Bx > 0).
    L : (k,) chord length, m (treated as an independent variable, as in the paper).
    H : (k,) horizontal tension ϑ_Bx, N (> 0).
    w : cable weight per length ρ0 g, N/m.
    """
    Bx, Bz, L, H = (np.asarray(a, dtype=float) for a in (Bx, Bz, L, H))
    t = Bz / Bx
    r = w * L / H
    k1, k2 = t + r / 2, t - r / 2
    c1, c2 = np.sqrt(1 + k1**2), np.sqrt(1 + k2**2)
    small = r < SMALL_R
    with np.errstate(divide="ignore", invalid="ignore"):
        # exact forms (eq. 7, 8)
        length = Bx * (c1 * k1 - c2 * k2 + np.arcsinh(k1) - np.arcsinh(k2)) / (2 * r)
        dc = (c1 - c2) / r  # (c1 - c2) / r
        g = -2 * length + (c1 + c2) * Bx  # -2 l + (c1 + c2) B_x
    if small.any():
        # series in r about tanβ0 (c(k) = sqrt(1 + k²) and its derivatives at t)
        q = 1 + t**2
        c0 = np.sqrt(q)
        c_1 = t / c0
        c_2 = q**-1.5
        c_3 = -3 * t * q**-2.5
        c_4 = (12 * t**2 - 3) * q**-3.5
        length = np.where(small, Bx * (c0 + c_2 * r**2 / 24 + c_4 * r**4 / 1920), length)
        dc = np.where(small, c_1 + c_3 * r**2 / 24, dc)
        g = np.where(small, Bx * (c_2 * r**2 / 6 + c_4 * r**4 / 240), g)
    N1 = length / Bx - dc * Bz / Bx
    N2 = dc
    N3 = g / (2 * L)
    N4 = -g / (2 * H)
    return LengthTerms(length_m=length, N1=N1, N2=N2, N3=N3, N4=N4)


def cable_state(
    robot: RobotModel, T_base_platform: FloatArray, theta_bx_N: FloatArray
) -> CableState:
    """Evaluate the parabolic model of every cable at a pose and horizontal tensions.

    Parameters
    ----------
    robot : the robot (geometry, ρ0).
    T_base_platform : (4, 4) platform pose in the base frame.
    theta_bx_N : (k,) horizontal tensions ϑ_Bx, N; must be > 0 (a cable pulls).

    Raises
    ------
    CableModelError
        Wrong shape, non-finite or non-positive tension (slack cable), or a vertical cable.
    """
    H = np.asarray(theta_bx_N, dtype=float)
    if H.shape != (robot.n_cables,):
        raise CableModelError(f"theta_bx_N must have shape ({robot.n_cables},), got {H.shape}")
    if not np.all(np.isfinite(H)) or np.any(H <= 0):
        bad = [int(i) + 1 for i in np.flatnonzero(~(np.isfinite(H) & (H > 0)))]
        raise CableModelError(f"cable(s) {bad} slack or invalid: ϑ_Bx must be finite and > 0")
    g = chord_geometry(robot, T_base_platform)
    w = robot.w_N_per_m
    terms = length_terms(g.Bx, g.Bz, g.L_m, H, w)
    r = w * g.L_m / H
    t = g.Bz / g.Bx
    z = np.array([0.0, 0.0, 1.0])
    # H / cos β0 · u = H · d / B_x
    axial = (H / g.Bx)[:, None] * g.d_base
    weight_half = (w * g.L_m / 2)[:, None] * z
    theta_B = axial + weight_half
    theta_A = -axial + weight_half
    tA = np.linalg.norm(theta_A, axis=1)
    tB = np.linalg.norm(theta_B, axis=1)
    return CableState(
        A_base=g.A_base,
        B_base=g.B_base,
        L_m=g.L_m,
        u_base=g.u_base,
        gamma_rad=g.gamma_rad,
        R_base_cable=g.R_base_cable,
        B_cable=np.stack([g.Bx, np.zeros_like(g.Bx), g.Bz], axis=-1),
        beta0_rad=np.arctan(t),
        alpha_rad=np.arctan(t - r / 2),
        beta_rad=np.arctan(t + r / 2),
        theta_bx_N=H,
        r=r,
        length_m=terms.length_m,
        theta_A_base=theta_A,
        theta_B_base=theta_B,
        tension_A_N=tA,
        tension_B_N=tB,
        u_A_base=theta_A / tA[:, None],
    )


def cable_profile_base(state: CableState, i: int, s: FloatArray) -> FloatArray:
    """Points of cable ``i`` (0-based) along its parabolic profile, base frame.

    Parameters
    ----------
    state : the cable state.
    i : cable index, 0-based.
    s : (n,) fraction of the horizontal span, 0 at A_i, 1 at B_i.

    Returns
    -------
    (n, 3) points, m, in the base frame (eq. 2 mapped through F_Ai).
    """
    s = np.asarray(s, dtype=float)
    Bx, Bz = state.B_cable[i, 0], state.B_cable[i, 2]
    x = s * Bx
    z = -(state.r[i] / (2 * Bx)) * x * (Bx - x) + x * (Bz / Bx)
    p_cable = np.stack([x, np.zeros_like(x), z], axis=-1)
    return np.asarray(state.A_base[i] + p_cable @ state.R_base_cable[i].T)


def theta_bx_from_sensors(
    robot: RobotModel,
    T_base_platform: FloatArray,
    u_A_base: FloatArray,
    tension_A_N: FloatArray,
) -> FloatArray:
    """Horizontal tensions ϑ_Bx from measured tangents and tensions at A (eq. 39).

    ``ϑ_B = -|ϑ_A| u_A + ρ0 g L z`` (force balance on the cable), then ``ϑ_Bx = x_Ai · ϑ_B``
    with ``x_Ai`` the horizontal unit toward B_i from the measured pose.

    Parameters
    ----------
    T_base_platform : (4, 4) measured pose.
    u_A_base : (k, 3) measured unit force directions at A (base frame).
    tension_A_N : (k,) measured tensions at A, N.

    Returns
    -------
    (k,) ϑ_Bx, N. May be ≤ 0 when the measurements are inconsistent; callers check.
    """
    g = chord_geometry(robot, T_base_platform)
    u_A = np.asarray(u_A_base, dtype=float)
    tA = np.asarray(tension_A_N, dtype=float)
    k = robot.n_cables
    if u_A.shape != (k, 3) or tA.shape != (k,):
        raise CableModelError(
            f"u_A_base must be ({k}, 3) and tension_A_N ({k},), got {u_A.shape}, {tA.shape}"
        )
    theta_B = -tA[:, None] * u_A
    theta_B[:, 2] += robot.w_N_per_m * g.L_m
    return np.asarray(np.einsum("ij,ij->i", g.x_cable_base, theta_B))


def tangents_from_tensions(
    robot: RobotModel,
    T_base_platform: FloatArray,
    tension_A_N: FloatArray,
    iterations: int = 4,
) -> FloatArray:
    """The parabolic model's tangents at A (k, 3) for a pose and the tensions measured at A.

    The fallback of a cable whose tangent was not measured: the horizontal tension of each
    cable is the one for which the model's tension at A equals the measured one, found by the
    fixed point ``H ← H · |ϑ_A| / |ϑ_A(H)|`` from the chord's ``H = |ϑ_A| cos β0`` (the model's
    tension at A grows with H, and each step is exact for an inextensible straight cable;
    a few steps reach 1e-9 for CoGiRo's cables).

    Raises
    ------
    CableModelError
        Non-finite or non-positive tensions, or a vertical cable.
    """
    tA = np.asarray(tension_A_N, dtype=float)
    if tA.shape != (robot.n_cables,) or not np.all(np.isfinite(tA)) or np.any(tA <= 0):
        raise CableModelError(f"tension_A_N must be {robot.n_cables} positive finite values")
    g = chord_geometry(robot, T_base_platform)
    H = tA * g.Bx / np.hypot(g.Bx, g.Bz)
    for _ in range(iterations):
        st = cable_state(robot, T_base_platform, H)
        H = H * tA / st.tension_A_N
    return cable_state(robot, T_base_platform, H).u_A_base
