"""Benchmark of rig refinement from platform views (projection-only, no rendering).

A site (the ``cogiro-12`` preset, or :func:`second_site`, a different layout) provides the
true rig and the platform target. A "short calibration" is simulated by drawing every
camera's extrinsics from a calibration covariance around the truth (the drawn rig carries that
covariance, as a ``rig.yaml`` from ``cdpr calibrate`` would); a sequence of platform poses is
projected exactly through the true rig (the target's corners, white Gaussian noise of the
corner sigma). The rig is refined from the sequence (:func:`cdpr_calib.rig_refine.refine_rig`)
and the platform pose is estimated on *other* frames (fresh noise) with the true, the drawn and
the refined rig (:class:`cdpr_perception.pose_fusion.PoseFusion`), so that the figures compare
rigs, not fits to the refinement's own frames.

Short calibration with its joint covariance (the ``*_60frame_calibration`` cases): the rig is
drawn jointly, with the cross-camera correlations, from the Cramér–Rao joint covariance of a
calibration of the site with that many frames (:func:`short_calibration_covariance`,
:func:`draw_rig_joint`); the refinement's prior is that joint covariance; the camera-centre
errors and their covariances are split into the pose cameras' common rigid motion and their
relative geometry (:func:`error_split`).

Fixed boards: the surveyed boards of ``targets.yaml`` that a camera detects by the planner's
proxy (:func:`cdpr_datasets.plan_calib.visible_corners`: squares at least 40 px wide, board
facing the camera within 70 deg, at least 8 corners) are projected in every frame too, with
the corners the platform hides left out (a ray-box test against the platform's box), the
same white noise, and a repeated error of 0.04 px per axis per corner (drawn once per camera,
board and corner: the detector's bias on a view that does not change; the BA's static floor).
Every case is refined twice in the same run, from the platform views alone and with the fixed
boards added, side by side.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from cdpr_calib.camera_model import CameraModel
from cdpr_calib.observations import BoardDetection
from cdpr_calib.rig_covariance import RigCovariance
from cdpr_calib.rig_io import Rig
from cdpr_calib.rig_refine import (
    PlatformView,
    RefineOptions,
    common_motion_cov_at,
    refine_rig,
)
from cdpr_calib.targets import Targets, corner_points_board
from cdpr_core.progress import progress_bar
from cdpr_core.types import FloatArray
from cdpr_perception import synthetic as S
from cdpr_perception.observations import CameraCorners
from cdpr_perception.pose_fusion import PoseFusion, pose_error_base
from cdpr_perception.pose_init import GeneralizedPnP
from cdpr_perception.target_detection import PlatformTarget


def calibration_cov(sigma_rot_deg: float, sigma_mm: float) -> FloatArray:
    """Isotropic ``cov_T_base_cam`` (6, 6): ``sigma_rot_deg`` per rotation axis,
    ``sigma_mm`` per translation axis (base-frame convention of CameraModel)."""
    return np.diag([np.radians(sigma_rot_deg) ** 2] * 3 + [(1e-3 * sigma_mm) ** 2] * 3)


def perturb_camera(cam: CameraModel, xi_base: FloatArray) -> CameraModel:
    """``cam`` moved by ``xi_base = (dtheta, dt)`` (6,) in the base frame: ``R' = Exp(dtheta)
    R``, ``t' = t + dt`` (the convention of ``cov_T_base_cam``)."""
    T = cam.T_base_cam.copy()
    T[:3, :3] = Rotation.from_rotvec(xi_base[:3]).as_matrix() @ T[:3, :3]
    T[:3, 3] = T[:3, 3] + xi_base[3:]
    return replace(cam, T_base_cam=T, extra=dict(cam.extra))


def draw_rig(rig_true: Rig, cov: FloatArray, rng: np.random.Generator) -> Rig:
    """A calibrated rig: every camera drawn from ``cov`` (6, 6) around the truth, carrying
    ``cov`` as its ``cov_T_base_cam``."""
    L = np.linalg.cholesky(cov)
    cams = [replace(perturb_camera(c, L @ rng.normal(size=6)), cov_T_base_cam=cov.copy())
            for c in rig_true.cameras]
    return Rig(cams, dict(rig_true.metadata))


def short_calibration_covariance(rig_true: Rig, targets: Targets, frames: int = 60,
                                 seed: int = 0) -> RigCovariance:
    """Joint covariance of the extrinsics of every camera of ``rig_true`` after a
    ``frames``-frame calibration of the site: the bundle adjustment's Cramér–Rao bound of the
    planned calibration set (:func:`cdpr_datasets.plan_calib.calibration_bound`; the view plan
    of ``cdpr dataset make --kind calibration``, the planner's default noise and
    detectability), in the rig's convention (:mod:`cdpr_calib.rig_covariance`). The cameras'
    errors are correlated (they share the boards and the gauge). The intrinsics' rows are
    zero: the benchmark keeps them true (the extrinsics' block is their marginal, the
    intrinsics' uncertainty included)."""
    from cdpr_calib.joint_prior import joint_cov_base_from_right
    from cdpr_datasets.plan_calib import N_CAM, calibration_bound, calibration_scene
    from cdpr_datasets.site_plan import preset_site_plan

    plan = preset_site_plan("cogiro")
    plan.rig, plan.targets = rig_true, targets
    plan.calibration = replace(plan.calibration, frames=int(frames), seed=int(seed))
    bound = calibration_bound(calibration_scene(plan))
    if bound.singular:
        raise ValueError(f"a {frames}-frame calibration does not determine cameras "
                         f"{bound.singular}")
    names = list(bound.joint_cameras)
    idx = np.concatenate([np.arange(N_CAM * i, N_CAM * i + 6) for i in range(len(names))])
    ext = joint_cov_base_from_right([rig_true.camera(c).T_base_cam for c in names],
                                    bound.cov_joint[np.ix_(idx, idx)])
    return extrinsics_only_covariance(rig_true, names, ext)


def extrinsics_only_covariance(rig: Rig, names: list[str], cov_ext: FloatArray
                               ) -> RigCovariance:  # fmt: skip
    """A :class:`RigCovariance` of ``names`` whose extrinsics' joint covariance is
    ``cov_ext`` (6 k, 6 k; base-frame convention) and whose intrinsics' rows are zero (known
    intrinsics), each block sized for the camera's lens in ``rig``."""
    n_i = [rig.camera(c).lens.n_intrinsics for c in names]
    N = sum(6 + n for n in n_i)
    cov = np.zeros((N, N))
    offs = np.cumsum([0] + [6 + n for n in n_i])[:-1]
    for a, oa in enumerate(offs):
        for b, ob in enumerate(offs):
            cov[oa: oa + 6, ob: ob + 6] = cov_ext[6 * a: 6 * a + 6, 6 * b: 6 * b + 6]
    return RigCovariance(tuple(names), tuple(n_i), cov)


def draw_rig_joint(rig_true: Rig, cov: RigCovariance, rng: np.random.Generator,
                   scale: float = 1.0) -> Rig:
    """A calibrated rig whose cameras' errors are drawn jointly (correlated) from
    ``scale**2 * cov`` (extrinsics; intrinsics kept true); it carries that joint covariance
    and its per-camera blocks as ``cov_T_base_cam``."""
    names = list(cov.cameras)
    C = scale**2 * cov.extrinsics(names)
    w, V = np.linalg.eigh(0.5 * (C + C.T))
    xi = V @ (np.sqrt(np.clip(w, 0.0, None)) * rng.normal(size=len(w)))
    full = RigCovariance(cov.cameras, cov.n_intrinsics, scale**2 * cov.cov)
    cams = []
    for c in rig_true.cameras:
        if c.name not in names:
            cams.append(c)
            continue
        i = names.index(c.name)
        cams.append(replace(perturb_camera(c, xi[6 * i: 6 * i + 6]),
                            cov_T_base_cam=full.block(c.name)[:6, :6].copy(),
                            cov_intrinsics=None))
    return Rig(cams, dict(rig_true.metadata), full)


def error_split(rig: Rig, rig_true: Rig, names: list[str], cov_base: FloatArray,
                cov_ref_base: FloatArray, p_ref_base: FloatArray) -> dict[str, Any]:
    """The camera-centre errors of ``rig`` split into the common rigid motion of ``names``
    and the rest (their relative geometry), with the covariances that predict them.

    The common motion ``G g`` (:func:`cdpr_calib.rig_refine.common_motion_basis`, about
    ``p_ref_base``) is fitted by generalised least squares in the metric of
    ``cov_ref_base`` (6 k, 6 k; the calibration's joint covariance, the same for every rig
    compared): ``P = G (G^T W G)^-1 G^T W``, ``W = cov_ref^-1``. The relative (gauge-aligned)
    error is ``(I - P) e`` and its covariance ``(I - P) cov (I - P)^T``; ``cov_base`` is the
    rig's own joint covariance of the extrinsics of ``names``. Per camera the centre's
    error norm [mm] and the predicted RMS ``sqrt(trace)`` [mm]: ``base`` (as is), ``relative``
    and ``common``; medians over the cameras."""
    from cdpr_calib.rig_refine import common_motion_basis

    e = np.concatenate([pose_error_base(rig.camera(n).T_base_cam, rig_true.camera(n).T_base_cam)
                        for n in names])
    G = common_motion_basis(np.array([rig_true.camera(n).T_base_cam[:3, 3] for n in names]),
                            p_ref_base)
    W = np.linalg.inv(cov_ref_base)
    P = G @ np.linalg.solve(G.T @ W @ G, G.T @ W)
    Q = np.eye(len(e)) - P
    parts = {"base": (e, cov_base), "relative": (Q @ e, Q @ cov_base @ Q.T),
             "common": (P @ e, P @ cov_base @ P.T)}
    out: dict[str, Any] = {}
    for key, (x, C) in parts.items():
        err = [1e3 * float(np.linalg.norm(x[6 * i + 3: 6 * i + 6])) for i in range(len(names))]
        sig = [1e3 * float(np.sqrt(np.trace(C[6 * i + 3: 6 * i + 6, 6 * i + 3: 6 * i + 6])))
               for i in range(len(names))]
        rot = [float(np.degrees(np.linalg.norm(x[6 * i: 6 * i + 3]))) for i in range(len(names))]
        out[key] = {"centre_mm_median": float(np.median(err)),
                    "centre_sigma_mm_median": float(np.median(sig)),
                    "rot_deg_median": float(np.median(rot))}
    return out


def sequence_poses(n: int, T_center: FloatArray, rng: np.random.Generator,
                   spread_m: tuple[float, float, float] = (2.0, 1.5, 0.6),
                   tilt_deg: float = 8.0) -> list[FloatArray]:
    """``n`` platform poses (4, 4) of a smooth random motion around ``T_center`` (sums of a
    few sines per axis, like a robot going through its workspace)."""
    t = np.linspace(0.0, 1.0, n)
    out = []
    freqs = rng.uniform(0.5, 2.5, (6, 2))
    phases = rng.uniform(0, 2 * np.pi, (6, 2))
    amp = np.array([*spread_m, *(np.radians(tilt_deg),) * 3])
    for tk in t:
        s = np.sum(np.sin(2 * np.pi * freqs * tk + phases), axis=1) / 2.0 * amp
        T = np.array(T_center, float)
        T[:3, 3] += s[:3]
        T[:3, :3] = Rotation.from_rotvec(s[3:]).as_matrix() @ T[:3, :3]
        out.append(T)
    return out


def project_frames(pose_cams: list[Any], target: S.SyntheticTarget, poses: list[FloatArray],
                   sigma_px: float, rng: np.random.Generator) -> list[list[CameraCorners]]:
    """Exact projection of the target's corners through ``pose_cams`` plus white noise."""
    return [S.observe(pose_cams, target, T, sigma_px, rng) for T in poses]


def fixed_points_base(targets: Targets) -> dict[str, FloatArray]:
    """Every corner (m, 3) of each fixed board of ``targets`` in the base frame [m]."""
    out = {}
    for fb in targets.fixed:
        T = fb.T_base_board
        out[fb.board] = corner_points_board(targets.board(fb.board)) @ T[:3, :3].T + T[:3, 3]
    return out


def visible_fixed(cams: list[CameraModel], targets: Targets, min_square_px: float = 40.0,
                  max_view_angle_deg: float = 70.0, min_corners: int = 8
                  ) -> dict[tuple[str, str], np.ndarray]:  # fmt: skip
    """Corner ids of each fixed board that each camera detects (the planner's proxy,
    :func:`cdpr_datasets.plan_calib.visible_corners`), per ``(camera, board)`` with at least
    ``min_corners``."""
    from cdpr_datasets.plan_calib import visible_corners

    pts = fixed_points_base(targets)
    out = {}
    for cam in cams:
        for fb in targets.fixed:
            T = fb.T_base_board
            ok, _ = visible_corners(cam, pts[fb.board], targets.board(fb.board).squares[0] - 1,
                                    T[:3, 2], T[:3, 3], min_square_px, max_view_angle_deg)
            if ok.sum() >= min_corners:
                out[(cam.name, fb.board)] = np.flatnonzero(ok)
    return out


def hidden_by_box(c_base: FloatArray, p_base: FloatArray, T_base_box: FloatArray,
                  box_min: FloatArray, box_max: FloatArray) -> np.ndarray:
    """Which points (n,) the box ``[box_min, box_max]`` (its own frame, pose ``T_base_box``)
    hides from the camera centre ``c_base`` (3,): the segment between them crosses the box
    (slab test)."""
    R, t = T_base_box[:3, :3], T_base_box[:3, 3]
    c = R.T @ (np.asarray(c_base, float) - t)
    p = (np.asarray(p_base, float) - t) @ R
    d = p - c
    par = np.abs(d) < 1e-15
    dd = np.where(par, 1.0, d)
    t1, t2 = (box_min - c) / dd, (box_max - c) / dd
    lo = np.where(par, -np.inf, np.minimum(t1, t2))
    hi = np.where(par, np.inf, np.maximum(t1, t2))
    outside_slab = par & ((c < box_min) | (c > box_max))
    s_lo = np.maximum(lo.max(axis=1), 0.0)
    s_hi = np.minimum(hi.min(axis=1), 1.0)
    return np.asarray((s_lo <= s_hi) & ~outside_slab.any(axis=1))


def fixed_frames(cams: list[CameraModel], targets: Targets, poses: list[FloatArray],
                 sigma_px: float, bias_px: float, rng: np.random.Generator,
                 visible: dict[tuple[str, str], np.ndarray],
                 box: tuple[FloatArray, FloatArray] | None = None) -> list[BoardDetection]:
    """Detections of the fixed boards in every frame: the ``visible`` corners projected
    exactly, minus those the platform's ``box`` hides at that frame's pose, plus a repeated
    error of ``bias_px`` per axis (one draw per camera, board and corner) and white noise of
    ``sigma_px``."""
    pts = fixed_points_base(targets)
    by_name = {c.name: c for c in cams}
    bias = {k: rng.normal(0.0, bias_px, (len(ids), 2)) for k, ids in visible.items()}
    out = []
    for f, T in enumerate(poses):
        for (cam, board), ids in visible.items():
            c = by_name[cam]
            p = pts[board][ids]
            keep = np.ones(len(ids), bool) if box is None else \
                ~hidden_by_box(c.center_base, p, T, *box)
            if keep.sum() < 4:
                continue
            uv = c.project(p[keep]) + bias[(cam, board)][keep] + \
                rng.normal(0.0, sigma_px, (int(keep.sum()), 2))
            out.append(BoardDetection(cam, f, board, ids[keep].astype(np.int64), uv))
    return out


def platform_views(names: list[str], frames: list[list[CameraCorners]]) -> list[PlatformView]:
    """Refinement views from per-frame corner observations (``cam_index`` into ``names``)."""
    return [PlatformView(names[o.cam_index], f, o.corner_id, o.p_platform, o.uv)
            for f, obs in enumerate(frames) for o in obs]


def estimate_poses(pose_cams: list[Any], frames: list[list[CameraCorners]], sigma_px: float,
                   rig_uncertainty: bool = False, common_cov_origin: FloatArray | None = None,
                   rig_covariance: RigCovariance | None = None,
                   ) -> list[tuple[FloatArray, FloatArray] | None]:  # fmt: skip
    """Fused platform pose (4, 4) and covariance (6, 6) per frame (None when lost).

    ``rig_uncertainty``: add the cameras' ``cov_T_base_cam`` as independent
    (:class:`PoseFusion`); ``common_cov_origin``: add the rig's common rigid motion
    (:func:`cdpr_calib.rig_refine.common_motion_cov_at`, the refined rig's unobservable part);
    ``rig_covariance``: add the pose covariance of the rig's joint covariance instead.
    """
    gp = GeneralizedPnP(pose_cams)
    fu = PoseFusion(pose_cams, sigma_px=sigma_px, rig_uncertainty=rig_uncertainty
                    or rig_covariance is not None, rig_covariance=rig_covariance)
    out: list[tuple[FloatArray, FloatArray] | None] = []
    for obs in frames:
        g = gp.estimate(obs) if obs else None
        if g is None:
            out.append(None)
            continue
        f = fu.fuse(obs, g.T_base_platform)
        cov = f.cov_pose
        if common_cov_origin is not None:
            cov = cov + common_motion_cov_at(common_cov_origin, f.T_base_platform[:3, 3])
        out.append((f.T_base_platform, cov))
    return out


def _pose_stats(est: list[tuple[FloatArray, FloatArray] | None], truth: list[FloatArray]
                ) -> dict[str, float]:  # fmt: skip
    et, er, nees = [], [], []
    for e, T in zip(est, truth, strict=True):
        if e is None:
            continue
        xi = pose_error_base(e[0], T)
        et.append(1e3 * float(np.linalg.norm(xi[3:])))
        er.append(float(np.degrees(np.linalg.norm(xi[:3]))))
        nees.append(float(xi @ np.linalg.solve(e[1], xi)) / 6.0)
    return {"trans_mm_mean": float(np.mean(et)), "rot_deg_mean": float(np.mean(er)),
            "nees_mean": float(np.mean(nees)), "frames": float(len(et))}


def rig_errors(rig: Rig, rig_true: Rig, names: list[str]) -> dict[str, float]:
    """Median / max over ``names`` of the extrinsic errors (deg, mm of the camera centre) and
    the NEES ``xi^T cov^-1 xi / 6`` of ``cov_T_base_cam``."""
    rot, tr, nees = [], [], []
    for n in names:
        c, t = rig.camera(n), rig_true.camera(n)
        xi = pose_error_base(c.T_base_cam, t.T_base_cam)
        rot.append(float(np.degrees(np.linalg.norm(xi[:3]))))
        tr.append(1e3 * float(np.linalg.norm(xi[3:])))
        if c.cov_T_base_cam is not None:
            nees.append(float(xi @ np.linalg.solve(c.cov_T_base_cam, xi)) / 6.0)
    return {"rot_deg_median": float(np.median(rot)), "rot_deg_max": float(np.max(rot)),
            "trans_mm_median": float(np.median(tr)), "trans_mm_max": float(np.max(tr)),
            "nees_mean": float(np.mean(nees)) if nees else float("nan")}


def _per_axis_sigma(rig: Rig, names: list[str]) -> dict[str, list[float]]:
    """Per camera of ``names``, the RMS per-axis 1-sigma of ``cov_T_base_cam``: rotation
    [deg] and translation [mm]."""
    out: dict[str, list[float]] = {"rot_deg_per_axis": [], "mm_per_axis": []}
    for n in names:
        C = rig.camera(n).cov_T_base_cam
        assert C is not None
        out["rot_deg_per_axis"].append(float(np.degrees(np.sqrt(np.trace(C[:3, :3]) / 3))))
        out["mm_per_axis"].append(float(1e3 * np.sqrt(np.trace(C[3:, 3:]) / 3)))
    return out


def second_site(seed: int = 3) -> tuple[Rig, Targets, FloatArray]:
    """A site unlike the preset: 6 pose cameras on a 14 x 9 m hexagon at 3.5-6 m height
    (another lens: 2048 x 1536, f = 1900 px), aimed at the workspace from various heights;
    the preset's platform target. Returns the rig, the targets and the platform's centre
    pose ``T_base_platform`` (4, 4)."""
    from cdpr_datasets.site_presets import load_site_preset

    _, targets, _ = load_site_preset()
    rng = np.random.default_rng(seed)
    cams = []
    centre = np.array([0.3, -0.2, 1.2])
    for j in range(6):
        a = np.radians(15.0 + 60.0 * j) + rng.normal(0, 0.05)
        eye = np.array([7.0 * np.cos(a), 4.5 * np.sin(a), 3.5 + 2.5 * (j % 2)])
        T = S.look_at(eye, centre + rng.normal(0, 0.3, 3))
        w, h = 2048, 1536
        K = np.array([[1900.0, 0.0, (w - 1) / 2 + rng.normal(0, 6)],
                      [0.0, 1900.0, (h - 1) / 2 + rng.normal(0, 6)], [0.0, 0.0, 1.0]])
        dist = np.array([-0.08, 0.02, 0.0, 0.0, 0.0])
        cams.append(CameraModel(f"hex{j}", "pose", None, "opencv", (w, h), K, dist, T))
    T_c = np.eye(4)
    T_c[:3, 3] = [0.3, -0.2, 0.6]
    return Rig(cams, {"site": "second site (hexagon, refine_bench.second_site)"}), targets, T_c


def preset_site() -> tuple[Rig, Targets, FloatArray]:
    """The ``cogiro-12`` preset: rig, targets and the task frame's origin as platform centre."""
    from cdpr_datasets.site_presets import load_site_preset
    from cdpr_servo.robot import load_robot

    rig, targets, _ = load_site_preset()
    robot = load_robot("cogiro")
    return rig, targets, robot.task_pose([0.5, 0.0, 0.0], [0.0, 0.0, 0.0])


def platform_box() -> tuple[FloatArray, FloatArray]:
    """The platform's bounding box (platform frame) of the ``cogiro-12`` site [m]."""
    from cdpr_datasets.site_presets import load_site_preset

    _, _, site = load_site_preset()
    return np.asarray(site.platform_box_min, float), np.asarray(site.platform_box_max, float)


FLOOR_WHAT_IF = {"like": "floor0", "name": "floor4", "size_scale": 1.6,
                 "center_base_m": [0.5, 0.0, 0.003], "yaw_deg": 0.0}
"""The planner's what-if board (``cdpr plan``): 6 x 4 squares of 0.4 m flat on the floor
under the workspace centre, which the four ``cogiro-12`` pose cameras detect."""


def with_floor_board(targets: Targets) -> Targets:
    """``targets`` with :data:`FLOOR_WHAT_IF` added (:mod:`cdpr_datasets.plan_whatif`)."""
    from cdpr_datasets.plan_whatif import _add_board

    return _add_board(targets, dict(FLOOR_WHAT_IF), "floor what-if")


FLOOR_BOARDS = ("floor0", "floor1", "floor2", "floor3")
"""The ``cogiro-12`` preset's surveyed floor boards (6 x 4 squares of 0.25 m)."""


def with_scaled_floor_boards(targets: Targets, scale: float,
                             boards: tuple[str, ...] = FLOOR_BOARDS) -> Targets:
    """``targets`` with the fixed ``boards`` printed ``scale`` times larger (squares and
    markers), each with the same centre, orientation and marker ids: a site-design variant
    whose floor boards the pose cameras can detect (``scale`` 1.6: 0.4 m squares)."""
    from cdpr_calib.targets import FixedBoard

    specs = [replace(b, square_m=b.square_m * scale, marker_m=b.marker_m * scale)
             if b.name in boards else b for b in targets.boards]
    fixed = []
    for fb in targets.fixed:
        if fb.board not in boards:
            fixed.append(fb)
            continue
        w, h = targets.board(fb.board).size_m
        T = np.array(fb.T_base_board, float)
        centre = T[:3, :3] @ np.array([w / 2, h / 2, 0.0]) + T[:3, 3]
        T[:3, 3] = centre - T[:3, :3] @ np.array([scale * w / 2, scale * h / 2, 0.0])
        fixed.append(FixedBoard(fb.board, T))
    return Targets(specs, list(targets.platform), fixed)


def _ratios(r: dict[str, Any], refined: str = "refined") -> dict[str, float]:
    """The ratios the targets are stated in, from ``pose_true|drawn|<refined>`` and
    ``rig_drawn|<refined>`` figures."""
    pt, pd, pr = r["pose_true"], r["pose_drawn"], r[f"pose_{refined}"]
    rd, rr = r["rig_drawn"], r[f"rig_{refined}"]
    return {
        "pose_trans_refined_over_true": pr["trans_mm_mean"] / pt["trans_mm_mean"],
        "pose_rot_refined_over_true": pr["rot_deg_mean"] / pt["rot_deg_mean"],
        "pose_trans_drawn_over_true": pd["trans_mm_mean"] / pt["trans_mm_mean"],
        "pose_rot_drawn_over_true": pd["rot_deg_mean"] / pt["rot_deg_mean"],
        "pose_trans_refined_over_drawn": pr["trans_mm_mean"] / pd["trans_mm_mean"],
        "pose_rot_refined_over_drawn": pr["rot_deg_mean"] / pd["rot_deg_mean"],
        "rig_rot_drawn_over_refined": rd["rot_deg_median"] / rr["rot_deg_median"],
        "rig_trans_drawn_over_refined": rd["trans_mm_median"] / rr["trans_mm_median"],
    }


def refine_case(rig_true: Rig, targets: Targets, T_center: FloatArray, *,
                sigma_rot_deg: float, sigma_mm: float, n_frames: int = 150,
                n_test: int = 60, sigma_px: float = 0.08, seed: int = 0,
                fixed_bias_px: float = 0.04, fixed: bool = True,
                calibration: RigCovariance | None = None, calibration_scale: float = 1.0
                ) -> dict[str, Any]:  # fmt: skip
    """One benchmark case: draw the rig, refine it from ``n_frames`` frames, compare the rig
    and the pose on ``n_test`` fresh frames with the true, drawn and refined rigs.

    ``calibration``: the joint covariance of a short calibration
    (:func:`short_calibration_covariance`, times ``calibration_scale**2``): the rig is drawn
    from it (:func:`draw_rig_joint`, correlated) instead of per camera from
    ``sigma_rot_deg`` / ``sigma_mm``, the refinement's prior is that joint covariance, the
    same rig is also refined with the per-camera marginals only (``refined_blockdiag``, platform
    views), the pose covariances use the rigs' joint covariances, and the camera-centre errors
    are split into common motion and relative geometry (:func:`error_split`, ``split_*``).

    ``fixed``: also refine with the fixed boards the cameras detect (:func:`visible_fixed`,
    :func:`fixed_frames`; ``fixed_bias_px`` their repeated error) and report it as
    ``refined_fixed`` beside ``refined`` (platform views only); the stereo cameras that see
    a fixed board are refined from it (``rig_stereo_*``)."""
    rng = np.random.default_rng(seed)
    pose_true = rig_true.by_role("pose")
    names = [c.name for c in pose_true]
    tgt = S.target_from_platform(PlatformTarget.from_targets(targets))
    joint = calibration is not None
    drawn = draw_rig_joint(rig_true, calibration, rng, calibration_scale) \
        if calibration is not None else \
        draw_rig(rig_true, calibration_cov(sigma_rot_deg, sigma_mm), rng)
    poses = sequence_poses(n_frames, T_center, rng)
    frames = project_frames(pose_true, tgt, poses, sigma_px, rng)
    pose_drawn = [drawn.camera(n) for n in names]
    init = estimate_poses(pose_drawn, frames, sigma_px)
    views = platform_views(names, frames)
    start = {f: e[0] for f, e in enumerate(init) if e is not None}
    views = [v for v in views if v.frame_id in start]
    res = refine_rig(drawn, views, start, RefineOptions())
    rigs = {"true": rig_true, "drawn": drawn, "refined": res.rig}
    out: dict[str, Any] = {"frames": n_frames, "test_frames": n_test, "sigma_px": sigma_px,
                           "calibration_sigma": {"rot_deg": sigma_rot_deg, "mm": sigma_mm}}
    if joint:
        res_b = refine_rig(drawn, views, start, RefineOptions(joint_prior=False))
        rigs["refined_blockdiag"] = res_b.rig
        out["calibration_sigma"] = {"joint": True, "scale": calibration_scale, **{
            k: float(np.median(v)) for k, v in _per_axis_sigma(drawn, names).items()}}
    cms = {"refined": np.asarray(res.rig.metadata["refinement"]["common_motion_cov_base_origin"])}
    res_f = None
    if fixed:
        vis = visible_fixed(rig_true.cameras, targets)
        det = fixed_frames(rig_true.cameras, targets, poses, sigma_px, fixed_bias_px, rng, vis,
                           platform_box())
        det = [d for d in det if d.frame_id in start]
        res_f = refine_rig(drawn, views, start, RefineOptions(), fixed_views=det,
                           fixed_points_base=fixed_points_base(targets))
        rigs["refined_fixed"] = res_f.rig
        cms["refined_fixed"] = np.asarray(
            res_f.rig.metadata["refinement"]["common_motion_cov_base_origin"])
        out["fixed_boards_seen"] = {c: b for c, b in res_f.fixed_boards.items()}
        out["fixed_bias_px"] = fixed_bias_px
    test_poses = sequence_poses(n_test, T_center, rng)
    test = project_frames(pose_true, tgt, test_poses, sigma_px, rng)
    stereo = [c.name for c in rig_true.cameras if c.role != "pose"
              and res_f is not None and c.name in res_f.fixed_boards]
    for key, rig in rigs.items():
        cams = [rig.camera(n) for n in names]
        jcov = rig.joint_covariance if joint and key != "true" else None
        out[f"pose_{key}"] = _pose_stats(
            estimate_poses(cams, test, sigma_px, rig_uncertainty=key == "drawn",
                           common_cov_origin=None if jcov is not None else cms.get(key),
                           rig_covariance=jcov), test_poses)
        if joint and key != "true":
            assert drawn.joint_covariance is not None and rig.joint_covariance is not None
            out[f"split_{key}"] = error_split(
                rig, rig_true, names, rig.joint_covariance.extrinsics(names),
                drawn.joint_covariance.extrinsics(names), T_center[:3, 3])
        if key != "true":
            out[f"rig_{key}"] = rig_errors(rig, rig_true, names)
            if stereo and key in ("drawn", "refined_fixed"):
                out[f"rig_stereo_{key}"] = rig_errors(rig, rig_true, stereo)
    out["ratios"] = _ratios(out)
    out["refinement"] = res.summary()
    if res_f is not None:
        out["ratios_fixed"] = _ratios(out, "refined_fixed")
        out["refinement_fixed"] = res_f.summary()
    return out


CASES = {
    "preset_short_calibration": ("preset", 0.016, 0.5, 0),
    "second_site_short_calibration": ("second", 0.016, 0.5, 0),
    "preset_well_calibrated": ("preset", 0.0015, 0.15, 0),
    "preset_floor_board_short_calibration": ("preset+floor", 0.016, 0.5, 0),
    "preset_60frame_calibration": ("preset", 0.0, 0.0, 60),
    "preset_floor_board_60frame_calibration": ("preset+floor", 0.0, 0.0, 60),
    "second_site_60frame_calibration": ("second", 0.0, 0.0, 60),
    "preset_300frame_calibration": ("preset", 0.0, 0.0, 300),
    "preset_floor40_60frame_calibration": ("preset+floor40", 0.0, 0.0, 60),
    "preset_floor50_60frame_calibration": ("preset+floor50", 0.0, 0.0, 60),
}
"""Benchmark cases: site, calibration 1-sigma per axis (deg, mm), frames of a planned
calibration. Frames 0: every camera drawn independently from the isotropic sigma; the short
calibration's sigma gives the median camera errors of a short calibration measured on a
foreign site (0.024 deg / 0.74 mm), the well-calibrated one those of the 300-frame
calibration. Frames > 0: the rig drawn jointly from the Cramér–Rao joint covariance of a
calibration of that many frames of the site (:func:`short_calibration_covariance`, times
the bench's ``calibration_scale**2``), which is also the refinement's prior (joint).
``preset+floor``: the preset with :data:`FLOOR_WHAT_IF` (a what-if: the preset's own floor
boards are too small for its pose cameras to detect; its calibration sees the board too).
``preset+floor40`` / ``preset+floor50``: the preset's four floor boards printed with 0.4 m /
0.5 m squares (:func:`with_scaled_floor_boards`; same centres), a site-design variant that
the pose cameras detect (each sees 1-3 / 3-4 of them by the planner's proxy); the
calibration is planned with them too."""

_MEAN_KEYS = ("trans_mm_mean", "rot_deg_mean", "nees_mean")


def _site(site: str) -> tuple[Rig, Targets, FloatArray]:
    if site == "second":
        return second_site()
    rig, targets, T_c = preset_site()
    if site == "preset+floor":
        return rig, with_floor_board(targets), T_c
    if site.startswith("preset+floor"):  # preset+floor40: the floor boards' squares in cm
        return rig, with_scaled_floor_boards(targets, float(site[12:]) / 25.0), T_c
    return rig, targets, T_c


def _max_change(runs: list[dict[str, Any]], key: str, names: set[str] | None = None) -> float:
    return float(max(
        max(c["change_deg"] / c["prior_sigma_deg"], c["change_mm"] / c["prior_sigma_mm"])
        for r in runs for n, c in r[key]["cameras"].items() if names is None or n in names))


def run_refine_bench(n_seeds: int = 5, n_frames: int = 150, n_test: int = 60,
                     sigma_px: float = 0.08, cases: list[str] | None = None,
                     progress: bool = False, fixed: bool = True,
                     calibration_scale: float = 1.0) -> dict[str, Any]:
    """Every case of :data:`CASES` over ``n_seeds`` rig draws: the means over the draws of
    the pose figures (true / drawn / refined rig; ``fixed``: also the rig refined with the
    fixed boards) and of the rig's median errors, with the ratios the targets are stated in,
    and the per-draw ratios' worst value."""

    out: dict[str, Any] = {"seeds": n_seeds, "frames": n_frames, "test_frames": n_test,
                           "sigma_px": sigma_px, "calibration_scale": calibration_scale,
                           "cases": {}}
    names = cases or list(CASES)
    unknown = sorted(set(names) - set(CASES))
    if unknown:
        raise ValueError(f"unknown refine bench case(s) {unknown}; cases: {sorted(CASES)}")
    todo = [(c, s) for c in names for s in range(n_seeds)]
    per: dict[str, list[dict[str, Any]]] = {c: [] for c in names}
    cal_cache: dict[tuple[str, int], RigCovariance] = {}
    for case, seed in progress_bar(todo, desc="refine bench", enabled=progress):
        site, s_rot, s_mm, cal_frames = CASES[case]
        rig, targets, T_c = _site(site)
        cal = None
        if cal_frames:
            if (site, cal_frames) not in cal_cache:
                cal_cache[(site, cal_frames)] = short_calibration_covariance(rig, targets,
                                                                             cal_frames)
            cal = cal_cache[(site, cal_frames)]
        per[case].append(refine_case(rig, targets, T_c, sigma_rot_deg=s_rot, sigma_mm=s_mm,
                                     n_frames=n_frames, n_test=n_test, sigma_px=sigma_px,
                                     seed=seed, fixed=fixed, calibration=cal,
                                     calibration_scale=calibration_scale))
    for case, runs in per.items():
        agg: dict[str, Any] = {"calibration_sigma": runs[0]["calibration_sigma"]}
        if CASES[case][3]:
            agg["calibration_frames"] = CASES[case][3]
        for key in ("pose_true", "pose_drawn", "pose_refined", "pose_refined_fixed",
                    "pose_refined_blockdiag"):
            if key in runs[0]:
                agg[key] = {k: float(np.mean([r[key][k] for r in runs])) for k in _MEAN_KEYS}
        for key in ("rig_drawn", "rig_refined", "rig_refined_fixed", "rig_stereo_drawn",
                    "rig_stereo_refined_fixed", "rig_refined_blockdiag"):
            if key in runs[0]:
                agg[key] = {k: float(np.mean([r[key][k] for r in runs])) for k in runs[0][key]}
        for key in ("split_drawn", "split_refined", "split_refined_fixed",
                    "split_refined_blockdiag"):
            if key in runs[0]:
                agg[key] = {part: {k: float(np.mean([r[key][part][k] for r in runs]))
                                   for k in runs[0][key][part]} for part in runs[0][key]}
        agg["ratios"] = _ratios(agg)
        if "pose_refined_blockdiag" in agg:
            agg["ratios_blockdiag"] = _ratios(agg, "refined_blockdiag")
        for key in ("refined", "refined_fixed"):
            if f"split_{key}" in agg:
                d, r = agg["split_drawn"], agg[f"split_{key}"]
                agg[f"centre_ratios_{key}"] = {
                    "base_measured": d["base"]["centre_mm_median"]
                    / r["base"]["centre_mm_median"],
                    "base_predicted": d["base"]["centre_sigma_mm_median"]
                    / r["base"]["centre_sigma_mm_median"],
                    "relative_measured": d["relative"]["centre_mm_median"]
                    / r["relative"]["centre_mm_median"],
                    "relative_predicted": d["relative"]["centre_sigma_mm_median"]
                    / r["relative"]["centre_sigma_mm_median"],
                }
        agg["gauge_held_by_prior"] = runs[0]["refinement"]["gauge_held_by_prior"]
        agg["max_change_over_prior_sigma"] = _max_change(runs, "refinement")
        agg["refine_runtime_s_mean"] = float(np.mean([r["refinement"]["runtime_s"]
                                                      for r in runs]))
        if "ratios_fixed" in runs[0]:
            agg["ratios_fixed"] = _ratios(agg, "refined_fixed")
            agg["fixed_boards_seen"] = runs[0]["fixed_boards_seen"]
            agg["common_motion_sigma_fixed"] = runs[0]["refinement_fixed"]["common_motion_sigma"]
            pose_names = set(runs[0]["refinement"]["refined_cameras"])
            agg["max_change_over_prior_sigma_fixed"] = _max_change(
                runs, "refinement_fixed", pose_names)
            agg["refine_runtime_s_mean_fixed"] = float(np.mean(
                [r["refinement_fixed"]["runtime_s"] for r in runs]))
            if "rig_stereo_drawn" in agg:
                agg["ratios_fixed"]["stereo_rig_rot_drawn_over_refined"] = \
                    agg["rig_stereo_drawn"]["rot_deg_median"] / \
                    agg["rig_stereo_refined_fixed"]["rot_deg_median"]
                agg["ratios_fixed"]["stereo_rig_trans_drawn_over_refined"] = \
                    agg["rig_stereo_drawn"]["trans_mm_median"] / \
                    agg["rig_stereo_refined_fixed"]["trans_mm_median"]
        out["cases"][case] = agg
    return out


def health_case(rig_true: Rig, targets: Targets, T_center: FloatArray, *, n_frames: int,
                bump_frame: int | None = None, bump_camera: str | None = None,
                bump_xi_base: FloatArray | None = None, rig_sigma: tuple[float, float] | None
                = None, sigma_px: float = 0.08, fps: float = 30.0, seed: int = 0,
                options: Any = None, fused_start: bool = False, refine_frames: int = 0,
                drift_frames: int = 0) -> dict[str, Any]:  # fmt: skip
    """Bumped-camera detection on projection-only frames: the true rig projects, the camera
    ``bump_camera`` moved by ``bump_xi_base`` ((6,), base frame, :func:`perturb_camera`) from
    ``bump_frame`` on; the monitor holds the rig (the truth, or drawn from ``rig_sigma`` =
    (deg, mm) per axis when given: a refined rig's residual error) and is given the true
    platform pose moved by 0.02 deg / 2 mm as its starting point (it refines it from the
    admitted cameras; ``fused_start``: the pose fused from all the cameras instead, slower).
    ``drift_frames > 0``: the move grows linearly from 0 at ``bump_frame`` to
    ``bump_xi_base`` ``drift_frames`` later (a drifting camera) instead of at once.
    ``refine_frames > 0``: the drawn rig is first refined from that many frames
    (:func:`refine_rig`), and the monitor holds the refined rig with its covariances and noise.
    Returns the events, the detection delay
    [frames] and the false alarms (flags of other cameras, or before the bump; a drifting
    camera flagged again after its re-admission is not one)."""
    import time

    from cdpr_calib.camera_health import CameraHealthMonitor, HealthOptions
    from cdpr_calib.projection import K_dist_to_intrinsics
    from cdpr_core.geometry import cov_body_from_base

    rng = np.random.default_rng(seed)
    names = [c.name for c in rig_true.by_role("pose")]
    tgt = S.target_from_platform(PlatformTarget.from_targets(targets))
    rig = rig_true if rig_sigma is None else draw_rig(rig_true, calibration_cov(*rig_sigma),
                                                      rng)
    if refine_frames:
        rp = sequence_poses(refine_frames, T_center, rng)
        fr = project_frames(rig_true.by_role("pose"), tgt, rp, sigma_px, rng)
        init = estimate_poses([rig.camera(n) for n in names], fr, sigma_px)
        start = {f: e[0] for f, e in enumerate(init) if e is not None}
        rig = refine_rig(rig, [v for v in platform_views(names, fr) if v.frame_id in start],
                         start).rig
    mon_cams = {}
    for n in names:
        c = rig.camera(n)
        cov = c.cov_T_base_cam if c.cov_T_base_cam is not None else \
            calibration_cov(*(rig_sigma or (0.003, 0.3)))
        s_px = c.extra.get("refinement", {}).get("sigma_px", sigma_px)
        mon_cams[n] = {"T_base_cam": c.T_base_cam, "intrinsics": K_dist_to_intrinsics(c.K, c.dist),
                       "cov_T_base_cam_right": cov_body_from_base(c.T_base_cam, cov),
                       "sigma_px": s_px}
    mon = CameraHealthMonitor(mon_cams, options or HealthOptions())
    def moved_rig(f: int) -> list[CameraModel]:
        if bump_frame is None or bump_xi_base is None or f < bump_frame:
            return rig_true.by_role("pose")
        k = min(1.0, (f - bump_frame) / drift_frames) if drift_frames else 1.0
        return [perturb_camera(c, k * np.asarray(bump_xi_base)) if c.name == bump_camera
                else c for c in rig_true.by_role("pose")]

    poses = sequence_poses(n_frames, T_center, rng)
    fu = PoseFusion([rig.camera(n) for n in names], sigma_px=sigma_px)
    gp = GeneralizedPnP([rig.camera(n) for n in names])
    excluded_frames = 0
    monitor_cpu = 0.0
    start_offset = np.eye(4)
    start_offset[:3, :3] = Rotation.from_rotvec(np.radians([0.02, 0.0, 0.0])).as_matrix()
    start_offset[:3, 3] = [0.002, 0.0, 0.0]
    for f, T in enumerate(poses):
        obs = project_frames(moved_rig(f), tgt, [T], sigma_px, rng)[0]
        if fused_start:
            g = gp.estimate(obs) if obs else None
            T0 = None if g is None else fu.fuse(obs, g.T_base_platform).T_base_platform
        else:
            T0 = T @ start_offset
        t_cpu = time.process_time()
        st = mon.update(f, f / fps, T0, {names[o.cam_index]: (o.p_platform, o.uv) for o in obs})
        monitor_cpu += time.process_time() - t_cpu
        excluded_frames += int(st.degraded)
    flags = [e for e in mon.events if e.kind == "flagged"]
    true_flags = [e for e in flags if bump_frame is not None and e.camera == bump_camera
                  and e.frame_id >= bump_frame]
    return {
        "frames": n_frames, "bump_frame": bump_frame, "bump_camera": bump_camera,
        "events": [e.as_dict() for e in mon.events],
        "detection_delay_frames": (true_flags[0].frame_id - int(bump_frame))
        if true_flags and bump_frame is not None else None,
        "false_alarms": len(flags) - len(true_flags),
        "flags_of_the_moved_camera": len(true_flags),
        "degraded_frames": excluded_frames,
        "threshold": mon.opts.threshold,
        "monitor_cpu_ms_per_frame": 1e3 * monitor_cpu / n_frames,
    }


def run_health_bench(n_frames: int = 1000, bump_frames: int = 100, sigma_px: float = 0.08,
                     camera: str = "cam02", seed: int = 0) -> dict[str, Any]:
    """Bumped-camera detection on the ``cogiro-12`` preset: false alarms over ``n_frames`` of
    an unmoved rig (the true rig, and a short-calibration rig refined from 150 frames), and
    the detection delay of a 0.05 deg rotation about each camera axis (x, y across the view;
    z the optical axis) and a 1 mm move along each, made at frame 60 of ``60 +
    bump_frames``."""
    rig, targets, T_c = preset_site()
    out: dict[str, Any] = {"sigma_px": sigma_px, "unmoved": {}, "bumps": {}}
    for key, kw in (("true_rig", {}),
                    ("refined_rig", {"rig_sigma": (0.016, 0.5), "refine_frames": 150})):
        r = health_case(rig, targets, T_c, n_frames=n_frames, sigma_px=sigma_px, seed=seed,
                        **kw)  # type: ignore[arg-type]
        out["unmoved"][key] = {"frames": n_frames, "false_alarms": r["false_alarms"],
                               "threshold": r["threshold"],
                               "monitor_cpu_ms_per_frame": r["monitor_cpu_ms_per_frame"]}
    R = rig.camera(camera).T_base_cam[:3, :3]
    for kind in ("rot", "trans"):
        for k, axis in enumerate("xyz"):
            a = R[:, k]
            xi = np.r_[np.radians(0.05) * a, 0, 0, 0] if kind == "rot" else \
                np.r_[0, 0, 0, 1e-3 * a]
            r = health_case(rig, targets, T_c, n_frames=60 + bump_frames, bump_frame=60,
                            bump_camera=camera, bump_xi_base=xi, sigma_px=sigma_px,
                            seed=seed + 1 + k, rig_sigma=(0.016, 0.5), refine_frames=150)
            back = [e for e in r["events"] if e["kind"] == "readmitted"]
            out["bumps"][f"{'0.05deg' if kind == 'rot' else '1mm'}_{axis}"] = {
                "detection_delay_frames": r["detection_delay_frames"],
                "false_alarms": r["false_alarms"],
                "readmitted_after_frames": back[0]["frame_id"] - 60 if back else None,
                "reestimated_shift_px": back[0]["shift_px"] if back else None,
            }
    a = R[:, 0]
    r = health_case(rig, targets, T_c, n_frames=60 + 400, bump_frame=60, bump_camera=camera,
                    bump_xi_base=np.r_[np.radians(0.05) * a, 0, 0, 0], sigma_px=sigma_px,
                    seed=seed + 9, rig_sigma=(0.016, 0.5), refine_frames=150,
                    drift_frames=300)
    first = [e for e in r["events"] if e["kind"] == "flagged"]
    out["drift_0.05deg_x_over_300_frames"] = {
        "detection_delay_frames": r["detection_delay_frames"],
        "drift_at_detection_deg": 0.05 * min(1.0, r["detection_delay_frames"] / 300)
        if r["detection_delay_frames"] is not None else None,
        "flags": len(first), "false_alarms": r["false_alarms"]}
    return out


def run_online_bench(n_frames: int = 1200, every_n: int = 600, window: int = 150,
                     stride: int = 4, fps: float = 30.0, sigma_px: float = 0.08, seed: int = 0
                     ) -> dict[str, Any]:  # fmt: skip
    """Online refinement on the ``cogiro-12`` preset (short-calibration rig drawn as in
    :data:`CASES`): ``n_frames`` projection-only frames fed to
    :class:`cdpr_perception.online_refine.OnlineRefiner` (refinement every ``every_n`` frames
    over the last ``window`` kept frames, every ``stride``-th, in a worker process). The frames
    are fed as fast as they come here, so fewer refinements run than in real time; CPU cost at
    ``fps`` frame sets/s: the worker's CPU time per refinement over the ``every_n / fps``
    seconds between refinements, plus the loop's own bookkeeping (``add``) per second, as a
    fraction of one core. Rig error of the prior and of the last swapped-in rig."""
    import time

    from cdpr_perception.online_refine import OnlineRefiner

    rig_true, targets, T_c = preset_site()
    rng = np.random.default_rng(seed)
    names = [c.name for c in rig_true.by_role("pose")]
    prior = draw_rig(rig_true, calibration_cov(0.016, 0.5), rng)
    tgt = S.target_from_platform(PlatformTarget.from_targets(targets))
    poses = sequence_poses(n_frames, T_c, rng)
    frames = project_frames(rig_true.by_role("pose"), tgt, poses, sigma_px, rng)
    est = estimate_poses([prior.camera(n) for n in names], frames, sigma_px)
    online = OnlineRefiner(prior, names, every_n=every_n, window=window, stride=stride)
    loop_cpu = 0.0
    try:
        for f, (obs, e) in enumerate(zip(frames, est, strict=True)):
            t0 = time.process_time()
            online.add(f, None if e is None else e[0], obs)
            loop_cpu += time.process_time() - t0
        online.wait()
    finally:
        online.close()
    per_refinement = online.worker_cpu_s / max(online.version, 1)
    return {
        "frames": n_frames, "every_n": every_n, "window": window, "stride": stride, "fps": fps,
        "refinements": online.version, "errors": online.errors,
        "worker_cpu_s_per_refinement": per_refinement, "loop_add_cpu_s": loop_cpu,
        "cpu_fraction_of_one_core": per_refinement / (every_n / fps)
        + loop_cpu / (n_frames / fps),
        "rig_prior": rig_errors(prior, rig_true, names),
        "rig_online": rig_errors(online.rig, rig_true, names),
    }
