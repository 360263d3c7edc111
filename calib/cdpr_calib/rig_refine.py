"""Rig refinement from the platform's own motion (continuous calibration).

During operation every frame set shows the platform target, a rigid body of known geometry,
to several pose cameras at once. A window of such frames is a bundle adjustment over the
cameras' ``T_base_cam`` (and optionally their intrinsics) and one platform pose per frame,
solved with the machinery of :mod:`cdpr_calib.ba_problem` (same factors, robust reweighting,
per-camera noise, repeated-error model, marginal covariances). The calibration's result is
the prior: each camera's ``T_base_cam`` with its ``cov_T_base_cam`` from ``rig.yaml`` (and,
when the intrinsics are refined, their ``cov_intrinsics`` diagonal), so that a few frames cannot
pull the rig away.

Gauge
-----
Platform views alone cannot see the base frame: moving every camera and every platform pose by
one rigid motion leaves all the projections unchanged (the target's known size fixes the
scale). These 6 degrees of freedom are held by the prior alone; :func:`common_motion_sigma`
gives their 1-sigma (from the priors, which the data leave untouched), i.e. the floor of the
platform pose error that refinement cannot remove. What the data do correct is the cameras'
disagreement with each other.

Cross-camera correlations: a calibrated rig carries the cameras' joint covariance
(:attr:`Rig.joint_covariance`, ``rig_covariance.npz`` beside ``rig.yaml``). When it does, the
prior of the refined cameras is their joint marginal, one GTSAM factor over all of them
(:mod:`cdpr_calib.joint_prior`): the shared error of the calibration (the common motion its
boards left) is counted once, and what the data say about one camera reaches the others
through the correlations. Cameras the joint covariance does not cover (or every camera, for a
rig with per-camera covariances only, or with ``RefineOptions.joint_prior`` off) get their own
``PriorFactorPose3`` (block-diagonal). The refined rig carries the posterior's joint
covariance of the refined cameras (extrinsics from GTSAM's joint marginal; intrinsics that were
not refined keep their own covariance, without cross terms), so that it is itself a valid
prior; the cameras' ``cov_T_base_cam`` are its diagonal blocks.

Fixed boards
------------
The surveyed boards of the calibration (``targets.yaml`` ``fixed``, known ``T_base_board``)
stay where they are during operation. Their corners seen in the window's frames
(``fixed_views``) are exactly the base-frame information platform views lack: with them the
common rigid motion is observed too. A static camera sees a fixed board identically in every
frame, so its views of one board are merged into one (median pixel per corner,
:func:`cdpr_calib.observations.merge_static_detections`) that carries the BA's static noise
floor (``BAOptions.static_sigma_floor_px``: the detector's repeated bias, which no number of
frames averages out). A camera that sees fixed boards but not the platform (a cable stereo
camera and its pulley plate) is refined from them alone (``RefineOptions.fixed_only_cameras``).

Caveat: when the calibration already used the same views of the same boards, their repeated
bias is in the prior as well, and the refinement counts it a second time (the prior stores no
such correlation); what is new in operation is the average over more frames, the boards the
calibration did not see well, and light and occlusion that differ.

Cameras that see neither the platform nor a fixed board in the window are not variables: they
keep their calibrated pose and covariance.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from cdpr_core.geometry import cov_base_from_body, cov_body_from_base, skew
from cdpr_core.types import FloatArray, IntArray

from .ba_problem import (
    BAOptions,
    BAProblem,
    BAResult,
    BundleAdjustmentError,
    ObservationGroup,
    bundle_adjust,
    group_sigma_px,
)
from .camera_model import CameraModel
from .joint_prior import JointExtrinsicsPrior, joint_cov_right_from_base
from .observations import BASE_BODY, BoardDetection, TargetLayout, merge_static_detections
from .projection import K_dist_to_intrinsics, intrinsics_to_K_dist, observation_jacobians
from .rig_covariance import RigCovariance
from .rig_io import Rig

PLATFORM_BOARD = "platform"
"""Board name of the platform target's corners in the refinement's observation groups."""


class RigRefineError(ValueError):
    """The refinement cannot be posed (no covariance in the rig, no platform views...)."""


@dataclass
class PlatformView:
    """The platform target's corners seen by one camera in one frame.

    Attributes
    ----------
    camera : str
    frame_id : int
    corner_ids : (n,) int
        Target-wide corner ids (the same physical corner has the same id in every camera).
    p_platform : (n, 3)
        Corners in the platform frame [m].
    pixels : (n, 2)
        Detected corners [px], OpenCV convention.
    """

    camera: str
    frame_id: int
    corner_ids: IntArray
    p_platform: FloatArray
    pixels: FloatArray


@dataclass
class RefineOptions:
    """Settings of :func:`refine_rig`.

    Attributes
    ----------
    refine_intrinsics : bool
        Also refine the 9 intrinsics of the observed cameras, with the diagonal of their
        ``cov_intrinsics`` as prior (cameras without one keep theirs fixed).
    min_corners : int
        A view with fewer corners is left out (a fixed board's merged view too).
    fixed_only_cameras : bool
        Refine the cameras that see fixed boards but not the platform (from those boards and
        their prior); else they are held.
    joint_prior : bool
        Use the rig's joint covariance (:attr:`Rig.joint_covariance`) as one joint prior over
        the refined cameras it covers; off: per-camera priors from ``cov_T_base_cam`` only.
    ba : BAOptions
        Solver settings (robust reweighting, noise model); the covariances are not scaled by
        the variance factor (the corner noise is estimated, the prior is known).
    """

    refine_intrinsics: bool = False
    min_corners: int = 4
    fixed_only_cameras: bool = True
    joint_prior: bool = True
    ba: BAOptions = field(
        default_factory=lambda: BAOptions(sigma_px_init=0.2, scale_covariance=False))


@dataclass
class RefineResult:
    """Outcome of :func:`refine_rig`.

    Attributes
    ----------
    rig : Rig
        The refined rig (refined cameras with their posterior ``T_base_cam`` and marginal
        covariance; the others unchanged), metadata ``refinement`` added.
    refined : list[str]
        Cameras that were variables.
    held_by_prior : list[str]
        Cameras without platform views in the window (unchanged).
    platform_poses : dict[int, (4, 4)]
        Refined ``T_base_platform`` per frame.
    ba : BAResult
    gauge_sigma : dict[str, float]
        1-sigma of the common rigid motion of the platform cameras (:func:`common_motion_sigma`)
        at the mean platform position: ``rot_deg`` and ``trans_mm`` (largest axis); from the
        priors alone (unobservable) without fixed-board views, with their information added
        when there are some.
    fixed_boards : dict[str, list[str]]
        Per camera, the fixed boards whose merged view entered the refinement.
    joint_prior_cameras : the cameras whose prior was the rig's joint covariance (empty:
        per-camera priors only).
    cov_joint_base : (6 k, 6 k)
        Posterior joint covariance of the refined cameras' extrinsics (order of ``refined``),
        base-frame convention of ``cov_T_base_cam`` per camera.
    """

    rig: Rig
    refined: list[str]
    held_by_prior: list[str]
    platform_poses: dict[int, FloatArray]
    ba: BAResult
    gauge_sigma: dict[str, float]
    fixed_boards: dict[str, list[str]] = field(default_factory=dict)
    joint_prior_cameras: list[str] = field(default_factory=list)
    cov_joint_base: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))

    def summary(self) -> dict[str, Any]:
        """JSON-ready figures: per refined camera the change (deg, mm), the prior and
        posterior 1-sigma (largest axis), RMS and noise; the gauge; solver figures."""
        cams: dict[str, Any] = {}
        for name in self.refined:
            cams[name] = dict(self.rig.camera(name).extra.get("refinement", {}))
        return {
            "frames": len(self.platform_poses),
            "refined_cameras": list(self.refined),
            "held_by_prior": list(self.held_by_prior),
            "cameras": cams,
            "gauge_held_by_prior": dict(self.gauge_sigma) if not self.fixed_boards else None,
            "common_motion_sigma": dict(self.gauge_sigma),
            "fixed_boards": {c: list(b) for c, b in self.fixed_boards.items()},
            "joint_prior_cameras": list(self.joint_prior_cameras),
            "sigma_px": self.ba.sigma_px,
            "variance_factor": self.ba.variance_factor,
            "rounds": self.ba.rounds,
            "runtime_s": self.ba.runtime_s,
        }


cov_right_from_base = cov_body_from_base
"""Base-frame left-perturbation covariance ``(dtheta, dt)`` of :class:`CameraModel` (6, 6) ->
GTSAM's right-perturbation chart ``(omega, v)`` in the camera frame
(:func:`cdpr_core.geometry.cov_body_from_base`)."""

cov_base_from_right = cov_base_from_body
"""Inverse of :func:`cov_right_from_base` (:func:`cdpr_core.geometry.cov_base_from_body`)."""


def common_motion_basis(centres_base: FloatArray, p_ref_base: FloatArray) -> FloatArray:
    """How a common rigid motion ``(omega, v)`` of the rig about ``p_ref_base`` (3,) moves each
    camera: (6 k, 6), per camera ``dtheta_i = omega``, ``dt_i = v - [t_i - p_ref]x omega``
    (base-frame convention of ``cov_T_base_cam``; ``centres_base`` (k, 3) the ``t_i`` [m])."""
    c = np.asarray(centres_base, float).reshape(-1, 3)
    G = np.zeros((6 * len(c), 6))
    for i, t in enumerate(c):
        G[6 * i: 6 * i + 6] = np.eye(6)
        G[6 * i + 3: 6 * i + 6, :3] = -skew(t - np.asarray(p_ref_base, float))
    return G


def common_motion_sigma(cameras: list[CameraModel], p_ref_base: FloatArray,
                        extra_info: dict[str, FloatArray] | None = None,
                        joint_cov_base: FloatArray | None = None,
                        ) -> tuple[FloatArray, dict[str, float]]:  # fmt: skip
    """Covariance of the common rigid motion of ``cameras`` that platform views cannot see.

    A rigid motion ``(omega, v)`` of the whole rig (base frame, about ``p_ref_base``) moves
    camera ``i`` by ``dtheta_i = omega``, ``dt_i = v - [t_i - p_ref]x omega`` (the convention of
    ``cov_T_base_cam``; :func:`common_motion_basis` ``G``); its information is the prior's
    information mapped that way, ``G^T L G``, and the data add none. ``L`` is the inverse of
    ``joint_cov_base`` when given (the cameras' joint prior, :mod:`cdpr_calib.joint_prior`),
    else block-diagonal from each camera's ``cov_T_base_cam``. At ``p_ref_base`` (e.g. the
    platform) it is the pose error that the rig's common error leaves after any refinement from
    platform views.

    With ``extra_info`` (per camera a (6, 6) information in the same base-frame convention,
    e.g. :func:`fixed_board_information`) the data that do see the common motion are added:
    the posterior covariance of the common motion when the cameras' relative poses are fixed
    by the platform views (the limit of many frames).

    Parameters
    ----------
    cameras : cameras with ``cov_T_base_cam``.
    p_ref_base : (3,) reference point, base frame [m].
    extra_info : dict[str, (6, 6)], optional
    joint_cov_base : (6 k, 6 k), optional
        Joint prior covariance of ``cameras`` (in that order).

    Returns
    -------
    cov : (6, 6) over ``(omega [rad], v [m])`` at ``p_ref_base``.
    sigma : ``rot_deg`` and ``trans_mm``, the largest axis.
    """
    k = len(cameras)
    if joint_cov_base is not None:
        if np.shape(joint_cov_base) != (6 * k, 6 * k):
            raise RigRefineError(f"joint prior covariance of shape {np.shape(joint_cov_base)} "
                                 f"for {k} cameras")
        L = np.linalg.inv(np.asarray(joint_cov_base, float))
    else:
        L = np.zeros((6 * k, 6 * k))
        for i, c in enumerate(cameras):
            if c.cov_T_base_cam is None:
                raise RigRefineError(f"camera '{c.name}': no cov_T_base_cam in the rig")
            L[6 * i: 6 * i + 6, 6 * i: 6 * i + 6] = np.linalg.inv(c.cov_T_base_cam)
    for i, c in enumerate(cameras):
        if extra_info is not None and c.name in extra_info:
            L[6 * i: 6 * i + 6, 6 * i: 6 * i + 6] += extra_info[c.name]
    G = common_motion_basis(np.array([c.T_base_cam[:3, 3] for c in cameras]), p_ref_base)
    cov = np.asarray(np.linalg.inv(G.T @ L @ G), dtype=np.float64)
    return cov, {
        "rot_deg": float(np.degrees(np.sqrt(np.max(np.linalg.eigvalsh(cov[:3, :3]))))),
        "trans_mm": float(1e3 * np.sqrt(np.max(np.linalg.eigvalsh(cov[3:, 3:])))),
    }


def common_motion_cov_at(cov_origin: FloatArray, p_base: FloatArray) -> FloatArray:
    """Move the covariance (6, 6) of a common rigid motion ``(omega, v)`` about the base origin
    to the point ``p_base`` (3,): ``v_p = v - [p]x omega``. At the platform's origin it is the
    covariance, in the convention of the perception measurement, of the pose error the rig's
    common motion causes."""
    G = np.eye(6)
    G[3:, :3] = -skew(np.asarray(p_base, float))
    return np.asarray(G @ cov_origin @ G.T)


def largest_sigma(cov_base: FloatArray) -> tuple[float, float]:
    """Largest 1-sigma of a ``cov_T_base_cam``: rotation [deg], translation [mm]."""
    rot = float(np.degrees(np.sqrt(np.max(np.linalg.eigvalsh(cov_base[:3, :3])))))
    tr = float(1e3 * np.sqrt(np.max(np.linalg.eigvalsh(cov_base[3:, 3:]))))
    return rot, tr


def _groups(views: list[PlatformView], cams: set[str], min_corners: int
            ) -> list[ObservationGroup]:  # fmt: skip
    out = []
    for v in views:
        if v.camera not in cams:
            raise RigRefineError(f"frame {v.frame_id}: camera '{v.camera}' is not in the rig")
        if len(v.pixels) < min_corners:
            continue
        out.append(ObservationGroup(
            camera=v.camera, body=("platform", str(int(v.frame_id))), frame_id=int(v.frame_id),
            board=PLATFORM_BOARD, corner_ids=np.asarray(v.corner_ids, np.int64),
            p_body=np.asarray(v.p_platform, float), pixels=np.asarray(v.pixels, float)))
    return out


def fixed_groups(detections: list[BoardDetection], points_base: dict[str, FloatArray],
                 cams: set[str], min_corners: int) -> list[ObservationGroup]:
    """Merged views (one per camera and fixed board) of the fixed boards' detections.

    Parameters
    ----------
    detections : per camera and frame, the corners of a fixed board (``board`` a key of
        ``points_base``; ``corner_ids`` rows of its corner array).
    points_base : dict[str, (m, 3)]
        Every corner of each fixed board in the base frame [m] (``T_base_board`` applied).
    cams : the rig's cameras.
    min_corners : a merged view with fewer corners is left out.
    """
    for d in detections:
        if d.camera not in cams:
            raise RigRefineError(f"frame {d.frame_id}: camera '{d.camera}' is not in the rig")
        if d.board not in points_base:
            raise RigRefineError(f"frame {d.frame_id}, camera '{d.camera}': board '{d.board}' "
                                 f"is not a fixed board ({sorted(points_base)})")
        n = len(points_base[d.board])
        if len(d.corner_ids) and (d.corner_ids.min() < 0 or d.corner_ids.max() >= n):
            raise RigRefineError(f"frame {d.frame_id}, camera '{d.camera}': corner id out of "
                                 f"range for fixed board '{d.board}' ({n} corners)")
    layout = TargetLayout(board_points=dict(points_base),
                          fixed={b: np.eye(4) for b in points_base})
    out = []
    for d in merge_static_detections(list(detections), layout):
        if len(d.pixels) < min_corners:
            continue
        _, p_base = layout.points_body(d)
        out.append(ObservationGroup(
            camera=d.camera, body=BASE_BODY, frame_id=int(d.frame_id), board=d.board,
            corner_ids=np.asarray(d.corner_ids, np.int64), p_body=p_base,
            pixels=np.asarray(d.pixels, float), n_views=d.n_views))
    return out


def fixed_board_information(res: BAResult, problem: BAProblem, options: BAOptions
                            ) -> dict[str, FloatArray]:  # fmt: skip
    """Per camera, the information (6, 6) of its fixed-board views about its ``T_base_cam``
    in the base-frame convention of ``cov_T_base_cam`` (``(dtheta, dt)``), at the solution,
    with the noise each inlier corner had in the final solve (class noise, static floor,
    Huber weight from the final residuals)."""
    out: dict[str, FloatArray] = {}
    for g, r, m in zip(res.groups, res.residuals, res.inliers, strict=True):
        if g.body != BASE_BODY or not m.any():
            continue
        s_cls = res.sigma_px_per_class.get(f"{g.camera}|fixed", res.sigma_px_per_camera[
            g.camera])
        s_g = group_sigma_px(g, s_cls, options)
        norms = np.linalg.norm(r[m], axis=1)
        w = np.minimum(1.0, options.huber_k * s_cls / np.maximum(norms, 1e-12))
        T = res.T_base_cam[g.camera]
        _, J_c, _, _ = observation_jacobians(T, np.eye(4), g.p_body[m],
                                             res.intrinsics[g.camera], problem.lens_of(g.camera))
        J = J_c.reshape(-1, 6) * np.repeat(np.sqrt(w) / s_g, 2)[:, None]
        # blockdiag(R, R) is orthogonal: information moves between the charts like covariance
        L = cov_base_from_body(T, J.T @ J)
        out[g.camera] = out.get(g.camera, np.zeros((6, 6))) + L
    return out


def refine_rig(rig: Rig, views: list[PlatformView], platform_poses: dict[int, FloatArray],
               options: RefineOptions | None = None,
               fixed_views: list[BoardDetection] | None = None,
               fixed_points_base: dict[str, FloatArray] | None = None) -> RefineResult:
    """Refine the rig from a window of platform views, with the rig itself as prior.

    Parameters
    ----------
    rig : Rig
        The calibrated rig; every camera seen in ``views`` needs ``cov_T_base_cam`` (and
        ``cov_intrinsics`` for its intrinsics to be refined).
    views : list[PlatformView]
        The platform target's corners per camera and frame.
    platform_poses : dict[int, (4, 4)]
        Initial ``T_base_platform`` per frame (e.g. perception's measurement with ``rig``).
    options : RefineOptions, optional
    fixed_views : list[BoardDetection], optional
        The fixed (surveyed) boards' corners seen in the window's frames, per camera and
        frame; merged per camera and board (:func:`fixed_groups`).
    fixed_points_base : dict[str, (m, 3)], optional
        Every corner of each fixed board in the base frame [m] (needed with ``fixed_views``;
        e.g. :func:`cdpr_calib.targets.corner_points_board` moved by ``T_base_board``).

    Returns
    -------
    RefineResult

    Raises
    ------
    RigRefineError
        A camera without covariance, a view of an unknown camera, a frame without an initial
        pose, no usable view, or a problem the solver cannot handle (message names them).
    """
    opts = options or RefineOptions()
    groups = _groups(views, set(rig.names), opts.min_corners)
    if not groups:
        raise RigRefineError("no platform view with enough corners to refine the rig from")
    missing = sorted({g.frame_id for g in groups if g.frame_id not in platform_poses})
    if missing:
        raise RigRefineError(f"no initial platform pose for frame(s) {missing[:10]}")
    platform_cams = {g.camera for g in groups}
    if fixed_views:
        if fixed_points_base is None:
            raise RigRefineError("fixed-board views given without the boards' corners "
                                 "(fixed_points_base)")
        fgroups = fixed_groups(fixed_views, fixed_points_base, set(rig.names), opts.min_corners)
        if not opts.fixed_only_cameras:
            fgroups = [g for g in fgroups if g.camera in platform_cams]
        groups = groups + fgroups
    seen = {g.camera for g in groups}
    refined = [c for c in rig.names if c in seen]
    held = [c for c in rig.names if c not in seen]
    intr0: dict[str, FloatArray] = {}
    prior_cov: dict[str, FloatArray] = {}
    intr_sigma: dict[str, FloatArray] = {}
    fixed_intr: set[str] = set()
    for name in refined:
        cam = rig.camera(name)
        if cam.cov_T_base_cam is None:
            raise RigRefineError(
                f"camera '{name}': the rig has no cov_T_base_cam (the refinement's prior); "
                "use a rig written by 'cdpr calibrate'")
        intr0[name] = K_dist_to_intrinsics(cam.K, cam.dist)
        prior_cov[name] = cov_right_from_base(cam.T_base_cam, cam.cov_T_base_cam)
        d = None if cam.cov_intrinsics is None else np.sqrt(np.clip(
            np.diag(cam.cov_intrinsics), 0.0, None))
        if opts.refine_intrinsics and d is not None and np.all(d > 0):
            intr_sigma[name] = d
        else:
            fixed_intr.add(name)
    jc = rig.joint_covariance if opts.joint_prior else None
    joint_cams = [c for c in refined if jc is not None and c in jc.cameras]
    joint = None
    if jc is not None and joint_cams:
        joint = JointExtrinsicsPrior(tuple(joint_cams), joint_cov_right_from_base(
            [rig.camera(c).T_base_cam for c in joint_cams], jc.extrinsics(joint_cams)))
        for c in joint_cams:
            del prior_cov[c]
    problem = BAProblem(
        cameras=refined, intrinsics=intr0,
        T_base_cam={c: rig.camera(c).T_base_cam.copy() for c in refined},
        body_poses={("platform", str(int(f))): np.asarray(T, float)
                    for f, T in platform_poses.items()},
        groups=groups, fixed_intrinsics=fixed_intr, intrinsics_prior_sigma=intr_sigma,
        extrinsics_prior_cov=prior_cov, extrinsics_prior_joint=joint)
    try:
        res = bundle_adjust(problem, replace(opts.ba, joint_covariance=True))
    except BundleAdjustmentError as exc:
        raise RigRefineError(f"rig refinement failed: {exc}") from None
    stats = res.camera_stats()
    post = posterior_joint(rig, res)
    cov_ext = post.extrinsics(refined)
    new_cams = []
    for cam in rig.cameras:
        if cam.name not in seen:
            new_cams.append(cam)
            continue
        T = res.T_base_cam[cam.name]
        cov = post.block(cam.name)[:6, :6]
        K, dist = intrinsics_to_K_dist(res.intrinsics[cam.name])
        ang = float(np.degrees(np.linalg.norm(
            _rotvec(cam.T_base_cam[:3, :3].T @ T[:3, :3]))))
        prior_s = largest_sigma(np.asarray(cam.cov_T_base_cam))
        post_s = largest_sigma(cov)
        info = {
            "change_deg": ang,
            "change_mm": float(1e3 * np.linalg.norm(T[:3, 3] - cam.T_base_cam[:3, 3])),
            "prior_sigma_deg": prior_s[0], "prior_sigma_mm": prior_s[1],
            "posterior_sigma_deg": post_s[0], "posterior_sigma_mm": post_s[1],
            "frames": stats[cam.name]["frames"], "corners": stats[cam.name]["corners"],
            "rejected": stats[cam.name]["rejected"], "rms_px": stats[cam.name]["rms_px"],
            "sigma_px": res.sigma_px_per_camera[cam.name],
        }
        extra = dict(cam.extra)
        extra["refinement"] = info
        kw: dict[str, Any] = {"T_base_cam": T, "cov_T_base_cam": cov, "extra": extra}
        if cam.name not in fixed_intr:
            kw.update(K=K, dist=dist, cov_intrinsics=res.cov_intrinsics[cam.name])
        new_cams.append(replace(cam, **kw))
    poses = {int(b[1]): T for b, T in res.body_poses.items()}
    p_mean = np.mean([T[:3, 3] for T in poses.values()], axis=0)
    boards: dict[str, list[str]] = {}
    for g in groups:
        if g.body == BASE_BODY:
            boards.setdefault(g.camera, []).append(g.board)
    pcams = [rig.camera(c) for c in refined if c in platform_cams]
    finfo = fixed_board_information(res, problem, opts.ba) if boards else None
    jprior = None
    if jc is not None and all(c.name in jc.cameras for c in pcams):
        jprior = jc.extrinsics([c.name for c in pcams])
    _, gauge = common_motion_sigma(pcams, p_mean, finfo, jprior)
    cov_cm0, _ = common_motion_sigma(pcams, np.zeros(3), finfo, jprior)
    if boards:
        gauge_text = (
            "base frame observed through the fixed boards "
            f"({', '.join(c + ': ' + '/'.join(b) for c, b in boards.items())}) and held by the "
            "prior; common rigid motion of the platform cameras, 1-sigma at the platform: "
            f"{gauge['rot_deg']:.4f} deg, {gauge['trans_mm']:.3f} mm")
    else:
        gauge_text = (
            "base frame held by the prior: a common rigid motion of the cameras is not "
            "observable from platform views (1-sigma at the platform: "
            f"{gauge['rot_deg']:.4f} deg, {gauge['trans_mm']:.3f} mm)")
    meta = dict(rig.metadata)
    meta["refinement"] = {
        "frames": len(poses), "refined_cameras": refined, "held_by_prior": held,
        "refined_intrinsics": sorted(set(refined) - fixed_intr),
        "fixed_boards": boards,
        "gauge": gauge_text,
        "prior_correlations": (
            f"joint covariance of {', '.join(joint_cams)} (rig_covariance.npz)"
            + (f"; per-camera marginals for {', '.join(sorted(prior_cov))}" if prior_cov
               else "")) if joint_cams else
        "per-camera marginals only (the rig has no joint covariance)",
        "common_motion_cov_base_origin": cov_cm0.tolist(),
        "sigma_px": res.sigma_px, "variance_factor": res.variance_factor,
    }
    meta.pop("joint_covariance", None)
    return RefineResult(Rig(new_cams, meta, post), refined, held, poses, res, gauge, boards,
                        joint_cams, cov_ext)


def posterior_joint(rig: Rig, res: BAResult) -> RigCovariance:
    """The refinement's joint covariance of its cameras in the rig's convention
    (:mod:`cdpr_calib.rig_covariance`): GTSAM's joint marginal (:attr:`BAResult.cov_joint`)
    moved to the base-frame convention; a camera whose intrinsics were not refined keeps its
    own ``cov_intrinsics`` (zeros without one) and no cross terms with them."""
    from .pipeline import joint_rig_covariance

    jc = joint_rig_covariance(res)
    if jc is None:
        raise RigRefineError("the refinement computed no joint covariance")
    cov = jc.cov.copy()
    for c, (o, size) in jc.offsets().items():
        n = size - 6
        if not np.any(res.cov_joint[o + 6: o + size, o + 6: o + size]):
            ci = rig.camera(c).cov_intrinsics
            if ci is not None and np.shape(ci) == (n, n):
                cov[o + 6: o + size, o + 6: o + size] = ci
    return RigCovariance(jc.cameras, jc.n_intrinsics, cov)


def _rotvec(R: FloatArray) -> FloatArray:
    from scipy.spatial.transform import Rotation

    return np.asarray(Rotation.from_matrix(R).as_rotvec())


__all__ = [
    "PLATFORM_BOARD",
    "PlatformView",
    "RefineOptions",
    "RefineResult",
    "RigRefineError",
    "common_motion_basis",
    "common_motion_cov_at",
    "common_motion_sigma",
    "cov_base_from_right",
    "cov_right_from_base",
    "fixed_board_information",
    "fixed_groups",
    "largest_sigma",
    "posterior_joint",
    "refine_rig",
]
