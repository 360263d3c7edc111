"""Exports of a calibrated rig to other tools' formats, and import of a Kalibr camchain.

- Kalibr ``camchain.yaml``: ``camN: {camera_model: pinhole, intrinsics: [fu, fv, pu, pv],
  distortion_model: radtan, distortion_coeffs: [k1, k2, r1, r2], resolution, T_cn_cnm1}``.
  Kalibr's radtan has no k3; it is kept (with the base-frame pose, the camera name, role and
  pair) in extra ``cdpr_*`` keys that Kalibr ignores, so a round trip through this module is
  lossless. Kalibr's pixel convention is OpenCV's.
- COLMAP: ``cameras.txt`` (model ``FULL_OPENCV``; the principal point is shifted by +0.5 px
  because COLMAP puts the centre of the top-left pixel at (0.5, 0.5)) and ``rig_config.json``
  (the first camera is the reference sensor; ``cam_from_rig`` = ``T_cam_ref``, quaternion
  w, x, y, z).
- OpenCV ``FileStorage`` YAML per camera (``camera_matrix``, ``distortion_coefficients``,
  ``image_width``, ``image_height``, ``T_base_cam``).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from scipy.spatial.transform import Rotation

from .atomic_io import atomic_path, write_text_atomic
from .observations import FloatArray
from .rig_io import Rig
from .yaml_io import write_yaml_atomic

COLMAP_PIXEL_SHIFT = 0.5


class CamchainError(ValueError):
    """A camchain file is unreadable or invalid (the message names file, camera and field)."""


@dataclass
class CamchainCamera:
    """One camera read from a Kalibr camchain."""

    name: str
    K: FloatArray
    dist: FloatArray
    resolution: tuple[int, int]
    T_cam0_cam: FloatArray
    T_base_cam: FloatArray | None
    role: str | None
    pair: dict[str, Any] | None


def write_camchain(rig: Rig, path: str | Path) -> None:
    """Write ``rig`` as a Kalibr camchain (atomically)."""
    data: dict[str, Any] = {}
    prev: FloatArray | None = None
    for i, c in enumerate(rig.cameras):
        d: dict[str, Any] = {
            "camera_model": "pinhole",
            "intrinsics": [float(c.K[0, 0]), float(c.K[1, 1]), float(c.K[0, 2]), float(c.K[1, 2])],
            "distortion_model": "radtan",
            "distortion_coeffs": [float(v) for v in c.dist[:4]],
            "resolution": [int(c.resolution[0]), int(c.resolution[1])],
            "rostopic": f"/{c.name}/image_raw",
        }
        if prev is not None:
            # T_cn_cnm1 maps camera n-1 coordinates to camera n
            d["T_cn_cnm1"] = (np.linalg.inv(c.T_base_cam) @ prev).tolist()
        d["cdpr_name"] = c.name
        d["cdpr_k3"] = float(c.dist[4])
        d["cdpr_T_base_cam"] = c.T_base_cam.tolist()
        d["cdpr_role"] = c.role
        d["cdpr_pair"] = None if c.pair is None else dict(c.pair)
        data[f"cam{i}"] = d
        prev = c.T_base_cam
    write_yaml_atomic(data, path)


def _mat(value: Any, shape: tuple[int, ...], where: str) -> FloatArray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise CamchainError(f"{where} is not numeric") from None
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise CamchainError(f"{where} must be finite with shape {shape}")
    return a


def read_camchain(path: str | Path) -> list[CamchainCamera]:
    """Read a Kalibr camchain (pinhole-radtan cameras) as an initial guess."""
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise CamchainError(f"cannot read camchain {p}: {exc}") from None
    if not isinstance(data, dict):
        raise CamchainError(f"{p}: top level must be a mapping of camN entries")
    keys = sorted(
        (k for k in data if isinstance(k, str) and k.startswith("cam")),
        key=lambda k: int(k[3:]) if k[3:].isdigit() else 10**9,
    )
    if not keys:
        raise CamchainError(f"{p}: no camN entry")
    out: list[CamchainCamera] = []
    T_cam0_prev = np.eye(4)
    for i, k in enumerate(keys):
        d = data[k]
        where = f"{p}: {k}"
        if not isinstance(d, dict):
            raise CamchainError(f"{where} must be a mapping")
        if d.get("camera_model", "pinhole") != "pinhole":
            raise CamchainError(f"{where}: field 'camera_model' must be pinhole")
        if d.get("distortion_model", "radtan") not in ("radtan", "none"):
            raise CamchainError(f"{where}: field 'distortion_model' must be radtan")
        for f in ("intrinsics", "resolution"):
            if f not in d:
                raise CamchainError(f"{where}: missing field '{f}'")
        fu, fv, pu, pv = _mat(d["intrinsics"], (4,), f"{where}: field 'intrinsics'")
        K = np.array([[fu, 0, pu], [0, fv, pv], [0, 0, 1.0]])
        dc = _mat(d.get("distortion_coeffs", [0, 0, 0, 0]), (4,), f"{where}: 'distortion_coeffs'")
        dist = np.array([*dc, float(d.get("cdpr_k3", 0.0))])
        res = _mat(d["resolution"], (2,), f"{where}: field 'resolution'")
        if i == 0:
            T_cam0_cam = np.eye(4)
        else:
            if "T_cn_cnm1" not in d:
                raise CamchainError(f"{where}: missing field 'T_cn_cnm1'")
            T_cn_cnm1 = _mat(d["T_cn_cnm1"], (4, 4), f"{where}: field 'T_cn_cnm1'")
            T_cam0_cam = T_cam0_prev @ np.linalg.inv(T_cn_cnm1)
        T_cam0_prev = T_cam0_cam
        T_base = d.get("cdpr_T_base_cam")
        out.append(
            CamchainCamera(
                name=str(d.get("cdpr_name", f"cam{i:02d}")),
                K=K,
                dist=dist,
                resolution=(int(res[0]), int(res[1])),
                T_cam0_cam=T_cam0_cam,
                T_base_cam=None if T_base is None else _mat(T_base, (4, 4), f"{where}: T_base_cam"),
                role=d.get("cdpr_role"),
                pair=d.get("cdpr_pair"),
            )
        )
    return out


def write_colmap(rig: Rig, folder: str | Path) -> tuple[Path, Path]:
    """Write COLMAP ``cameras.txt`` and ``rig_config.json`` into ``folder``."""
    folder = Path(folder)
    lines = [
        "# Camera list with one line of data per camera:",
        "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]",
        f"# Number of cameras: {len(rig.cameras)}",
    ]
    cams_json = []
    T_base_ref = rig.cameras[0].T_base_cam
    for i, c in enumerate(rig.cameras, start=1):
        params = [
            c.K[0, 0],
            c.K[1, 1],
            c.K[0, 2] + COLMAP_PIXEL_SHIFT,
            c.K[1, 2] + COLMAP_PIXEL_SHIFT,
            *c.dist[:5],
            0.0,
            0.0,
            0.0,
        ]
        w, h = c.resolution
        lines.append(f"{i} FULL_OPENCV {w} {h} " + " ".join(repr(float(v)) for v in params))
        entry: dict[str, Any] = {
            "image_prefix": f"{c.name}/",
            "camera_model_name": "FULL_OPENCV",
            "camera_params": [float(v) for v in params],
        }
        if i == 1:
            entry["ref_sensor"] = True
        else:
            T_cam_ref = np.linalg.inv(c.T_base_cam) @ T_base_ref
            q_xyzw = Rotation.from_matrix(T_cam_ref[:3, :3]).as_quat()
            entry["cam_from_rig_rotation"] = [float(q_xyzw[3]), *map(float, q_xyzw[:3])]
            entry["cam_from_rig_translation"] = [float(v) for v in T_cam_ref[:3, 3]]
        cams_json.append(entry)
    cam_path = folder / "cameras.txt"
    rig_path = folder / "rig_config.json"
    write_text_atomic(cam_path, "\n".join(lines) + "\n")
    write_text_atomic(rig_path, json.dumps([{"cameras": cams_json}], indent=2) + "\n")
    return cam_path, rig_path


def read_colmap_cameras(path: str | Path) -> dict[int, tuple[str, int, int, FloatArray]]:
    """Parse a COLMAP ``cameras.txt`` -> {id: (model, w, h, params)} (params as COLMAP has
    them, principal point in COLMAP's convention)."""
    out = {}
    for line in Path(path).read_text().splitlines():
        if not line.strip() or line.startswith("#"):
            continue
        tok = line.split()
        out[int(tok[0])] = (tok[1], int(tok[2]), int(tok[3]), np.array([float(v) for v in tok[4:]]))
    return out


def write_opencv_yaml(rig: Rig, folder: str | Path) -> list[Path]:
    """One OpenCV FileStorage YAML per camera (``<name>.yaml``) in ``folder``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for c in rig.cameras:
        final = folder / f"{c.name}.yaml"
        with atomic_path(final) as tmp:  # suffix .yaml: FileStorage picks the format from it
            fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
            fs.write("camera_name", c.name)
            fs.write("image_width", int(c.resolution[0]))
            fs.write("image_height", int(c.resolution[1]))
            fs.write("camera_matrix", np.asarray(c.K, dtype=float))
            fs.write("distortion_coefficients", np.asarray(c.dist, dtype=float).reshape(1, 5))
            fs.write("T_base_cam", np.asarray(c.T_base_cam, dtype=float))
            fs.release()
        paths.append(final)
    return paths


def read_opencv_yaml(
    path: str | Path,
) -> tuple[FloatArray, FloatArray, tuple[int, int], FloatArray]:
    """Read one camera file written by :func:`write_opencv_yaml`: K, dist, (w, h), T_base_cam."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    if not fs.isOpened():
        raise ValueError(f"cannot open {path}")
    K = fs.getNode("camera_matrix").mat()
    dist = fs.getNode("distortion_coefficients").mat().ravel()
    w = int(fs.getNode("image_width").real())
    h = int(fs.getNode("image_height").real())
    T = fs.getNode("T_base_cam").mat()
    fs.release()
    return (
        np.asarray(K, dtype=float),
        np.asarray(dist, dtype=float),
        (w, h),
        np.asarray(T, dtype=float),
    )


def export_all(rig: Rig, folder: str | Path) -> dict[str, str]:
    """All exports into ``folder``: camchain.yaml, cameras.txt, rig_config.json, opencv/."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    write_camchain(rig, folder / "camchain.yaml")
    cam, rc = write_colmap(rig, folder)
    write_opencv_yaml(rig, folder / "opencv")
    return {
        "camchain": str(folder / "camchain.yaml"),
        "colmap_cameras": str(cam),
        "colmap_rig_config": str(rc),
        "opencv": str(folder / "opencv"),
    }
