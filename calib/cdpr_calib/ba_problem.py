"""Bundle adjustment of camera extrinsics, intrinsics and target poses (GTSAM).

Unknowns: ``T_base_cam`` (Pose3) and the intrinsics ``(fx, fy, cx, cy, *dist)`` of every
camera (9 for the radtan lens ``k1 k2 p1 p2 k3``, 12 for rational, 8 for equidistant; see
:mod:`cdpr_calib.lens` and ``BAProblem.lens``), and the pose ``T_base_body`` (Pose3) of
every moving body (a hand-carried board in a frame, the platform in a frame). The base body
(fixed surveyed boards) is a constant: it fixes the gauge, so the cameras come out in the
robot's base frame. Boards surveyed with an uncertainty are bodies with a prior
(``BAProblem.body_prior``), and relative mode holds one camera by a tight prior
(``BAProblem.extrinsics_prior_cov``); see :mod:`cdpr_calib.gauge`. Optionally
(:mod:`cdpr_calib.ba_motion`): a time offset per camera with a body twist per moving-board
frame (``BAProblem.motion``), and a scale factor per carried board (``BAProblem.board_scale``).

Each factor is one detection (one camera, one body, one frame): a GTSAM ``CustomFactor``
whose error is the stacked pixel residuals of its corners and whose Jacobians are the
analytic ones of :mod:`cdpr_calib.projection`. GTSAM's Levenberg–Marquardt with its sparse
elimination solves the problem; ``gtsam.Marginals`` gives the covariances.

Robustness: iteratively reweighted least squares around the GTSAM solve. Each round estimates
the corner noise ``sigma`` robustly (median of the 2D residual norms, Rayleigh-scaled), gives
every corner the Huber weight ``min(1, k sigma / |r|)`` (as per-corner sigmas of the factor's
diagonal noise model) and rejects corners whose residual exceeds ``reject * sigma`` (they may
come back in a later round). The covariances are those of the final weighted problem, scaled
by the a-posteriori variance factor.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import gtsam
import numpy as np
from numpy.typing import NDArray

from cdpr_core.geometry import rotation_translation_error

from .ba_information import (
    DenseMarginals,
    MarginalsLike,
    SingularInformation,
    dropped_views_warning,
    tie_text,
    uninformative_views,
    weak_tie_warning,
    weak_ties,
)
from .ba_motion import BoardScaleModel, MotionModel, MotionState, MotionVariables, timed_error
from .joint_prior import JointExtrinsicsPrior, joint_prior_factor
from .lens import RADTAN, LensModel, lens_model
from .observations import BASE_BODY, BodyKey, FloatArray, IntArray, body_label, is_fixed_body
from .projection import observation_jacobians, transform_points
from .survey_points import (
    RAYLEIGH_MEDIAN,
    PointObservation,
    add_point_factors,
    estimate_points_sigma_px,
    point_residuals,
    point_sigma_px,
)


class BundleAdjustmentError(RuntimeError):
    """The problem cannot be solved as posed (no gauge, unconstrained variables...)."""


@dataclass
class ObservationGroup:
    """Corners of one body seen by one camera in one frame.

    Attributes
    ----------
    camera : str
    body : tuple
        Body key (see :mod:`cdpr_calib.observations`).
    frame_id : int
    board : str
    corner_ids : (n,) int
    p_body : (n, 3)
        Corners in the body frame [m].
    pixels : (n, 2)
        Measured corners [px], OpenCV convention.
    n_views : int
        Identical views merged into this one (``BoardDetection.n_views``).
    """

    camera: str
    body: BodyKey
    frame_id: int
    board: str
    corner_ids: IntArray
    p_body: FloatArray
    pixels: FloatArray
    n_views: int = 1


@dataclass
class BAProblem:
    """A bundle adjustment problem with its initial values.

    Attributes
    ----------
    cameras : list[str]
    intrinsics : dict[str, (n_intrinsics,)]
        Initial (or fixed) intrinsics per camera, ``(fx, fy, cx, cy, *dist)`` of its lens.
    T_base_cam : dict[str, (4, 4)]
        Initial extrinsics.
    body_poses : dict[body, (4, 4)]
        Initial ``T_base_body`` of every moving body that appears in ``groups``.
    groups : list[ObservationGroup]
    fixed_intrinsics : set[str]
        Cameras whose intrinsics stay constant.
    intrinsics_prior_sigma : dict[str, (n_intrinsics,)]
        Optional Gaussian prior (around the initial intrinsics) per camera.
    lens : dict[str, LensModel | str]
        Lens model per camera (:func:`cdpr_calib.lens.lens_model` names); radtan where absent.
    extrinsics_prior_cov : dict[str, (6, 6)]
        Optional Gaussian prior around the initial ``T_base_cam`` per camera, covariance in
        GTSAM's right-perturbation chart ``(omega, v)`` [rad, m] (that of
        :attr:`BAResult.cov_T_base_cam`). With a prior on every camera the problem needs no
        fixed board: the priors hold the gauge (rig refinement, :mod:`cdpr_calib.rig_refine`).
        A tight prior on one camera holds it too (relative mode, :mod:`cdpr_calib.gauge`).
    extrinsics_prior_joint : JointExtrinsicsPrior, optional
        One joint Gaussian prior around the initial ``T_base_cam`` of several cameras, with
        their cross-camera correlations (:mod:`cdpr_calib.joint_prior`: the calibration's
        joint covariance as the prior of a rig refinement); its cameras must not also have a
        per-camera prior in ``extrinsics_prior_cov``.
    body_prior : dict[body, ((4, 4), (6, 6))]
        Optional Gaussian prior ``(T_base_body, covariance)`` on moving bodies, covariance in
        the right-perturbation chart ``(omega, v)`` [rad, m]: a fixed board surveyed with an
        uncertainty (:mod:`cdpr_calib.gauge`). One such body holds the gauge.
    survey_points : dict[str, ((3,), float)]
        Surveyed points (:mod:`cdpr_calib.survey_points`): id -> surveyed position in the
        base frame [m] and its 1-sigma per axis [m]; each observed point is a ``Point3``
        variable with that prior. Three or more hold the gauge.
    point_observations : list[PointObservation]
        The cameras' views of the surveyed points.
    motion : MotionModel, optional
        Estimate a time offset per camera from the moving carried board
        (:mod:`cdpr_calib.ba_motion`).
    board_scale : BoardScaleModel, optional
        Estimate the scale factor of printed carried boards (:mod:`cdpr_calib.ba_motion`).
    """

    cameras: list[str]
    intrinsics: dict[str, FloatArray]
    T_base_cam: dict[str, FloatArray]
    body_poses: dict[BodyKey, FloatArray]
    groups: list[ObservationGroup]
    fixed_intrinsics: set[str] = field(default_factory=set)
    intrinsics_prior_sigma: dict[str, FloatArray] = field(default_factory=dict)
    lens: dict[str, LensModel | str] = field(default_factory=dict)
    extrinsics_prior_cov: dict[str, FloatArray] = field(default_factory=dict)
    extrinsics_prior_joint: JointExtrinsicsPrior | None = None
    body_prior: dict[BodyKey, tuple[FloatArray, FloatArray]] = field(default_factory=dict)
    survey_points: dict[str, tuple[FloatArray, float]] = field(default_factory=dict)
    point_observations: list[PointObservation] = field(default_factory=list)
    motion: MotionModel | None = None
    board_scale: BoardScaleModel | None = None

    def lens_of(self, camera: str) -> LensModel:
        """The lens model of ``camera`` (radtan unless :attr:`lens` names another)."""
        return lens_model(self.lens.get(camera, RADTAN))


@dataclass
class BAOptions:
    """Solver settings.

    Attributes
    ----------
    sigma_px_init : float
        Corner noise assumed in the first round [px].
    huber_k : float
        Huber threshold in units of the estimated sigma.
    reject_k : float
        Corners with a residual above ``reject_k * sigma`` are rejected.
    reject_min_px : float
        Never reject below this residual [px].
    max_rounds : int
        IRLS rounds at most.
    max_iterations : int
        Levenberg–Marquardt iterations per round.
    compute_covariance : bool
    joint_covariance : bool
        Also the joint marginal covariance of every camera's extrinsics and intrinsics
        (:attr:`BAResult.cov_joint`): the cameras' errors are correlated (they share the
        boards and the gauge), which the per-camera blocks do not show.
    scale_covariance : bool
        Scale the covariances by the a-posteriori variance factor. Off for a problem with
        priors (rig refinement): the corner noise is estimated from the residuals already,
        and scaling would also inflate the priors' part.
    per_camera_sigma : bool
        Estimate the corner noise per camera (cameras differ: range, blur, resolution); a
        camera with fewer than ``min_corners_for_sigma`` inlier corners uses the global one.
    static_sigma_floor_px : float
        Extra corner noise [px] of the merged views of the fixed (base) boards and of every
        other view standing for several identical ones (``n_views > 1``: the still
        platform), added in quadrature (:func:`group_sigma_px`): a static camera sees such a
        board identically in every frame, so the detector's bias on that view never averages
        out, whatever the number of frames.
        0.04 px: the per-corner bias of the pulley plates' repeated views measured on the
        rendered sets (0.036-0.047 px RMS at full and half resolution, point-symmetry
        corners); on the full-resolution set it took ``nees_mean`` from 2.6 to 0.95 and the
        median errors from 0.0039 deg / 0.20 mm to 0.0035 deg / 0.14 mm.
    per_class_sigma : bool
        Within a camera, estimate the noise of each class of body apart (fixed boards,
        platform, carried boards; see :func:`noise_class`) when the class has at least
        ``min_corners_for_sigma`` inlier corners, else the camera's. The classes differ: on
        rendered half-resolution sets the platform's small boards (4 corners, 23 px squares)
        are detected 2-3x less precisely than the carried board, and weighting them with the
        camera's noise made the extrinsic covariance 3x too optimistic (``nees_mean`` 10).
    shared_bias_classes : tuple of str
        Noise classes (:func:`noise_class`) whose corners a camera sees nearly the same way in
        every frame, so that part of their detector error repeats instead of averaging out:
        the platform, which the robot turns by a few degrees only (unlike the carried board,
        which the crew holds at a new angle in every frame). For these, the repeated part
        ``s`` of each camera's corner errors is estimated from the residuals
        (:func:`shared_bias_px`) and a corner seen in ``n`` views is given the noise
        ``sqrt(sigma^2 + n s^2)``: the mean of its ``n`` views then has the variance
        ``sigma^2 / n + s^2`` it really has. On the 300-frame cogiro-12 set ``s`` is
        0.0025-0.005 px (against 0.015 px per view) and the moving platform's views,
        replaced by the projected truth plus independent noise, take ``nees_mean`` from 2.35
        to 0.83: their repeated error was what made the covariance too small.
    min_views_for_shared, min_corners_for_shared : int
        A corner enters the estimate of ``s`` when it has at least ``min_views_for_shared``
        inlier views; a camera's class needs ``min_corners_for_shared`` such corners, else
        ``s = 0`` for it.
    drop_uninformative_views : bool
        Leave out (with a warning, :attr:`BAResult.warnings`) the views that carry no
        information on the rig: a moving body seen by one camera alone whose intrinsics are
        fixed (:func:`cdpr_calib.ba_information.uninformative_views`). They change no
        estimate but the body's own pose, and each costs conditioning: on a half-resolution
        set whose pose cameras were tied to each other by four 4-corner platform views only,
        their lone wand views made GTSAM's Cholesky give up (Levenberg-Marquardt took
        100 iterations per round instead of 2, the covariance failed). Their residuals are
        still reported: after the solve each of their bodies is fitted to the solved camera
        (:attr:`BAResult.groups` and :attr:`BAResult.residuals` include them; they do not
        enter the noise estimate, the variance factor or the covariance).
    min_tie_corners : int
        A camera whose views shared with another camera or a survey hold fewer corners than
        this is reported as weakly tied (:func:`cdpr_calib.ba_information.weak_ties`): 24,
        one 6 x 4 corner board view; four 4-corner platform views (16 corners) tied such
        cameras at 33-48 mm (1-sigma, largest axis) where the camera sharing a wand view
        had 6 mm.
    """

    sigma_px_init: float = 1.0
    huber_k: float = 2.5
    reject_k: float = 6.0
    reject_min_px: float = 0.5
    max_rounds: int = 8
    max_iterations: int = 100
    compute_covariance: bool = True
    joint_covariance: bool = True
    scale_covariance: bool = True
    per_camera_sigma: bool = True
    per_class_sigma: bool = True
    min_corners_for_sigma: int = 50
    static_sigma_floor_px: float = 0.04
    shared_bias_classes: tuple[str, ...] = ("platform",)
    min_views_for_shared: int = 4
    min_corners_for_shared: int = 8
    drop_uninformative_views: bool = True
    min_tie_corners: int = 24


@dataclass
class BAResult:
    """Outcome of :func:`bundle_adjust`.

    Attributes
    ----------
    T_base_cam : dict[str, (4, 4)]
    intrinsics : dict[str, (n_intrinsics,)]
    body_poses : dict[body, (4, 4)]
    cov_T_base_cam : dict[str, (6, 6)]
        Covariance in GTSAM's right-perturbation chart of ``T_base_cam``: ``(omega, v)`` in
        the camera frame [rad, m].
    cov_intrinsics : dict[str, (n_intrinsics, n_intrinsics)]
        Covariance of the intrinsics (zero for fixed intrinsics).
    sigma_px : float
        Estimated corner noise (robust; median over cameras) [px].
    sigma_px_per_camera : dict[str, float]
        Corner noise estimated per camera (all its corners).
    sigma_px_per_class : dict[str, float]
        Corner noise each corner was weighted with, per ``"camera|class"``
        (:func:`noise_class`).
    shared_bias_px : dict[str, float]
        Repeated part of the corner errors per ``"camera|class"`` of
        ``BAOptions.shared_bias_classes`` (:func:`shared_bias_px`) [px].
    points : dict[str, (3,)]
        Estimated surveyed points in the base frame [m] (:attr:`BAProblem.survey_points`).
    cov_points : dict[str, (3, 3)]
        Their covariance [m^2].
    point_residuals : list[(2,)]
        Final residuals [px] of ``BAProblem.point_observations``.
    point_inliers : list[bool]
    sigma_px_points : float
        Noise of the point views estimated from their residuals [px] (0: too few views; the
        cameras' corner noise is used).
    variance_factor : float
        A-posteriori variance factor of the final weighted problem.
    cov_joint : (m, m)
        Joint covariance of all cameras' ``(xi_cam (6), intrinsics (n_c))``, cameras in
        the order of :attr:`joint_cameras`, each block in the chart of
        :attr:`cov_T_base_cam` and :attr:`cov_intrinsics` (zero rows and columns for fixed
        intrinsics); its diagonal blocks are those two. Empty when not computed.
    joint_cameras : list of (camera, n_intrinsics), the layout of :attr:`cov_joint`.
    residuals : list[(n, 2)]
        Final residuals (predicted - measured) [px] per group, same order as ``groups``.
    inliers : list[(n,) bool]
    rounds, iterations : int
    runtime_s : float
    time_offset_s, sigma_time_offset_s : dict[str, float]
        With :attr:`BAProblem.motion`: each camera's time offset and its 1-sigma [s] (the
        reference camera 0, 0; cameras without a view of the moving board are absent).
    time_reference_camera : str or None
    board_scale, sigma_board_scale : dict[str, float]
        With :attr:`BAProblem.board_scale`: each listed board's scale factor and 1-sigma.
    twists : dict[body, (6,)]
        Body twists ``(omega, v)`` of the moving board frames [rad/s, m/s].
    warnings : list[str]
        What the solver did that the user should know: views left out
        (:attr:`BAOptions.drop_uninformative_views`), weakly tied cameras, a covariance from
        the dense fallback (:class:`cdpr_calib.ba_information.DenseMarginals`).
    dropped_groups : list[ObservationGroup]
        The views left out of the solve (at the end of :attr:`groups`, with the residuals of
        their bodies fitted to the solved cameras).
    """

    T_base_cam: dict[str, FloatArray]
    intrinsics: dict[str, FloatArray]
    body_poses: dict[BodyKey, FloatArray]
    cov_T_base_cam: dict[str, FloatArray]
    cov_intrinsics: dict[str, FloatArray]
    sigma_px: float
    sigma_px_per_camera: dict[str, float]
    variance_factor: float
    residuals: list[FloatArray]
    inliers: list[NDArray[np.bool_]]
    groups: list[ObservationGroup]
    rounds: int
    iterations: int
    runtime_s: float
    sigma_px_per_class: dict[str, float] = field(default_factory=dict)
    shared_bias_px: dict[str, float] = field(default_factory=dict)
    points: dict[str, FloatArray] = field(default_factory=dict)
    cov_points: dict[str, FloatArray] = field(default_factory=dict)
    point_residuals: list[FloatArray] = field(default_factory=list)
    point_inliers: list[bool] = field(default_factory=list)
    sigma_px_points: float = 0.0
    time_offset_s: dict[str, float] = field(default_factory=dict)
    sigma_time_offset_s: dict[str, float] = field(default_factory=dict)
    time_reference_camera: str | None = None
    board_scale: dict[str, float] = field(default_factory=dict)
    sigma_board_scale: dict[str, float] = field(default_factory=dict)
    twists: dict[BodyKey, FloatArray] = field(default_factory=dict)
    cov_joint: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    joint_cameras: list[tuple[str, int]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    dropped_groups: list[ObservationGroup] = field(default_factory=list)

    def camera_stats(self) -> dict[str, dict[str, float]]:
        """Per camera: frames used, corners used (inliers), rejected corners, RMS [px]."""
        out: dict[str, dict[str, float]] = {}
        acc: dict[str, dict[str, Any]] = {}
        for g, r, m in zip(self.groups, self.residuals, self.inliers, strict=True):
            a = acc.setdefault(g.camera, {"frames": set(), "sq": 0.0, "n": 0, "rej": 0})
            if m.any():
                a["frames"].add(g.frame_id)
            a["sq"] += float(np.sum(r[m] ** 2))
            a["n"] += int(m.sum())
            a["rej"] += int((~m).sum())
        for cam, a in acc.items():
            n = max(a["n"], 1)
            out[cam] = {
                "frames": float(len(a["frames"])),
                "corners": float(a["n"]),
                "rejected": float(a["rej"]),
                "rms_px": float(np.sqrt(a["sq"] / n)),
            }
        return out


def noise_class(group: ObservationGroup) -> str:
    """Noise class of a group's body: ``fixed`` (base or surveyed board), ``platform`` or
    ``board``."""
    if is_fixed_body(group.body):
        return "fixed"
    return "platform" if group.body[0] == "platform" else "board"


def _noise_key(group: ObservationGroup) -> str:
    return f"{group.camera}|{noise_class(group)}"


def _pose3(T: FloatArray) -> gtsam.Pose3:
    return gtsam.Pose3(np.asarray(T, dtype=float))


class _Keys:
    """GTSAM keys of the variables."""

    def __init__(self, cameras: list[str], bodies: list[BodyKey],
                 points: tuple[str, ...] = ()) -> None:
        self.cam = {c: gtsam.symbol("c", i) for i, c in enumerate(cameras)}
        self.intr = {c: gtsam.symbol("k", i) for i, c in enumerate(cameras)}
        self.body = {b: gtsam.symbol("b", i) for i, b in enumerate(bodies)}
        self.point = {p: gtsam.symbol("q", i) for i, p in enumerate(points)}


def _make_error(
    group: ObservationGroup,
    mask: NDArray[np.bool_],
    keys: list[int],
    body_const: FloatArray | None,
    intr_const: FloatArray | None,
    lens: LensModel = RADTAN,
) -> Callable[[Any, gtsam.Values, Any], FloatArray]:
    """Error function of one group's CustomFactor (closure over the group's data)."""
    p_body = np.ascontiguousarray(group.p_body[mask])
    meas = group.pixels[mask].reshape(-1)
    k_cam = keys[0]
    k_body = keys[1] if body_const is None else None
    k_intr = keys[-1] if intr_const is None else None

    def error(this: Any, values: gtsam.Values, jacobians: Any) -> FloatArray:
        T_c = values.atPose3(k_cam).matrix()
        T_b = values.atPose3(k_body).matrix() if k_body is not None else body_const
        intr = values.atVector(k_intr) if k_intr is not None else intr_const
        assert T_b is not None and intr is not None
        uv, J_c, J_b, J_i = observation_jacobians(T_c, T_b, p_body, intr, lens)
        if jacobians is not None:
            i = 0
            jacobians[i] = J_c.reshape(-1, 6)
            i += 1
            if k_body is not None:
                jacobians[i] = J_b.reshape(-1, 6)
                i += 1
            if k_intr is not None:
                jacobians[i] = J_i.reshape(-1, lens.n_intrinsics)
        return uv.reshape(-1) - meas

    return error


def _residuals(
    problem: BAProblem,
    T_base_cam: dict[str, FloatArray],
    intr: dict[str, FloatArray],
    bodies: dict[BodyKey, FloatArray],
    motion: MotionState | None = None,
) -> list[FloatArray]:
    out = []
    st = motion or MotionState()
    for g in problem.groups:
        T_b = np.eye(4) if g.body == BASE_BODY else bodies[g.body]
        T_b, p_body = st.effective(g, T_b)
        uv, _, _, _ = observation_jacobians(T_base_cam[g.camera], T_b, p_body, intr[g.camera],
                                            problem.lens_of(g.camera))
        out.append(uv - g.pixels)
    return out


def check_problem(problem: BAProblem) -> None:
    """Raise :class:`BundleAdjustmentError` when the problem has no gauge or a camera has no
    observations."""
    unsurveyed = sorted({o.point for o in problem.point_observations} - set(problem.survey_points))
    if unsurveyed:
        raise BundleAdjustmentError(f"observed points without a survey: {', '.join(unsurveyed)}")
    jp = problem.extrinsics_prior_joint
    if jp is not None:
        unknown = sorted(set(jp.cameras) - set(problem.cameras))
        both = sorted(set(jp.cameras) & set(problem.extrinsics_prior_cov))
        if unknown:
            raise BundleAdjustmentError(f"joint extrinsics prior on unknown camera(s) {unknown}")
        if both:
            raise BundleAdjustmentError(f"camera(s) {both} have both a joint and a per-camera "
                                        "extrinsics prior")
    held_by_priors = bool(problem.extrinsics_prior_cov) or jp is not None or any(
        g.body in problem.body_prior for g in problem.groups) or \
        len({o.point for o in problem.point_observations}) >= 3
    if not held_by_priors and not any(g.body == BASE_BODY for g in problem.groups):
        raise BundleAdjustmentError(
            "no camera sees a fixed surveyed board: the base frame (gauge) is undetermined"
        )
    seen = {g.camera for g in problem.groups} | {o.camera for o in problem.point_observations}
    missing = [c for c in problem.cameras if c not in seen]
    if missing:
        raise BundleAdjustmentError(f"cameras without any observation: {', '.join(missing)}")
    for g in problem.groups:
        if g.body != BASE_BODY and g.body not in problem.body_poses:
            raise BundleAdjustmentError(f"no initial pose for body {body_label(g.body)}")
    for c in problem.cameras:
        try:
            lens = problem.lens_of(c)
        except ValueError as exc:
            raise BundleAdjustmentError(f"{c}: {exc}") from None
        n = np.asarray(problem.intrinsics[c]).size
        if n != lens.n_intrinsics:
            raise BundleAdjustmentError(
                f"{c}: the {lens.rig_model} lens has {lens.n_intrinsics} intrinsics "
                f"({' '.join(lens.intrinsic_names)}), the initial values have {n}"
            )


def group_sigma_px(group: ObservationGroup, sigma_class_px: float, options: BAOptions) -> float:
    """Corner noise [px] of one observation group: its class's ``sigma_class_px``, with
    ``options.static_sigma_floor_px`` added in quadrature for the views whose detector bias
    never averages out: the fixed boards' and any view standing for several identical ones
    (``n_views > 1``: a still platform seen in many frames)."""
    repeated = is_fixed_body(group.body) or group.n_views > 1
    if repeated and options.static_sigma_floor_px > 0:
        return float(np.hypot(sigma_class_px, options.static_sigma_floor_px))
    return float(sigma_class_px)


def _shared_corner_key(group: ObservationGroup, corner_id: int) -> CornerKey:
    return (_noise_key(group), group.board, int(corner_id))


def _shares_bias(group: ObservationGroup, options: BAOptions) -> bool:
    """Whether a group's views enter the repeated-error model (single views of the
    ``shared_bias_classes``; merged views have the static floor instead)."""
    return group.n_views == 1 and group.body != BASE_BODY and \
        noise_class(group) in options.shared_bias_classes


CornerKey = tuple[str, str, int]
"""``("camera|class", board, corner id)``: one corner of one board as one camera sees it."""


def residuals_per_corner(problem: BAProblem, residuals: list[FloatArray],
                         masks: list[NDArray[np.bool_]], options: BAOptions
                         ) -> dict[CornerKey, list[FloatArray]]:  # fmt: skip
    """The inlier residuals (2,) [px] of every corner over its views, for the groups of
    ``options.shared_bias_classes`` (single views; :func:`group_sigma_px` floors the merged
    ones)."""
    per: dict[CornerKey, list[FloatArray]] = {}
    for g, r, m in zip(problem.groups, residuals, masks, strict=True):
        if _shares_bias(g, options):
            for cid, rr in zip(g.corner_ids[m], r[m], strict=True):
                per.setdefault(_shared_corner_key(g, cid), []).append(rr)
    return per


def repeated_part_px(per_corner: dict[CornerKey, list[FloatArray]], options: BAOptions
                     ) -> dict[str, float]:  # fmt: skip
    """Repeated part ``s`` [px, per axis] of the corner errors per ``"camera|class"``, from
    the residuals of each corner over its views (:func:`residuals_per_corner`).

    For each corner seen in ``n_k >= min_views_for_shared`` views, the mean ``m_k`` of its
    residuals over the views has ``E|m_k|^2 / 2 = s^2 + sigma_k^2 / n_k`` with ``sigma_k^2``
    the spread about that mean (per axis, unbiased), so

    .. math::  s^2 = \\max\\Big(0, \\operatorname{mean}_k \\big(|m_k|^2 / 2 -
               \\hat\\sigma_k^2 / n_k\\big)\\Big).

    The camera and body poses absorb part of a repeated error, so ``s`` is a lower bound.
    A class with fewer than ``min_corners_for_shared`` such corners gets ``s = 0``.
    """
    terms: dict[str, list[float]] = {}
    for (key, _, _), rs in per_corner.items():
        n = len(rs)
        if n < max(options.min_views_for_shared, 2):
            continue
        a = np.asarray(rs)
        mean = a.mean(axis=0)
        spread2 = float(np.sum((a - mean) ** 2)) / (2.0 * (n - 1))
        terms.setdefault(key, []).append(0.5 * float(mean @ mean) - spread2 / n)
    return {
        key: float(np.sqrt(max(float(np.mean(t)), 0.0))) if len(t) >= options.min_corners_for_shared
        else 0.0
        for key, t in terms.items()
    }


def shared_bias_px(problem: BAProblem, residuals: list[FloatArray],
                   masks: list[NDArray[np.bool_]], options: BAOptions) -> dict[str, float]:
    """Repeated part ``s`` [px, per axis] of the corner errors, per ``"camera|class"`` of
    ``options.shared_bias_classes``, from the residuals (n, 2) of the inlier corners
    (:func:`repeated_part_px` of :func:`residuals_per_corner`)."""
    return repeated_part_px(residuals_per_corner(problem, residuals, masks, options), options)


def corner_view_counts(problem: BAProblem, per_corner: dict[CornerKey, list[FloatArray]],
                       options: BAOptions) -> list[FloatArray]:
    """Per group (n,): how many inlier views its camera has of each of its corners (the same
    corner of the same board over the frames, :func:`residuals_per_corner`) for the groups of
    ``options.shared_bias_classes``; 0 elsewhere."""
    return [
        np.array([len(per_corner.get(_shared_corner_key(g, c), ())) for c in g.corner_ids],
                 dtype=float)
        if _shares_bias(g, options) else np.zeros(len(g.corner_ids))
        for g in problem.groups
    ]


def corner_sigmas(group: ObservationGroup, sigma_class_px: float, w: FloatArray,
                  n_views: FloatArray, shared_px: float, options: BAOptions) -> FloatArray:
    """Noise [px] (2 n,) of a group's corners, interleaved ``(u, v)``: the class's noise
    ``sigma_class_px`` (with the static floor, :func:`group_sigma_px`) over the Huber weights
    ``w`` (n,), and ``n_views * shared_px^2`` (:func:`shared_bias_px`, ``n_views`` (n,) from
    :func:`corner_view_counts`) added in quadrature."""
    s_g = group_sigma_px(group, sigma_class_px, options)
    var = s_g**2 / np.maximum(w, 1e-12) + n_views * shared_px**2
    return np.repeat(np.sqrt(var), 2)


def _solve_round(
    problem: BAProblem,
    weights: list[FloatArray],
    masks: list[NDArray[np.bool_]],
    sigma: dict[str, float],
    values0: gtsam.Values,
    keys: _Keys,
    options: BAOptions,
    shared: tuple[list[FloatArray], dict[str, float]] | None = None,
    points: tuple[list[bool], float] | None = None,
    extra: MotionVariables | None = None,
) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values, int]:
    """One weighted solve. ``shared``: per group the view counts of its corners
    (:func:`corner_view_counts`) and the repeated error per ``"camera|class"``
    (:func:`shared_bias_px`) [px]. ``points``: inlier surveyed-point views and
    their estimated noise [px] (:func:`cdpr_calib.survey_points.estimate_points_sigma_px`).
    ``extra``: the time-offset, board-twist and board-scale variables
    (:class:`cdpr_calib.ba_motion.MotionVariables`)."""
    graph = gtsam.NonlinearFactorGraph()
    for i, (g, w, m) in enumerate(zip(problem.groups, weights, masks, strict=True)):
        if m.sum() < 1:
            continue
        fkeys = [keys.cam[g.camera]]
        body_const = None
        if g.body == BASE_BODY:
            body_const = np.eye(4)
        else:
            fkeys.append(keys.body[g.body])
        intr_const = None
        if g.camera in problem.fixed_intrinsics:
            intr_const = problem.intrinsics[g.camera]
        else:
            fkeys.append(keys.intr[g.camera])
        n_views = shared[0][i][m] if shared is not None else np.zeros(int(m.sum()))
        s_shared = shared[1].get(_noise_key(g), 0.0) if shared is not None else 0.0
        sig = corner_sigmas(g, sigma[_noise_key(g)], w[m], n_views, s_shared, options)
        noise = gtsam.noiseModel.Diagonal.Sigmas(sig)
        ek = extra.group_keys(g) if extra is not None else (None, None, None)
        if extra is not None and ek != (None, None, None):
            tkeys, err = timed_error(g, m, fkeys[0], None if body_const is not None else fkeys[1],
                                     None if intr_const is not None else fkeys[-1], ek,
                                     body_const, intr_const, problem.lens_of(g.camera),
                                     extra.stamp_delta(g))
            graph.add(gtsam.CustomFactor(noise, tkeys, err))
            continue
        graph.add(
            gtsam.CustomFactor(noise, fkeys, _make_error(g, m, fkeys, body_const, intr_const,
                                                         problem.lens_of(g.camera)))
        )
    if extra is not None:
        extra.add_factors(graph, keys.body)
    for cam, s in problem.intrinsics_prior_sigma.items():
        if cam in problem.fixed_intrinsics:
            continue
        graph.add(
            gtsam.PriorFactorVector(
                keys.intr[cam], problem.intrinsics[cam], gtsam.noiseModel.Diagonal.Sigmas(s)
            )
        )
    add_point_factors(graph, problem, keys, sigma, points[0] if points else None,
                      options.static_sigma_floor_px, points[1] if points else 0.0)
    for cam, cov in problem.extrinsics_prior_cov.items():
        graph.add(gtsam.PriorFactorPose3(keys.cam[cam], _pose3(problem.T_base_cam[cam]),
                                         gtsam.noiseModel.Gaussian.Covariance(cov)))
    jp = problem.extrinsics_prior_joint
    if jp is not None:
        graph.add(joint_prior_factor([keys.cam[c] for c in jp.cameras],
                                     [problem.T_base_cam[c] for c in jp.cameras], jp.cov_right))
    for body, (T_prior, cov) in problem.body_prior.items():
        if body in keys.body:
            graph.add(gtsam.PriorFactorPose3(keys.body[body], _pose3(T_prior),
                                             gtsam.noiseModel.Gaussian.Covariance(cov)))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(options.max_iterations)
    params.setRelativeErrorTol(1e-12)
    params.setAbsoluteErrorTol(1e-12)
    params.setlambdaUpperBound(1e12)
    opt = gtsam.LevenbergMarquardtOptimizer(graph, values0, params)
    result = opt.optimize()
    return graph, result, int(opt.iterations())


def _robust_sigmas(
    problem: BAProblem,
    norms: list[FloatArray],
    masks: list[NDArray[np.bool_]],
    previous: dict[str, float],
    opts: BAOptions,
) -> dict[str, float]:
    """Median-based (Rayleigh-scaled) corner noise from the inlier residuals: per camera
    (keys ``camera``) and per camera and body class (keys ``camera|class``, the camera's
    value where the class has too few corners or ``per_class_sigma`` is off)."""
    per: dict[str, list[FloatArray]] = {c: [] for c in problem.cameras}
    per_cls: dict[str, list[FloatArray]] = {}
    for n, m, g in zip(norms, masks, problem.groups, strict=True):
        per[g.camera].append(n[m])
        per_cls.setdefault(_noise_key(g), []).append(n[m])
    allv = np.concatenate([np.concatenate(v) if v else np.zeros(0) for v in per.values()])
    glob = (
        float(np.median(allv) / RAYLEIGH_MEDIAN)
        if allv.size
        else np.median(list(previous.values()))
    )
    glob = max(float(glob), 1e-6)
    out = {}
    for c, v in per.items():
        vals = np.concatenate(v) if v else np.zeros(0)
        if opts.per_camera_sigma and vals.size >= opts.min_corners_for_sigma:
            out[c] = max(float(np.median(vals) / RAYLEIGH_MEDIAN), 1e-6)
        else:
            out[c] = glob
    for key, v in per_cls.items():
        vals = np.concatenate(v)
        cam = key.split("|")[0]
        if opts.per_class_sigma and opts.per_camera_sigma and \
                vals.size >= opts.min_corners_for_sigma:
            out[key] = max(float(np.median(vals) / RAYLEIGH_MEDIAN), 1e-6)
        else:
            out[key] = out[cam]
    return out


def _point_weights(problem: BAProblem, values: gtsam.Values, keys: _Keys,
                   T_c: dict[str, FloatArray], intr: dict[str, FloatArray],
                   sigma: dict[str, float], previous: tuple[list[bool], float],
                   opts: BAOptions) -> tuple[list[bool], float]:
    """The surveyed-point views' noise [px] estimated from the residuals of the previous
    inliers, and the views whose residual is within ``reject_k`` of their noise
    (:func:`cdpr_calib.survey_points.point_sigma_px`, not below ``reject_min_px``)."""
    points = {p: np.asarray(values.atPoint3(k), dtype=float) for p, k in keys.point.items()}
    res = point_residuals(problem, T_c, intr, points)
    # each point's 3 coordinates are fitted, mostly by its survey prior: few dof are lost
    s_pts = estimate_points_sigma_px(res, previous[0])
    masks = [
        bool(np.linalg.norm(r) <= max(opts.reject_k * point_sigma_px(
            sigma[o.camera], opts.static_sigma_floor_px, s_pts), opts.reject_min_px))
        for o, r in zip(problem.point_observations, res, strict=True)
    ]
    return masks, s_pts


def _unpack(
    problem: BAProblem, values: gtsam.Values, keys: _Keys
) -> tuple[dict[str, FloatArray], dict[str, FloatArray], dict[BodyKey, FloatArray]]:
    T_base_cam = {c: values.atPose3(keys.cam[c]).matrix() for c in problem.cameras}
    intr = {
        c: (
            problem.intrinsics[c].copy()
            if c in problem.fixed_intrinsics
            else np.asarray(values.atVector(keys.intr[c]), dtype=float).copy()
        )
        for c in problem.cameras
    }
    bodies = {b: values.atPose3(k).matrix() for b, k in keys.body.items()}
    return T_base_cam, intr, bodies


def bundle_adjust(
    problem: BAProblem,
    options: BAOptions | None = None,
    progress: Callable[[str], None] | None = None,
) -> BAResult:
    """Solve the bundle adjustment with robust reweighting and outlier rejection.

    Parameters
    ----------
    problem : BAProblem
        Observations and initial values.
    options : BAOptions, optional
    progress : callable, optional
        Called with a short status line after every round.

    Returns
    -------
    BAResult

    Raises
    ------
    BundleAdjustmentError
        No gauge, missing initial values, or a singular final problem (names the camera).
    """
    t0 = time.perf_counter()
    opts = options or BAOptions()
    check_problem(problem)
    notes: list[str] = []
    dropped: list[ObservationGroup] = []
    full_problem = problem
    if opts.drop_uninformative_views:
        problem, dropped = _without_uninformative_views(problem)
        if dropped:
            notes.append(dropped_views_warning(dropped))
    bodies_used = sorted({g.body for g in problem.groups if g.body != BASE_BODY})
    points_used = tuple(sorted({o.point for o in problem.point_observations}))
    keys = _Keys(problem.cameras, bodies_used, points_used)
    values = gtsam.Values()
    for c in problem.cameras:
        values.insert(keys.cam[c], _pose3(problem.T_base_cam[c]))
        if c not in problem.fixed_intrinsics:
            values.insert(keys.intr[c], np.asarray(problem.intrinsics[c], dtype=float))
    for b in bodies_used:
        values.insert(keys.body[b], _pose3(problem.body_poses[b]))
    for p in points_used:
        values.insert(keys.point[p], np.asarray(problem.survey_points[p][0], dtype=float))
    pts_w: tuple[list[bool], float] = ([True] * len(problem.point_observations), 0.0)
    try:
        extra = MotionVariables(problem, bodies_used)
    except ValueError as exc:
        raise BundleAdjustmentError(str(exc)) from None
    extra.insert_initial(values, problem)

    masks = [np.ones(len(g.pixels), dtype=bool) for g in problem.groups]
    weights = [np.ones(len(g.pixels)) for g in problem.groups]
    sigma = {c: opts.sigma_px_init for c in problem.cameras}
    sigma.update({_noise_key(g): opts.sigma_px_init for g in problem.groups})
    total_iter = 0
    graph: gtsam.NonlinearFactorGraph | None = None
    rounds = 0
    residuals: list[FloatArray] = []
    shared: tuple[list[FloatArray], dict[str, float]] | None = None
    for rounds in range(1, opts.max_rounds + 1):  # noqa: B007
        graph, values, it = _solve_round(problem, weights, masks, sigma, values, keys, opts,
                                         shared, pts_w, extra)
        total_iter += it
        T_c, intr, bodies = _unpack(problem, values, keys)
        residuals = _residuals(problem, T_c, intr, bodies, extra.unpack(values))
        norms = [np.linalg.norm(r, axis=1) for r in residuals]
        new_sigma = _robust_sigmas(problem, norms, masks, sigma, opts)
        thr = {c: max(opts.reject_k * s, opts.reject_min_px) for c, s in new_sigma.items()}
        pts_w = _point_weights(problem, values, keys, T_c, intr, new_sigma, pts_w, opts)
        new_masks = [n <= thr[_noise_key(g)] for n, g in zip(norms, problem.groups, strict=True)]
        new_weights = [
            np.minimum(1.0, opts.huber_k * new_sigma[_noise_key(g)] / np.maximum(n, 1e-12))
            for n, g in zip(norms, problem.groups, strict=True)
        ]
        changed = sum(int((a != b).sum()) for a, b in zip(masks, new_masks, strict=True))
        sigma_change = max(abs(new_sigma[c] - sigma[c]) / sigma[c] for c in sigma)
        wchange = max(
            (
                float(np.max(np.abs(a - b)))
                for a, b in zip(weights, new_weights, strict=True)
                if a.size
            ),
            default=0.0,
        )
        if progress is not None:
            n_rej = sum(int((~m).sum()) for m in new_masks)
            s_med = float(np.median([new_sigma[c] for c in problem.cameras]))
            progress(
                f"round {rounds}: sigma {s_med:.4f} px (median over cameras), rejected {n_rej}, "
                f"LM iterations {it}"
            )
        per_corner = residuals_per_corner(problem, residuals, new_masks, opts)
        new_shared = repeated_part_px(per_corner, opts)
        shared_change = max(
            (abs(v - (shared[1] if shared else {}).get(k, 0.0)) / max(v, 1e-4)
             for k, v in new_shared.items()),
            default=0.0,
        )
        masks, weights, sigma = new_masks, new_weights, new_sigma
        shared = (corner_view_counts(problem, per_corner, opts), new_shared)
        if changed == 0 and sigma_change < 1e-2 and wchange < 2e-2 and shared_change < 5e-2 \
                and rounds > 1:
            break
    # Final solve with the converged weights so that the covariance belongs to this problem.
    graph, values, it = _solve_round(problem, weights, masks, sigma, values, keys, opts,
                                     shared, pts_w, extra)
    total_iter += it
    T_c, intr, bodies = _unpack(problem, values, keys)
    motion = extra.unpack(values)
    residuals = _residuals(problem, T_c, intr, bodies, motion)
    points = {p: np.asarray(values.atPoint3(k), dtype=float) for p, k in keys.point.items()}
    p_res = point_residuals(problem, T_c, intr, points)
    # each point's prior adds as many observations as the point has unknowns: they cancel
    point_masks, sigma_pts = pts_w
    n_obs = 2 * sum(int(m.sum()) for m in masks) + 2 * sum(point_masks)
    n_par = 6 * len(problem.cameras) + 6 * len(bodies_used)
    n_par += sum(problem.lens_of(c).n_intrinsics for c in problem.cameras
                 if c not in problem.fixed_intrinsics)
    n_par += extra.n_params
    # The variance factor scales the per-view noise: chi2 of the weighted residuals without the
    # repeated part (which hardly shows in the residuals: it is common to a corner's views).
    chi2 = sum(
        float(np.sum(w[m] * np.sum(r[m] ** 2, axis=1)))
        / group_sigma_px(g, sigma[_noise_key(g)], opts) ** 2
        for g, r, w, m in zip(problem.groups, residuals, weights, masks, strict=True)
    )
    chi2 += sum(float(r @ r) / point_sigma_px(sigma[o.camera], opts.static_sigma_floor_px,
                                              sigma_pts) ** 2
                for o, r, m in zip(problem.point_observations, p_res, point_masks, strict=True)
                if m)
    dof = max(n_obs - n_par, 1)
    variance_factor = float(chi2 / dof)

    cov_cam: dict[str, FloatArray] = {}
    cov_pts: dict[str, FloatArray] = {}
    cov_intr: dict[str, FloatArray] = {}
    cov_joint = np.zeros((0, 0))
    joint_cameras: list[tuple[str, int]] = []
    cov_scale = variance_factor if opts.scale_covariance else 1.0
    if opts.compute_covariance:
        marg = _marginals(problem, graph, values, keys, extra, notes, opts.min_tie_corners)
        for c in problem.cameras:
            try:
                cov_cam[c] = cov_scale * marg.marginalCovariance(keys.cam[c])
                if c in problem.fixed_intrinsics:
                    n_i = problem.lens_of(c).n_intrinsics
                    cov_intr[c] = np.zeros((n_i, n_i))
                else:
                    cov_intr[c] = cov_scale * marg.marginalCovariance(keys.intr[c])
            except RuntimeError as exc:
                raise BundleAdjustmentError(f"{c}: covariance unavailable ({exc})") from exc
        cov_pts = {p: cov_scale * marg.marginalCovariance(k) for p, k in keys.point.items()}
        sig_dt, sig_s = extra.sigmas(marg, cov_scale)
        if opts.joint_covariance:
            cov_joint, joint_cameras = joint_camera_covariance(problem, marg, keys, cov_scale)
    else:
        sig_dt, sig_s = {}, {}
    notes.extend(_weak_tie_notes(problem, T_c, cov_cam, opts.min_tie_corners))
    groups, inliers = problem.groups, masks
    if dropped:  # their residuals, each body fitted to the solved camera (as the joint BA would)
        lone_res, lone_masks, lone_bodies = _fit_lone_views(full_problem, dropped, T_c, opts)
        groups, residuals = [*groups, *dropped], [*residuals, *lone_res]
        inliers = [*masks, *lone_masks]
        bodies = {**bodies, **lone_bodies}
    return BAResult(
        T_base_cam=T_c,
        intrinsics=intr,
        body_poses=bodies,
        cov_T_base_cam=cov_cam,
        cov_intrinsics=cov_intr,
        sigma_px=float(np.median([sigma[c] for c in problem.cameras])),
        sigma_px_per_camera={c: sigma[c] for c in problem.cameras},
        sigma_px_per_class={k: v for k, v in sigma.items() if "|" in k},
        shared_bias_px=dict(shared[1]) if shared is not None else {},
        variance_factor=variance_factor,
        residuals=residuals,
        inliers=inliers,
        groups=groups,
        rounds=rounds,
        iterations=total_iter,
        runtime_s=time.perf_counter() - t0,
        points=points,
        cov_points=cov_pts,
        point_residuals=p_res,
        point_inliers=list(point_masks),
        sigma_px_points=sigma_pts,
        time_offset_s=motion.offset_s,
        sigma_time_offset_s=sig_dt,
        time_reference_camera=extra.reference,
        board_scale=motion.scale,
        sigma_board_scale=sig_s,
        twists=motion.twist,
        cov_joint=cov_joint,
        joint_cameras=joint_cameras,
        warnings=notes,
        dropped_groups=dropped,
    )


def _without_uninformative_views(problem: BAProblem
                                 ) -> tuple[BAProblem, list[ObservationGroup]]:  # fmt: skip
    """``problem`` without the views of :func:`cdpr_calib.ba_information.uninformative_views`
    (and without their bodies' initial poses), and the views left out."""
    drop = set(uninformative_views(problem))
    if not drop:
        return problem, []
    kept = [g for i, g in enumerate(problem.groups) if i not in drop]
    alone = sorted({problem.groups[i].camera for i in drop} - {g.camera for g in kept}
                   - {o.camera for o in problem.point_observations})
    if alone:
        c = alone[0]
        raise BundleAdjustmentError(
            f"{c} only sees boards that no other camera and no survey holds "
            f"({tie_text([g for g in problem.groups if g.camera == c])}): its pose is not tied "
            "to the base frame")
    bodies = {g.body for g in kept}
    out = replace(problem, groups=kept,
                  body_poses={b: T for b, T in problem.body_poses.items() if b in bodies})
    return out, [problem.groups[i] for i in sorted(drop)]


def _fit_lone_views(problem: BAProblem, lone: list[ObservationGroup],
                    T_base_cam: dict[str, FloatArray], opts: BAOptions
                    ) -> tuple[list[FloatArray], list[NDArray[np.bool_]],
                               dict[BodyKey, FloatArray]]:  # fmt: skip
    """Residuals, inlier masks and body poses of the views left out of the bundle adjustment
    (:func:`_without_uninformative_views`): each body's pose fitted to its views with the
    camera held where the bundle adjustment put it (a prior it cannot move: the views carry
    no information on it), with the same robust reweighting, so that the cameras' residual
    statistics and the report still show them."""
    cams = sorted({g.camera for g in lone})
    sub = BAProblem(
        cams, {c: problem.intrinsics[c] for c in cams}, {c: T_base_cam[c] for c in cams},
        {g.body: problem.body_poses[g.body] for g in lone}, lone,
        fixed_intrinsics=set(cams), lens={c: problem.lens.get(c, RADTAN) for c in cams},
        extrinsics_prior_cov={c: 1e-12 * np.eye(6) for c in cams})
    res = bundle_adjust(sub, replace(opts, compute_covariance=False,
                                     drop_uninformative_views=False, min_tie_corners=0))
    return res.residuals, res.inliers, res.body_poses


def _key_labels(problem: BAProblem, keys: _Keys, extra: MotionVariables) -> dict[int, str]:
    """Readable names of the problem's GTSAM keys (for messages)."""
    out = {k: f"{c} pose" for c, k in keys.cam.items()}
    out.update({k: f"{c} intrinsics" for c, k in keys.intr.items()})
    out.update({k: f"{body_label(b)} pose" for b, k in keys.body.items()})
    out.update({k: f"point {p}" for p, k in keys.point.items()})
    out.update({k: f"{body_label(b)} twist" for b, k in extra.k_twist.items()})
    out.update({k: f"{c} time offset" for c, k in extra.k_offset.items()})
    out.update({k: f"{b} scale" for b, k in extra.k_scale.items()})
    return out


def _marginals(problem: BAProblem, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
               keys: _Keys, extra: MotionVariables, notes: list[str], min_tie_corners: int
               ) -> MarginalsLike:  # fmt: skip
    """``gtsam.Marginals`` of the final problem; where its sparse Cholesky gives up, the dense
    fallback :class:`cdpr_calib.ba_information.DenseMarginals` (with a note in ``notes``).

    Raises
    ------
    BundleAdjustmentError
        The information matrix is singular (names the variables of its null directions and
        the weakly tied cameras with their views), or too large for the fallback.
    """
    try:
        return gtsam.Marginals(graph, values)
    except RuntimeError as exc:
        labels = _key_labels(problem, keys, extra)
        near = re.search(r"Symbol: ([A-Za-z])(\d+)", str(exc))
        first = "near the " + labels.get(gtsam.symbol(near[1], int(near[2])), near[0]) \
            if near else type(exc).__name__
        try:
            dense = DenseMarginals(graph, values, labels)
        except SingularInformation as sing:
            weak = weak_ties(problem.cameras, problem.groups, problem.body_prior,
                             min_tie_corners)
            ties = " ".join(weak_tie_warning(c, g, None, None) + "." for c, g in weak.items())
            raise BundleAdjustmentError(
                f"the final problem is singular (a camera or board pose is not constrained): "
                f"{sing}. {ties}".strip()) from exc
        except ValueError as big:
            raise BundleAdjustmentError(
                f"the final problem is singular or too badly conditioned for GTSAM's "
                f"Cholesky (it gave up {first}), and {big}") from exc
    notes.append(
        f"GTSAM's sparse Cholesky gave up on the final problem ({first}); its covariances come "
        f"from the dense information matrix instead (eigen-decomposition: not singular, "
        f"condition number {dense.condition:.1e} once scaled to unit diagonal): a camera is "
        "badly tied to the others")
    return dense


def _weak_tie_notes(problem: BAProblem, T_base_cam: dict[str, FloatArray],
                    cov_cam: dict[str, FloatArray], min_corners: int) -> list[str]:
    """One warning per weakly tied camera (:func:`cdpr_calib.ba_information.weak_ties`), with
    its position 1-sigma [mm] (largest axis, base frame) where the covariance is known."""
    weak = weak_ties(problem.cameras, problem.groups, problem.body_prior, min_corners)
    if not weak:
        return []
    sig = {}
    for c, cov in cov_cam.items():
        R = T_base_cam[c][:3, :3]
        sig[c] = 1e3 * float(np.sqrt(np.max(np.linalg.eigvalsh(R @ cov[3:, 3:] @ R.T))))
    med = float(np.median(list(sig.values()))) if sig else None
    return [weak_tie_warning(c, g, sig.get(c), med if c in sig else None)
            for c, g in weak.items()]


def joint_camera_covariance(problem: BAProblem, marg: MarginalsLike, keys: _Keys,
                            scale: float) -> tuple[FloatArray, list[tuple[str, int]]]:
    """Joint marginal covariance of every camera's ``(xi_cam, intrinsics)`` (see
    :attr:`BAResult.cov_joint`) from GTSAM's ``jointMarginalCovariance`` over the camera
    keys, times ``scale``; fixed intrinsics get zero rows and columns."""
    layout = [(c, problem.lens_of(c).n_intrinsics) for c in problem.cameras]
    blocks: list[tuple[int, int]] = []  # (key, offset) of each variable in the output
    off = 0
    for c, n_i in layout:
        blocks.append((keys.cam[c], off))
        if c not in problem.fixed_intrinsics:
            blocks.append((keys.intr[c], off + 6))
        off += 6 + n_i
    try:
        jm = marg.jointMarginalCovariance(gtsam.KeyVector([k for k, _ in blocks]))
    except RuntimeError as exc:
        raise BundleAdjustmentError(f"joint camera covariance unavailable ({exc})") from exc
    out = np.zeros((off, off))
    for ka, oa in blocks:
        for kb, ob in blocks:
            blk = np.asarray(jm.at(ka, kb), dtype=float)
            out[oa: oa + blk.shape[0], ob: ob + blk.shape[1]] = blk
    out = 0.5 * (out + out.T)
    return scale * out, layout


def pose_error(T_est: FloatArray, T_true: FloatArray) -> FloatArray:
    """Error ``xi = Log(T_est^-1 T_true)`` (6,) in GTSAM's chart ``(omega, v)``, matching the
    covariance of :attr:`BAResult.cov_T_base_cam`."""
    return np.asarray(_pose3(T_est).localCoordinates(_pose3(T_true)), dtype=float)


__all__ = [
    "BAOptions",
    "BAProblem",
    "BAResult",
    "BundleAdjustmentError",
    "ObservationGroup",
    "bundle_adjust",
    "check_problem",
    "noise_class",
    "pose_error",
    "rotation_translation_error",
    "transform_points",
]
