"""OpenCV ChArUco corners against the renderer's truth (used by tests and ``cdpr bench``).

The truth of a board corner is the projection, through the ground-truth camera, of OpenCV's
``getChessboardCorners()`` placed at the board's true pose. Detection is plain OpenCV:
``cv2.aruco.CharucoDetector`` followed by ``cv2.cornerSubPix``.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from cdpr_calib.camera_model import CameraModel
from cdpr_calib.targets import BoardSpec, corner_points_board, cv_board
from cdpr_core.types import FloatArray


def auto_refine_window(corners: FloatArray, margin_fraction: float = 0.5) -> int:
    """``cornerSubPix`` half window (px) from the detected corner spacing.

    ~1/6 of the spacing, kept inside the white margin between the corner and the markers
    (``margin_fraction`` = (square - marker) / 2 / square) so that marker edges stay out of
    the window, in [2, 8] px.
    """
    if len(corners) < 2:
        return 3
    d = np.linalg.norm(corners[:, None] - corners[None], axis=-1)
    d[d == 0] = np.inf
    spacing = float(np.median(d.min(axis=1)))
    win = min(spacing / 6.0, margin_fraction * spacing - 1.5)
    return int(np.clip(round(win), 2, 8))


def detect_charuco(
    img: NDArray[np.uint8], spec: BoardSpec, refine_win: int | None = None
) -> tuple[NDArray[np.int64], FloatArray]:
    """Detect the ChArUco corners of ``spec`` in a grey image.

    ``refine_win``: ``cornerSubPix`` half window (px); ``None`` picks ~1/6 of the corner
    spacing (:func:`auto_refine_window`); 0 keeps the detector's corners.

    Returns
    -------
    ids (n,) ChArUco corner ids and corners (n, 2) in pixels (OpenCV convention).
    """
    det = cv2.aruco.CharucoDetector(cv_board(spec))
    corners, ids, _, _ = det.detectBoard(img)
    if ids is None or len(ids) == 0:
        return np.zeros(0, dtype=np.int64), np.zeros((0, 2))
    c = np.asarray(corners, dtype=np.float32).reshape(-1, 1, 2)
    if refine_win is None:
        margin = 0.5 * (spec.square_m - spec.marker_m) / spec.square_m
        refine_win = auto_refine_window(c.reshape(-1, 2).astype(float), margin)
    if refine_win > 0:
        crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4)
        c = np.asarray(
            cv2.cornerSubPix(img, c, (refine_win, refine_win), (-1, -1), crit), dtype=np.float32
        )
    return np.asarray(ids, dtype=np.int64).ravel(), np.asarray(c, dtype=float).reshape(-1, 2)


def true_corners_px(cam: CameraModel, spec: BoardSpec, T_base_board: FloatArray) -> FloatArray:
    """Projected true ChArUco corners (n, 2), row = corner id (NaN behind the camera)."""
    p = corner_points_board(spec) @ T_base_board[:3, :3].T + T_base_board[:3, 3]
    uv = cam.project(p)
    uv[~cam.points_in_front(p)] = np.nan
    return uv


def corner_errors(
    img: NDArray[np.uint8], cam: CameraModel, spec: BoardSpec, T_base_board: FloatArray,
    refine_win: int | None = None,
) -> FloatArray:  # fmt: skip
    """Distances (n,) px between detected corners and the projected truth."""
    ids, uv = detect_charuco(img, spec, refine_win)
    if len(ids) == 0:
        return np.zeros(0)
    truth = true_corners_px(cam, spec, T_base_board)
    return np.asarray(np.linalg.norm(uv - truth[ids], axis=1))
