"""Predicted calibration accuracy of a planned site: the bundle adjustment's Cramér–Rao bound.

The calibration set that ``cdpr dataset make --kind calibration`` would render for the site
(the same view plan, :func:`cdpr_datasets.make_sets.calibration_plan`) is projected, not
rendered: every board (fixed, platform, carried) in every frame and camera, a corner kept where
it is inside the image, its board faces the camera within ``max_view_angle_deg`` and the
squares around it appear at least ``min_square_px`` wide (the detectability proxy of the
projection-only loop in ``docs/calibration.md``). Each fixed board is one view per camera
with the noise ``hypot(sigma, fixed_bias_px)``: it is seen identically in every frame, so its
detector error does not average out (the bundle adjustment merges such views the same way).

The bound is the inverse of the bundle adjustment's information matrix at the truth,
``sum J^T J / sigma^2`` over the corners with the BA's own Jacobians
(:func:`cdpr_calib.projection.observation_jacobians`: right perturbation ``(omega, v)`` of
``T_base_cam`` and ``T_base_body``, 9 intrinsics), the moving bodies (carried board and
platform of each frame) eliminated by their Schur complement; the fixed boards are the gauge.
Its per-camera blocks are in the chart of :attr:`cdpr_calib.ba_problem.BAResult.cov_T_base_cam`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from cdpr_calib.ba_problem import BAProblem, ObservationGroup
from cdpr_calib.observations import BASE_BODY, BodyKey
from cdpr_calib.projection import N_INTRINSICS, K_dist_to_intrinsics, observation_jacobians
from cdpr_calib.targets import corner_points_board
from cdpr_core.types import FloatArray
from cdpr_datasets.make_sets import calibration_plan
from cdpr_datasets.site_plan import SitePlan

N_CAM = 6 + N_INTRINSICS


@dataclass
class PlannedView:
    """Exact corners of one board seen by one camera in one frame.

    Attributes
    ----------
    camera, board : names.
    body : body key (:mod:`cdpr_calib.observations`): ``BASE_BODY`` for a fixed board.
    frame_id : int
    corner_ids : (n,) corner indices of the board.
    p_body : (n, 3) corners in the body frame, m.
    pixels : (n, 2) exact projections, px.
    sigma_px : corner noise of this view (1 sigma per axis).
    """

    camera: str
    board: str
    body: BodyKey
    frame_id: int
    corner_ids: NDArray[np.int64]
    p_body: FloatArray
    pixels: FloatArray
    sigma_px: float


@dataclass
class CalibrationScene:
    """The planned calibration views with their truth."""

    cameras: list[str]
    views: list[PlannedView]
    T_base_cam: dict[str, FloatArray]
    intrinsics: dict[str, FloatArray]
    body_poses: dict[BodyKey, FloatArray] = field(default_factory=dict)


def visible_corners(cam: object, p_base: FloatArray, n_cols: int, board_z_base: FloatArray,
                    board_origin_base: FloatArray, min_square_px: float,
                    max_view_angle_deg: float) -> tuple[NDArray[np.bool_], FloatArray]:
    """Which corners (n,) of a board a camera detects, and their exact pixels (n, 2).

    ``p_base`` (n, 3) the board's inner corners in ChArUco order (``n_cols`` per row),
    ``board_z_base`` the board's z axis (into the board: the printed face looks along -z).
    A corner counts when in front of the camera, 4 px inside the image, its board faces the
    camera within ``max_view_angle_deg`` and its neighbouring squares appear at least
    ``min_square_px`` wide.
    """
    from cdpr_calib.camera_model import CameraModel

    assert isinstance(cam, CameraModel)
    n = len(p_base)
    none = np.zeros(n, bool)
    to = cam.center_base - board_origin_base
    if -(to @ board_z_base) / np.linalg.norm(to) < np.cos(np.radians(max_view_angle_deg)):
        return none, np.zeros((n, 2))
    front = cam.points_in_front(p_base)
    if not front.any():
        return none, np.zeros((n, 2))
    uv = cam.project(p_base)
    ok = front & cam.in_image(uv, margin_px=4.0)
    if n_cols > 0 and n % n_cols == 0 and n // n_cols >= 1:
        g = uv.reshape(-1, n_cols, 2)
        side = np.full(g.shape[:2], np.inf)
        if n_cols > 1:
            dx = np.linalg.norm(np.diff(g, axis=1), axis=2)
            side[:, :-1] = np.minimum(side[:, :-1], dx)
            side[:, 1:] = np.minimum(side[:, 1:], dx)
        if g.shape[0] > 1:
            dy = np.linalg.norm(np.diff(g, axis=0), axis=2)
            side[:-1, :] = np.minimum(side[:-1, :], dy)
            side[1:, :] = np.minimum(side[1:, :], dy)
        ok &= side.ravel() >= min_square_px
    return ok, uv


def calibration_scene(plan: SitePlan) -> CalibrationScene:
    """Project the site's calibration view plan (see the module docstring)."""
    rig, targets = plan.rig, plan.targets
    cv = plan.calibration
    frames = calibration_plan(plan.robot, rig, targets, plan.geometry, cv.frames, cv.seed)
    pts = {b.name: corner_points_board(b) for b in targets.boards}
    n_cols = {b.name: b.squares[0] - 1 for b in targets.boards}
    views: list[PlannedView] = []
    bodies: dict[BodyKey, FloatArray] = {}

    def observe(cam: object, f: int, board: str, body: BodyKey, T_base_board: FloatArray,
                T_body_board: FloatArray, sigma: float) -> None:
        p_board = pts[board]
        p_base = p_board @ T_base_board[:3, :3].T + T_base_board[:3, 3]
        ok, uv = visible_corners(cam, p_base, n_cols[board], T_base_board[:3, 2],
                                 T_base_board[:3, 3],
                                 cv.min_square_px * plan.detect_factor(cam.name),  # type: ignore[attr-defined]
                                 cv.max_view_angle_deg)
        if ok.sum() < min(8, len(p_board)):
            return
        p_body = p_board[ok] @ T_body_board[:3, :3].T + T_body_board[:3, 3]
        views.append(PlannedView(cam.name, board, body, f,  # type: ignore[attr-defined]
                                 np.flatnonzero(ok).astype(np.int64), p_body, uv[ok], sigma))

    for cam in rig.cameras:
        s = plan.noise.corner_px(cam.role)
        s_fixed = float(np.hypot(s, plan.noise.fixed_bias_px))
        for fb in targets.fixed:
            observe(cam, -1, fb.board, BASE_BODY, fb.T_base_board, fb.T_base_board, s_fixed)
    for fp in frames:
        plat: BodyKey = ("platform", str(fp.frame_id))
        moved = bool(fp.note == "platform")
        for b, T in fp.boards:
            bodies[("board", b, str(fp.frame_id))] = T
        if moved:
            bodies[plat] = fp.T_base_platform
        for cam in rig.cameras:
            s = plan.noise.corner_px(cam.role)
            for b, T in fp.boards:
                observe(cam, fp.frame_id, b, ("board", b, str(fp.frame_id)), T, np.eye(4), s)
            if moved:
                for pb in targets.platform:
                    observe(cam, fp.frame_id, pb.board, plat,
                            fp.T_base_platform @ pb.T_platform_board, pb.T_platform_board, s)
    used = {v.body for v in views}
    return CalibrationScene(
        rig.names, views, {c.name: c.T_base_cam for c in rig.cameras},
        {c.name: K_dist_to_intrinsics(c.K, c.dist) for c in rig.cameras},
        {k: v for k, v in bodies.items() if k in used},
    )


@dataclass
class CalibrationBound:
    """Predicted calibration accuracy per camera (1 sigma).

    Attributes
    ----------
    cov_T_base_cam : camera -> (6, 6) bound of the extrinsics, ``(omega, v)`` in the camera
        frame (rad, m), the chart of ``BAResult.cov_T_base_cam``.
    cov_intrinsics : camera -> (9, 9).
    views, corners : camera -> number of board views and corners in the plan.
    singular : cameras whose parameters the plan does not determine.
    cov_joint : (15 m, 15 m) the joint bound of the determined cameras (their errors are
        correlated: they share the gauge and the boards), per camera the 6 extrinsics then the
        9 intrinsics, cameras in the order of ``joint_cameras``.
    joint_cameras : the determined cameras, in scene order.
    """

    cov_T_base_cam: dict[str, FloatArray]
    cov_intrinsics: dict[str, FloatArray]
    views: dict[str, int]
    corners: dict[str, int]
    singular: list[str] = field(default_factory=list)
    cov_joint: FloatArray = field(default_factory=lambda: np.zeros((0, 0)))
    joint_cameras: list[str] = field(default_factory=list)

    def rotation_sigma_rad(self, cam: str) -> float:
        """``sqrt(trace)`` of the rotation block: the RMS of the rotation error's norm."""
        return float(np.sqrt(np.trace(self.cov_T_base_cam[cam][:3, :3])))

    def translation_sigma_m(self, cam: str) -> float:
        """``sqrt(trace)`` of the translation block (RMS error of the camera centre)."""
        return float(np.sqrt(np.trace(self.cov_T_base_cam[cam][3:, 3:])))


def _information(scene: CalibrationScene, excluded: set[str]
                 ) -> tuple[FloatArray, dict[str, int], dict[str, int]]:  # fmt: skip
    """Information matrix (15 m, 15 m) of the cameras' parameters (order of
    ``scene.cameras``) with the moving bodies eliminated, from the views of the cameras not
    in ``excluded``; and the views and corners per camera."""
    cams = scene.cameras
    idx = {c: i for i, c in enumerate(cams)}
    n = N_CAM * len(cams)
    H = np.zeros((n, n))
    body_H: dict[BodyKey, FloatArray] = {}
    body_C: dict[BodyKey, dict[int, FloatArray]] = {}
    views = dict.fromkeys(cams, 0)
    corners = dict.fromkeys(cams, 0)
    for v in scene.views:
        if v.camera in excluded:
            continue
        i = idx[v.camera]
        T_b = np.eye(4) if v.body == BASE_BODY else scene.body_poses[v.body]
        _, J_c, J_b, J_i = observation_jacobians(scene.T_base_cam[v.camera], T_b, v.p_body,
                                                 scene.intrinsics[v.camera])
        w = 1.0 / v.sigma_px
        Jc = np.concatenate([J_c, J_i], axis=2).reshape(-1, N_CAM) * w
        sl = slice(N_CAM * i, N_CAM * (i + 1))
        H[sl, sl] += Jc.T @ Jc
        views[v.camera] += 1
        corners[v.camera] += len(v.p_body)
        if v.body == BASE_BODY:
            continue
        Jb = J_b.reshape(-1, 6) * w
        body_H[v.body] = body_H.get(v.body, np.zeros((6, 6))) + Jb.T @ Jb
        blk = body_C.setdefault(v.body, {})
        blk[i] = blk.get(i, np.zeros((6, N_CAM))) + Jb.T @ Jc
    for b, Hbb in body_H.items():
        C = np.zeros((6, n))
        for i, Cb in body_C[b].items():
            C[:, N_CAM * i: N_CAM * (i + 1)] = Cb
        # pseudo-inverse: a body its views do not fix carries no information along its null
        # space (Schur complement of a rank-deficient block)
        H -= C.T @ np.linalg.pinv(Hbb, rcond=1e-12, hermitian=True) @ C
    return H, views, corners


def calibration_bound(scene: CalibrationScene, rcond: float = 1e-12) -> CalibrationBound:
    """Cramér–Rao bound of every camera's extrinsics and intrinsics (module docstring).

    Cameras without views, or whose parameters the plan leaves undetermined, are listed in
    ``singular`` (covariance infinite) and the others bounded without them: while the
    (diagonally scaled) information matrix has an eigenvalue below ``rcond`` times its
    largest, the camera with the largest share of that null vector is dropped with its views.
    """
    cams = scene.cameras
    singular: list[str] = []
    views0: dict[str, int] | None = None
    corners0: dict[str, int] = {}
    cov_cam: dict[str, FloatArray] = {}
    cov_intr: dict[str, FloatArray] = {}
    cov = np.zeros((0, 0))
    joint: list[str] = []
    while True:
        H, views, corners = _information(scene, set(singular))
        if views0 is None:
            views0, corners0 = views, corners
        singular += [c for c in cams if views[c] == 0 and c not in singular]
        keep = [i for i, c in enumerate(cams) if c not in singular]
        if not keep:
            break
        cols = np.concatenate([np.arange(N_CAM * i, N_CAM * (i + 1)) for i in keep])
        Hk = H[np.ix_(cols, cols)]
        d = np.sqrt(np.maximum(np.diag(Hk), 1e-300))  # pixels vs radians vs metres
        Hs = Hk / np.outer(d, d)
        ev, vec = np.linalg.eigh(Hs)
        if ev[0] < rcond * ev[-1]:
            share = np.sum(vec[:, 0].reshape(len(keep), N_CAM) ** 2, axis=1)
            singular.append(cams[keep[int(np.argmax(share))]])
            continue
        cov = np.linalg.inv(Hs) / np.outer(d, d)
        joint = [cams[i] for i in keep]
        for k, i in enumerate(keep):
            cb = cov[N_CAM * k: N_CAM * (k + 1), N_CAM * k: N_CAM * (k + 1)]
            cov_cam[cams[i]] = cb[:6, :6]
            cov_intr[cams[i]] = cb[6:, 6:]
        break
    for c in singular:
        cov_cam[c] = np.full((6, 6), np.inf)
        cov_intr[c] = np.full((N_INTRINSICS, N_INTRINSICS), np.inf)
    assert views0 is not None
    return CalibrationBound(cov_cam, cov_intr, views0, corners0, singular, cov, joint)


def noisy_problem(scene: CalibrationScene, rng: np.random.Generator) -> BAProblem:
    """A bundle adjustment problem of the planned views with Gaussian corner noise of each
    view's ``sigma_px`` on the exact pixels, started at the truth (Monte-Carlo check of the
    bound)."""
    groups = [
        ObservationGroup(v.camera, v.body, v.frame_id, v.board, v.corner_ids, v.p_body,
                         v.pixels + rng.normal(0.0, v.sigma_px, v.pixels.shape))
        for v in scene.views
    ]
    return BAProblem(list(scene.cameras), {c: v.copy() for c, v in scene.intrinsics.items()},
                     {c: v.copy() for c, v in scene.T_base_cam.items()},
                     dict(scene.body_poses), groups)
