"""Image sets in the layout of DESIGN §4.4: writer and validating reader.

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

Frame ids are non-negative integers. Cable indices in ``cables.csv`` are 0-based (cable 1 of
the paper is ``0``); ``u`` is the unit direction of the cable force at the drawing point A_i,
in the base frame. Positions in m, tensions in N, lengths in m (the sagging cable's length).
"""

from __future__ import annotations

import csv
import io
import os
import shutil
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from cdpr_calib.rig_io import Rig, RigFileError, load_rig, rig_to_dict
from cdpr_calib.targets import TargetFileError, Targets, load_targets, targets_to_dict

FloatArray = NDArray[np.float64]

KINDS = ("calibration", "sequence")
DATA_CSV_HEADER = ["frame_id", "timestamp_ns", "filename"]
PLATFORM_HEADER = ["frame_id", "x", "y", "z", "qw", "qx", "qy", "qz"]
CABLES_HEADER = [
    "frame_id", "cable", "ux", "uy", "uz", "tension_A_N", "tension_B_N", "length_m",
]  # fmt: skip
BOARDS_HEADER = ["frame_id", "board", "x", "y", "z", "qw", "qx", "qy", "qz"]


class DatasetError(ValueError):
    """An image set is missing, malformed or unsafe; the message names the file and field."""


# ---- pose rows --------------------------------------------------------------------------
def pose_to_row(T: FloatArray) -> list[float]:
    """``T_base_x`` (4, 4) to ``[x, y, z, qw, qx, qy, qz]`` (scalar-first unit quaternion)."""
    T = np.asarray(T, dtype=float)
    q_xyzw = Rotation.from_matrix(T[:3, :3]).as_quat()
    if q_xyzw[3] < 0:
        q_xyzw = -q_xyzw
    return [*map(float, T[:3, 3]), float(q_xyzw[3]), *map(float, q_xyzw[:3])]


def row_to_pose(values: Iterable[float]) -> FloatArray:
    """``[x, y, z, qw, qx, qy, qz]`` to a (4, 4) pose; the quaternion is normalised."""
    v = np.asarray(list(values), dtype=float)
    T = np.eye(4)
    q_wxyz = v[3:7]
    n = np.linalg.norm(q_wxyz)
    if not np.isfinite(n) or n < 1e-9:
        raise ValueError("quaternion has zero norm")
    T[:3, :3] = Rotation.from_quat([q_wxyz[1], q_wxyz[2], q_wxyz[3], q_wxyz[0]]).as_matrix()
    T[:3, 3] = v[:3]
    return T


def _fmt(x: float) -> str:
    return repr(float(x))


# ---- writer -----------------------------------------------------------------------------
def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text_atomic(path: Path, text: str) -> None:
    """Write text to ``path`` through a temp file in the same folder and ``os.replace``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(text)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


class DatasetWriter:
    """Write a set into a temporary folder beside ``out``, then rename it to ``out``.

    Use as a context manager; on an exception the temporary folder is removed and nothing is
    left at ``out``. Images may be written by other processes into :meth:`image_path` and
    recorded with :meth:`record_image`.

    Parameters
    ----------
    out : target folder; must not exist unless ``overwrite``.
    kind : ``calibration`` or ``sequence``.
    cameras : camera names (``cam00`` ...), one folder each.
    overwrite : replace an existing ``out`` (only after the new set is complete).
    """

    def __init__(
        self, out: str | Path, kind: str, cameras: list[str], *, overwrite: bool = False
    ) -> None:
        if kind not in KINDS:
            raise DatasetError(f"kind must be one of {KINDS}, got {kind!r}")
        self.out = Path(out).absolute()
        if self.out.exists() and not overwrite:
            raise DatasetError(f"output folder {self.out} exists (use --overwrite to replace it)")
        if self.out.exists() and not self.out.is_dir():
            raise DatasetError(f"output {self.out} exists and is not a folder")
        self.kind = kind
        self.cameras = list(cameras)
        self.overwrite = overwrite
        self.tmp: Path | None = None
        self._images: dict[str, list[tuple[int, int, str]]] = {c: [] for c in self.cameras}
        self._platform: list[list[str]] = []
        self._cables: list[list[str]] = []
        self._boards: list[list[str]] = []
        self.manifest: dict[str, Any] = {}

    def __enter__(self) -> DatasetWriter:
        self.out.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.tmp-", dir=self.out.parent))
        os.chmod(self.tmp, 0o777 & ~_umask())
        for c in self.cameras:
            (self.tmp / c / "data").mkdir(parents=True)
        (self.tmp / "groundtruth").mkdir()
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            self._finish()
        elif self.tmp is not None and self.tmp.exists():
            shutil.rmtree(self.tmp, ignore_errors=True)

    @property
    def root(self) -> Path:
        """The temporary folder being written."""
        if self.tmp is None:
            raise RuntimeError("DatasetWriter used outside its 'with' block")
        return self.tmp

    # -- metadata files
    def write_yaml(self, name: str, data: Any) -> None:
        """Write a YAML file at the set root (``manifest.yaml`` is written at the end)."""
        text = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=120)
        write_text_atomic(self.root / name, text)

    def write_rig(self, rig: Rig) -> None:
        """Write the ground-truth ``rig.yaml``."""
        self.write_yaml("rig.yaml", rig_to_dict(rig))

    def write_targets(self, targets: Targets) -> None:
        """Write ``targets.yaml``."""
        self.write_yaml("targets.yaml", targets_to_dict(targets))

    def write_robot(self, robot_dict: dict[str, Any]) -> None:
        """Write ``robot.yaml`` (a plain dict, e.g. ``cdpr_servo.robot.robot_to_dict``)."""
        self.write_yaml("robot.yaml", robot_dict)

    # -- images
    def image_path(self, camera: str, frame_id: int) -> Path:
        """Where the image of ``camera`` at ``frame_id`` goes (``camNN/data/<frame_id>.png``)."""
        if camera not in self._images:
            raise DatasetError(f"unknown camera '{camera}'")
        return self.root / camera / "data" / f"{int(frame_id):06d}.png"

    def record_image(self, camera: str, frame_id: int, timestamp_ns: int) -> None:
        """Record an image already written at :meth:`image_path`."""
        path = self.image_path(camera, frame_id)
        if not path.is_file():
            raise DatasetError(f"image {path} was not written")
        self._images[camera].append((int(frame_id), int(timestamp_ns), path.name))

    def add_image(self, camera: str, frame_id: int, timestamp_ns: int, image: NDArray[Any]) -> None:
        """Write an 8-bit image (grey (h, w) or colour (h, w, 3)) and record it."""
        img = np.asarray(image)
        if img.dtype != np.uint8:
            raise DatasetError(f"image of {camera} frame {frame_id} must be uint8")
        path = self.image_path(camera, frame_id)
        if not cv2.imwrite(str(path), img):
            raise DatasetError(f"cannot write {path}")
        self.record_image(camera, frame_id, timestamp_ns)

    # -- ground truth
    def add_platform(self, frame_id: int, T_base_platform: FloatArray) -> None:
        """Record the true platform pose of a frame."""
        self._platform.append([str(int(frame_id)), *map(_fmt, pose_to_row(T_base_platform))])

    def add_cables(
        self,
        frame_id: int,
        u_A_base: FloatArray,
        tension_A_N: FloatArray,
        tension_B_N: FloatArray,
        length_m: FloatArray,
    ) -> None:
        """Record the true cable states of a frame (arrays over the k cables)."""
        u = np.asarray(u_A_base, float).reshape(-1, 3)
        for i in range(len(u)):
            self._cables.append(
                [
                    str(int(frame_id)), str(i), *map(_fmt, u[i]), _fmt(tension_A_N[i]),
                    _fmt(tension_B_N[i]), _fmt(length_m[i]),
                ]
            )  # fmt: skip

    def add_board(self, frame_id: int, board: str, T_base_board: FloatArray) -> None:
        """Record the true pose of a board at a frame."""
        self._boards.append([str(int(frame_id)), board, *map(_fmt, pose_to_row(T_base_board))])

    def set_manifest(self, **fields: Any) -> None:
        """Extra manifest fields (generator parameters, seed, description ...)."""
        self.manifest.update(fields)

    @staticmethod
    def _csv_text(header: list[str], rows: list[list[str]]) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)
        return buf.getvalue()

    def _finish(self) -> None:
        root = self.root
        frames: set[int] = set()
        for cam, img_rows in self._images.items():
            img_rows.sort()
            ids = [r[0] for r in img_rows]
            if len(set(ids)) != len(ids):
                raise DatasetError(f"camera {cam} has duplicate frame ids")
            frames.update(ids)
            text = self._csv_text(DATA_CSV_HEADER, [[str(a), str(b), c] for a, b, c in img_rows])
            write_text_atomic(root / cam / "data.csv", text)
        gt = root / "groundtruth"
        if self._platform:
            rows = sorted(self._platform, key=lambda r: int(r[0]))
            write_text_atomic(gt / "platform.csv", self._csv_text(PLATFORM_HEADER, rows))
        if self._cables:
            rows = sorted(self._cables, key=lambda r: (int(r[0]), int(r[1])))
            write_text_atomic(gt / "cables.csv", self._csv_text(CABLES_HEADER, rows))
        if self._boards:
            rows = sorted(self._boards, key=lambda r: (int(r[0]), r[1]))
            write_text_atomic(gt / "boards.csv", self._csv_text(BOARDS_HEADER, rows))
        manifest = {
            "kind": self.kind,
            "cameras": self.cameras,
            "frame_count": len(frames),
            **self.manifest,
        }
        self.write_yaml("manifest.yaml", manifest)
        if self.out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.old-", dir=self.out.parent))
            os.replace(self.out, old / "set")
            os.replace(root, self.out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(root, self.out)
        self.tmp = None


# ---- reader -----------------------------------------------------------------------------
@dataclass(frozen=True)
class ImageEntry:
    """One row of a camera's ``data.csv``."""

    frame_id: int
    timestamp_ns: int
    path: Path


@dataclass(frozen=True)
class CableTruth:
    """True cable states of one frame, arrays over the k cables (base frame, SI)."""

    u_A_base: FloatArray
    tension_A_N: FloatArray
    tension_B_N: FloatArray
    length_m: FloatArray


def _read_csv(path: Path, header: list[str]) -> list[list[str]]:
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
    try:
        v = int(value)
    except ValueError:
        raise DatasetError(f"{path} line {line}: field '{field}' is not an integer") from None
    if v < 0:
        raise DatasetError(f"{path} line {line}: field '{field}' must be >= 0")
    return v


def _floats(values: list[str], path: Path, line: int, fields: list[str]) -> list[float]:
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


class DatasetReader:
    """Load and validate any set in the DESIGN §4.4 layout.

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
        try:
            manifest = yaml.safe_load(mpath.read_text())
        except OSError as exc:
            raise DatasetError(f"cannot read {mpath}: {exc}") from None
        except yaml.YAMLError as exc:
            raise DatasetError(f"{mpath} is not valid YAML: {exc}") from None
        if not isinstance(manifest, dict):
            raise DatasetError(f"{mpath}: top level must be a mapping")
        kind = manifest.get("kind")
        if kind not in KINDS:
            raise DatasetError(f"{mpath}: field 'kind' must be one of {KINDS}, got {kind!r}")
        cams = manifest.get("cameras")
        if cams is None:
            cams = sorted(p.name for p in self.root.iterdir() if (p / "data.csv").is_file())
        if not isinstance(cams, list) or not cams or not all(isinstance(c, str) for c in cams):
            raise DatasetError(f"{mpath}: field 'cameras' must be a non-empty list of names")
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

    # -- frames and images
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
        """The ``data.csv`` row of ``camera`` at ``frame_id``."""
        entries = self._camera(camera)
        if int(frame_id) not in entries:
            raise DatasetError(f"set {self.root}: camera {camera} has no frame {frame_id}")
        return entries[int(frame_id)]

    def timestamp_ns(self, camera: str, frame_id: int) -> int:
        """Timestamp (ns) of ``camera``'s image at ``frame_id``."""
        return self.entry(camera, frame_id).timestamp_ns

    def image(self, camera: str, frame_id: int) -> NDArray[np.uint8]:
        """The image of ``camera`` at ``frame_id`` as 8-bit grey (h, w)."""
        path = self.entry(camera, frame_id).path
        img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise DatasetError(f"cannot decode image {path}")
        return np.asarray(img, dtype=np.uint8)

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

    def robot(self) -> Any:
        """The robot of the set (``cdpr_servo.robot.RobotModel``)."""
        from cdpr_servo.robot import RobotFileError, load_robot

        path = self.root / "robot.yaml"
        if not path.is_file():
            raise DatasetError(f"set {self.root} has no robot.yaml")
        try:
            return load_robot(path)
        except RobotFileError as exc:
            raise DatasetError(str(exc)) from None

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
