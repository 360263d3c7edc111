"""Precomputed 2D detections: one OpenCV ``FileStorage`` JSON file per camera.

The layout of the image points of OpenCV's multiview calibration sample, one camera per file
(``<camera>.json``, the camera named by the file's stem)::

    {
      "image_size": opencv-matrix 1x2 [w, h]      (px; required: the intrinsics need it)
      "board": "wand"                             (optional: default the targets' only board)
      "frame_0": opencv-matrix N x 2              (N = the board's corner count, in the order
      "frame_3": ...                               of its points; a corner not seen: -1, -1)
      "frame_5_fixed0": ...                       (frame 5, board 'fixed0': several boards)
    }

The board points are those of the targets file (``--targets``); frame ``i`` is frame set
``i`` of every camera (frames go by index). Files are read with ``cv2.FileStorage``; a file
with the wrong number of points, a frame key that is not ``frame_<i>`` or a board the targets
do not define is an error naming the file, frame and board.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from .detect import ImageDetections
from .frame_sync import group_by_index
from .image_set import DatasetError, ImageEntry
from .targets import Targets

FRAME_KEY = re.compile(r"^frame_(\d+)(?:_(.+))?$")
MISSING = -1.0


class DetectionsFileError(DatasetError):
    """A detections file is malformed (names the file, frame and board)."""


def _looks_like_detections(path: Path) -> bool:
    try:
        head = path.open("rb").read(4096).decode("utf-8", "replace")
    except OSError:
        return False
    return head.lstrip().startswith("{") and '"frame_' in head


def is_detections_folder(path: Path) -> bool:
    """Whether ``path`` is a folder of OpenCV detections files (``*.json`` with frame keys)."""
    files = sorted(path.glob("*.json")) if path.is_dir() else []
    return bool(files) and all(_looks_like_detections(f) for f in files)


def write_detections(dets: list[ImageDetections], targets: Targets, out_dir: str | Path,
                     resolution: dict[str, tuple[int, int]]) -> list[Path]:
    """Write ``dets`` as one FileStorage JSON file per camera (corners as doubles, so they
    read back bit-exactly); returns the files."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    boards = {b.name: b for b in targets.boards}
    single = len(boards) == 1
    paths = []
    for cam in sorted({d.camera for d in dets}):
        path = out / f"{cam}.json"
        tmp = out / f".{cam}.tmp.json"
        fs = cv2.FileStorage(str(tmp), cv2.FileStorage_WRITE)
        w, h = resolution[cam]
        fs.write("image_size", np.array([[w, h]], dtype=np.int32))
        for d in sorted((d for d in dets if d.camera == cam), key=lambda d: d.frame_id):
            for name, (ids, uv) in sorted(d.boards.items()):
                full = np.full((boards[name].n_corners, 2), MISSING)
                full[np.asarray(ids, dtype=int)] = uv
                fs.write(f"frame_{d.frame_id}" + ("" if single else f"_{name}"), full)
        fs.release()
        tmp.replace(path)
        paths.append(path)
    return paths


def read_detections(path: Path, targets: Targets, camera: str
                    ) -> tuple[tuple[int, int], dict[int, dict[str, tuple[NDArray[np.int64],
                                                                         NDArray[np.float64]]]]]:
    """Image size and ``frame -> board -> (ids, corners)`` of one camera's file.

    Raises
    ------
    DetectionsFileError
    """
    try:
        fs = cv2.FileStorage(str(path), cv2.FileStorage_READ)
    except cv2.error as exc:
        raise DetectionsFileError(f"{path}: not a FileStorage JSON file ({exc.msg})") from None
    if not fs.isOpened():
        raise DetectionsFileError(f"{path}: cannot be opened as a FileStorage file")
    root = fs.root()
    size_node = fs.getNode("image_size")
    size = None if size_node.empty() else size_node.mat()
    if size is None or np.asarray(size).size != 2:
        raise DetectionsFileError(f"{path}: field 'image_size' must be a 1x2 matrix [w, h] px")
    wh = (int(np.asarray(size).ravel()[0]), int(np.asarray(size).ravel()[1]))
    names = {b.name: b for b in targets.boards}
    board_node = fs.getNode("board")
    default = board_node.string() if not board_node.empty() else None
    if default is None and len(names) == 1:
        default = next(iter(names))
    out: dict[int, dict[str, tuple[Any, Any]]] = {}
    for key in root.keys():
        if key in ("image_size", "board"):
            continue
        m = FRAME_KEY.match(key)
        if not m:
            raise DetectionsFileError(f"{path}: key {key!r} is not frame_<i> or "
                                      "frame_<i>_<board>")
        fid = int(m.group(1))
        board = m.group(2) or default
        if board is None:
            raise DetectionsFileError(f"{path} {key}: which board? the targets define "
                                      f"{sorted(names)}: write frame_{fid}_<board> or a "
                                      "'board' field")
        if board not in names:
            raise DetectionsFileError(f"{path} {key}: board {board!r} is not in the targets "
                                      f"({sorted(names)})")
        try:
            pts = fs.getNode(key).mat()
        except cv2.error as exc:
            raise DetectionsFileError(f"{path} {key} (camera {camera}): malformed matrix "
                                      f"({exc.msg.strip()})") from None
        n = names[board].n_corners
        if pts is None or pts.ndim != 2 or pts.shape[1] != 2:
            raise DetectionsFileError(f"{path} {key} (camera {camera}): must be an N x 2 "
                                      "matrix of pixel corners")
        if pts.shape[0] != n:
            raise DetectionsFileError(
                f"{path} {key} (camera {camera}): {pts.shape[0]} points, board {board!r} "
                f"has {n} corners (write -1, -1 for a corner not seen)")
        pts = np.asarray(pts, dtype=np.float64)
        seen = np.all(np.isfinite(pts), axis=1) & ~np.all(pts == MISSING, axis=1)
        ids = np.flatnonzero(seen).astype(np.int64)
        if len(ids):
            out.setdefault(fid, {})[board] = (ids, pts[seen])
    fs.release()
    return wh, out


class DetectionsReader:
    """A folder of detections files with the reading interface of an image set (frames by
    index, no images): :meth:`detections` replaces detection in the pipeline."""

    kind = "calibration"
    format = "detections"

    def __init__(self, root: str | Path, sync: Any = None) -> None:
        self.root = Path(root)
        files = sorted(self.root.glob("*.json")) if self.root.is_dir() else []
        if not files:
            raise DatasetError(f"{self.root}: no detections file (*.json)")
        self.files = {f.stem: f for f in files}
        self.cameras = list(self.files)
        self.manifest: dict[str, Any] = {"kind": "calibration", "cameras": self.cameras}
        self.warnings: list[str] = []
        if sync is not None and getattr(sync, "mode", "index") != "index":
            self.warnings.append("detections files have no timestamps: frames grouped by "
                                 "index (frame_<i>)")
        self._frames: dict[str, list[int]] = {}
        fsync = None
        for cam, f in self.files.items():
            fs = cv2.FileStorage(str(f), cv2.FileStorage_READ)
            keys = fs.root().keys() if fs.isOpened() else []
            fs.release()
            ids = sorted({int(m.group(1)) for k in keys if (m := FRAME_KEY.match(k))})
            self._frames[cam] = ids
        fsync = group_by_index({c: list(range(len(v))) for c, v in self._frames.items()})
        self.sync_report: dict[str, Any] = {"format": "detections", "source": str(self.root),
                                            **fsync.report, "mode": "index (frame_<i>)"}

    def frames(self) -> list[int]:
        """Sorted frame ids of any camera."""
        return sorted({i for v in self._frames.values() for i in v})

    def camera_frames(self, camera: str) -> list[int]:
        """Frame ids with a key in ``camera``'s file."""
        return list(self._frames[camera])

    def has_image(self, camera: str, frame_id: int) -> bool:
        """Whether ``camera``'s file has a key for ``frame_id``."""
        return int(frame_id) in self._frames.get(camera, [])

    def entry(self, camera: str, frame_id: int) -> ImageEntry:
        """The camera's detections file, as the entry of every frame."""
        return ImageEntry(int(frame_id), int(frame_id), self.files[camera])

    def timestamp_ns(self, camera: str, frame_id: int) -> int:
        """Frames have no timestamps: the frame index."""
        return int(frame_id)

    def image(self, camera: str, frame_id: int) -> NDArray[np.uint8]:
        """Detections files hold no image."""
        raise DatasetError(f"{self.files[camera]}: a detections file holds no images "
                           f"(camera {camera}, frame {frame_id})")

    def has(self, name: str) -> bool:
        """Whether the folder holds ``name``."""
        return (self.root / name).is_file()

    def targets(self) -> Targets:
        """Detections carry no targets file: ``--targets`` gives the boards."""
        raise DatasetError(f"{self.root}: detections need --targets (the board points)")

    def rig(self) -> Any:
        """No ground truth."""
        raise DatasetError(f"{self.root} has no rig.yaml: give --rig")

    def drawing_points(self) -> Any:
        """No robot file."""
        raise DatasetError(f"{self.root} has no robot.yaml")

    def detections(self, targets: Targets) -> list[ImageDetections]:
        """Every camera's detections as :class:`~cdpr_calib.detect.ImageDetections`."""
        out = []
        for cam, f in self.files.items():
            size, frames = read_detections(f, targets, cam)
            for fid in self._frames[cam]:
                out.append(ImageDetections(cam, fid, f"{f} frame_{fid}", size,
                                           dict(frames.get(fid, {}))))
        return out
