"""Image sets in the project's set layout (``docs/datasets.md``): the writer.

The validating reader is :mod:`cdpr_calib.image_set` (calibration and perception read sets,
and ``cdpr_calib`` may not import ``cdpr_datasets``); its names are re-exported here.

The layout (files, frames, units) is described in :mod:`cdpr_calib.image_set`. Poses are
written as ``x,y,z,qw,qx,qy,qz`` (m, scalar-first unit quaternion with ``qw >= 0``), numbers
as ``repr(float)`` so they read back exactly.
"""

from __future__ import annotations

import csv
import io
import os
import shutil
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from cdpr_calib.atomic_io import current_umask, write_text_atomic
from cdpr_calib.image_set import (
    BOARDS_HEADER,
    CABLES_HEADER,
    DATA_CSV_HEADER,
    KINDS,
    PLATFORM_HEADER,
    CableTruth,
    DatasetError,
    DatasetReader,
    ImageEntry,
    row_to_pose,
)
from cdpr_calib.rig_io import Rig, rig_to_dict
from cdpr_calib.targets import Targets, targets_to_dict
from cdpr_core.types import FloatArray

PNG_PARAMS = (cv2.IMWRITE_PNG_COMPRESSION, 1, cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_SUB,
              cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY)
"""How the sets' PNG images are encoded: the "sub" row filter and Huffman coding only, zlib
level 1. Lossless like any PNG; on the rendered images (sensor noise in every pixel) 2.5x
faster to encode than zlib level 1 with the adaptive filters and ~13 % smaller (a
full-resolution pose camera: 0.10 s and 5.0 MB against 0.26 s and 5.8 MB)."""


def encode_png(image: NDArray[Any], what: str = "image") -> bytes:
    """PNG bytes of an 8-bit image with :data:`PNG_PARAMS`; OSError naming ``what``."""
    ok, buf = cv2.imencode(".png", image, list(PNG_PARAMS))
    if not ok:
        raise OSError(f"cannot encode {what} as PNG")
    return bytes(buf.tobytes())

__all__ = [
    "BOARDS_HEADER",
    "CABLES_HEADER",
    "DATA_CSV_HEADER",
    "KINDS",
    "PLATFORM_HEADER",
    "CableTruth",
    "DatasetError",
    "DatasetReader",
    "DatasetWriter",
    "ImageEntry",
    "pose_to_row",
    "row_to_pose",
    "write_text_atomic",
]


# ---- pose rows --------------------------------------------------------------------------
def pose_to_row(T: FloatArray) -> list[float]:
    """``T_base_x`` (4, 4) to ``[x, y, z, qw, qx, qy, qz]`` (scalar-first unit quaternion)."""
    T = np.asarray(T, dtype=float)
    q_xyzw = Rotation.from_matrix(T[:3, :3]).as_quat()
    if q_xyzw[3] < 0:
        q_xyzw = -q_xyzw
    return [*map(float, T[:3, 3]), float(q_xyzw[3]), *map(float, q_xyzw[:3])]


def _fmt(x: float) -> str:
    return repr(float(x))


# ---- writer -----------------------------------------------------------------------------
FINISH_THREADS = 8
"""Files the writer syncs to the disk at the same time when it closes a set."""


def _yaml_text(data: Any) -> str:
    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=120)


def image_file(root: str | Path, camera: str, frame_id: int) -> Path:
    """Where a set's image goes below the set's folder ``root``: ``camNN/data/<frame_id>.png``
    (a worker process writing into :attr:`DatasetWriter.root` uses it)."""
    return Path(root) / camera / "data" / f"{int(frame_id):06d}.png"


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
        os.chmod(self.tmp, 0o777 & ~current_umask())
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
        write_text_atomic(self.root / name, _yaml_text(data))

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
        return image_file(self.root, camera, frame_id)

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
        if not cv2.imwrite(str(path), img, list(PNG_PARAMS)):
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
        files: list[tuple[Path, str]] = []  # written at the end, each synced to the disk
        for cam, img_rows in self._images.items():
            img_rows.sort()
            ids = [r[0] for r in img_rows]
            if len(set(ids)) != len(ids):
                raise DatasetError(f"camera {cam} has duplicate frame ids")
            frames.update(ids)
            text = self._csv_text(DATA_CSV_HEADER, [[str(a), str(b), c] for a, b, c in img_rows])
            files.append((root / cam / "data.csv", text))
        gt = root / "groundtruth"
        if self._platform:
            rows = sorted(self._platform, key=lambda r: int(r[0]))
            files.append((gt / "platform.csv", self._csv_text(PLATFORM_HEADER, rows)))
        if self._cables:
            rows = sorted(self._cables, key=lambda r: (int(r[0]), int(r[1])))
            files.append((gt / "cables.csv", self._csv_text(CABLES_HEADER, rows)))
        if self._boards:
            rows = sorted(self._boards, key=lambda r: (int(r[0]), r[1]))
            files.append((gt / "boards.csv", self._csv_text(BOARDS_HEADER, rows)))
        manifest = {
            "kind": self.kind,
            "cameras": self.cameras,
            "frame_count": len(frames),
            **self.manifest,
        }
        files.append((root / "manifest.yaml", _yaml_text(manifest)))
        # synced side by side (one after the other: ~5-10 ms each, the serial tail of a set
        # rendered in parallel); the set appears only with the rename of its folder, after
        with ThreadPoolExecutor(min(FINISH_THREADS, len(files))) as pool:
            list(pool.map(lambda f: write_text_atomic(*f), files))
        if self.out.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{self.out.name}.old-", dir=self.out.parent))
            os.replace(self.out, old / "set")
            os.replace(root, self.out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(root, self.out)
        self.tmp = None
