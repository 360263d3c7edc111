"""Synthetic corner observations with known ground truth (tests and Monte-Carlo benches).

A CoGiRo-like scene: pose cameras 8-12 m from a ~1 m platform carrying planar boards on its
top and side faces. Corners are projected with ``cv2.projectPoints`` and perturbed by white
Gaussian pixel noise. Nothing here reads images: it isolates the estimation core.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from cdpr_core.geometry import look_at
from cdpr_core.types import FloatArray
from cdpr_perception.cameras import PerceptionCamera, project_base, simple_camera
from cdpr_perception.observations import CameraCorners


@dataclass
class SyntheticTarget:
    """Planar boards on the platform: corners (n, 3) in the platform frame, board index (n,),
    outward normals (n_boards, 3) in the platform frame."""

    p_platform: FloatArray
    board: NDArray[np.int64]
    normals_platform: FloatArray


def pose_cameras(
    n: int = 4,
    radius_m: float = 9.0,
    height_m: float = 5.5,
    look_at_base: tuple[float, float, float] = (0.0, 0.0, 1.5),
    resolution: tuple[int, int] = (2048, 1536),
    focal_px: float = 2400.0,
    dist: tuple[float, ...] = (-0.05, 0.01, 0.0, 0.0, 0.0),
    rng: np.random.Generator | None = None,
    model: str = "opencv",
) -> list[PerceptionCamera]:
    """``n`` pose cameras on a circle of ``radius_m`` around the workspace, ``height_m`` up,
    with the lens ``model`` (``dist`` its coefficients)."""
    rng = np.random.default_rng(0) if rng is None else rng
    cams = []
    w, h = resolution
    for j in range(n):
        a = np.deg2rad(45.0 + 360.0 * j / n) + rng.normal(0, 0.05)
        eye = np.array([radius_m * np.cos(a), 0.75 * radius_m * np.sin(a), height_m])
        T = look_at(eye, np.asarray(look_at_base) + rng.normal(0, 0.1, 3))
        K = np.array(
            [[focal_px, 0, (w - 1) / 2 + rng.normal(0, 5)],
             [0, focal_px, (h - 1) / 2 + rng.normal(0, 5)],
             [0, 0, 1]]
        )
        cams.append(simple_camera(f"cam{j:02d}", K, np.asarray(dist, float), (w, h), T,
                                  model=model))
    return cams


def platform_target(
    size_m: float = 1.0, squares: int = 6, square_m: float = 0.12
) -> SyntheticTarget:
    """Boards with ``(squares-1)^2`` inner corners centred on the top face and the four sides
    of a cube of edge ``size_m`` whose bottom-face centre is the platform origin."""
    g = (np.arange(squares - 1) - (squares - 2) / 2.0) * square_m
    gx, gy = np.meshgrid(g, g)
    grid = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    half = size_m / 2
    faces = [
        (np.array([0, 0, 1.0]), np.array([0, 0, size_m])),
        (np.array([1.0, 0, 0]), np.array([half, 0, half])),
        (np.array([-1.0, 0, 0]), np.array([-half, 0, half])),
        (np.array([0, 1.0, 0]), np.array([0, half, half])),
        (np.array([0, -1.0, 0]), np.array([0, -half, half])),
    ]
    pts, board, normals = [], [], []
    for b, (nrm, centre) in enumerate(faces):
        # rotation taking board z to the face normal
        R, _ = Rotation.align_vectors([nrm], [[0, 0, 1.0]])
        pts.append(grid @ R.as_matrix().T + centre)
        board.append(np.full(len(grid), b))
        normals.append(nrm)
    return SyntheticTarget(np.concatenate(pts), np.concatenate(board), np.array(normals))


def random_platform_pose(rng: np.random.Generator, spread_m: float = 1.5,
                         tilt_deg: float = 10.0) -> FloatArray:
    """A ``T_base_platform`` (4, 4) near the workspace centre."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rng.normal(0, np.deg2rad(tilt_deg), 3)).as_matrix()
    T[:3, 3] = np.array([0.0, 0.0, 1.0]) + rng.uniform(-spread_m, spread_m, 3) * [1, 1, 0.3]
    return T


def observe(
    cams: list[PerceptionCamera],
    target: SyntheticTarget,
    T_base_platform: FloatArray,
    sigma_px: float,
    rng: np.random.Generator,
    hidden: set[int] | None = None,
    min_cos: float = 0.15,
) -> list[CameraCorners]:
    """Noisy corner observations of every camera not in ``hidden`` (indices) that sees a board
    front-facing (cosine between the normal and the view ray > ``min_cos``) inside the image."""
    hidden = set() if hidden is None else hidden
    R = T_base_platform[:3, :3]
    p_base = target.p_platform @ R.T + T_base_platform[:3, 3]
    n_base = target.normals_platform @ R.T
    out = []
    ids = np.arange(len(target.p_platform))
    for j, cam in enumerate(cams):
        if j in hidden:
            continue
        uv, depth = project_base(cam, p_base)
        view = cam.T_base_cam[:3, 3] - p_base
        view /= np.linalg.norm(view, axis=1, keepdims=True)
        facing = np.einsum("ij,ij->i", view, n_base[target.board]) > min_cos
        w, h = cam.resolution
        inside = (uv[:, 0] > 2) & (uv[:, 0] < w - 3) & (uv[:, 1] > 2) & (uv[:, 1] < h - 3)
        m = facing & inside & (depth > 0)
        if m.sum() < 4:
            continue
        noisy = uv[m] + rng.normal(0, sigma_px, (int(m.sum()), 2))
        out.append(CameraCorners(j, target.board[m], ids[m], noisy, target.p_platform[m]))
    return out


def stereo_pair_looking_at(
    A_base: FloatArray, direction: FloatArray, distance_m: float = 3.0,
    resolution: tuple[int, int] = (1280, 960), focal_px: float = 1400.0,
    along_m: float = 1.0, model: str = "opencv",
    dist: tuple[float, ...] = (-0.03, 0.005, 0.0, 0.0, 0.0),
) -> list[PerceptionCamera]:
    """Two cameras ~``distance_m`` from the point ``along_m`` down the cable from A, with a
    baseline across the cable (not parallel to it), lens ``model`` with coefficients
    ``dist``."""
    d = np.asarray(direction, float)
    d /= np.linalg.norm(d)
    target = np.asarray(A_base, float) + along_m * d
    side = np.cross(d, [0, 0, 1.0])
    side /= np.linalg.norm(side)
    up = np.cross(side, d)
    cams = []
    w, h = resolution
    K = np.array([[focal_px, 0, (w - 1) / 2], [0, focal_px, (h - 1) / 2], [0, 0, 1]])
    for k, s in enumerate((-1.0, 1.0)):
        eye = target + distance_m * (0.8 * side * s - 0.6 * up) * 1.0
        cam = simple_camera(f"st{k}", K, np.asarray(dist, float), (w, h),
                            look_at(eye, target), role="stereo",
                            pair={"index": 0, "side": ("left", "right")[k]}, model=model)
        cams.append(cam)
    return cams


def render_cable(
    cam: Any, points_base: FloatArray, width_px: float = 3.0,
    background: float = 200.0, contrast: float = 120.0, noise_grey: float = 2.0,
    rng: np.random.Generator | None = None,
) -> NDArray[np.uint8]:
    """Grey image of a dark cable (Gaussian cross-profile of ``width_px`` FWHM-ish) through the
    projections of densely sampled centreline points (n, 3), plus Gaussian grey noise."""
    import cv2
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(0) if rng is None else rng
    uv, depth = project_base(cam, points_base)
    w, h = cam.resolution
    keep = (depth > 0.1) & (np.abs(uv[:, 0] - w / 2) < w) & (np.abs(uv[:, 1] - h / 2) < h)
    uv = uv[keep]
    img = np.full((h, w), background, float)
    if len(uv) >= 2:
        # resample the polyline at 0.05 px
        seg = np.linalg.norm(np.diff(uv, axis=0), axis=1)
        s = np.concatenate([[0], np.cumsum(seg)])
        ss = np.arange(0, s[-1], 0.05)
        dense = np.column_stack([np.interp(ss, s, uv[:, 0]), np.interp(ss, s, uv[:, 1])])
        tree = cKDTree(dense)
        band = np.zeros((h, w), np.uint8)
        pts = np.round(dense[::20] * 16).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(band, [pts], False, 255, thickness=int(np.ceil(8 * width_px)) + 2,
                      shift=4)
        ys, xs = np.nonzero(band)
        dist, _ = tree.query(np.column_stack([xs, ys]), distance_upper_bound=4 * width_px)
        sig = width_px / 2.355
        prof = np.where(np.isfinite(dist), np.exp(-0.5 * (dist / sig) ** 2), 0.0)
        img[ys, xs] -= contrast * prof
    img += rng.normal(0, noise_grey, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def render_platform_boards(
    cam: Any, targets: Any, T_base_platform: FloatArray, background: int = 128,
    px_per_square: int = 120, noise_grey: float = 1.0, rng: np.random.Generator | None = None,
    fixed_boards: bool = False,
) -> NDArray[np.uint8]:
    """Grey image of the platform target's ChArUco boards seen by ``cam`` (a planar warp of
    each board's OpenCV image; distortion is ignored, so use a distortion-free camera).
    ``fixed_boards``: the fixed boards of ``targets`` too, drawn first (the platform hides
    them, never the reverse).

    Test helper standing in for the dataset renderer."""
    rng = np.random.default_rng(0) if rng is None else rng
    w, h = cam.resolution
    img = np.full((h, w), float(background))
    T_cam_base = np.linalg.inv(np.asarray(cam.T_base_cam, float))
    placed = [(fb.board, T_cam_base @ np.asarray(fb.T_base_board, float))
              for fb in (targets.fixed if fixed_boards else [])]
    placed += [(pb.board, T_cam_base @ T_base_platform @ np.asarray(pb.T_platform_board, float))
               for pb in targets.platform]
    for board, T_cam_board in placed:
        img = _draw_board(img, cam, targets.board(board), T_cam_board, px_per_square)
    img += rng.normal(0, noise_grey, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def _draw_board(img: FloatArray, cam: Any, spec: Any, T_cam_board: FloatArray,
                px_per_square: int) -> FloatArray:
    """``img`` (h, w) with the board ``spec`` at ``T_cam_board`` warped over it."""
    import cv2

    from cdpr_calib.targets import cv_board

    if T_cam_board[2, 2] <= 0.05:  # board z points into the board: printed face is at -z
        return img
    h, w = img.shape
    K = np.asarray(cam.K, float)
    nx, ny = spec.squares
    bw, bh = nx * px_per_square, ny * px_per_square
    board_img = cv_board(spec).generateImage((bw, bh), marginSize=0, borderBits=1)
    s = spec.square_m / px_per_square
    src = np.array([[0, 0], [bw, 0], [bw, bh], [0, bh]], np.float32) - 0.5
    P = np.array([[0, 0, 0], [bw * s, 0, 0], [bw * s, bh * s, 0], [0, bh * s, 0]])
    pc = P @ T_cam_board[:3, :3].T + T_cam_board[:3, 3]
    if np.any(pc[:, 2] <= 0):
        return img
    dst = (pc[:, :2] / pc[:, 2:]) @ K[:2, :2].T + K[:2, 2]
    H = cv2.getPerspectiveTransform(src, dst.astype(np.float32))
    warped = cv2.warpPerspective(board_img.astype(np.float32), H, (w, h),
                                 flags=cv2.INTER_AREA)
    mask = cv2.warpPerspective(np.ones_like(board_img, np.float32), H, (w, h),
                               flags=cv2.INTER_AREA)
    return np.asarray(img * (1 - mask) + warped)


def target_from_platform(pt: Any) -> SyntheticTarget:
    """A :class:`SyntheticTarget` from a ``target_detection.PlatformTarget`` (the boards of a
    ``targets.yaml``), corner order = global corner ids."""
    board = np.concatenate([np.full(len(p), b) for b, p in enumerate(pt.p_platform)])
    return SyntheticTarget(pt.all_points(), board, pt.normals_platform())
