"""Camera time offsets and printed-board scale factors in the bundle adjustment.

Cameras that are not hardware-triggered stamp their images with a clock that is off by a
constant ``dt_c`` [s]: the image of camera ``c`` stamped ``t_k`` was taken at
``t_k + dt_c``. While the carried board moves, camera ``c`` sees it where it was at
``t_k + dt_c``, not at ``t_k``. The board's pose between frames is modelled by its body twist
``xi_k = (omega, v)`` [rad/s, m/s] (right, in the board frame, GTSAM's ``Pose3`` chart):

    T_base_board(t_k + dt) = T_k @ Exp(xi_k * dt),

so camera ``c``'s view of the board in frame ``k`` is predicted from ``T_k @ Exp(xi_k dt_c)``
(Kalibr estimates its camera-IMU offset with the same kind of model). One camera, the
reference, is held at ``dt = 0`` (only differences of the offsets are observable from the
images); the others each have one scalar variable, with a weak prior. The twists are
variables too, tied to the board poses by a motion prior between the successive frames of a
board (:func:`motion_error`): white-noise acceleration of spectral density ``q``
(:attr:`MotionModel.accel_psd`), whose trapezoidal integration

    Log(T_k^-1 T_k+1) = h (xi_k + xi_k+1) / 2    (sigma^2 = q h^3 / 12),
    xi_k+1 - xi_k = 0                              (sigma^2 = q h),

with ``h = t_k+1 - t_k``, holds for the sampled motion of a hand-carried board. A board frame
with no neighbour within :attr:`MotionModel.max_gap_s` has no twist: its views carry no
information on the offsets and are predicted at ``T_k`` as before.

A printed board's corners sit at ``s * p_board`` with an unknown scale ``s`` (printer scale
errors of 0.1-0.5 % are common); with :class:`BoardScaleModel` the scale of each listed
carried board is one more variable. The fixed surveyed boards keep their surveyed geometry:
they fix the metric, against which the carried board's scale is observable (any view of it
by two cameras, or by one camera that also sees a fixed board with the same intrinsics).

Every Jacobian here is analytic (tested against central differences).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import gtsam
import numpy as np

from .lens import RADTAN, LensModel
from .observations import BodyKey, FloatArray
from .projection import observation_jacobians

if TYPE_CHECKING:
    from .ba_information import MarginalsLike
    from .ba_problem import BAProblem, ObservationGroup


@dataclass
class MotionModel:
    """Per-camera time offsets of a recording whose carried board moves.

    Attributes
    ----------
    frame_time_s : dict[int, float]
        Time stamp of each frame (frame set) [s].
    reference_camera : str, optional
        Camera held at ``dt = 0``; default: the one with most views of the moving board.
    max_gap_s : float
        Successive frames of a board further apart in time are not linked by the motion
        prior (the board was put down, or the recording jumps).
    accel_psd : (2,)
        Spectral density ``q`` of the white-noise angular and linear acceleration of the
        carried board [rad^2/s^3, m^2/s^3].
    offset_prior_sigma_s : float
        Weak prior on each offset around its initial value [s]: keeps a camera that never
        shares a moving-board view with another one solvable (its sigma then says so).
    initial_offset_s : dict[str, float]
        Initial offsets (0 where absent) [s].
    stamp_delta_s : dict[(str, int), float]
        ``(camera, frame) -> t_kc - t_k``: how much later than the frame's time stamp the
        camera's own image of the frame is stamped (frames grouped across free-running
        cameras by a tolerance, :mod:`cdpr_calib.frame_sync`); 0 where absent. That image
        was taken at ``t_k + stamp_delta + dt_c``.
    """

    frame_time_s: dict[int, float]
    reference_camera: str | None = None
    max_gap_s: float = 0.25
    accel_psd: tuple[float, float] = (4.0, 1.0)
    offset_prior_sigma_s: float = 0.1
    initial_offset_s: dict[str, float] = field(default_factory=dict)
    stamp_delta_s: dict[tuple[str, int], float] = field(default_factory=dict)


@dataclass
class BoardScaleModel:
    """Scale factors of printed carried boards, estimated in the bundle adjustment.

    Attributes
    ----------
    boards : set[str]
        Carried (free) boards whose scale is estimated: their corners are ``s * p_board``.
    prior_sigma : float
        Weak prior on ``s`` around 1 (relative): 0.01, twice the worst printer error.
    """

    boards: set[str]
    prior_sigma: float = 0.01


def is_carried(body: BodyKey) -> bool:
    """Whether ``body`` is a free hand-carried board in one frame (``("board", name, frame)``)."""
    return body[0] == "board" and len(body) == 3


# ---- measurement function ----------------------------------------------------------------
def timed_observation_jacobians(
    T_base_cam: FloatArray,
    T_base_body: FloatArray,
    xi: FloatArray,
    dt_s: float,
    scale: float,
    p_body: FloatArray,
    intr: FloatArray,
    lens: LensModel = RADTAN,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Pixels of the points ``scale * p_body`` of a body seen at ``T_base_body @ Exp(xi dt)``.

    Parameters
    ----------
    T_base_cam, T_base_body : (4, 4)
        Camera pose, body pose at the frame's time stamp (base frame).
    xi : (6,)
        Body twist ``(omega, v)`` in the body frame [rad/s, m/s].
    dt_s : float
        The camera's time offset [s].
    scale : float
        Scale of the body's points.
    p_body : (n, 3)
        Nominal points in the body frame [m].
    intr : (lens.n_intrinsics,)
    lens : LensModel

    Returns
    -------
    uv : (n, 2)
    J_cam, J_body : (n, 2, 6)
        Right perturbations of ``T_base_cam`` and of ``T_base_body``.
    J_intr : (n, 2, lens.n_intrinsics)
    J_xi : (n, 2, 6)
        d uv / d xi.
    J_dt : (n, 2)
        d uv / d dt [px/s].
    J_scale : (n, 2)
        d uv / d scale [px].
    """
    xi = np.asarray(xi, dtype=float)
    E = gtsam.Pose3.Expmap(xi * dt_s)
    T_eff = T_base_body @ E.matrix()
    uv, J_c, J_e, J_i = observation_jacobians(T_base_cam, T_eff, scale * p_body, intr, lens)
    # T_k Exp(d) E = T_eff Exp(Ad(E^-1) d)
    J_b = J_e @ E.inverse().AdjointMap()
    # Exp((xi + d) dt) = Exp(xi dt) Exp(J_r(xi dt) d dt)
    J_xi = (J_e @ gtsam.Pose3.ExpmapDerivative(xi * dt_s)) * dt_s
    # Exp(xi (dt + e)) = Exp(xi dt) Exp(xi e) exactly
    J_dt = J_e @ xi
    # a right translation v of the body moves its points by R_eff v; d p / d scale = p_body
    J_s = np.einsum("nij,nj->ni", J_e[:, :, 3:], p_body)
    return uv, J_c, J_b, J_i, J_xi, J_dt, J_s


def motion_error(T_a: FloatArray, xi_a: FloatArray, T_b: FloatArray, xi_b: FloatArray,
                 h_s: float) -> tuple[FloatArray, list[FloatArray]]:  # fmt: skip
    """Error (12,) of the motion prior between two successive frames ``a``, ``b`` of a board.

    ``e[:6] = Log(T_a^-1 T_b) - h (xi_a + xi_b) / 2`` and ``e[6:] = xi_b - xi_a``; Jacobians
    (12, 6) with respect to ``T_a`` (right perturbation), ``xi_a``, ``T_b``, ``xi_b``.
    """
    D = gtsam.Pose3(T_a).between(gtsam.Pose3(T_b))
    d = gtsam.Pose3.Logmap(D)
    Jl = gtsam.Pose3.LogmapDerivative(d)
    e = np.concatenate([d - 0.5 * h_s * (xi_a + xi_b), xi_b - xi_a])
    eye = np.eye(6)
    J_Ta = np.vstack([-Jl @ D.inverse().AdjointMap(), np.zeros((6, 6))])
    J_xa = np.vstack([-0.5 * h_s * eye, -eye])
    J_Tb = np.vstack([Jl, np.zeros((6, 6))])
    J_xb = np.vstack([-0.5 * h_s * eye, eye])
    return e, [J_Ta, J_xa, J_Tb, J_xb]


def motion_sigmas(h_s: float, accel_psd: tuple[float, float]) -> FloatArray:
    """Sigmas (12,) of :func:`motion_error` for a step ``h_s`` [s] under white-noise
    acceleration of densities ``accel_psd`` (angular, linear)."""
    q = np.repeat(np.asarray(accel_psd, dtype=float), 3)
    return np.concatenate([np.sqrt(q * h_s**3 / 12.0), np.sqrt(q * h_s)])


# ---- the variables and factors of a problem --------------------------------------------
@dataclass
class MotionState:
    """Values of the extra variables: offsets [s], twists (6,), scales."""

    offset_s: dict[str, float] = field(default_factory=dict)
    twist: dict[BodyKey, FloatArray] = field(default_factory=dict)
    scale: dict[str, float] = field(default_factory=dict)
    stamp_delta_s: dict[tuple[str, int], float] = field(default_factory=dict)

    def effective(self, group: ObservationGroup, T_base_body: FloatArray
                  ) -> tuple[FloatArray, FloatArray]:  # fmt: skip
        """Pose of the group's body when its camera took the image, and its points (n, 3)."""
        p = group.p_body * self.scale.get(group.board, 1.0) if is_carried(group.body) \
            else group.p_body
        xi = self.twist.get(group.body)
        dt = self.offset_s.get(group.camera, 0.0) + \
            self.stamp_delta_s.get((group.camera, group.frame_id), 0.0)
        if xi is None or dt == 0.0:
            return T_base_body, p
        return T_base_body @ gtsam.Pose3.Expmap(xi * dt).matrix(), p


class MotionVariables:
    """GTSAM keys, initial values, factors and results of the time-offset and board-scale
    variables of one problem."""

    def __init__(self, problem: BAProblem, bodies_used: list[BodyKey]) -> None:
        self.model = problem.motion
        self.scale_model = problem.board_scale
        self.links: list[tuple[BodyKey, BodyKey, float]] = []
        twisted: set[BodyKey] = set()
        if self.model is not None:
            times = self.model.frame_time_s
            per_board: dict[str, list[tuple[float, BodyKey]]] = {}
            for b in bodies_used:
                if is_carried(b) and int(b[2]) in times:
                    per_board.setdefault(b[1], []).append((times[int(b[2])], b))
            for seq in per_board.values():
                seq.sort()
                for (ta, a), (tb, b) in zip(seq, seq[1:], strict=False):
                    if 0.0 < tb - ta <= self.model.max_gap_s:
                        self.links.append((a, b, tb - ta))
                        twisted.update([a, b])
        self.twisted = sorted(twisted)
        self.reference: str | None = None
        offset_cams: list[str] = []
        if self.model is not None and self.twisted:
            counts = {c: 0 for c in problem.cameras}
            for g in problem.groups:
                if g.body in twisted:
                    counts[g.camera] += 1
            ref = self.model.reference_camera
            if ref is not None and ref not in counts:
                raise ValueError(f"time offsets: reference camera {ref} is not in the problem")
            if ref is not None and counts[ref] == 0:
                raise ValueError(f"time offsets: reference camera {ref} never sees the moving "
                                 "board; choose one that does (or none: the camera with most "
                                 "views of it)")
            self.reference = ref or max(problem.cameras, key=lambda c: counts[c])
            offset_cams = [c for c in problem.cameras if counts[c] > 0 and c != self.reference]
        self.offset_cameras = offset_cams
        boards: list[str] = []
        if self.scale_model is not None:
            carried = {g.board for g in problem.groups if is_carried(g.body)}
            unknown = sorted(self.scale_model.boards - carried)
            if unknown:
                raise ValueError(f"board scale: {', '.join(unknown)} is not a carried board "
                                 "seen in the problem (the fixed boards keep their survey)")
            boards = sorted(self.scale_model.boards)
        self.scaled_boards = boards
        self.k_twist = {b: gtsam.symbol("w", i) for i, b in enumerate(self.twisted)}
        self.k_offset = {c: gtsam.symbol("o", i) for i, c in enumerate(offset_cams)}
        self.k_scale = {b: gtsam.symbol("s", i) for i, b in enumerate(boards)}  # q: points

    @property
    def active(self) -> bool:
        """Whether the problem has any extra variable."""
        return bool(self.k_offset or self.k_scale)

    @property
    def n_params(self) -> int:
        """Number of scalar unknowns added."""
        return 6 * len(self.k_twist) + len(self.k_offset) + len(self.k_scale)

    def insert_initial(self, values: gtsam.Values, problem: BAProblem) -> None:
        """Initial values: offsets from the model (0), scales 1, twists from the finite
        differences of the initial board poses over the links."""
        sums: dict[BodyKey, list[FloatArray]] = {}
        for a, b, h in self.links:
            d = np.asarray(gtsam.Pose3.Logmap(gtsam.Pose3(problem.body_poses[a]).between(
                gtsam.Pose3(problem.body_poses[b]))), dtype=float) / h
            sums.setdefault(a, []).append(d)
            sums.setdefault(b, []).append(d)
        for body, k in self.k_twist.items():
            values.insert(k, np.mean(sums[body], axis=0))
        init = self.model.initial_offset_s if self.model is not None else {}
        for c, k in self.k_offset.items():
            values.insert(k, np.array([float(init.get(c, 0.0))]))
        for _, k in self.k_scale.items():
            values.insert(k, np.array([1.0]))

    def stamp_delta(self, group: ObservationGroup) -> float:
        """Known delay [s] of the group's image stamp after its frame's stamp."""
        if self.model is None:
            return 0.0
        return float(self.model.stamp_delta_s.get((group.camera, group.frame_id), 0.0))

    def group_keys(self, group: ObservationGroup) -> tuple[int | None, int | None, int | None]:
        """Keys (twist, offset, scale) a group's factor depends on (None: not a variable)."""
        k_xi = self.k_twist.get(group.body)
        k_dt = self.k_offset.get(group.camera)
        if k_xi is None:
            k_dt = None
        elif k_dt is None and self.stamp_delta(group) == 0.0:
            k_xi = None
        k_s = self.k_scale.get(group.board) if is_carried(group.body) else None
        return k_xi, k_dt, k_s

    def add_factors(self, graph: gtsam.NonlinearFactorGraph, body_keys: dict[BodyKey, int]
                    ) -> None:  # fmt: skip
        """The motion priors of the links, and the weak priors on offsets and scales."""
        if self.model is not None:
            for a, b, h in self.links:
                keys = [body_keys[a], self.k_twist[a], body_keys[b], self.k_twist[b]]
                noise = gtsam.noiseModel.Diagonal.Sigmas(motion_sigmas(h, self.model.accel_psd))
                graph.add(gtsam.CustomFactor(noise, keys, _motion_factor_error(h)))
            s_dt = gtsam.noiseModel.Isotropic.Sigma(1, self.model.offset_prior_sigma_s)
            for c, k in self.k_offset.items():
                graph.add(gtsam.PriorFactorVector(
                    k, np.array([float(self.model.initial_offset_s.get(c, 0.0))]), s_dt))
        if self.scale_model is not None:
            s_s = gtsam.noiseModel.Isotropic.Sigma(1, self.scale_model.prior_sigma)
            for k in self.k_scale.values():
                graph.add(gtsam.PriorFactorVector(k, np.array([1.0]), s_s))

    def unpack(self, values: gtsam.Values) -> MotionState:
        """The current values of the extra variables."""
        st = MotionState()
        if self.model is not None:
            st.stamp_delta_s = dict(self.model.stamp_delta_s)
        st.offset_s = {c: float(values.atVector(k)[0]) for c, k in self.k_offset.items()}
        if self.reference is not None:
            st.offset_s[self.reference] = 0.0
        st.twist = {b: np.asarray(values.atVector(k), dtype=float).copy()
                    for b, k in self.k_twist.items()}
        st.scale = {b: float(values.atVector(k)[0]) for b, k in self.k_scale.items()}
        return st

    def sigmas(self, marg: MarginalsLike, cov_scale: float
               ) -> tuple[dict[str, float], dict[str, float]]:  # fmt: skip
        """1-sigma of the offsets [s] (0 for the reference) and of the scales."""
        s_dt = {c: float(np.sqrt(cov_scale * marg.marginalCovariance(k)[0, 0]))
                for c, k in self.k_offset.items()}
        if self.reference is not None:
            s_dt[self.reference] = 0.0
        s_s = {b: float(np.sqrt(cov_scale * marg.marginalCovariance(k)[0, 0]))
               for b, k in self.k_scale.items()}
        return s_dt, s_s


def _motion_factor_error(h_s: float) -> Callable[[Any, gtsam.Values, Any], FloatArray]:
    def error(this: Any, values: gtsam.Values, jacobians: Any) -> FloatArray:
        k = this.keys()
        e, J = motion_error(values.atPose3(k[0]).matrix(), values.atVector(k[1]),
                            values.atPose3(k[2]).matrix(), values.atVector(k[3]), h_s)
        if jacobians is not None:
            for i in range(4):
                jacobians[i] = J[i]
        return e

    return error


def timed_error(
    group: ObservationGroup,
    mask: Any,
    k_cam: int,
    k_body: int | None,
    k_intr: int | None,
    extra: tuple[int | None, int | None, int | None],
    body_const: FloatArray | None,
    intr_const: FloatArray | None,
    lens: LensModel = RADTAN,
    stamp_delta_s: float = 0.0,
) -> tuple[list[int], Callable[[Any, gtsam.Values, Any], FloatArray]]:
    """Keys and error function of a group's factor with time offset and/or board scale
    (``extra`` from :meth:`MotionVariables.group_keys`); the image was stamped
    ``stamp_delta_s`` after its frame."""
    p_body = np.ascontiguousarray(group.p_body[mask])
    meas = group.pixels[mask].reshape(-1)
    k_xi, k_dt, k_s = extra
    keys = [k for k in (k_cam, k_body, k_intr, k_xi, k_dt, k_s) if k is not None]
    n_i = lens.n_intrinsics

    def error(this: Any, values: gtsam.Values, jacobians: Any) -> FloatArray:
        T_c = values.atPose3(k_cam).matrix()
        T_b = values.atPose3(k_body).matrix() if k_body is not None else body_const
        intr = values.atVector(k_intr) if k_intr is not None else intr_const
        assert T_b is not None and intr is not None
        xi = values.atVector(k_xi) if k_xi is not None else np.zeros(6)
        dt = (float(values.atVector(k_dt)[0]) if k_dt is not None else 0.0) + stamp_delta_s
        s = float(values.atVector(k_s)[0]) if k_s is not None else 1.0
        uv, J_c, J_b, J_i, J_xi, J_dt, J_s = timed_observation_jacobians(
            T_c, T_b, xi, dt, s, p_body, intr, lens)
        if jacobians is not None:
            blocks = [(k_cam, J_c.reshape(-1, 6)), (k_body, J_b.reshape(-1, 6)),
                      (k_intr, J_i.reshape(-1, n_i)), (k_xi, J_xi.reshape(-1, 6)),
                      (k_dt, J_dt.reshape(-1, 1)), (k_s, J_s.reshape(-1, 1))]
            for i, (_, J) in enumerate(b for b in blocks if b[0] is not None):
                jacobians[i] = J
        return uv.reshape(-1) - meas

    return keys, error


__all__ = [
    "BoardScaleModel",
    "MotionModel",
    "MotionState",
    "MotionVariables",
    "is_carried",
    "motion_error",
    "motion_sigmas",
    "timed_error",
    "timed_observation_jacobians",
]
