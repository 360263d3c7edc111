"""Synthetic corner observations with known truth (cv2.projectPoints + Gaussian pixel noise)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from cdpr_calib.lens import lens_for_intrinsics
from cdpr_calib.observations import BoardDetection, BodyKey, TargetLayout
from cdpr_calib.projection import intrinsics_to_K_dist
from cdpr_core.geometry import look_at


def grid_points(nx: int = 9, ny: int = 7, square: float = 0.1) -> np.ndarray:
    """Inner corners of an nx x ny-square board, OpenCV ChArUco order (x fastest), z = 0."""
    xs, ys = np.meshgrid(np.arange(1, nx) * square, np.arange(1, ny) * square)
    return np.column_stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)])


def board_facing(origin: np.ndarray, toward: np.ndarray, tilt_rad: float, rng) -> np.ndarray:
    """T_base_board of a board whose visible side (-z of the board) faces ``toward``."""
    n = toward - origin
    n = n / np.linalg.norm(n)
    axis = np.cross(n, rng.normal(size=3))
    axis /= np.linalg.norm(axis)
    n = Rotation.from_rotvec(axis * tilt_rad).apply(n)
    z = -n
    x = np.cross(z, rng.normal(size=3))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, y, z])
    T[:3, 3] = origin
    return T


@dataclass
class SynthScene:
    cameras: list[str]
    resolution: tuple[int, int]
    layout: TargetLayout
    detections: list[BoardDetection]
    T_base_cam: dict[str, np.ndarray]
    intrinsics: dict[str, np.ndarray]
    body_poses: dict[BodyKey, np.ndarray] = field(default_factory=dict)
    sigma_px: float = 0.1


def project(T_base_cam, intr, p_base):
    """Pixels (n, 2) and camera-frame points (n, 3); the lens is the one with ``len(intr)``
    intrinsics (radtan 9, rational 12, equidistant 8)."""
    K, dist = intrinsics_to_K_dist(intr)
    T_cam_base = np.linalg.inv(T_base_cam)
    if len(intr) != 9:
        p_cam = p_base @ T_cam_base[:3, :3].T + T_cam_base[:3, 3]
        return lens_for_intrinsics(intr).project(p_cam, K, dist), p_cam
    rvec, _ = cv2.Rodrigues(T_cam_base[:3, :3])
    uv, _ = cv2.projectPoints(p_base.reshape(-1, 1, 3), rvec, T_cam_base[:3, 3], K, dist)
    p_cam = p_base @ T_cam_base[:3, :3].T + T_cam_base[:3, 3]
    return uv.reshape(-1, 2), p_cam


def make_scene(
    n_cams: int = 4,
    n_frames: int = 30,
    sigma_px: float = 0.1,
    seed: int = 0,
    resolution: tuple[int, int] = (640, 480),
    isolate: tuple[int, ...] = (),
    min_corners: int = 8,
    fixed_facing: int = 0,
    intrinsics: dict[int, np.ndarray] | None = None,
) -> SynthScene:
    """Cameras on a circle (radius 3 m, height 3.5 m) looking at the centre; one fixed board
    facing camera ``fixed_facing``; a free board per frame facing a random camera.

    Cameras in ``isolate`` only see boards that no other camera sees (disconnected graph).
    ``intrinsics``: camera index -> intrinsics vector replacing the generated one (its length
    picks the lens, :func:`project`).
    """
    rng = np.random.default_rng(seed)
    w, h = resolution
    cams = [f"cam{i:02d}" for i in range(n_cams)]
    T_base_cam: dict[str, np.ndarray] = {}
    intr: dict[str, np.ndarray] = {}
    for i, c in enumerate(cams):
        a = 2 * np.pi * i / n_cams + rng.normal(0, 0.05)
        center = np.array([3.0 * np.cos(a), 3.0 * np.sin(a), 3.5 + rng.normal(0, 0.1)])
        T_base_cam[c] = look_at(center, np.array([0.0, 0.0, 1.0]) + rng.normal(0, 0.1, 3))
        f = 520.0 * (1 + rng.normal(0, 0.03))
        intr[c] = np.array(
            [
                f,
                f * (1 + rng.normal(0, 0.002)),
                w / 2 + rng.normal(0, 5),
                h / 2 + rng.normal(0, 5),
                -0.12,
                0.06,
                2e-4,
                -3e-4,
                -0.01,
            ]
        )
    for i, v in (intrinsics or {}).items():
        intr[cams[i]] = np.asarray(v, float).copy()
    pts = grid_points()
    fixed_T = board_facing(
        np.array([-0.4, -0.3, 0.8]), T_base_cam[cams[fixed_facing]][:3, 3], 0.2, rng
    )
    layout = TargetLayout(
        board_points={"fixed0": pts, "wand": pts}, fixed={"fixed0": fixed_T}, platform={}
    )
    dets: list[BoardDetection] = []
    bodies: dict[BodyKey, np.ndarray] = {}

    def observe(cam_i: int, frame: int, board: str, T_base_board: np.ndarray) -> None:
        c = cams[cam_i]
        p_base = pts @ T_base_board[:3, :3].T + T_base_board[:3, 3]
        uv, p_cam = project(T_base_cam[c], intr[c], p_base)
        # visible side: camera centre on the -z side of the board
        to_cam = T_base_cam[c][:3, 3] - T_base_board[:3, 3]
        cosang = -float(to_cam @ T_base_board[:3, 2]) / np.linalg.norm(to_cam)
        if cosang < np.cos(np.radians(75)):
            return
        ok = (p_cam[:, 2] > 0.1) & (uv[:, 0] > 2) & (uv[:, 0] < w - 3) & (uv[:, 1] > 2)
        ok &= uv[:, 1] < h - 3
        if ok.sum() < min_corners:
            return
        ids = np.nonzero(ok)[0].astype(np.int64)
        noisy = uv[ok] + rng.normal(0, sigma_px, size=(len(ids), 2))
        dets.append(BoardDetection(c, frame, board, ids, noisy))

    for f in range(n_frames):
        target_cam = int(rng.integers(n_cams))
        cam_c = T_base_cam[cams[target_cam]][:3, 3]
        # board position: between workspace centre and that camera
        origin = np.array([0.0, 0.0, 1.0]) + rng.uniform(-0.6, 0.6, 3)
        origin = origin + rng.uniform(0.0, 0.5) * (cam_c - origin)
        toward = cam_c if f % 2 else np.array([0.0, 0.0, 6.0]) + rng.uniform(-1, 1, 3)
        T_bb = board_facing(origin, toward, np.radians(rng.uniform(0, 35)), rng)
        T_bb[:3, 3] -= T_bb[:3, :3] @ np.array([0.45, 0.35, 0.0])  # centre the board on origin
        bodies[("board", "wand", str(f))] = T_bb
        for i in range(n_cams):
            if isolate and (
                (i in isolate) != (target_cam in isolate) or (i in isolate and i != target_cam)
            ):
                continue
            observe(i, f, "wand", T_bb)
            if i not in isolate:
                observe(i, f, "fixed0", fixed_T)
    return SynthScene(cams, resolution, layout, dets, T_base_cam, intr, bodies, sigma_px)


def cogiro_scene(n_frames: int = 300, sigma_px: float = 0.04, seed: int = 0,
                 wand: Any = None, stereo_intrinsics: Any = None) -> SynthScene:  # fmt: skip
    """Corner observations on the ``cogiro-12`` preset rig (projection only): the carried
    board placed in front of each camera in turn (1.5-7 m for pose cameras, 0.8-2.5 m for the
    stereo pairs, tilted up to 50 deg), seen by every camera that sees it; the fixed boards
    every 10th frame.

    The carried board is ``wand``, by default the first preset's 6 x 5 wand of 0.2 m squares
    (the figures in docs/calibration.md were measured with it). With the current preset's
    10 x 8 wand, ``cv2.calibrateCamera`` diverged on some stereo cameras of this scene until
    the intrinsics initialisation learnt to drop its worst views
    (``tests/calib/test_intrinsics_init.py``).

    ``stereo_intrinsics``: intrinsics vector given to every stereo camera instead of the
    preset's (its length picks the lens: 8 for an equidistant lens).
    """
    from cdpr_calib.projection import K_dist_to_intrinsics
    from cdpr_calib.rig_io import load_rig
    from cdpr_calib.targets import BoardSpec, corner_points_board, load_targets
    from cdpr_datasets.site_presets import preset_dir

    rig = load_rig(preset_dir() / "rig.yaml")
    targ = load_targets(preset_dir() / "targets.yaml")
    first_wand = wand or BoardSpec("wand", "charuco", (6, 5), 0.2, 0.15, "DICT_5X5_1000",
                                   False, 108)  # fmt: skip
    layout = TargetLayout(
        board_points={b.name: corner_points_board(first_wand if b.name == "wand" else b)
                      for b in targ.boards},  # fmt: skip
        fixed={f.board: f.T_base_board for f in targ.fixed},
        platform={p.board: p.T_platform_board for p in targ.platform},
    )
    rng = np.random.default_rng(seed)
    cams = rig.names
    intr = {c.name: K_dist_to_intrinsics(c.K, c.dist) for c in rig.cameras}
    if stereo_intrinsics is not None:
        intr.update({c.name: np.asarray(stereo_intrinsics, float).copy()
                     for c in rig.cameras if c.role == "stereo"})  # fmt: skip
    T = {c.name: c.T_base_cam for c in rig.cameras}
    res = {c.name: c.resolution for c in rig.cameras}
    dets: list[BoardDetection] = []
    bodies: dict[BodyKey, np.ndarray] = {}

    def observe(c: str, f: int, board: str, Tbb: np.ndarray) -> None:
        pts = layout.board_points[board]
        uv, pc = project(T[c], intr[c], pts @ Tbb[:3, :3].T + Tbb[:3, 3])
        to = T[c][:3, 3] - Tbb[:3, 3]
        if -(to @ Tbb[:3, 2]) / np.linalg.norm(to) < np.cos(np.radians(75)):
            return
        w, h = res[c]
        ok = (pc[:, 2] > 0.2) & (uv[:, 0] > 2) & (uv[:, 0] < w - 3) & (uv[:, 1] > 2)
        ok &= uv[:, 1] < h - 3
        if ok.sum() < 8:
            return
        ids = np.nonzero(ok)[0].astype(np.int64)
        dets.append(
            BoardDetection(c, f, board, ids, uv[ok] + rng.normal(0, sigma_px, (len(ids), 2)))
        )

    wp = layout.board_points["wand"]
    for f in range(n_frames):
        c = cams[f % len(cams)]
        Tc = T[c]
        is_pose = rig[c].role == "pose"
        d = rng.uniform(1.5, 7.0) if is_pose else rng.uniform(0.8, 2.5)
        w, h = res[c]
        u, v = rng.uniform(0.15, 0.85) * w, rng.uniform(0.15, 0.85) * h
        ray = np.array([(u - intr[c][2]) / intr[c][0], (v - intr[c][3]) / intr[c][1], 1.0])
        origin = Tc[:3, :3] @ (ray / np.linalg.norm(ray) * d) + Tc[:3, 3]
        Tbb = board_facing(origin, Tc[:3, 3], np.radians(rng.uniform(0, 50)), rng)
        Tbb[:3, 3] -= Tbb[:3, :3] @ wp.mean(axis=0)
        bodies[("board", "wand", str(f))] = Tbb
        for cc in cams:
            observe(cc, f, "wand", Tbb)
            if f % 10 == 0:
                for b, Tf in layout.fixed.items():
                    observe(cc, f, b, Tf)
    return SynthScene(cams, (0, 0), layout, dets, T, intr, bodies, sigma_px)


def cogiro_plan_scene(
    n_frames: int = 300,
    resolution_scale: float = 0.5,
    sigma_px: tuple[float, float] = (0.08, 0.04),
    min_square_px: float = 22.0,
    seed: int = 0,
) -> SynthScene:
    """Corner observations of the calibration set that ``cdpr dataset make --kind calibration``
    would render (same view plan, :func:`cdpr_datasets.make_sets.calibration_plan`), by
    projection only: every board (fixed, platform, wand) in every frame and camera, a corner
    kept where it is in the image, its board faces the camera within 70 deg and its squares
    appear at least ``min_square_px`` wide (a proxy for marker detectability: at half
    resolution 22 px reproduces the rendered sets' figures); Gaussian noise ``sigma_px``
    (pose, stereo cameras); no occlusion. ``resolution_scale`` as in ``--resolution-scale``.
    """
    from cdpr_calib.projection import K_dist_to_intrinsics
    from cdpr_calib.targets import corner_points_board
    from cdpr_datasets.make_sets import calibration_plan
    from cdpr_datasets.site_presets import load_site_preset
    from cdpr_servo.robot import load_robot

    rig, targets, site = load_site_preset()
    if resolution_scale != 1.0:
        rig = rig.scaled(resolution_scale)
    plans = calibration_plan(load_robot("cogiro"), rig, targets, site, n_frames, seed)
    layout = TargetLayout(
        board_points={b.name: corner_points_board(b) for b in targets.boards},
        fixed={f.board: f.T_base_board for f in targets.fixed},
        platform={p.board: p.T_platform_board for p in targets.platform},
    )
    n_cols = {b.name: b.squares[0] - 1 for b in targets.boards}
    cams = rig.names
    intr = {c.name: K_dist_to_intrinsics(c.K, c.dist) for c in rig.cameras}
    T = {c.name: c.T_base_cam for c in rig.cameras}
    sig = {c.name: sigma_px[0] if c.role == "pose" else sigma_px[1] for c in rig.cameras}
    rng = np.random.default_rng([seed, 7])
    dets: list[BoardDetection] = []
    bodies: dict[BodyKey, np.ndarray] = {}

    def observe(c: str, f: int, board: str, Tbb: np.ndarray) -> None:
        pts = layout.board_points[board]
        uv, pc = project(T[c], intr[c], pts @ Tbb[:3, :3].T + Tbb[:3, 3])
        to = T[c][:3, 3] - Tbb[:3, 3]
        if -(to @ Tbb[:3, 2]) / np.linalg.norm(to) < np.cos(np.radians(70)):
            return
        g = uv.reshape(-1, n_cols[board], 2)
        dx = np.linalg.norm(np.diff(g, axis=1), axis=2)
        dy = np.linalg.norm(np.diff(g, axis=0), axis=2)
        side = np.full(g.shape[:2], np.inf)
        side[:, :-1] = np.minimum(side[:, :-1], dx)
        side[:, 1:] = np.minimum(side[:, 1:], dx)
        side[:-1, :] = np.minimum(side[:-1, :], dy)
        side[1:, :] = np.minimum(side[1:, :], dy)
        w, h = rig[c].resolution
        ok = (pc[:, 2] > 0.2) & (uv[:, 0] > 4) & (uv[:, 0] < w - 5)
        ok &= (uv[:, 1] > 4) & (uv[:, 1] < h - 5) & (side.ravel() >= min_square_px)
        if ok.sum() < min(8, len(pts)):
            return
        ids = np.nonzero(ok)[0].astype(np.int64)
        noise = rng.normal(0, sig[c], (len(ids), 2))
        dets.append(BoardDetection(c, f, board, ids, uv[ok] + noise))

    for pl in plans:
        for b, Tbb in pl.boards:
            bodies[("board", b, str(pl.frame_id))] = Tbb
        for c in cams:
            for b, Tf in layout.fixed.items():
                observe(c, pl.frame_id, b, Tf)
            for b, Tbb in pl.boards:
                observe(c, pl.frame_id, b, Tbb)
            for b, Tpb in layout.platform.items():
                observe(c, pl.frame_id, b, pl.T_base_platform @ Tpb)
    res = rig[cams[0]].resolution
    return SynthScene(cams, (int(res[0]), int(res[1])), layout, dets, T, intr, bodies,
                      float(max(sigma_px)))  # fmt: skip
