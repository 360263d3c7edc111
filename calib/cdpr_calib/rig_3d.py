"""3D export of a rig for viewers (MeshLab, CloudCompare, Open3D): camera frusta as a PLY line set.

Each camera contributes its centre, the four corners of its image plane back-projected to
``depth_m`` (through the pinhole part of K; distortion does not change a frustum's corners
much and is ignored here) and the edges between them; an optional set of points (e.g. the
robot's drawing points A_i) is added as isolated vertices joined to nothing.

The file is a binary little-endian PLY with a ``vertex`` element (``double x, y, z`` [m], base
frame) and an ``edge`` element (``int vertex1, vertex2`` and ``uchar red, green, blue``), the
layout MeshLab, CloudCompare and Open3D read as a line set; it is written atomically.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cdpr_calib.camera_model import CameraModel
from cdpr_core.atomic_io import write_bytes_atomic
from cdpr_core.types import FloatArray, IntArray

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


@dataclass(frozen=True)
class LineSet:
    """Vertices (n, 3) [m, base frame], edges (m, 2) as vertex indices, edge colours (m, 3)
    in [0, 1]."""

    points: FloatArray
    lines: IntArray
    colors: FloatArray


def rig_line_set(
    cameras: Sequence[CameraModel],
    depth_m: float = 0.5,
    extra_points_base: FloatArray | None = None,
) -> LineSet:
    """Line set of the camera frusta (pose cameras red, stereo cameras blue)."""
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
    return LineSet(
        points=np.asarray(pts, dtype=float).reshape(-1, 3),
        lines=np.asarray(lines, dtype=np.int64).reshape(-1, 2),
        colors=np.asarray(colours, dtype=float).reshape(-1, 3),
    )


def line_set_ply_bytes(ls: LineSet) -> bytes:
    """The binary little-endian PLY encoding of ``ls`` (module docstring)."""
    n, m = len(ls.points), len(ls.lines)
    if m and (ls.lines.min() < 0 or ls.lines.max() >= n):
        raise ValueError(f"line set: edge index outside the {n} vertices")
    header = (
        "ply\nformat binary_little_endian 1.0\ncomment cdpr-vision rig frusta\n"
        f"element vertex {n}\nproperty double x\nproperty double y\nproperty double z\n"
        f"element edge {m}\nproperty int vertex1\nproperty int vertex2\n"
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
    )
    edges = np.zeros(m, dtype=[("v", "<i4", 2), ("rgb", "u1", 3)])
    edges["v"] = ls.lines
    edges["rgb"] = np.clip(np.round(255.0 * ls.colors), 0, 255)
    return header.encode("ascii") + ls.points.astype("<f8").tobytes() + edges.tobytes()


def write_rig_ply(
    path: str | Path,
    cameras: Sequence[CameraModel],
    depth_m: float = 0.5,
    extra_points_base: FloatArray | None = None,
) -> Path:
    """Write the rig's frusta (and ``extra_points_base``) to a PLY file atomically."""
    path = Path(path)
    write_bytes_atomic(path, line_set_ply_bytes(rig_line_set(cameras, depth_m, extra_points_base)))
    return path
