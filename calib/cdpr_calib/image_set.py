"""Read image sets in the project's set layout (``docs/datasets.md``): validating reader (the
writer is ``cdpr_datasets.dataset_io.DatasetWriter``).

Layout::

    <set>/manifest.yaml              kind: calibration | sequence, cameras, frame_count,
                                     generator {name, version, parameters, seed}, description
    <set>/targets.yaml               cdpr_calib.targets
    <set>/robot.yaml                 cdpr_servo.robot (sequences; optional in calibration sets)
    <set>/rig.yaml                   ground-truth rig (synthetic sets only; never read by calib)
    <set>/camNN/data.csv             frame_id,timestamp_ns,filename   (filename relative to
                                     camNN/data/; a frame may be missing for a camera)
    <set>/camNN/data/<frame_id>.png  8-bit grey or colour
    <set>/groundtruth/platform.csv   frame_id,x,y,z,qw,qx,qy,qz            T_base_platform
    <set>/groundtruth/cables.csv     frame_id,cable,ux,uy,uz,tension_A_N,tension_B_N,length_m
    <set>/groundtruth/boards.csv     frame_id,board,x,y,z,qw,qx,qy,qz      T_base_board

Frame ids and timestamps (ns) are non-negative integers. Poses are ``T_base_x``: position
(x, y, z) of frame x's origin in the base frame, in m, and the scalar-first unit quaternion
``(qw, qx, qy, qz)`` of its rotation. Cable indices in ``cables.csv`` are 0-based (cable 1 of
the paper is ``0``); ``u`` is the unit direction of the cable force at the drawing point A_i,
in the base frame. Tensions in N, lengths in m (the sagging cable's length). Images are
returned as 8-bit grey (h, w), pixel convention of OpenCV.

The reader lives in ``cdpr_calib`` because calibration and perception read sets; it depends
only on ``cdpr_calib``'s rig and target files. ``robot.yaml`` is the servo's file
(``cdpr_servo.robot.load_robot`` reads it; calibration does not import the servo): only its
drawing points are read here (:meth:`DatasetReader.drawing_points`, to draw them in the
calibration report).
"""

from __future__ import annotations

import csv
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import cv2
import numpy as np
from numpy.typing import NDArray
from pydantic import AfterValidator, BaseModel, ConfigDict, Field
from scipy.spatial.transform import Rotation

from cdpr_calib.rig_io import Rig, RigFileError, load_rig
from cdpr_calib.targets import TargetFileError, Targets, load_targets
from cdpr_calib.yaml_io import load_yaml_file
from cdpr_core.types import FloatArray
from cdpr_core.validation import validate_document

KINDS = ("calibration", "sequence")
DATA_CSV_HEADER = ["frame_id", "timestamp_ns", "filename"]
PLATFORM_HEADER = ["frame_id", "x", "y", "z", "qw", "qx", "qy", "qz"]
CABLES_HEADER = [
    "frame_id", "cable", "ux", "uy", "uz", "tension_A_N", "tension_B_N", "length_m",
]  # fmt: skip
BOARDS_HEADER = ["frame_id", "board", "x", "y", "z", "qw", "qx", "qy", "qz"]


def _camera_name(name: str) -> str:
    if "/" in name or "\\" in name or "\0" in name or name in ("", ".", ".."):
        raise ValueError(f"bad camera name {name!r} (a folder name of the set)")
    return name


class ManifestDocument(BaseModel):
    """``manifest.yaml``: ``kind``, ``cameras`` (default: the folders with a ``data.csv``),
    ``frame_count``; any other key (``generator``, ``description`` ...) is free."""

    model_config = ConfigDict(extra="allow", frozen=True)

    kind: Literal["calibration", "sequence"]
    cameras: list[Annotated[str, AfterValidator(_camera_name)]] | None = Field(
        default=None, min_length=1)
    frame_count: int | None = Field(default=None, ge=0)


class DatasetError(ValueError):
    """An image set is missing, malformed or unsafe; the message names the file and field."""


def row_to_pose(values: Iterable[float]) -> FloatArray:
    """``[x, y, z, qw, qx, qy, qz]`` (m, scalar-first quaternion) to a (4, 4) pose ``T_base_x``;
    the quaternion is normalised."""
    v = np.asarray(list(values), dtype=float)
    T = np.eye(4)
    q_wxyz = v[3:7]
    n = np.linalg.norm(q_wxyz)
    if not np.isfinite(n) or n < 1e-9:
        raise ValueError("quaternion has zero norm")
    T[:3, :3] = Rotation.from_quat([q_wxyz[1], q_wxyz[2], q_wxyz[3], q_wxyz[0]]).as_matrix()
    T[:3, 3] = v[:3]
    return T


@dataclass(frozen=True)
class ImageEntry:
    """One row of a camera's ``data.csv`` (``path``: resolved, inside the set folder)."""

    frame_id: int
    timestamp_ns: int
    path: Path


@dataclass(frozen=True)
class CableTruth:
    """True cable states of one frame, arrays over the k cables (base frame, SI).

    ``u_A_base`` (k, 3) unit force directions at A_i; ``tension_A_N``, ``tension_B_N`` (k,)
    in N; ``length_m`` (k,) sagging lengths in m.
    """

    u_A_base: FloatArray
    tension_A_N: FloatArray
    tension_B_N: FloatArray
    length_m: FloatArray


def _read_csv(path: Path, header: list[str]) -> list[list[str]]:
    """Rows (stripped strings) after a header that must equal ``header``."""
    try:
        with path.open(newline="") as fh:
            rows = [r for r in csv.reader(fh) if r and any(c.strip() for c in r)]
    except OSError as exc:
        raise DatasetError(f"cannot read {path}: {exc}") from None
    if not rows:
        raise DatasetError(f"{path}: empty file (expected header {','.join(header)})")
    got = [c.strip().lstrip("#").strip() for c in rows[0]]
    if got != header:
        raise DatasetError(f"{path}: header must be {','.join(header)}, got {','.join(got)}")
    for i, r in enumerate(rows[1:], start=2):
        if len(r) != len(header):
            raise DatasetError(f"{path} line {i}: expected {len(header)} fields, got {len(r)}")
    return [[c.strip() for c in r] for r in rows[1:]]


def _int(value: str, path: Path, line: int, field: str) -> int:
    """A non-negative integer field."""
    try:
        v = int(value)
    except ValueError:
        raise DatasetError(f"{path} line {line}: field '{field}' is not an integer") from None
    if v < 0:
        raise DatasetError(f"{path} line {line}: field '{field}' must be >= 0")
    return v


def _floats(values: list[str], path: Path, line: int, fields: list[str]) -> list[float]:
    """Finite float fields."""
    out = []
    for v, f in zip(values, fields, strict=True):
        try:
            x = float(v)
        except ValueError:
            raise DatasetError(f"{path} line {line}: field '{f}' is not a number") from None
        if not np.isfinite(x):
            raise DatasetError(f"{path} line {line}: field '{f}' is not finite")
        out.append(x)
    return out


class FrameIndex:
    """Frame ids and image entries per camera (``_entries``: camera -> frame id ->
    :class:`ImageEntry`), shared by every reader of image sets and recordings."""

    root: Path
    cameras: list[str]
    _entries: dict[str, dict[int, ImageEntry]]

    def frames(self) -> list[int]:
        """Sorted frame ids present in at least one camera."""
        ids: set[int] = set()
        for e in self._entries.values():
            ids.update(e)
        return sorted(ids)

    def camera_frames(self, camera: str) -> list[int]:
        """Sorted frame ids that ``camera`` has."""
        return sorted(self._camera(camera))

    def _camera(self, camera: str) -> dict[int, ImageEntry]:
        if camera not in self._entries:
            raise DatasetError(f"set {self.root} has no camera '{camera}' (has {self.cameras})")
        return self._entries[camera]

    def has_image(self, camera: str, frame_id: int) -> bool:
        """Whether ``camera`` has an image at ``frame_id``."""
        return int(frame_id) in self._camera(camera)

    def entry(self, camera: str, frame_id: int) -> ImageEntry:
        """The entry (file, timestamp) of ``camera``'s image at ``frame_id``."""
        entries = self._camera(camera)
        if int(frame_id) not in entries:
            raise DatasetError(f"set {self.root}: camera {camera} has no frame {frame_id}")
        return entries[int(frame_id)]

    def timestamp_ns(self, camera: str, frame_id: int) -> int:
        """Timestamp (ns) of ``camera``'s image at ``frame_id``."""
        return self.entry(camera, frame_id).timestamp_ns

    def origin(self, camera: str, frame_id: int) -> str:
        """Where the image of ``camera`` at ``frame_id`` comes from, for messages (its file;
        readers of recordings name the bag topic and message)."""
        return str(self.entry(camera, frame_id).path)

    def image(self, camera: str, frame_id: int) -> NDArray[np.uint8]:
        """The image of ``camera`` at ``frame_id`` as 8-bit grey (h, w)."""
        path = self.entry(camera, frame_id).path
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise DatasetError(f"cannot decode image {self.origin(camera, frame_id)}")
        return np.asarray(img, dtype=np.uint8)


class DatasetReader(FrameIndex):
    """Load and validate any set in the project's set layout.

    Validation on open: ``manifest.yaml`` (kind, cameras), every listed camera's ``data.csv``
    (header, integer ids, no duplicates, filenames that stay inside the set folder and exist).
    Ground-truth files, rig, targets and robot are parsed when first asked for.
    """

    def __init__(self, root: str | Path, *, check_files: bool = True) -> None:
        self.root = Path(root)
        if not self.root.is_dir():
            raise DatasetError(f"image set {self.root} is not a folder")
        self._root_resolved = self.root.resolve()
        mpath = self.root / "manifest.yaml"
        manifest = load_yaml_file(mpath, "manifest", DatasetError)
        doc = validate_document(ManifestDocument, manifest, str(mpath), DatasetError)
        kind = doc.kind
        cams = doc.cameras
        if cams is None:
            cams = sorted(p.name for p in self.root.iterdir() if (p / "data.csv").is_file())
        if not cams:
            raise DatasetError(f"{mpath}: cameras: no camera listed and no <camera>/data.csv")
        self.manifest: dict[str, Any] = manifest
        self.kind: str = kind
        self.cameras: list[str] = list(cams)
        self._entries: dict[str, dict[int, ImageEntry]] = {}
        for cam in self.cameras:
            self._entries[cam] = self._read_camera(cam, check_files)
        self._platform: dict[int, FloatArray] | None = None

    def _inside(self, path: Path, what: str) -> Path:
        resolved = path.resolve()
        if not resolved.is_relative_to(self._root_resolved):
            raise DatasetError(f"{what}: '{path}' points outside the set folder {self.root}")
        return resolved

    def _read_camera(self, cam: str, check_files: bool) -> dict[int, ImageEntry]:
        if "/" in cam or "\\" in cam or cam in ("", ".", ".."):
            raise DatasetError(f"{self.root / 'manifest.yaml'}: bad camera name {cam!r}")
        path = self.root / cam / "data.csv"
        rows = _read_csv(path, DATA_CSV_HEADER)
        out: dict[int, ImageEntry] = {}
        for line, (fid_s, ts_s, fname) in enumerate(rows, start=2):
            fid = _int(fid_s, path, line, "frame_id")
            ts = _int(ts_s, path, line, "timestamp_ns")
            if fid in out:
                raise DatasetError(f"{path} line {line}: duplicate frame_id {fid}")
            if not fname or Path(fname).is_absolute():
                raise DatasetError(f"{path} line {line}: filename {fname!r} must be relative")
            img = self._inside(self.root / cam / "data" / fname, f"{path} line {line}")
            if check_files and not img.is_file():
                raise DatasetError(f"{path} line {line}: image {img} does not exist")
            out[fid] = ImageEntry(fid, ts, img)
        return out

    # -- metadata files
    def _yaml_path(self, name: str) -> Path:
        return self.root / name

    def has(self, name: str) -> bool:
        """Whether the set holds ``name`` (``rig.yaml``, ``robot.yaml``, ``groundtruth/...``)."""
        return (self.root / name).is_file()

    def rig(self) -> Rig:
        """The ground-truth rig (synthetic sets)."""
        try:
            return load_rig(self.root / "rig.yaml")
        except RigFileError as exc:
            raise DatasetError(str(exc)) from None

    def targets(self) -> Targets:
        """The targets of the set."""
        try:
            return load_targets(self.root / "targets.yaml")
        except TargetFileError as exc:
            raise DatasetError(str(exc)) from None

    def drawing_points(self) -> FloatArray:
        """The robot's drawing points A_i (k, 3), base frame, m: ``cables[i].A_base`` of the
        set's ``robot.yaml``. Only this part of the file is read (the robot
        model is ``cdpr_servo.robot.load_robot(<set>/robot.yaml)``, which validates it all).

        Raises
        ------
        DatasetError
            No ``robot.yaml``, not YAML, or no list of finite 3-vectors ``cables[*].A_base``.
        """
        path = self.root / "robot.yaml"
        if not path.is_file():
            raise DatasetError(f"set {self.root} has no robot.yaml")
        data = load_yaml_file(path, "robot file", DatasetError)
        cables: Any = data.get("cables") if isinstance(data, dict) else None
        try:
            A = np.array([c["A_base"] for c in cables], dtype=np.float64)
        except (TypeError, KeyError, ValueError):
            raise DatasetError(f"{path}: 'cables' is not a list of {{A_base: [x, y, z]}}") from None
        if A.ndim != 2 or A.shape[1] != 3 or len(A) == 0 or not np.all(np.isfinite(A)):
            raise DatasetError(f"{path}: cables[*].A_base must be finite 3-vectors, got shape "
                               f"{A.shape}")
        return A

    # -- ground truth
    def groundtruth_platform(self) -> dict[int, FloatArray]:
        """``frame_id -> T_base_platform`` (4, 4)."""
        if self._platform is None:
            path = self.root / "groundtruth" / "platform.csv"
            out: dict[int, FloatArray] = {}
            for line, r in enumerate(_read_csv(path, PLATFORM_HEADER), start=2):
                fid = _int(r[0], path, line, "frame_id")
                if fid in out:
                    raise DatasetError(f"{path} line {line}: duplicate frame_id {fid}")
                vals = _floats(r[1:], path, line, PLATFORM_HEADER[1:])
                try:
                    out[fid] = row_to_pose(vals)
                except ValueError as exc:
                    raise DatasetError(f"{path} line {line}: {exc}") from None
            self._platform = out
        return dict(self._platform)

    def groundtruth_cables(self) -> dict[int, CableTruth]:
        """``frame_id -> CableTruth`` (arrays over cables, in cable order 0..k-1)."""
        path = self.root / "groundtruth" / "cables.csv"
        per: dict[int, dict[int, list[float]]] = {}
        for line, r in enumerate(_read_csv(path, CABLES_HEADER), start=2):
            fid = _int(r[0], path, line, "frame_id")
            cable = _int(r[1], path, line, "cable")
            vals = _floats(r[2:], path, line, CABLES_HEADER[2:])
            if cable in per.setdefault(fid, {}):
                raise DatasetError(f"{path} line {line}: duplicate cable {cable} at frame {fid}")
            per[fid][cable] = vals
        out: dict[int, CableTruth] = {}
        for fid, d in per.items():
            k = len(d)
            if sorted(d) != list(range(k)):
                raise DatasetError(f"{path}: frame {fid} has cables {sorted(d)}, need 0..{k - 1}")
            a = np.array([d[i] for i in range(k)])
            u = a[:, 0:3]
            norms = np.linalg.norm(u, axis=1)
            if np.any(np.abs(norms - 1.0) > 1e-6):
                raise DatasetError(f"{path}: frame {fid} has a non-unit cable direction u")
            out[fid] = CableTruth(u, a[:, 3], a[:, 4], a[:, 5])
        return out

    def groundtruth_boards(self) -> dict[int, dict[str, FloatArray]]:
        """``frame_id -> {board name -> T_base_board (4, 4)}``."""
        path = self.root / "groundtruth" / "boards.csv"
        out: dict[int, dict[str, FloatArray]] = {}
        for line, r in enumerate(_read_csv(path, BOARDS_HEADER), start=2):
            fid = _int(r[0], path, line, "frame_id")
            vals = _floats(r[2:], path, line, BOARDS_HEADER[2:])
            boards = out.setdefault(fid, {})
            if r[1] in boards:
                raise DatasetError(f"{path} line {line}: duplicate board {r[1]} at frame {fid}")
            try:
                boards[r[1]] = row_to_pose(vals)
            except ValueError as exc:
                raise DatasetError(f"{path} line {line}: {exc}") from None
        return out
