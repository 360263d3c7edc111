r"""3D-pose visual servo (PBVS) of the paper, §IV-A (eqs. 35–37).

Frames: ``f`` fixed (= base here), ``m`` the mobile target frame on the platform, ``m*`` its
desired location, ``e`` the end-effector frame (origin E, the reference point of the twist
used by D_a).

Feature ``"paper"`` (eq. 35, as printed)
    ``s = (s_t, s_w)``, ``s_t = ^m t_{m*}`` (translation of ``^m T_{m*} = ^f T_m^{-1} ^f T_{m*}``),
    ``s_w = θu`` of ``^m R_{m*}``, with ``ṡ = L_s ^mτ_m``,

    .. math::

        L_s = \begin{pmatrix} -I_3 & [s_t]_\times \\ 0 & -L_w \end{pmatrix}, \quad
        L_w = I_3 - \frac{θ}{2}[u]_\times
              + \Bigl(1 - \frac{\mathrm{sinc}\,θ}{\mathrm{sinc}^2(θ/2)}\Bigr)[u]_\times^2 .

    ``s`` then decays exponentially, but the origin of ``m`` does not move on a straight line
    in the fixed frame while the platform rotates (the term ``s_t × θu`` of the twist turns
    the path by up to the initial rotation angle).

Feature ``"straight"`` (ViSP's ``vpFeatureTranslation::cdMc`` form)
    ``s_t = ^{m*} t_m = R*^T (t_m - t*)``, ``s_w = θu`` of ``^{m*} R_m``,
    ``L_s = [[^{m*}R_m, 0], [0, L_w(-s_w)]]``: the origin of ``m`` follows the straight line to
    its goal in the fixed frame.

The law is ``^mτ_m = -λ L̂_s^+ s`` (36), mapped to the twist of E in the fixed frame by
``^fτ_e = D_t ^mτ_m`` with ``D_t = [[R, R [^m Em]_×], [0, R]]`` (``R = ^f R_m``), and the winch
rates are ``q̇ = (1/r_c) D_a ^fτ_e`` (10), (37). Twists are ``(v (3), ω (3))``: linear velocity
of the frame origin, then angular velocity.

Options that users of ViSP's ``vpServo`` expect live in :class:`PBVSOptions`: an adaptive gain
(``vpAdaptiveGain``), saturation of the twist and of the winch rates (the whole vector is
scaled, so its direction is kept), a convergence threshold on ‖s‖ and an iteration limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.spatial.transform import Rotation

from cdpr_core.geometry import skew
from cdpr_core.types import FloatArray

Feature = Literal["paper", "straight"]


class ServoInputError(ValueError):
    """A pose or Jacobian given to the servo is not finite or has the wrong shape."""


def _sinc(x: float) -> float:
    return 1.0 - x * x / 6.0 if abs(x) < 1e-8 else math.sin(x) / x


def rotation_interaction(theta_u: FloatArray) -> FloatArray:
    r"""``L_w`` of eq. (35) for the rotation vector ``θu`` (3,), rad; returns (3, 3).

    ``L_w = I - (θ/2)[u]_× + (1 - sinc θ / sinc²(θ/2)) [u]_×²``. With ``s_w = θu`` of a rotation
    ``R(t)`` that moves as ``Ṙ = -[ω]_× R`` (``^m R_{m*}`` while ``m`` turns with body rate ω),
    ``ṡ_w = -L_w ω``.
    """
    theta_u = np.asarray(theta_u, dtype=float)
    theta = float(np.linalg.norm(theta_u))
    if theta < 1e-12:
        return np.eye(3)
    u = theta_u / theta
    U = skew(u)
    coef = 1.0 - _sinc(theta) / _sinc(theta / 2.0) ** 2
    return np.eye(3) - (theta / 2.0) * U + coef * (U @ U)


def _check_pose(T: FloatArray, what: str) -> FloatArray:
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ServoInputError(f"{what} must be a finite 4x4 pose, got shape {T.shape}")
    return T


def pose_feature(
    T_f_m: FloatArray, T_f_mstar: FloatArray, feature: Feature = "paper"
) -> FloatArray:
    """The feature vector ``s`` (6,) = (translation m, θu rad) of the current pose ``T_f_m``."""
    T_f_m = _check_pose(T_f_m, "current pose T_f_m")
    T_f_mstar = _check_pose(T_f_mstar, "desired pose T_f_mstar")
    R, t = T_f_m[:3, :3], T_f_m[:3, 3]
    Rs, ts = T_f_mstar[:3, :3], T_f_mstar[:3, 3]
    if feature == "paper":
        s_t = R.T @ (ts - t)
        s_w = Rotation.from_matrix(R.T @ Rs).as_rotvec()
    elif feature == "straight":
        s_t = Rs.T @ (t - ts)
        s_w = Rotation.from_matrix(Rs.T @ R).as_rotvec()
    else:
        raise ValueError(f"unknown PBVS feature '{feature}' (use 'paper' or 'straight')")
    return np.concatenate([s_t, s_w])


def interaction_matrix(
    s: FloatArray, T_f_m: FloatArray, T_f_mstar: FloatArray, feature: Feature = "paper"
) -> FloatArray:
    """``L_s`` (6, 6) with ``ṡ = L_s ^mτ_m`` (``^mτ_m`` = body twist of m, in m)."""
    s = np.asarray(s, dtype=float)
    L = np.zeros((6, 6))
    if feature == "paper":
        L[:3, :3] = -np.eye(3)
        L[:3, 3:] = skew(s[:3])
        L[3:, 3:] = -rotation_interaction(s[3:])
    elif feature == "straight":
        L[:3, :3] = np.asarray(T_f_mstar)[:3, :3].T @ np.asarray(T_f_m)[:3, :3]
        L[3:, 3:] = rotation_interaction(-s[3:])
    else:
        raise ValueError(f"unknown PBVS feature '{feature}' (use 'paper' or 'straight')")
    return L


def twist_transform(T_f_m: FloatArray, T_e_m: FloatArray) -> FloatArray:
    """``D_t`` (6, 6): maps ``^mτ_m`` (body twist of m) to ``^fτ_e`` (twist of E in f).

    ``D_t = [[R, R [^m Em]_×], [0, R]]`` with ``R = ^f R_m`` and ``^m Em`` the vector from E to the
    origin of m written in m (from ``T_e_m`` = the target pose in the platform frame).
    """
    R = np.asarray(T_f_m, dtype=float)[:3, :3]
    T_e_m = np.asarray(T_e_m, dtype=float)
    Em_m = T_e_m[:3, :3].T @ T_e_m[:3, 3]
    D = np.zeros((6, 6))
    D[:3, :3] = R
    D[:3, 3:] = R @ skew(Em_m)
    D[3:, 3:] = R
    return D


@dataclass(frozen=True)
class AdaptiveGain:
    """ViSP ``vpAdaptiveGain``: ``λ(x) = (λ0 - λ∞) exp(-λ'0 x / (λ0 - λ∞)) + λ∞``, x = ‖s‖.

    Attributes
    ----------
    gain_at_zero : λ0, gain when ‖s‖ → 0, 1/s.
    gain_at_infinity : λ∞, gain for large ‖s‖, 1/s.
    slope_at_zero : λ'0, slope dλ/dx at x = 0 (magnitude), 1/(s·unit of s).
    """

    gain_at_zero: float
    gain_at_infinity: float
    slope_at_zero: float

    def __call__(self, norm_s: float) -> float:
        """Gain (1/s) for an error norm ``norm_s``."""
        d = self.gain_at_zero - self.gain_at_infinity
        if abs(d) < 1e-15:
            return self.gain_at_zero
        return float(d * math.exp(-self.slope_at_zero * norm_s / d) + self.gain_at_infinity)


@dataclass(frozen=True)
class PBVSOptions:
    """Settings of the 3D-pose servo (SI).

    Attributes
    ----------
    gain : λ of eq. (36), 1/s (used when ``adaptive`` is None).
    adaptive : optional :class:`AdaptiveGain` replacing the constant gain.
    feature : ``"paper"`` (eq. 35) or ``"straight"`` (straight-line path of m), see module doc.
    max_linear_speed_m_per_s, max_angular_speed_rad_per_s : twist saturation (None = off); the
        whole twist is scaled by the largest ratio, keeping its direction.
    max_winch_rate_rad_per_s : saturation of ``max |q̇_i|`` (None = off), whole vector scaled.
    convergence_threshold : the servo reports convergence when ‖s‖ (m and rad mixed, as in
        ViSP) falls below it.
    max_iterations : iteration limit of a servo run.
    """

    gain: float = 0.22
    adaptive: AdaptiveGain | None = None
    feature: Feature = "paper"
    max_linear_speed_m_per_s: float | None = 0.5
    max_angular_speed_rad_per_s: float | None = 0.5
    max_winch_rate_rad_per_s: float | None = None
    convergence_threshold: float = 1e-4
    max_iterations: int = 100000

    def gain_for(self, norm_s: float) -> float:
        """λ used for an error norm ‖s‖."""
        return self.adaptive(norm_s) if self.adaptive is not None else self.gain


@dataclass
class ServoCommand:
    """One evaluation of the control law.

    Attributes
    ----------
    s : (6,) feature vector.
    gain : λ used, 1/s.
    twist_m : (6,) ``^mτ_m`` after saturation (body twist of m).
    twist_f : (6,) ``^fτ_e`` twist of E in the fixed frame, after saturation.
    qdot_rad_per_s : (k,) winch rates, or empty when no D_a was given.
    saturated_twist, saturated_winch : whether a saturation scaled the command.
    converged : ‖s‖ below the threshold.
    """

    s: FloatArray
    gain: float
    twist_m: FloatArray
    twist_f: FloatArray
    qdot_rad_per_s: FloatArray = field(default_factory=lambda: np.zeros(0))
    saturated_twist: bool = False
    saturated_winch: bool = False
    converged: bool = False


def _saturate_twist(tw: FloatArray, opts: PBVSOptions) -> tuple[FloatArray, float]:
    ratio = 1.0
    if opts.max_linear_speed_m_per_s is not None:
        ratio = max(ratio, float(np.linalg.norm(tw[:3])) / opts.max_linear_speed_m_per_s)
    if opts.max_angular_speed_rad_per_s is not None:
        ratio = max(ratio, float(np.linalg.norm(tw[3:])) / opts.max_angular_speed_rad_per_s)
    return tw / ratio, ratio


def servo_twist(
    T_f_m: FloatArray, T_f_mstar: FloatArray, T_e_m: FloatArray, opts: PBVSOptions
) -> ServoCommand:
    """Evaluate eqs. (35)–(36) and ``D_t``: the twist to send, before the winch map."""
    s = pose_feature(T_f_m, T_f_mstar, opts.feature)
    norm_s = float(np.linalg.norm(s))
    lam = opts.gain_for(norm_s)
    L = interaction_matrix(s, T_f_m, T_f_mstar, opts.feature)
    tw_m = -lam * (np.linalg.pinv(L) @ s)
    Dt = twist_transform(T_f_m, T_e_m)
    tw_f = Dt @ tw_m
    tw_f_sat, ratio = _saturate_twist(tw_f, opts)
    return ServoCommand(
        s=s,
        gain=lam,
        twist_m=tw_m / ratio,
        twist_f=tw_f_sat,
        saturated_twist=ratio > 1.0,
        converged=norm_s < opts.convergence_threshold,
    )


def winch_rates(
    cmd: ServoCommand,
    D_a: FloatArray,
    drum_radius_m: float,
    opts: PBVSOptions,
    ldot_extra_m_per_s: FloatArray | None = None,
) -> ServoCommand:
    """Complete ``cmd`` with ``q̇ = (1/r_c) D_a ^fτ_e`` (rad/s), applying winch saturation.

    ``ldot_extra_m_per_s`` (k,) adds length rates that do not move the platform (e.g. an
    internal-force loop, see ``closed_loop``). When the winch saturation scales ``q̇``, the
    twists in ``cmd`` are scaled by the same factor, so they stay the motion actually sent.
    """
    D_a = np.asarray(D_a, dtype=float)
    if D_a.ndim != 2 or D_a.shape[1] != 6 or not np.all(np.isfinite(D_a)):
        raise ServoInputError(f"D_a must be a finite (k, 6) matrix, got shape {D_a.shape}")
    ldot = D_a @ cmd.twist_f
    if ldot_extra_m_per_s is not None:
        ldot = ldot + np.asarray(ldot_extra_m_per_s, dtype=float)
    qdot = ldot / drum_radius_m
    ratio = 1.0
    if opts.max_winch_rate_rad_per_s is not None and qdot.size:
        ratio = max(1.0, float(np.max(np.abs(qdot))) / opts.max_winch_rate_rad_per_s)
    cmd.qdot_rad_per_s = qdot / ratio
    if ratio > 1.0:
        cmd.twist_f = cmd.twist_f / ratio
        cmd.twist_m = cmd.twist_m / ratio
        cmd.saturated_winch = True
    return cmd
