"""Disk cache of the renderer's per-camera set-up: ray map, tile bounds, static layers.

Building a :class:`~cdpr_datasets.render.CameraRenderer` evaluates the lens model on every
pixel (the ray map), bounds each tile's rays and renders the static scene once (radiance and
depth, supersampled where a static quad is). At full resolution that is ~75 s of CPU for the
12 cameras of a site, paid again by every process (each seed of a closed-loop run, each
``cdpr dataset make``). This module stores those arrays per camera in one ``.npz`` file and
gives them back bit for bit.

The entry's name is a SHA-256 of everything the arrays depend on: the camera (lens model,
resolution, ``K``, distortion, pose), the static scene's content key (site geometry, targets,
texture seed), the supersampling factor and tile size, the source code of the modules that
compute them (renderer, ray casting, textures, scene, lens model: any edit makes a new
entry) and the versions of numpy, OpenCV and numba. An entry is written atomically
(:func:`cdpr_core.atomic_io.atomic_path`: several processes may build the same entry at once,
each rename leaves a complete file) and checked on load: its key, every array's shape and
dtype and a SHA-256 of its bytes. A damaged, foreign or stale entry is never used: it is
rebuilt, with a :class:`RenderCacheWarning`. The folder is kept under a size limit
(:data:`MAX_SIZE_ENV`, default 8 GB: the least recently used entries go first).

Where: ``--render-cache DIR``, else ``$CDPR_RENDER_CACHE`` (a folder, or ``off``), else
``$XDG_CACHE_HOME/cdpr-vision/render`` (``~/.cache/cdpr-vision/render``);
:func:`resolve_cache_dir`.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import json
import os
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numba
import numpy as np
from numpy.typing import NDArray

from cdpr_calib.camera_model import CameraModel
from cdpr_calib.rig_io import camera_to_dict
from cdpr_core.atomic_io import atomic_path

CACHE_FORMAT = 1
"""Layout of an entry (bump when the arrays stored change)."""
CACHE_ENV = "CDPR_RENDER_CACHE"
"""Environment variable naming the cache folder (``off``: no disk cache)."""
MAX_SIZE_ENV = "CDPR_RENDER_CACHE_MAX_GB"
"""Environment variable: the most the folder's entries may hold, GB (default
:data:`DEFAULT_MAX_GB`); the least recently used entries beyond it are removed."""
DEFAULT_MAX_GB = 8.0
CODE_MODULES = (
    "cdpr_datasets.render",
    "cdpr_datasets.ray_map",
    "cdpr_datasets.trace_kernel",
    "cdpr_datasets.textures",
    "cdpr_datasets.scene",
    "cdpr_calib.lens",
    "cdpr_calib.camera_model",
    "cdpr_calib.targets",
)
"""Modules whose source is part of every key (they compute what an entry holds; this
module's layout is :data:`CACHE_FORMAT`)."""
_CAMERA_KEYS_IGNORED = ("name", "role", "pair", "cov_T_base_cam", "cov_intrinsics")
"""Camera fields that do not change its pixels' rays or what it sees."""


class RenderCacheWarning(UserWarning):
    """A render cache entry could not be used (damaged, foreign or unwritable): rebuilt."""


@dataclass
class CameraSetup:
    """What a camera's renderer computes once (the arrays of one cache entry).

    Attributes
    ----------
    rays : (h + 2, w + 2, 2) float32 ray map (:func:`cdpr_datasets.ray_map.ray_map`).
    tile_xy : (nty, ntx, 4) float64 bounds of each tile's rays (x min, x max, y min, y max).
    tile_pitch : (nty, ntx) float64 angular pixel pitch at each tile's centre.
    norm_step : largest normalised step between neighbouring pixels' rays.
    r_valid : radius of the valid normalised coordinates.
    static_rad, static_depth : (h, w) float32 radiance and camera depth (m) of the static
        scene; None in an entry read before they were computed.
    """

    rays: NDArray[np.float32]
    tile_xy: NDArray[np.float64]
    tile_pitch: NDArray[np.float64]
    norm_step: float
    r_valid: float
    static_rad: NDArray[np.float32] | None = None
    static_depth: NDArray[np.float32] | None = None


def resolve_cache_dir(option: str | Path | None = None, *, disabled: bool = False
                      ) -> Path | None:  # fmt: skip
    """The cache folder: ``option`` (``--render-cache``), else :data:`CACHE_ENV`, else
    ``$XDG_CACHE_HOME/cdpr-vision/render``; None when ``disabled`` (``--no-render-cache``)
    or the variable says ``off``."""
    if disabled:
        return None
    if option is not None:
        return Path(option).expanduser()
    env = os.environ.get(CACHE_ENV)
    if env:
        return None if env.strip().lower() in ("off", "0", "none", "no") else Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "cdpr-vision" / "render"


@functools.cache
def code_fingerprint() -> str:
    """SHA-256 of the sources of :data:`CODE_MODULES` and the numerical libraries' versions."""
    h = hashlib.sha256()
    for name in CODE_MODULES:
        mod = importlib.import_module(name)
        h.update(name.encode())
        h.update(Path(str(mod.__file__)).read_bytes())
    h.update(f"numpy {np.__version__} opencv {cv2.__version__} numba {numba.__version__}"
             .encode())  # fmt: skip
    return h.hexdigest()


def setup_key(cam: CameraModel, scene_key: str, supersample: int, tile: int) -> str:
    """The entry's key (hex SHA-256) of a camera's set-up; see the module docstring."""
    d = camera_to_dict(cam)
    for k in _CAMERA_KEYS_IGNORED:
        d.pop(k, None)
    doc = {"format": CACHE_FORMAT, "camera": d, "scene": scene_key,
           "supersample": int(supersample), "tile": int(tile), "code": code_fingerprint()}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, default=str).encode()).hexdigest()


def entry_path(cache_dir: Path, key: str) -> Path:
    """File of the entry ``key`` in ``cache_dir``."""
    return Path(cache_dir) / f"setup-{key[:40]}.npz"


def _digest(a: NDArray[Any]) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).view(np.uint8).data).hexdigest()


def _expected(cam: CameraModel, tile: int) -> dict[str, tuple[tuple[int, ...], str]]:
    w, h = cam.resolution
    nty, ntx = -(-h // tile), -(-w // tile)
    return {"rays": ((h + 2, w + 2, 2), "float32"), "tile_xy": ((nty, ntx, 4), "float64"),
            "tile_pitch": ((nty, ntx), "float64"), "scalars": ((2,), "float64"),
            "static_rad": ((h, w), "float32"), "static_depth": ((h, w), "float32")}


def load_setup(cache_dir: Path, key: str, cam: CameraModel, tile: int) -> CameraSetup | None:
    """The entry ``key`` if it is there and valid; None if absent. An entry that does not
    check out (unreadable, another key, a wrong shape, dtype or digest) gives a
    :class:`RenderCacheWarning` naming the camera and the reason, and None (rebuilt)."""
    path = entry_path(cache_dir, key)
    try:
        arrays = _read_checked(path, key, cam, tile)
    except FileNotFoundError:  # absent (or removed by another process's clean-up just now)
        return None
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
        warnings.warn(f"render cache: entry {path} of camera {cam.name} not used ({exc}); "
                      "rebuilt", RenderCacheWarning, stacklevel=3)
        return None
    try:
        os.utime(path)  # recently used: the size limit removes the others first
    except OSError:
        pass
    sc = arrays["scalars"]
    return CameraSetup(arrays["rays"], arrays["tile_xy"], arrays["tile_pitch"], float(sc[0]),
                       float(sc[1]), arrays["static_rad"], arrays["static_depth"])


def _read_checked(path: Path, key: str, cam: CameraModel, tile: int
                  ) -> dict[str, NDArray[Any]]:  # fmt: skip
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"][()]))
        if meta.get("key") != key:
            raise ValueError("stored under another key")
        out: dict[str, NDArray[Any]] = {}
        for name, (shape, dtype) in _expected(cam, tile).items():
            a = z[name]
            if a.shape != shape or a.dtype != np.dtype(dtype):
                raise ValueError(f"{name}: {a.dtype}{list(a.shape)}, expected {dtype}{list(shape)}")
            if meta["sha256"].get(name) != _digest(a):
                raise ValueError(f"{name}: content digest mismatch")
            out[name] = a
    return out


def save_setup(cache_dir: Path, key: str, cam: CameraModel, setup: CameraSetup) -> Path | None:
    """Write the entry ``key`` atomically; returns its path (None, with a
    :class:`RenderCacheWarning`, if it cannot be written: the render goes on without it)."""
    if setup.static_rad is None or setup.static_depth is None:
        raise ValueError("a render cache entry needs the static layers")
    arrays: dict[str, NDArray[Any]] = {
        "rays": setup.rays, "tile_xy": setup.tile_xy, "tile_pitch": setup.tile_pitch,
        "scalars": np.array([setup.norm_step, setup.r_valid], dtype=np.float64),
        "static_rad": setup.static_rad, "static_depth": setup.static_depth,
    }
    meta = {"key": key, "format": CACHE_FORMAT, "camera": cam.name,
            "sha256": {k: _digest(v) for k, v in arrays.items()}}
    path = entry_path(cache_dir, key)
    try:
        with atomic_path(path) as tmp:
            np.savez(tmp, meta=np.array(json.dumps(meta)), **arrays)  # type: ignore[arg-type]
    except OSError as exc:
        warnings.warn(f"render cache: cannot write {path} for camera {cam.name} ({exc})",
                      RenderCacheWarning, stacklevel=3)
        return None
    prune(cache_dir, keep=path)
    return path


def max_cache_bytes() -> int:
    """The size limit of the cache folder, bytes (:data:`MAX_SIZE_ENV`)."""
    text = os.environ.get(MAX_SIZE_ENV)
    try:
        gb = float(text) if text else DEFAULT_MAX_GB
    except ValueError:
        gb = DEFAULT_MAX_GB
    return int(max(gb, 0.0) * 1e9)


def prune(cache_dir: Path, keep: Path | None = None, limit_bytes: int | None = None) -> list[Path]:
    """Remove the least recently used entries of ``cache_dir`` until the rest fit in
    ``limit_bytes`` (default :func:`max_cache_bytes`); ``keep`` is never removed. Returns the
    files removed. Safe beside other processes: a reader holding an entry open keeps reading
    it (POSIX), and one that finds it gone builds it again."""
    limit = max_cache_bytes() if limit_bytes is None else limit_bytes
    entries = []
    for p in Path(cache_dir).glob("setup-*.npz"):
        try:
            st = p.stat()
        except OSError:
            continue
        entries.append((st.st_mtime, st.st_size, p))
    total = sum(e[1] for e in entries)
    removed = []
    for _, size, p in sorted(entries, key=lambda e: e[0]):
        if total <= limit:
            break
        if keep is not None and p == keep:
            continue
        try:
            p.unlink()
        except OSError:
            continue
        total -= size
        removed.append(p)
    return removed
