"""The rig file ``rig.yaml``: a list of cameras and free metadata.

Layout::

    metadata: {rms_px: {cam00: ...}, frames_used: ..., date: ..., tool_version: ..., ...}
    cameras:
      - name: cam00
        role: pose | stereo
        pair: null | {index: 0, side: left | right}
        model: opencv | rational | equidistant   # lens model (aliases: radtan, fisheye...)
        resolution: [w, h]
        K: 3x3
        dist: [k1, k2, p1, p2, k3]  # the model's coefficients: 5, 8 or 4 (cdpr_calib.lens)
        T_base_cam: 4x4
        cov_T_base_cam: 6x6        # optional, see CameraModel
        cov_intrinsics: NxN        # optional, (fx, fy, cx, cy, *dist): N = 9, 12 or 8

Other keys of a camera entry are kept in ``CameraModel.extra`` and written back.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cdpr_calib.camera_model import CameraModel, CameraModelError
from cdpr_calib.yaml_io import load_yaml_file, top_level_mapping, write_yaml_atomic

REQUIRED_CAMERA_KEYS = ("name", "role", "pair", "model", "resolution", "K", "dist", "T_base_cam")
OPTIONAL_CAMERA_KEYS = ("cov_T_base_cam", "cov_intrinsics")


class RigFileError(ValueError):
    """A rig file is missing, unreadable or invalid; the message names file, camera and field."""


@dataclass
class Rig:
    """A camera rig: cameras in file order and a free metadata mapping."""

    cameras: list[CameraModel]
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        names = [c.name for c in self.cameras]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise RigFileError(f"rig has duplicate camera names: {dup}")

    @property
    def names(self) -> list[str]:
        """Camera names in order."""
        return [c.name for c in self.cameras]

    def camera(self, name: str) -> CameraModel:
        """The camera called ``name`` (KeyError naming the known cameras otherwise)."""
        for c in self.cameras:
            if c.name == name:
                return c
        raise KeyError(f"no camera '{name}' in rig; cameras: {self.names}")

    def __getitem__(self, name: str) -> CameraModel:
        return self.camera(name)

    def __len__(self) -> int:
        return len(self.cameras)

    def by_role(self, role: str) -> list[CameraModel]:
        """Cameras with ``role`` (``pose`` or ``stereo``), in order."""
        return [c for c in self.cameras if c.role == role]

    def stereo_pairs(self) -> dict[int, tuple[CameraModel, CameraModel]]:
        """Stereo pairs by index: ``{index: (left, right)}``; incomplete pairs are skipped."""
        out: dict[int, dict[str, CameraModel]] = {}
        for c in self.cameras:
            if c.pair is not None:
                out.setdefault(int(c.pair["index"]), {})[c.pair["side"]] = c
        return {i: (d["left"], d["right"]) for i, d in sorted(out.items()) if len(d) == 2}

    def scaled(self, factor: float) -> Rig:
        """All cameras scaled by ``factor`` (see :meth:`CameraModel.scaled`)."""
        return Rig([c.scaled(factor) for c in self.cameras], dict(self.metadata))


def _plain(value: Any) -> Any:
    """Numpy scalars/arrays to plain Python for yaml.safe_dump."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return value


def camera_to_dict(cam: CameraModel) -> dict[str, Any]:
    """Plain-data form of one camera (the ``rig.yaml`` keys)."""
    d: dict[str, Any] = {
        "name": cam.name,
        "role": cam.role,
        "pair": None if cam.pair is None else dict(cam.pair),
        "model": cam.model,
        "resolution": [int(cam.resolution[0]), int(cam.resolution[1])],
        "K": cam.K.tolist(),
        "dist": cam.dist.tolist(),
        "T_base_cam": cam.T_base_cam.tolist(),
    }
    if cam.cov_T_base_cam is not None:
        d["cov_T_base_cam"] = cam.cov_T_base_cam.tolist()
    if cam.cov_intrinsics is not None:
        d["cov_intrinsics"] = cam.cov_intrinsics.tolist()
    for k, v in cam.extra.items():
        if k not in d:
            d[k] = _plain(v)
    return d


def camera_from_dict(d: Any, source: str, index: int) -> CameraModel:
    """Validate one camera entry; errors name ``source``, the camera and the field."""
    if not isinstance(d, dict):
        raise RigFileError(f"{source}: cameras[{index}] must be a mapping")
    name = d.get("name", f"cameras[{index}]")
    missing = [k for k in REQUIRED_CAMERA_KEYS if k not in d]
    if missing:
        raise RigFileError(f"{source}: camera '{name}': missing field(s) {missing}")
    extra = {k: v for k, v in d.items() if k not in REQUIRED_CAMERA_KEYS + OPTIONAL_CAMERA_KEYS}
    try:
        return CameraModel(
            name=str(d["name"]),
            role=str(d["role"]),
            pair=d["pair"],
            model=str(d["model"]),
            resolution=tuple(d["resolution"]),  # type: ignore[arg-type]
            K=np.asarray(d["K"], dtype=float),
            dist=np.asarray(d["dist"], dtype=float),
            T_base_cam=np.asarray(d["T_base_cam"], dtype=float),
            cov_T_base_cam=(
                None if d.get("cov_T_base_cam") is None else np.asarray(d["cov_T_base_cam"], float)
            ),
            cov_intrinsics=(
                None if d.get("cov_intrinsics") is None else np.asarray(d["cov_intrinsics"], float)
            ),
            extra=extra,
        )
    except (CameraModelError, ValueError, TypeError) as exc:
        msg = str(exc)
        if not msg.startswith("camera '"):
            msg = f"camera '{name}': {msg}"
        raise RigFileError(f"{source}: {msg}") from None


def rig_to_dict(rig: Rig) -> dict[str, Any]:
    """Plain-data form of a rig."""
    return {"metadata": _plain(rig.metadata), "cameras": [camera_to_dict(c) for c in rig.cameras]}


def rig_from_dict(data: Any, source: str = "<dict>") -> Rig:
    """Validate a parsed rig file."""
    data = top_level_mapping(data, source, RigFileError)
    cams = data.get("cameras")
    if not isinstance(cams, list) or not cams:
        raise RigFileError(f"{source}: field 'cameras' must be a non-empty list")
    meta = data.get("metadata") or {}
    if not isinstance(meta, dict):
        raise RigFileError(f"{source}: field 'metadata' must be a mapping")
    cameras = [camera_from_dict(c, source, i) for i, c in enumerate(cams)]
    try:
        return Rig(cameras, dict(meta))
    except RigFileError as exc:
        raise RigFileError(f"{source}: {exc}") from None


def load_rig(path: str | Path) -> Rig:
    """Read and validate ``rig.yaml``.

    Raises
    ------
    RigFileError
        Missing/unreadable file, invalid YAML, or an invalid camera (the message names the
        file, the camera and the field).
    """
    path = Path(path)
    return rig_from_dict(load_yaml_file(path, "rig file", RigFileError), str(path))


def save_rig(rig: Rig, path: str | Path) -> None:
    """Write ``rig`` to ``path`` atomically."""
    write_yaml_atomic(rig_to_dict(rig), path)
