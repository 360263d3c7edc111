"""Ray maps: the undistorted normalised coordinates of every pixel of a camera, cached.

Every pixel's viewing ray goes through the full camera model (its lens model, distortion
included, :mod:`cdpr_calib.lens`): :func:`ray_map` evaluates
:meth:`CameraModel.undistort_normalized` on the pixel grid once per camera (kept in memory;
on disk with the renderer's set-up, :mod:`cdpr_datasets.render_cache`), and
:func:`sample_offsets` gives the sub-pixel sample pattern of the supersampled rays.
"""

from __future__ import annotations

import hashlib
import json

import numpy as np
from numpy.typing import NDArray

from cdpr_calib.camera_model import CameraModel
from cdpr_calib.rig_io import camera_to_dict
from cdpr_core.types import FloatArray

F32 = NDArray[np.float32]
RENDER_VERSION = "1"
NEAR_M = 0.02
"""Near clipping distance of every ray and cable segment, m (camera z)."""


def sample_offsets(ss: int) -> tuple[FloatArray, FloatArray]:
    """Sub-pixel offsets of the ``ss * ss`` samples of a pixel (sheared grid, "n-rooks").

    A regular ``ss x ss`` grid is sheared so that all ``ss**2`` samples have distinct ``x``
    and distinct ``y`` offsets: a straight edge near either axis is then resolved in
    ``1 / ss**2`` px steps instead of ``1 / ss``. Offsets are in (-0.5, 0.5) px.
    """
    n = ss * ss
    k = np.arange(n)
    i, j = k % ss, k // ss
    a = (i * ss + j + 0.5) / n - 0.5
    b = (j * ss + i + 0.5) / n - 0.5
    return a, b


def _camera_key(cam: CameraModel, extra: str = "") -> str:
    d = camera_to_dict(cam)
    d.pop("name", None)
    text = json.dumps(d, sort_keys=True, default=str) + extra + RENDER_VERSION
    return hashlib.sha1(text.encode()).hexdigest()[:20]


_RAY_MAPS: dict[str, F32] = {}
MEMORY_CACHE_ITEMS = 24
"""Ray maps and static layers kept in memory per process (shared by renderers of the same
camera, e.g. one per noise preset)."""


def _remember(key: str, arr: F32) -> None:
    if len(_RAY_MAPS) >= MEMORY_CACHE_ITEMS:
        _RAY_MAPS.pop(next(iter(_RAY_MAPS)))
    _RAY_MAPS[key] = arr


def _intrinsics_key(cam: CameraModel) -> str:
    return json.dumps({"model": cam.model, "K": cam.K.tolist(), "dist": cam.dist.tolist(),
                       "res": list(cam.resolution)})


def remember_ray_map(cam: CameraModel, rays: F32) -> F32:
    """Keep ``rays`` (read from the disk cache, :mod:`cdpr_datasets.render_cache`) as the
    in-memory ray map of ``cam``'s intrinsics; returns it."""
    _remember(_intrinsics_key(cam), rays)
    return rays


def ray_map(cam: CameraModel) -> F32:
    """Undistorted normalised coordinates of the pixel grid with a 1-px border (kept in memory
    per intrinsics; on disk with the renderer's set-up, :mod:`cdpr_datasets.render_cache`).

    Returns
    -------
    (h + 2, w + 2, 2) float32: entry ``[v + 1, u + 1]`` holds ``(x, y)`` of pixel ``(u, v)``
    for ``u in [-1, w]``, ``v in [-1, h]``.
    """
    w, h = cam.resolution
    mkey = _intrinsics_key(cam)
    if mkey in _RAY_MAPS:
        return _RAY_MAPS[mkey]
    out = np.empty((h + 2, w + 2, 2), dtype=np.float32)
    us = np.arange(-1, w + 1, dtype=float)
    rows_per_chunk = max(1, 400_000 // (w + 2))
    for v0 in range(-1, h + 1, rows_per_chunk):
        vs = np.arange(v0, min(v0 + rows_per_chunk, h + 1), dtype=float)
        uu, vv = np.meshgrid(us, vs)
        xy = cam.undistort_normalized(np.stack([uu.ravel(), vv.ravel()], axis=1))
        out[v0 + 1 : v0 + 1 + len(vs)] = xy.reshape(len(vs), w + 2, 2)
    _remember(mkey, out)
    return out
