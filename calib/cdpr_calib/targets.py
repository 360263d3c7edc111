"""Fiducial boards and the target file ``targets.yaml`` (DESIGN §4.2).

Layout::

    boards:
      - {name, type: charuco, squares: [nx, ny], square_m, marker_m,
         dictionary: DICT_5X5_1000, legacy: false, first_marker_id: 0}
    platform: [{board: <name>, T_platform_board: 4x4}]    # the platform target
    fixed:    [{board: <name>, T_base_board: 4x4}]        # surveyed reference boards

A board's points are those of OpenCV's ``cv2.aruco.CharucoBoard`` built from these parameters,
in the board frame as OpenCV defines it (origin at the board's outer corner, ``x`` along the
``nx`` squares, ``y`` along the ``ny`` squares, ``z`` = x cross y, into the board), with marker
ids ``first_marker_id .. first_marker_id + n_markers - 1``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from cdpr_calib.yaml_io import load_yaml_file, top_level_mapping, write_yaml_atomic

FloatArray = NDArray[np.float64]
BOARD_TYPES = ("charuco",)


class TargetFileError(ValueError):
    """A target file is missing or invalid; the message names file, board and field."""


def _rigid(value: Any, what: str) -> FloatArray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (4, 4) or not np.all(np.isfinite(arr)):
        raise TargetFileError(f"{what} must be a finite 4x4 matrix, got shape {arr.shape}")
    R = arr[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) <= 0:
        raise TargetFileError(f"{what}: rotation block is not a rotation")
    if not np.allclose(arr[3], [0, 0, 0, 1]):
        raise TargetFileError(f"{what}: last row must be [0, 0, 0, 1]")
    return arr


@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board: ``squares = (nx, ny)``, sizes in metres, cv2.aruco dictionary name."""

    name: str
    type: str
    squares: tuple[int, int]
    square_m: float
    marker_m: float
    dictionary: str
    legacy: bool = False
    first_marker_id: int = 0

    def __post_init__(self) -> None:
        where = f"board '{self.name}'"
        if self.type not in BOARD_TYPES:
            raise TargetFileError(f"{where}: field 'type' must be one of {BOARD_TYPES}")
        nx, ny = (int(v) for v in self.squares)
        if nx < 2 or ny < 2:
            raise TargetFileError(f"{where}: field 'squares' must be >= 2 each")
        object.__setattr__(self, "squares", (nx, ny))
        if not (0 < self.marker_m < self.square_m):
            raise TargetFileError(f"{where}: need 0 < marker_m < square_m")
        if not hasattr(cv2.aruco, self.dictionary) or not self.dictionary.startswith("DICT_"):
            raise TargetFileError(f"{where}: unknown field 'dictionary' {self.dictionary!r}")
        dic = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        n_dict = int(dic.bytesList.shape[0])
        if self.first_marker_id < 0 or self.first_marker_id + self.n_markers > n_dict:
            raise TargetFileError(
                f"{where}: marker ids {self.first_marker_id}..."
                f"{self.first_marker_id + self.n_markers - 1} exceed {self.dictionary} "
                f"({n_dict} markers)"
            )

    @property
    def n_markers(self) -> int:
        """Number of ArUco markers on the board."""
        return (self.squares[0] * self.squares[1]) // 2

    @property
    def n_corners(self) -> int:
        """Number of ChArUco (chessboard inner) corners."""
        return (self.squares[0] - 1) * (self.squares[1] - 1)

    @property
    def size_m(self) -> tuple[float, float]:
        """Board extent (x, y), m."""
        return (self.squares[0] * self.square_m, self.squares[1] * self.square_m)

    @property
    def marker_ids(self) -> NDArray[np.int32]:
        """Marker ids in OpenCV's board order."""
        return np.arange(
            self.first_marker_id, self.first_marker_id + self.n_markers, dtype=np.int32
        )

    @property
    def marker_bits(self) -> int:
        """Bits across a marker, border included (e.g. 7 for 5x5 dictionaries)."""
        dic = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return int(dic.markerSize) + 2


def cv_board(spec: BoardSpec) -> cv2.aruco.CharucoBoard:
    """The OpenCV ``CharucoBoard`` of ``spec`` (ids offset by ``first_marker_id``)."""
    dic = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec.dictionary))
    board = cv2.aruco.CharucoBoard(
        spec.squares, float(spec.square_m), float(spec.marker_m), dic, spec.marker_ids
    )
    board.setLegacyPattern(bool(spec.legacy))
    return board


def corner_points_board(spec: BoardSpec) -> FloatArray:
    """ChArUco corners (n, 3) in the board frame, m: ``board.getChessboardCorners()``.

    Row ``j`` is the corner with ChArUco id ``j``.
    """
    return np.asarray(cv_board(spec).getChessboardCorners(), dtype=float).reshape(-1, 3)


def marker_corners_board(spec: BoardSpec) -> dict[int, FloatArray]:
    """Marker corners per marker id, each (4, 3) in the board frame (OpenCV order)."""
    board = cv_board(spec)
    pts = board.getObjPoints()
    ids = np.asarray(board.getIds()).ravel()
    return {int(i): np.asarray(p, dtype=float).reshape(4, 3) for i, p in zip(ids, pts, strict=True)}


@dataclass
class PlatformBoard:
    """A board of the platform target and its pose ``T_platform_board`` (4, 4)."""

    board: str
    T_platform_board: FloatArray


@dataclass
class FixedBoard:
    """A surveyed reference board and its pose ``T_base_board`` (4, 4)."""

    board: str
    T_base_board: FloatArray


@dataclass
class Targets:
    """All boards, the platform target and the fixed reference boards."""

    boards: list[BoardSpec]
    platform: list[PlatformBoard] = field(default_factory=list)
    fixed: list[FixedBoard] = field(default_factory=list)

    def __post_init__(self) -> None:
        names = [b.name for b in self.boards]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise TargetFileError(f"duplicate board names: {dup}")
        used = [p.board for p in self.platform] + [f.board for f in self.fixed]
        for board_name in used:
            if board_name not in names:
                raise TargetFileError(f"board '{board_name}' is used but not defined in 'boards'")
        # Marker ids of boards sharing a dictionary must not collide (detections are by id).
        seen: dict[tuple[str, int], str] = {}
        for b in self.boards:
            for i in b.marker_ids.tolist():
                key = (b.dictionary, int(i))
                if key in seen:
                    raise TargetFileError(
                        f"boards '{seen[key]}' and '{b.name}' share marker id {i} of {b.dictionary}"
                    )
                seen[key] = b.name

    def board(self, name: str) -> BoardSpec:
        """The board called ``name``."""
        for b in self.boards:
            if b.name == name:
                return b
        raise KeyError(f"no board '{name}'; boards: {[b.name for b in self.boards]}")


def board_to_dict(b: BoardSpec) -> dict[str, Any]:
    """Plain-data form of a board."""
    return {
        "name": b.name,
        "type": b.type,
        "squares": [int(b.squares[0]), int(b.squares[1])],
        "square_m": float(b.square_m),
        "marker_m": float(b.marker_m),
        "dictionary": b.dictionary,
        "legacy": bool(b.legacy),
        "first_marker_id": int(b.first_marker_id),
    }


def targets_to_dict(t: Targets) -> dict[str, Any]:
    """Plain-data form of the targets."""
    return {
        "boards": [board_to_dict(b) for b in t.boards],
        "platform": [
            {"board": p.board, "T_platform_board": np.asarray(p.T_platform_board).tolist()}
            for p in t.platform
        ],
        "fixed": [
            {"board": f.board, "T_base_board": np.asarray(f.T_base_board).tolist()} for f in t.fixed
        ],
    }


def _board_from_dict(d: Any, source: str, i: int) -> BoardSpec:
    if not isinstance(d, dict):
        raise TargetFileError(f"{source}: boards[{i}] must be a mapping")
    name = d.get("name", f"boards[{i}]")
    keys = ("name", "type", "squares", "square_m", "marker_m", "dictionary")
    missing = [k for k in keys if k not in d]
    if missing:
        raise TargetFileError(f"{source}: board '{name}': missing field(s) {missing}")
    try:
        sq = d["squares"]
        if not isinstance(sq, list | tuple) or len(sq) != 2:
            raise TargetFileError(f"board '{name}': field 'squares' must be [nx, ny]")
        return BoardSpec(
            name=str(d["name"]),
            type=str(d["type"]),
            squares=(int(sq[0]), int(sq[1])),
            square_m=float(d["square_m"]),
            marker_m=float(d["marker_m"]),
            dictionary=str(d["dictionary"]),
            legacy=bool(d.get("legacy", False)),
            first_marker_id=int(d.get("first_marker_id", 0)),
        )
    except (TargetFileError, TypeError, ValueError) as exc:
        msg = str(exc)
        if not msg.startswith("board '"):
            msg = f"board '{name}': {msg}"
        raise TargetFileError(f"{source}: {msg}") from None


def targets_from_dict(data: Any, source: str = "<dict>") -> Targets:
    """Validate a parsed target file."""
    data = top_level_mapping(data, source, TargetFileError)
    boards_raw = data.get("boards")
    if not isinstance(boards_raw, list) or not boards_raw:
        raise TargetFileError(f"{source}: field 'boards' must be a non-empty list")
    boards = [_board_from_dict(b, source, i) for i, b in enumerate(boards_raw)]
    platform: list[PlatformBoard] = []
    fixed: list[FixedBoard] = []
    for key, cls, tkey in (
        ("platform", PlatformBoard, "T_platform_board"),
        ("fixed", FixedBoard, "T_base_board"),
    ):
        raw = data.get(key) or []
        if not isinstance(raw, list):
            raise TargetFileError(f"{source}: field '{key}' must be a list")
        for i, e in enumerate(raw):
            if not isinstance(e, dict) or "board" not in e or tkey not in e:
                raise TargetFileError(f"{source}: {key}[{i}] needs fields 'board' and '{tkey}'")
            try:
                T = _rigid(e[tkey], f"{key}[{i}] (board '{e['board']}') field '{tkey}'")
            except TargetFileError as exc:
                raise TargetFileError(f"{source}: {exc}") from None
            (platform if key == "platform" else fixed).append(cls(str(e["board"]), T))  # type: ignore[arg-type]
    try:
        return Targets(boards, platform, fixed)
    except TargetFileError as exc:
        raise TargetFileError(f"{source}: {exc}") from None


def load_targets(path: str | Path) -> Targets:
    """Read and validate ``targets.yaml`` (errors name the file, board and field)."""
    path = Path(path)
    return targets_from_dict(load_yaml_file(path, "target file", TargetFileError), str(path))


def save_targets(targets: Targets, path: str | Path) -> None:
    """Write ``targets`` to ``path`` atomically."""
    write_yaml_atomic(targets_to_dict(targets), path)
