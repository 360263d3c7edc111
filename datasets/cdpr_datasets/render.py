"""Physically exact renderer of the synthetic site.

Geometry
--------
Every pixel's viewing ray goes through the full camera model (its lens model, distortion
included: radtan, rational or equidistant, :mod:`cdpr_calib.lens`): the undistorted normalised
coordinates of the pixel grid (a *ray map*, :func:`cdpr_datasets.ray_map.ray_map`, computed
once per camera with :meth:`CameraModel.undistort_normalized`, cached) give the ray
``C + s R (x, y, 1)`` where ``s`` is the depth along the camera ``z`` axis. Rays are
intersected with

- the hall box seen from inside (textured floor, walls, ceiling),
- planar quads: post faces, fixed boards, platform faces, platform boards, carried boards
  (board textures are evaluated exactly from OpenCV's ChArUco definition, see
  :mod:`cdpr_datasets.textures`),
- cables: tubes of their real diameter along the given centreline polylines (the true sagging
  shape), with analytic pixel coverage from the exact ray-to-axis distance.

Supersampling: quads are rendered with ``supersample**2`` rays per pixel (box filter) in the
tiles they touch; the static scene is rendered once per camera and cached, so a frame only
re-renders the tiles of the moving parts and the pixels along the cables.

Sensor: :mod:`cdpr_datasets.sensor_model` (:class:`SensorParams`, presets
:data:`NOISE_PRESETS`; re-exported here). Optional motion blur (average of sub-exposure states)
and random occluders (harsh preset) are applied by the renderer; thin-lens depth of field,
illumination changes and JPEG compression by :mod:`cdpr_datasets.frame_effects`.

Modules: :mod:`cdpr_datasets.ray_map` (the pixels' rays and their cache),
:mod:`cdpr_datasets.cable_raster` (the cable tubes), :mod:`cdpr_datasets.sensor_model`
(radiance to 8-bit image); this module casts the rays and composes a frame.

Pixel convention: OpenCV (centre of the top-left pixel at (0, 0)).
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from cdpr_calib.camera_model import CameraModel
from cdpr_calib.rig_io import Rig
from cdpr_core.types import FloatArray
from cdpr_datasets.adaptive_box import draw_box_adaptive
from cdpr_datasets.cable_raster import CableView, draw_cables
from cdpr_datasets.frame_effects import frame_sensor_image, jpeg_roundtrip
from cdpr_datasets.ray_map import (
    MEMORY_CACHE_ITEMS,
    NEAR_M,
    RENDER_VERSION,
    _camera_key,
    ray_map,
    remember_ray_map,
    sample_offsets,
)
from cdpr_datasets.render_cache import CameraSetup, load_setup, save_setup, setup_key
from cdpr_datasets.scene import (
    AMBIENT,
    BoxPrim,
    FrameState,
    Quad,
    StaticScene,
    dynamic_quads,
    platform_box,
)
from cdpr_datasets.sensor_model import (
    NOISE_PRESETS,
    SensorParams,
    electrons,
    gain_map,
    noise_sigma,
    quantise,
    sensor_preset,
    sensor_to_dict,
    with_supersample,
)
from cdpr_datasets.sensor_model import sensor_image as _sensor_image
from cdpr_datasets.trace_kernel import intersect, sample_rays

__all__ = [
    "BACK_ALBEDO",
    "MEMORY_CACHE_ITEMS",
    "NEAR_M",
    "NOISE_PRESETS",
    "RENDER_VERSION",
    "CameraRenderer",
    "RenderStats",
    "Roi",
    "SensorParams",
    "SiteRenderer",
    "ray_map",
    "sample_offsets",
    "sensor_preset",
    "sensor_to_dict",
    "with_supersample",
]

F32 = NDArray[np.float32]
BACK_ALBEDO = 0.35
"""Albedo of the unprinted back of a board plate."""

Roi = tuple[int, int, int, int]
"""A pixel rectangle ``(x0, y0, x1, y1)``, ends exclusive."""

_STATIC: dict[tuple[str, str, int, int], tuple[F32, F32]] = {}
"""Static layers (radiance, depth) per camera, scene, supersampling and tile (in memory, at
most :data:`MEMORY_CACHE_ITEMS`)."""


_SCRATCH = threading.local()
"""Per thread: the full-frame float32 work arrays of the sensor model, per image shape."""


def _frame_scratch(h: int, w: int) -> tuple[F32, F32, F32]:
    """Three (h, w) float32 work arrays (electrons, noise sigma, noise), kept per thread and
    shape: frame after frame the sensor model writes into the same memory instead of
    allocating a full frame's arrays again (whose page faults cost more than the arithmetic;
    one set per resolution, shared by the cameras rendered one after the other)."""
    pool: dict[tuple[int, int], tuple[F32, F32, F32]] = getattr(_SCRATCH, "pool", None) or {}
    _SCRATCH.pool = pool
    if (h, w) not in pool:
        pool[(h, w)] = (np.empty((h, w), dtype=np.float32), np.empty((h, w), dtype=np.float32),
                        np.empty((h, w), dtype=np.float32))
    return pool[(h, w)]


@dataclass
class _Prepared:
    quad: Quad
    facing: bool
    tiles: NDArray[np.bool_]  # (nty, ntx)
    n: FloatArray
    cull_back: bool


@dataclass
class RenderStats:
    """Counters of the last frame (for benchmarks)."""

    dirty_tiles: int = 0
    cable_pixels: int = 0
    extra: dict[str, float] = field(default_factory=dict)


class CameraRenderer:
    """Renders one camera of the site. Build once, render many frames.

    Parameters
    ----------
    cam : the (ground-truth) camera.
    scene : the static scene.
    sensor : image formation parameters.
    tile : tile size in pixels for culling and supersampling.
    cache_dir : folder of the disk cache of the set-up (ray map, tile bounds, static layers;
        :mod:`cdpr_datasets.render_cache`); ``None``: no disk cache.
    """

    def __init__(
        self, cam: CameraModel, scene: StaticScene, sensor: SensorParams, *, tile: int = 32,
        cache_dir: Path | None = None,
    ) -> None:  # fmt: skip
        self.cam = cam
        self.scene = scene
        self.sensor = sensor
        self.tile = int(tile)
        self.w, self.h = cam.resolution
        self.R = np.asarray(cam.T_base_cam[:3, :3], dtype=float)
        self.C = cam.center_base
        T = self.tile
        self.nty = -(-self.h // T)
        self.ntx = -(-self.w // T)
        skey = (_camera_key(cam), scene.key, self.sensor.supersample, self.tile)
        disk_key = None if cache_dir is None else setup_key(cam, scene.key,
                                                            self.sensor.supersample, T)
        entry = None
        if cache_dir is not None and disk_key is not None:
            entry = load_setup(Path(cache_dir), disk_key, cam, T)
        self.cache_hit = entry is not None
        """Whether the set-up came from the disk cache (:mod:`cdpr_datasets.render_cache`)."""
        if entry is not None:
            self.rays = remember_ray_map(cam, entry.rays)
            self.tile_xy, self.tile_pitch = entry.tile_xy, entry.tile_pitch
            self.norm_step, self.r_valid = entry.norm_step, entry.r_valid
        else:
            self.rays = ray_map(cam)
            self._tile_bounds()
        self.cable_view = CableView(cam, self.rays, self.R, self.C, self.r_valid,
                                    self.tile_pitch, self.tile, self.tile_xy, self.norm_step)
        self.gain = gain_map(sensor, self.w, self.h)
        self.stats = RenderStats()
        self._static_quads = [
            self._prepare(q, cull_back=q.name.startswith("post")) for q in scene.quads
        ]
        if skey not in _STATIC:
            if len(_STATIC) >= MEMORY_CACHE_ITEMS:
                _STATIC.pop(next(iter(_STATIC)))
            if entry is not None and entry.static_rad is not None \
                    and entry.static_depth is not None:
                _STATIC[skey] = (entry.static_rad, entry.static_depth)
            else:
                _STATIC[skey] = self._render_static()
        self.static_rad, self.static_depth = _STATIC[skey]
        if cache_dir is not None and disk_key is not None and entry is None:
            save_setup(Path(cache_dir), disk_key, cam, CameraSetup(
                self.rays, self.tile_xy, self.tile_pitch, self.norm_step, self.r_valid,
                self.static_rad, self.static_depth))
        self.touched = np.zeros((self.nty, self.ntx), dtype=bool)
        self._work: tuple[F32, F32] | None = None  # ROI mode's radiance and depth buffers
        self._work_drawn = np.zeros((self.nty, self.ntx), dtype=bool)  # tiles not static there
        self.static_ss: dict[int, tuple[F32, F32]] = {}
        """Supersampled static tiles of the adaptive ROI mode (:mod:`cdpr_datasets.
        adaptive_box`), by flat tile index."""
        self._static_e: F32 | None = None
        self._static_sd: F32 | None = None
        self._static_sensor()  # blurred static electrons and noise sigma: part of the set-up

    # -- set-up
    def _tile_bounds(self) -> None:
        T = self.tile
        xb = np.full((self.nty, self.ntx, 4), np.nan, dtype=np.float64)
        pitch = np.zeros((self.nty, self.ntx), dtype=np.float64)
        for ty in range(self.nty):
            v0, v1 = ty * T, min((ty + 1) * T, self.h)
            for tx in range(self.ntx):
                u0, u1 = tx * T, min((tx + 1) * T, self.w)
                blk = self.rays[v0 : v1 + 2, u0 : u1 + 2]
                xb[ty, tx] = (blk[..., 0].min(), blk[..., 0].max(), blk[..., 1].min(),
                              blk[..., 1].max())  # fmt: skip
                c = self.rays[(v0 + v1) // 2 + 1, (u0 + u1) // 2 + 1].astype(float)
                du = self.rays[(v0 + v1) // 2 + 1, (u0 + u1) // 2 + 2].astype(float) - c
                dv = self.rays[(v0 + v1) // 2 + 2, (u0 + u1) // 2 + 1].astype(float) - c
                r2 = float(c @ c)
                pitch[ty, tx] = np.sqrt(np.linalg.norm(du) * np.linalg.norm(dv)) / (1 + r2) ** 0.75
        self.tile_xy = xb
        self.tile_pitch = pitch
        self.norm_step = float(max(np.abs(np.diff(self.rays[..., 0], axis=1)).max(),
                                   np.abs(np.diff(self.rays[..., 1], axis=0)).max(),
                                   np.abs(np.diff(self.rays[..., 0], axis=0)).max(),
                                   np.abs(np.diff(self.rays[..., 1], axis=1)).max()))
        """Largest normalised step between neighbouring pixels' rays."""
        corners = self.rays[[0, 0, -1, -1], [0, -1, 0, -1]].astype(float)
        self.r_valid = float(np.max(np.linalg.norm(corners, axis=1))) * 1.05

    def _norm_bbox(self, pts_base: FloatArray) -> tuple[float, float, float, float] | None:
        """Bounding box in normalised coordinates of a convex planar polygon (clipped)."""
        p = (np.asarray(pts_base, float) - self.C) @ self.R
        z = p[:, 2]
        if np.all(z <= NEAR_M):
            return None
        if np.any(z <= NEAR_M):
            clipped = []
            n = len(p)
            for i in range(n):
                a, b = p[i], p[(i + 1) % n]
                if a[2] > NEAR_M:
                    clipped.append(a)
                if (a[2] > NEAR_M) != (b[2] > NEAR_M):
                    t = (NEAR_M - a[2]) / (b[2] - a[2])
                    clipped.append(a + t * (b - a))
            p = np.array(clipped)
        xy = p[:, :2] / p[:, 2:3]
        return (float(xy[:, 0].min()), float(xy[:, 0].max()), float(xy[:, 1].min()),
                float(xy[:, 1].max()))  # fmt: skip

    def _tiles_of_bbox(self, bb: tuple[float, float, float, float] | None, margin_px: float
                       ) -> NDArray[np.bool_]:  # fmt: skip
        if bb is None:
            return np.zeros((self.nty, self.ntx), dtype=bool)
        m = margin_px * self.tile_pitch * 1.5
        tb = self.tile_xy
        return np.asarray(
            (tb[..., 1] + m >= bb[0]) & (tb[..., 0] - m <= bb[1])
            & (tb[..., 3] + m >= bb[2]) & (tb[..., 2] - m <= bb[3])
        )  # fmt: skip

    def _prepare(self, q: Quad, cull_back: bool, margin_px: float = 1.0) -> _Prepared:
        n = np.cross(q.ex, q.ey)
        facing = bool(np.dot(self.C - q.origin, q.normal) > 0)
        if cull_back and not facing:
            tiles = np.zeros((self.nty, self.ntx), dtype=bool)
        else:
            tiles = self._tiles_of_bbox(self._norm_bbox(q.corners()), margin_px)
        return _Prepared(q, facing, tiles, n, cull_back)

    # -- ray casting
    def _samples(self, tiles: NDArray[np.intp], ss: int,
                 near: tuple[NDArray[np.bool_], int] | None = None
                 ) -> tuple[F32, NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]:  # fmt: skip
        """Sample rays of the listed tiles: normalised xy (N, 2), tile index, pixel u, v.

        Sample order: pixel-major with ``ss*ss`` consecutive samples per pixel.
        """
        T = self.tile
        ty = tiles // self.ntx
        tx = tiles % self.ntx
        lu, lv = np.meshgrid(np.arange(T), np.arange(T))
        u = (tx[:, None] * T + lu.ravel()[None, :]).ravel()
        v = (ty[:, None] * T + lv.ravel()[None, :]).ravel()
        tid = np.repeat(np.arange(len(tiles)), T * T)
        ok = (u < self.w) & (v < self.h)
        if near is not None:  # pixels within pad of the tiles (the pad < a tile)
            m, pad = near
            hit = np.zeros(len(u), dtype=bool)
            for dv in (-pad, 0, pad):
                tv = np.clip((v + dv) // T, 0, self.nty - 1)
                for du in (-pad, 0, pad):
                    hit |= m[tv, np.clip((u + du) // T, 0, self.ntx - 1)]
            ok &= hit
        u, v, tid = u[ok], v[ok], tid[ok]
        return self.pixel_samples(u, v, ss), np.repeat(tid, ss * ss), u, v

    def pixel_samples(self, u: NDArray[np.intp], v: NDArray[np.intp], ss: int) -> F32:
        """Normalised ``xy`` (n ss², 2) of the ``ss x ss`` sub-pixel sample rays of the pixels
        ``(u, v)`` (pixel-major, :func:`sample_offsets`), from the ray map."""
        oa, ob = sample_offsets(ss)
        ia, ib = np.floor(oa).astype(np.int64), np.floor(ob).astype(np.int64)
        fa = np.array([np.float32(a - i) for a, i in zip(oa, ia, strict=True)], np.float32)
        fb = np.array([np.float32(b - i) for b, i in zip(ob, ib, strict=True)], np.float32)
        return sample_rays(self.rays, u.astype(np.int64), v.astype(np.int64), ia, ib, fa, fb)

    def _trace(self, xy: F32, tid: NDArray[np.intp], tiles: NDArray[np.intp],
               quads: Sequence[_Prepared],
               boxes: Sequence[tuple[BoxPrim, NDArray[np.bool_]]] = ()
               ) -> tuple[F32, F32]:  # fmt: skip
        """Radiance and camera depth of sample rays (normalised ``xy``, tile ids).

        Rays are ``C + s D`` with ``D = R (x, y, 1)`` (base frame), so ``s`` is the camera
        depth. Columns are kept as separate 1-D arrays (fast in numpy).
        """
        D, s_best, face, hit, box_face = self._intersect(xy, tid, tiles, quads, boxes)
        return self._shade(D, s_best, face, hit, box_face, quads, boxes), s_best

    def _intersect(self, xy: F32, tid: NDArray[np.intp], tiles: NDArray[np.intp],
                   quads: Sequence[_Prepared],
                   boxes: Sequence[tuple[BoxPrim, NDArray[np.bool_]]] = ()
                   ) -> tuple[list[F32], F32, NDArray[np.int8], NDArray[np.int64],
                              NDArray[np.int8]]:  # fmt: skip
        """The nearest hit of sample rays (as :meth:`_trace`): the ray directions ``D``
        (3 columns, base frame), camera depth, hall face, hit (-1 hall, ``-2 - b`` box ``b``,
        ``q`` quad ``q``) and box face of each ray."""
        R = self.R.astype(np.float32)
        x = xy[:, 0]
        y = xy[:, 1]
        D = [x * R[k, 0] + y * R[k, 1] + R[k, 2] for k in range(3)]
        C = self.C
        N = len(x)
        hall = self.scene.hall
        s_best = np.empty(N, dtype=np.float32)
        face = np.empty(N, dtype=np.int8)
        hit = np.empty(N, dtype=np.int64)
        box_face = np.empty(N, dtype=np.int8)
        nb, nq = len(boxes), len(quads)
        box_R = np.zeros((nb, 3, 3), dtype=np.float32)
        box_C = np.zeros((nb, 3), dtype=np.float32)
        box_lo64 = np.zeros((nb, 3))
        box_hi64 = np.zeros((nb, 3))
        box_tiles = np.zeros((nb, self.nty * self.ntx), dtype=bool)
        for bi, (box, btiles) in enumerate(boxes):
            Tb = box.T_base_box
            box_R[bi] = Tb[:3, :3].astype(np.float32)
            box_C[bi] = (Tb[:3, :3].T @ (C - Tb[:3, 3])).astype(np.float32)
            box_lo64[bi], box_hi64[bi] = box.lo, box.hi
            box_tiles[bi] = btiles.ravel()
        q_n = np.zeros((nq, 3), dtype=np.float32)
        q_num = np.zeros(nq, dtype=np.float32)
        q_ex = np.zeros((nq, 3), dtype=np.float32)
        q_ey = np.zeros((nq, 3), dtype=np.float32)
        q_coex = np.zeros(nq, dtype=np.float32)
        q_coey = np.zeros(nq, dtype=np.float32)
        q_size = np.zeros((nq, 2), dtype=np.float32)
        q_tiles = np.zeros((nq, self.nty * self.ntx), dtype=bool)
        for qi, pq in enumerate(quads):
            q = pq.quad
            q_n[qi] = pq.n.astype(np.float32)
            q_num[qi] = np.float32((q.origin - C) @ pq.n)
            co = (self.C - q.origin).astype(np.float32)
            q_ex[qi], q_ey[qi] = q.ex.astype(np.float32), q.ey.astype(np.float32)
            q_coex[qi], q_coey[qi] = co @ q_ex[qi], co @ q_ey[qi]
            q_size[qi] = q.size
            q_tiles[qi] = pq.tiles.ravel()
        intersect(D[0], D[1], D[2], np.asarray(tiles, dtype=np.int64)[tid], np.float32(NEAR_M),
                  (hall.hi - C).astype(np.float32), (hall.lo - C).astype(np.float32), box_R,
                  box_C, box_lo64.astype(np.float32), box_hi64.astype(np.float32), box_lo64,
                  box_hi64, box_tiles, q_n, q_num, q_ex, q_ey, q_coex, q_coey, q_size, q_tiles,
                  s_best, face, hit, box_face)
        return D, s_best, face, hit, box_face

    def _shade(self, D: list[F32], s_best: F32, face: NDArray[np.int8], hit: NDArray[np.int64],
               box_face: NDArray[np.int8], quads: Sequence[_Prepared],
               boxes: Sequence[tuple[BoxPrim, NDArray[np.bool_]]] = ()) -> F32:
        """Radiance of the rays of :meth:`_intersect` (textures and shading of each hit)."""
        C = self.C
        N = len(s_best)
        hall = self.scene.hall
        rad = np.empty(N, dtype=np.float32)
        # hall
        env = np.flatnonzero(hit == -1)
        if len(env):
            s = s_best[env]
            P = [np.float32(C[k]) + s * D[k][env] for k in range(3)]
            f = face[env]
            vals = np.empty(len(env), dtype=np.float32)
            for fc in range(6):
                m = f == fc
                if not np.any(m):
                    continue
                k, pos = fc // 2, bool(fc % 2)
                normal = np.zeros(3)
                normal[k] = -1.0 if pos else 1.0
                if k == 2:
                    tex = hall.ceiling if pos else hall.floor
                    a, b = P[0][m], P[1][m]
                else:
                    tex = hall.wall
                    a, b = (P[1][m] if k == 0 else P[0][m]), P[2][m]
                shade = AMBIENT + (1 - AMBIENT) * max(0.0, float(normal @ hall.light_dir))
                vals[m] = tex.albedo(a, b) * np.float32(shade)
            rad[env] = vals
        for bi, (box, _) in enumerate(boxes):
            sel = np.flatnonzero(hit == -2 - bi)
            if len(sel) == 0:
                continue
            rad[sel] = self._box_radiance(box, [D[0][sel], D[1][sel], D[2][sel]], s_best[sel],
                                          box_face[sel])
        for qi, pq in enumerate(quads):
            sel = np.flatnonzero(hit == qi)
            if len(sel) == 0:
                continue
            q = pq.quad
            if not pq.facing:
                rad[sel] = np.float32(BACK_ALBEDO * AMBIENT)
                continue
            lx, ly = self._quad_local(q, [D[0][sel], D[1][sel], D[2][sel]], s_best[sel])
            rad[sel] = q.texture.albedo(lx, ly) * np.float32(q.shade)
        return rad

    def _box_radiance(self, box: BoxPrim, Ds: list[F32], s: F32, fsel: NDArray[np.int8]
                      ) -> F32:  # fmt: skip
        """Radiance of the rays ``C + s D`` (``Ds``: 3 columns) that hit the faces ``fsel`` of
        ``box``: the board printed on the face (exact texture) or the box's albedo, shaded."""
        Rb = box.T_base_box[:3, :3].astype(np.float32)
        Cb = (box.T_base_box[:3, :3].T @ (self.C - box.T_base_box[:3, 3])).astype(np.float32)
        Pb = np.stack(
            [Cb[k] + s * (Ds[0] * Rb[0, k] + Ds[1] * Rb[1, k] + Ds[2] * Rb[2, k])
             for k in range(3)], axis=1,
        )  # fmt: skip
        vals = np.full(len(s), np.float32(box.albedo), dtype=np.float32)
        for fc in np.flatnonzero(np.bincount(fsel, minlength=6)):  # the faces hit, sorted
            m = fsel == fc
            if int(fc) in box.face_boards:
                tex, T_bb = box.face_boards[int(fc)]
                rel = Pb[m] - T_bb[:3, 3].astype(np.float32)
                lx = rel @ T_bb[:3, 0].astype(np.float32) + np.float32(tex.margin)
                ly = rel @ T_bb[:3, 1].astype(np.float32) + np.float32(tex.margin)
                pw, ph = tex.plate_size
                inside = (lx >= 0) & (ly >= 0) & (lx < pw) & (ly < ph)
                sub = vals[m]
                sub[inside] = tex.albedo(lx[inside], ly[inside])
                vals[m] = sub
            vals[m] *= np.float32(box.face_shade(int(fc)))
        return vals

    def _quad_local(self, q: Quad, Ds: list[F32], s: F32) -> tuple[F32, F32]:
        """Local quad coordinates of the points ``C + s D``."""
        co = (self.C - q.origin).astype(np.float32)
        ex = q.ex.astype(np.float32)
        ey = q.ey.astype(np.float32)
        dex = Ds[0] * ex[0] + Ds[1] * ex[1] + Ds[2] * ex[2]
        dey = Ds[0] * ey[0] + Ds[1] * ey[1] + Ds[2] * ey[2]
        return co @ ex + s * dex, co @ ey + s * dey

    def _render_tiles(self, tiles: NDArray[np.intp], quads: Sequence[_Prepared], ss: int,
                      boxes: Sequence[tuple[BoxPrim, NDArray[np.bool_]]] = (),
                      chunk: int = 2_000_000, near: tuple[NDArray[np.bool_], int] | None = None
                      ) -> tuple[F32, F32, NDArray[np.intp], NDArray[np.intp]]:  # fmt: skip
        """Render listed tiles with ``ss x ss`` supersampling: per-pixel radiance and depth.

        ``near = (tiles_mask, pad)``: only the pixels within ``pad`` px of those tiles.
        """
        T = self.tile
        per_tile = T * T * ss * ss
        step = max(1, chunk // per_tile)
        rads, deps, us, vs = [], [], [], []
        for i in range(0, len(tiles), step):
            tl = tiles[i : i + step]
            xy, tid, u, v = self._samples(tl, ss, near)
            if len(u) == 0:
                continue
            r, d = self._trace(xy, tid, tl, quads, boxes)
            k = ss * ss
            rads.append(r.reshape(-1, k).mean(axis=1, dtype=np.float32))
            deps.append(d.reshape(-1, k).min(axis=1))
            us.append(u)
            vs.append(v)
        if not us:
            e = np.zeros(0, dtype=np.float32)
            z = np.zeros(0, dtype=np.intp)
            return e, e, z, z
        return (np.concatenate(rads), np.concatenate(deps), np.concatenate(us),
                np.concatenate(vs))  # fmt: skip

    def _render_static(self) -> tuple[F32, F32]:
        rad = np.empty((self.h, self.w), dtype=np.float32)
        depth = np.empty((self.h, self.w), dtype=np.float32)
        all_tiles = np.arange(self.nty * self.ntx)
        r, d, u, v = self._render_tiles(all_tiles, self._static_quads, 1)
        rad[v, u] = r
        depth[v, u] = d
        ss = self.sensor.supersample
        if ss > 1:
            any_q = np.zeros((self.nty, self.ntx), dtype=bool)
            for pq in self._static_quads:
                any_q |= pq.tiles
            tl = np.flatnonzero(any_q.ravel())
            if len(tl):
                r, d, u, v = self._render_tiles(tl, self._static_quads, ss)
                rad[v, u] = r
                depth[v, u] = d
        return rad, depth

    # -- frames
    def radiance(self, state: FrameState, rois: Sequence[Roi] | None = None) -> tuple[F32, F32]:
        """Noise-free radiance image (h, w) and depth (camera z, m) of one state."""
        rad = self.static_rad.copy()
        depth = self.static_depth.copy()
        work_t = None if rois is None else self.tiles_of_rois(rois)
        self.touched = self._draw_moving(state, rad, depth, work_t)
        return rad, depth

    def _draw_moving(self, state: FrameState, rad: F32, depth: F32,
                     work_t: NDArray[np.bool_] | None,
                     near: tuple[NDArray[np.bool_], int] | None = None,
                     adaptive: bool = False) -> NDArray[np.bool_]:
        """The moving parts of ``state`` drawn over ``rad``/``depth`` (in the tiles ``work_t``
        only, None: everywhere; the moving quads only within ``near = (tiles, pad)``);
        returns the tiles changed. ``adaptive``: supersample only the edges of the platform
        box (:mod:`cdpr_datasets.adaptive_box`; when the box is the only moving quad)."""
        dyn, boxes, dirty = self._dynamic(state)
        if work_t is not None:
            dirty &= work_t
        tl = np.flatnonzero(dirty.ravel())
        self.stats = RenderStats(dirty_tiles=len(tl))
        touched = dirty.copy()
        if len(tl) and adaptive and not dyn and self.sensor.supersample > 1:
            drawn, sup = draw_box_adaptive(self, tl, self._static_quads, boxes, rad, depth, near)
            self.stats.extra.update(box_pixels=drawn, supersampled_pixels=sup)
        elif len(tl):
            quads = [*self._static_quads, *dyn]
            r, d, u, v = self._render_tiles(tl, quads, self.sensor.supersample, boxes=boxes,
                                            near=near)
            rad[v, u] = r
            depth[v, u] = d
        if state.cables:
            self.stats.cable_pixels += draw_cables(
                self.cable_view, rad, depth, state.cables, 0.5 * state.cable_diameter_m,
                touched, work_t)
        return touched

    def _dynamic(self, state: FrameState) -> tuple[list[_Prepared],
                                                   list[tuple[BoxPrim, NDArray[np.bool_]]],
                                                   NDArray[np.bool_]]:  # fmt: skip
        """Prepared moving quads, the platform box with its tiles, and the dirty tiles."""
        dyn = [self._prepare(q, cull_back=False) for q in dynamic_quads(self.scene, state)]
        dirty = np.zeros((self.nty, self.ntx), dtype=bool)
        for pq in dyn:
            dirty |= pq.tiles
        boxes = []
        box = platform_box(self.scene, state)
        if box is not None:
            corners = box.corners()
            z = (corners - self.C) @ self.R[:, 2]
            if np.all(z > NEAR_M):
                p = (corners - self.C) @ self.R
                xy = p[:, :2] / p[:, 2:3]
                bb = (float(xy[:, 0].min()), float(xy[:, 0].max()), float(xy[:, 1].min()),
                      float(xy[:, 1].max()))  # fmt: skip
                bt = self._tiles_of_bbox(bb, 1.0)
            elif np.any(z > NEAR_M):
                bt = np.ones((self.nty, self.ntx), dtype=bool)
            else:
                bt = np.zeros((self.nty, self.ntx), dtype=bool)
            boxes.append((box, bt))
            dirty |= bt
        return dyn, boxes, dirty

    def render(
        self, state: FrameState | Sequence[FrameState], rng: np.random.Generator,
        rois: Sequence[Roi] | None = None,
    ) -> NDArray[np.uint8]:  # fmt: skip
        """Render an 8-bit grey image of one frame.

        Parameters
        ----------
        state : the frame state, or a sequence of sub-exposure states (motion blur; at most
            ``sensor.motion_blur_samples`` are used, evenly picked).
        rng : noise source (occluders and sensor noise).
        rois : render only these pixel rectangles; the rest of the image is 0.
        """
        states = [state] if isinstance(state, FrameState) else list(state)
        out_rois = rois
        if rois is not None:  # render a margin around each ROI for the PSF
            pad = int(np.ceil(4 * self.sensor.psf_sigma_px)) + 2
            rois = [(x0 - pad, y0 - pad, x1 + pad, y1 + pad) for x0, y0, x1, y1 in rois]
        nmb = min(len(states), self.sensor.motion_blur_samples)
        if nmb < len(states):
            pick = np.round(np.linspace(0, len(states) - 1, nmb)).astype(int)
            states = [states[i] for i in pick]
        rad, depth = self.radiance(states[0], rois)
        dirty = self.stats.dirty_tiles
        touched = self.touched.copy()
        for st in states[1:]:
            r2, _ = self.radiance(st, rois)
            rad += r2
            touched |= self.touched
        if len(states) > 1:
            rad /= np.float32(len(states))
        if self.sensor.occluders and dirty:
            touched |= self._occlude(rad, states[0], rng)
        if self.sensor.frame_effects:  # defocus from depth, illumination: full-frame sensor
            img = frame_sensor_image(self.sensor, self.cam, rad, depth, self.gain, rng, out_rois)
        elif out_rois is not None:
            img = self.sensor_image(rad, rng, out_rois)
        else:
            img = self._sensor_incremental(rad, touched, rng)
        return jpeg_roundtrip(img, self.sensor.jpeg_quality)

    # -- ROI mode: only the tiles perception reads
    def tiles_of_rois(self, rois: Sequence[Roi]) -> NDArray[np.bool_]:
        """(nty, ntx) tiles that meet the pixel rectangles ``rois`` (clipped to the image)."""
        T = self.tile
        m = np.zeros((self.nty, self.ntx), dtype=bool)
        for x0, y0, x1, y1 in rois:
            x0, y0 = max(0, x0), max(0, y0)
            x1, y1 = min(self.w, x1), min(self.h, y1)
            if x1 > x0 and y1 > y0:
                m[y0 // T : (y1 - 1) // T + 1, x0 // T : (x1 - 1) // T + 1] = True
        return m

    def tile_rects(self, tiles: NDArray[np.bool_]) -> list[Roi]:
        """The tiles as pixel rectangles: the runs of consecutive tiles in a tile row, a run
        repeated in the next rows merged into one rectangle (disjoint, covering the tiles)."""
        T = self.tile
        padded = np.zeros((tiles.shape[0], tiles.shape[1] + 2), dtype=np.int8)
        padded[:, 1:-1] = tiles
        d = np.diff(padded, axis=1)
        sy, sx = np.nonzero(d == 1)  # row-major: runs in order along each row
        _, ex = np.nonzero(d == -1)
        rows: dict[tuple[int, int], list[int]] = {}  # run -> [first row, last row]
        out: list[tuple[int, int, int, int]] = []
        for ty, a, b in zip(sy.tolist(), sx.tolist(), ex.tolist(), strict=True):
            span = rows.get((a, b))
            if span is not None and span[1] == ty - 1:
                span[1] = ty  # the same run in the next tile row: one taller rectangle
                continue
            if span is not None:
                out.append((a, span[0], b, span[1]))
            rows[(a, b)] = [ty, ty]
        out += [(a, t0, b, t1) for (a, b), (t0, t1) in rows.items()]
        out.sort(key=lambda r: (r[1], r[0]))
        return [(a * T, t0 * T, min(b * T, self.w), min((t1 + 1) * T, self.h))
                for a, t0, b, t1 in out]

    def render_into(self, state: FrameState | Sequence[FrameState], rng: np.random.Generator,
                    rois: Sequence[Roi], out: NDArray[np.uint8], *, adaptive: bool = False
                    ) -> list[Roi]:  # fmt: skip
        """ROI mode: render the tiles that meet ``rois`` into ``out`` and nothing else.

        The radiance is computed only on those tiles and a PSF margin around them (the static
        layer copied there, the moving quads in their dirty tiles, the cables clipped to the
        tiles before their pixels are enumerated), so the cost follows the area perception
        reads. The noise-free content of every written pixel equals the full-frame render's
        (the same rays, the same segments per pixel, the PSF from a margin that covers its
        support); the noise is drawn per written block (the same distribution, another draw).
        A sensor with occluders, per-frame effects (defocus, illumination) or JPEG renders the
        full frame instead and copies the tiles (the pixels of :meth:`render`, same cost).

        Parameters
        ----------
        state, rng : as :meth:`render`.
        rois : pixel rectangles to cover (tile granularity: whole tiles are written).
        out : (h, w) image written in place (the caller's background elsewhere).
        adaptive : supersample the platform box only along its edges
            (:mod:`cdpr_datasets.adaptive_box`: equivalent, not identical, to the full
            render's pixels; used when the box is the only moving quad).

        Returns
        -------
        The rectangles written (one per run of tiles in a tile row), for the caller to
        restore its background there before the next frame.
        """
        states = [state] if isinstance(state, FrameState) else list(state)
        nmb = min(len(states), self.sensor.motion_blur_samples)
        if nmb < len(states):
            pick = np.round(np.linspace(0, len(states) - 1, nmb)).astype(int)
            states = [states[i] for i in pick]
        roi_t = self.tiles_of_rois(rois)
        rects = self.tile_rects(roi_t)
        if not rects:
            return rects
        if self.sensor.occluders or self.sensor.frame_effects or self.sensor.jpeg_quality:
            # occluders need the whole moving area, defocus and illumination the full-frame
            # sensor, JPEG its 8 x 8 blocks: render the full frame and copy the tiles
            img = self.render(states, rng)
            for x0, y0, x1, y1 in rects:
                out[y0:y1, x0:x1] = img[y0:y1, x0:x1]
            return rects
        s = self.sensor
        T = self.tile
        pad = int(np.ceil(4 * s.psf_sigma_px)) + 2 if s.psf_sigma_px > 0 else 0
        k = 2 * (-(-pad // T)) + 1
        work_t = cv2.dilate(roi_t.astype(np.uint8), np.ones((k, k), np.uint8)) > 0
        work_rects = self.tile_rects(work_t)
        if self._work is None:
            self._work = (self.static_rad.copy(), self.static_depth.copy())
            self._work_drawn = np.zeros((self.nty, self.ntx), dtype=bool)
        rad, depth = self._work
        acc = None
        for i, st in enumerate(states):
            # the work layers are the static layer but in the tiles drawn since: restore those
            for x0, y0, x1, y1 in self.tile_rects(self._work_drawn):
                rad[y0:y1, x0:x1] = self.static_rad[y0:y1, x0:x1]
                depth[y0:y1, x0:x1] = self.static_depth[y0:y1, x0:x1]
            self._work_drawn = self._draw_moving(
                st, rad, depth, work_t, (roi_t, pad) if pad < T else None, adaptive)
            if len(states) > 1:
                if acc is None:
                    acc = np.zeros_like(rad)
                for x0, y0, x1, y1 in work_rects:
                    acc[y0:y1, x0:x1] += rad[y0:y1, x0:x1]
                if i == len(states) - 1:
                    for x0, y0, x1, y1 in work_rects:
                        rad[y0:y1, x0:x1] = acc[y0:y1, x0:x1] / np.float32(len(states))
                    self._work_drawn = self._work_drawn | work_t
        for x0, y0, x1, y1 in rects:
            ay0, ay1 = max(0, y0 - pad), min(self.h, y1 + pad)
            ax0, ax1 = max(0, x0 - pad), min(self.w, x1 + pad)
            e = electrons(s, rad[ay0:ay1, ax0:ax1], self.gain[ay0:ay1, ax0:ax1])
            inner = np.ascontiguousarray(e[y0 - ay0 : y1 - ay0, x0 - ax0 : x1 - ax0])
            out[y0:y1, x0:x1] = quantise(s, inner, noise_sigma(s, inner), rng)
        return rects

    def _static_sensor(self) -> tuple[F32, F32 | None]:
        """Blurred electrons and noise sigma of the static scene (computed once)."""
        if self._static_e is None:
            s = self.sensor
            e = electrons(s, self.static_rad, self.gain)
            self._static_e = e
            self._static_sd = noise_sigma(self.sensor, e)
        assert self._static_e is not None
        return self._static_e, self._static_sd

    def _sensor_incremental(self, rad: F32, touched: NDArray[np.bool_],
                            rng: np.random.Generator) -> NDArray[np.uint8]:  # fmt: skip
        """Full-frame sensor model, recomputing PSF and noise sigma only in touched tiles.

        Equal to :meth:`sensor_image` (the blur of a region only needs ``pad`` pixels around
        it, and both use replicated borders at the image edges).
        """
        s = self.sensor
        e0, sd0 = self._static_sensor()
        e, sd_buf, work = _frame_scratch(self.h, self.w)
        np.copyto(e, e0)
        sd = None
        if sd0 is not None:
            np.copyto(sd_buf, sd0)
            sd = sd_buf
        T = self.tile
        pad = int(np.ceil(4 * s.psf_sigma_px)) + 2 if s.psf_sigma_px > 0 else 0
        if pad:  # the PSF spreads a changed pixel into the neighbouring tiles
            k = 2 * (-(-pad // T)) + 1
            touched = cv2.dilate(touched.astype(np.uint8), np.ones((k, k), np.uint8)) > 0
        for ty in range(self.nty):
            row = touched[ty]
            if not row.any():
                continue
            d = np.diff(np.concatenate([[0], row.astype(np.int8), [0]]))
            starts = np.flatnonzero(d == 1)
            ends = np.flatnonzero(d == -1)
            y0, y1 = ty * T, min((ty + 1) * T, self.h)
            for a, b in zip(starts.tolist(), ends.tolist(), strict=True):
                x0, x1 = int(a) * T, min(int(b) * T, self.w)
                ay0, ay1 = max(0, y0 - pad), min(self.h, y1 + pad)
                ax0, ax1 = max(0, x0 - pad), min(self.w, x1 + pad)
                blk = electrons(s, rad[ay0:ay1, ax0:ax1], self.gain[ay0:ay1, ax0:ax1])
                inner = blk[y0 - ay0 : y1 - ay0, x0 - ax0 : x1 - ax0]
                e[y0:y1, x0:x1] = inner
                if sd is not None:
                    sig = noise_sigma(self.sensor, np.ascontiguousarray(inner))
                    assert sig is not None
                    sd[y0:y1, x0:x1] = sig
        return quantise(self.sensor, e, sd, rng, work)

    def _occlude(self, rad: F32, state: FrameState, rng: np.random.Generator
                 ) -> NDArray[np.bool_]:  # fmt: skip
        """Draw random occluders over the moving targets; returns the tiles touched."""
        _, _, dirty = self._dynamic(state)
        ty, tx = np.nonzero(dirty)
        touched = np.zeros_like(dirty)
        if len(ty) == 0:
            return touched
        T = self.tile
        x0, x1 = tx.min() * T, (tx.max() + 1) * T
        y0, y1 = ty.min() * T, (ty.max() + 1) * T
        size = max(8.0, 0.25 * min(x1 - x0, y1 - y0))
        for _ in range(self.sensor.occluders):
            c = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
            n = int(rng.integers(3, 7))
            ang = np.sort(rng.uniform(0, 2 * np.pi, n))
            rr = size * rng.uniform(0.4, 1.0, n)
            pts = c + np.stack([rr * np.cos(ang), rr * np.sin(ang)], axis=1)
            cv2.fillPoly(rad, [np.round(pts).astype(np.int32)], float(rng.uniform(0.05, 0.6)),
                         lineType=cv2.LINE_AA)  # fmt: skip
        tys = slice(max(0, int((y0 - size) // T)), int((y1 + size) // T) + 1)
        txs = slice(max(0, int((x0 - size) // T)), int((x1 + size) // T) + 1)
        touched[tys, txs] = True
        return touched

    def sensor_image(self, rad: F32, rng: np.random.Generator,
                     rois: Sequence[Roi] | None = None) -> NDArray[np.uint8]:  # fmt: skip
        """Radiance (h, w) -> 8-bit image through PSF, noise and quantisation."""
        s = self.sensor
        if rois is None:
            return _sensor_image(self.sensor, rad, self.gain, rng)
        out = np.zeros((self.h, self.w), dtype=np.uint8)
        pad = int(np.ceil(4 * s.psf_sigma_px)) + 1
        for x0, y0, x1, y1 in rois:
            ax0, ay0 = max(0, x0 - pad), max(0, y0 - pad)
            ax1, ay1 = min(self.w, x1 + pad), min(self.h, y1 + pad)
            if ax1 <= ax0 or ay1 <= ay0:
                continue
            img = _sensor_image(self.sensor, rad[ay0:ay1, ax0:ax1], self.gain[ay0:ay1, ax0:ax1],
                                rng)
            cx0, cy0 = max(0, x0), max(0, y0)
            cx1, cy1 = min(self.w, x1), min(self.h, y1)
            out[cy0:cy1, cx0:cx1] = img[cy0 - ay0 : cy1 - ay0, cx0 - ax0 : cx1 - ax0]
        return out


class SiteRenderer:
    """All cameras of a rig over one static scene."""

    def __init__(self, rig: Rig, scene: StaticScene, sensor: SensorParams, *,
                 cache_dir: Path | None = None, cameras: Sequence[str] | None = None
                 ) -> None:  # fmt: skip
        names = list(cameras) if cameras is not None else rig.names
        self.rig = rig
        self.renderers = {n: CameraRenderer(rig[n], scene, sensor, cache_dir=cache_dir)
                          for n in names}  # fmt: skip

    def render_all(self, state: FrameState | Sequence[FrameState], seed: Sequence[int],
                   rois: dict[str, Sequence[Roi]] | None = None
                   ) -> dict[str, NDArray[np.uint8]]:  # fmt: skip
        """Render every camera; noise seeded by ``(*seed, camera index)``."""
        out = {}
        for k, (name, r) in enumerate(self.renderers.items()):
            rng = np.random.default_rng([*map(int, seed), k])
            out[name] = r.render(state, rng, None if rois is None else rois.get(name, []))
        return out
