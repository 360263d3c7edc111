"""Corner observations of the platform target, the input of pose estimation.

Frames: ``p_platform`` are the target's corner positions in the platform (end-effector) frame,
metres; ``uv`` are detected pixels (OpenCV convention).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cdpr_core.types import FloatArray, IntArray


@dataclass
class CameraCorners:
    """Corners of the platform target seen by one camera.

    Attributes
    ----------
    cam_index : index of the camera in the list of pose cameras given to the estimators.
    board : (n,) index of the board each corner belongs to.
    corner_id : (n,) target-wide corner id (same physical corner => same id in every camera).
    uv : (n, 2) detected pixels.
    p_platform : (n, 3) corner positions in the platform frame, m.
    """

    cam_index: int
    board: IntArray
    corner_id: IntArray
    uv: FloatArray
    p_platform: FloatArray

    def __post_init__(self) -> None:
        self.board = np.asarray(self.board, dtype=np.int64).reshape(-1)
        self.corner_id = np.asarray(self.corner_id, dtype=np.int64).reshape(-1)
        self.uv = np.asarray(self.uv, dtype=float).reshape(-1, 2)
        self.p_platform = np.asarray(self.p_platform, dtype=float).reshape(-1, 3)
        n = len(self.uv)
        if not (len(self.board) == len(self.corner_id) == len(self.p_platform) == n):
            raise ValueError(
                f"camera {self.cam_index}: inconsistent corner arrays "
                f"(board {len(self.board)}, id {len(self.corner_id)}, uv {n}, "
                f"points {len(self.p_platform)})"
            )

    @property
    def n(self) -> int:
        """Number of corners."""
        return len(self.uv)

    def subset(self, mask: NDArray[np.bool_]) -> CameraCorners:
        """The corners selected by a boolean mask (n,)."""
        return CameraCorners(
            self.cam_index, self.board[mask], self.corner_id[mask], self.uv[mask],
            self.p_platform[mask],
        )


def stack(obs: list[CameraCorners]) -> tuple[IntArray, IntArray, FloatArray, FloatArray]:
    """Concatenate observations: (cam_index (m,), corner_id (m,), uv (m, 2), p_platform (m, 3))."""
    if not obs:
        return (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 3)))
    cam = np.concatenate([np.full(o.n, o.cam_index, dtype=np.int64) for o in obs])
    cid = np.concatenate([o.corner_id for o in obs])
    uv = np.concatenate([o.uv for o in obs])
    p = np.concatenate([o.p_platform for o in obs])
    return cam, cid, uv, p
