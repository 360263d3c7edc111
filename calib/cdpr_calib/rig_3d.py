"""3D export of a rig for viewers (MeshLab, CloudCompare, Open3D): camera frusta as a PLY line set.

Each camera contributes its centre, the four corners of its image plane back-projected to
``depth_m`` (through the pinhole part of K; distortion does not change a frustum's corners
much and is ignored here) and the edges between them; an optional set of points (e.g. the
robot's drawing points A_i) is added as isolated vertices joined to nothing. Written with
``open3d.io.write_line_set`` through :mod:`cdpr_calib.atomic_io`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import open3d as o3d

from cdpr_calib.atomic_io import atomic_path
from cdpr_calib.camera_model import CameraModel
from cdpr_core.types import FloatArray

ROLE_COLOURS = {"pose": (0.85, 0.1, 0.1), "stereo": (0.1, 0.3, 0.85)}


def frustum_points_base(cam: CameraModel, depth_m: float) -> FloatArray:
    """Centre and the 4 image-corner rays at ``depth_m`` of one camera, (5, 3), base frame."""
    w, h = cam.resolution
    corners_px = np.array([[0.0, 0.0], [w - 1.0, 0.0], [w - 1.0, h - 1.0], [0.0, h - 1.0]])
    K_inv = np.linalg.inv(np.asarray(cam.K, dtype=float))
    rays = (K_inv @ np.column_stack([corners_px, np.ones(4)]).T).T  # z = 1 in the camera
    p_cam = np.vstack([np.zeros(3), depth_m * rays])
    T = np.asarray(cam.T_base_cam, dtype=float)
    return np.asarray(p_cam @ T[:3, :3].T + T[:3, 3])


def rig_line_set(
    cameras: Sequence[CameraModel],
    depth_m: float = 0.5,
    extra_points_base: FloatArray | None = None,
) -> o3d.geometry.LineSet:
    """Open3D line set of the camera frusta (pose cameras red, stereo cameras blue)."""
    points: list[FloatArray] = []
    lines: list[tuple[int, int]] = []
    colours: list[tuple[float, float, float]] = []
    for cam in cameras:
        base = len(points) * 5
        points.append(frustum_points_base(cam, depth_m))
        edges = [(0, 1), (0, 2), (0, 3), (0, 4), (1, 2), (2, 3), (3, 4), (4, 1)]
        lines += [(base + a, base + b) for a, b in edges]
        colours += [ROLE_COLOURS.get(cam.role, (0.3, 0.3, 0.3))] * len(edges)
    pts = np.vstack(points) if points else np.zeros((0, 3))
    if extra_points_base is not None and len(extra_points_base):
        pts = np.vstack([pts, np.asarray(extra_points_base, dtype=float)])
    ls = o3d.geometry.LineSet()
    ls.points = o3d.utility.Vector3dVector(pts)
    ls.lines = o3d.utility.Vector2iVector(np.asarray(lines, dtype=np.int32).reshape(-1, 2))
    ls.colors = o3d.utility.Vector3dVector(np.asarray(colours, dtype=float).reshape(-1, 3))
    return ls


def write_rig_ply(
    path: str | Path,
    cameras: Sequence[CameraModel],
    depth_m: float = 0.5,
    extra_points_base: FloatArray | None = None,
) -> Path:
    """Write the rig's frusta (and ``extra_points_base``) to a PLY file atomically."""
    path = Path(path)
    ls = rig_line_set(cameras, depth_m, extra_points_base)
    with atomic_path(path) as tmp:
        if not o3d.io.write_line_set(tmp, ls, write_ascii=False):
            raise OSError(f"open3d could not write the rig line set to {path}")
    return path
