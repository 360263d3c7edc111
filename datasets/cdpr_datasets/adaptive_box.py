"""Adaptive supersampling of the moving platform box (the renderer's ROI mode).

The full render casts ``supersample**2`` rays through every pixel of the box's tiles. Most of
those pixels see one flat region of one box face (a black or white square of a ChArUco
board, a marker bit, the bare box) or the static scene only, where the rays of the pixel
agree; only the pixels along an edge (the box's outline, a face edge, a square's or a bit's
border) need them. This module casts one ray through every pixel's centre (the ray map's
own entry: the ``supersample = 1`` ray), classifies it (the static scene, or box ``b`` face
``f`` with its shaded albedo, which is piecewise constant: the board textures are two-tone),
and supersamples exactly as the full render does only the pixels whose 3 x 3 neighbourhood of
centre rays is not all one class. The others get

- box class: the class's radiance (what each of the pixel's rays returns when they all fall
  in the region of its neighbours) and the centre ray's depth;
- static class: the static layer, unchanged (as every pixel outside the box's tiles).

What differs from the full render: a feature thinner than a pixel pitch that no centre ray of
a neighbourhood sees (a sliver of the box's corner between two centre rays) is missed, and the
smooth hall texture behind the box keeps the static layer's one ray per pixel instead of the
mean of its rays (as the hall has everywhere outside the moving tiles); depths of flat box
pixels are the centre's, not the nearest of the pixel's rays. ``tests/datasets/test_render.py``
bounds the differences (pixel statistics and corner positions against the full render).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import cv2
import numpy as np
from numpy.typing import NDArray

from cdpr_datasets.ray_map import NEAR_M, sample_offsets
from cdpr_datasets.scene import AMBIENT, BoxPrim
from cdpr_datasets.shade_kernel import (
    BoxTables,
    box_pixels,
    box_tables,
    hall_tables,
    shade_box_rays,
    shade_hall_rays,
)

if TYPE_CHECKING:
    from cdpr_datasets.render import CameraRenderer, _Prepared

F32 = NDArray[np.float32]
_STATIC_CLASS = -1.0
FEATURE_MIN_PX = 3.0
"""The pixels of a box face whose printed features (marker bits) are smaller than this along
the face's most foreshortened direction are all supersampled (grazing faces: the centre rays
of a neighbourhood can step over a whole feature there)."""


def draw_box_adaptive(r: CameraRenderer, tiles: NDArray[np.intp], quads: Sequence[_Prepared],
                      boxes: Sequence[tuple[BoxPrim, NDArray[np.bool_]]], rad: F32,
                      depth: F32, near: tuple[NDArray[np.bool_], int] | None = None,
                      chunk: int = 2_000_000) -> tuple[int, int]:  # fmt: skip
    """Draw the moving boxes (no other moving primitive) over ``rad``/``depth`` in the listed
    tiles, supersampling only the pixels on an edge.

    Parameters
    ----------
    r : the camera's renderer (its ray map, tiles, static layer).
    tiles : flat indices of the tiles to draw (the boxes' dirty tiles).
    quads : the static quads (prepared for the camera): what can hide a box.
    boxes : the moving boxes with their tiles.
    rad, depth : (h, w) radiance and camera depth (m), holding the static layer in ``tiles``;
        modified in place.
    near : ``(tiles_mask, pad)``: only the pixels within ``pad`` px of those tiles (as the
        full render's ROI mode).
    chunk : most sample rays cast at once.

    Returns
    -------
    The number of pixels drawn and of those supersampled.
    """
    T = r.tile
    ss = r.sensor.supersample
    if len(tiles) == 0:
        return 0, 0
    ty, tx = tiles // r.ntx, tiles % r.ntx
    x0, x1 = int(tx.min()) * T, min((int(tx.max()) + 1) * T, r.w)
    y0, y1 = int(ty.min()) * T, min((int(ty.max()) + 1) * T, r.h)
    tmask = np.zeros(r.nty * r.ntx, dtype=bool)
    tmask[tiles] = True
    tmask2 = tmask.reshape(r.nty, r.ntx)
    quads = [q for q in quads if q.tiles.ravel()[tiles].any()]  # the others are not cast here
    us, vs = np.arange(x0, x1), np.arange(y0, y1)
    draw = tmask2[np.ix_(vs // T, us // T)]
    if near is not None:  # pixels within pad of the tiles (the pad < a tile)
        m, pad = near
        hit_near = np.zeros_like(draw)
        for dv in (-pad, 0, pad):
            tv = np.clip((vs + dv) // T, 0, r.nty - 1)
            for du in (-pad, 0, pad):
                hit_near |= m[np.ix_(tv, np.clip((us + du) // T, 0, r.ntx - 1))]
        draw &= hit_near
    # centre rays over the drawn rectangle and a 1-px ring (the neighbourhoods)
    ex0, ey0, ex1, ey1 = max(0, x0 - 1), max(0, y0 - 1), min(r.w, x1 + 1), min(r.h, y1 + 1)
    ew, eh = ex1 - ex0, ey1 - ey0
    xy = np.ascontiguousarray(r.rays[ey0 + 1 : ey1 + 1, ex0 + 1 : ex1 + 1].reshape(-1, 2))
    eu = np.tile(np.arange(ex0, ex1), eh)
    ev = np.repeat(np.arange(ey0, ey1), ew)
    tid = (ev // T) * r.ntx + eu // T
    all_tiles = np.arange(r.nty * r.ntx)
    D, s, _, hit, box_face = r._intersect(xy, tid, all_tiles, quads, boxes)
    cls = np.full(len(s), _STATIC_CLASS, dtype=np.float32)
    val = np.zeros(len(s), dtype=np.float32)
    fine = np.zeros(len(s), dtype=bool)  # texture finer than FEATURE_MIN_PX
    tables = [box_tables(box, r.C) for box, _ in boxes]
    for bi, (box, _) in enumerate(boxes):
        sel = np.flatnonzero(hit == -2 - bi)
        if len(sel):
            cls[sel] = np.float32(8 * bi) + box_face[sel].astype(np.float32)
            val[sel] = _box_rad(r, box, tables[bi], D, s, box_face, sel)
            fine[sel] = _fine_faces(r, box, D, s, box_face, sel, tid)
    cls2, val2 = cls.reshape(eh, ew), val.reshape(eh, ew)
    k3 = np.ones((3, 3), np.uint8)
    edge = (cv2.dilate(cls2, k3) != cv2.erode(cls2, k3)) | (cv2.dilate(val2, k3)
                                                             != cv2.erode(val2, k3))
    edge |= fine.reshape(eh, ew)
    inner = (slice(y0 - ey0, y1 - ey0), slice(x0 - ex0, x1 - ex0))
    edge_in = edge[inner] & draw
    rad_v, depth_v = rad[y0:y1, x0:x1], depth[y0:y1, x0:x1]
    flat = draw & ~edge[inner]
    is_static = cls2[inner] == _STATIC_CLASS
    flat_static = flat & is_static
    if np.any(flat_static):
        st_rad, st_depth = _static_supersampled(r, tiles, x0, y0, x1, y1)
        np.copyto(rad_v, st_rad, where=flat_static)
        np.copyto(depth_v, st_depth, where=flat_static)
    flat_box = flat & ~is_static
    np.copyto(rad_v, val2[inner], where=flat_box)
    np.copyto(depth_v, s.reshape(eh, ew)[inner], where=flat_box)
    # edge pixels whose neighbours all see the box: their samples against the box alone
    all_box = cv2.erode((cls2 != _STATIC_CLASS).astype(np.uint8), k3,
                        borderType=cv2.BORDER_CONSTANT, borderValue=0)[inner] > 0
    bv, bu = np.nonzero(edge_in & all_box)
    if len(boxes) == 1 and tables[0] is not None and len(bu):
        ub, vb = (bu + x0).astype(np.intp), (bv + y0).astype(np.intp)
        rb, db, ok = box_pixels(tables[0], r.rays, r.R, ub, vb, *_offsets(ss), NEAR_M)
        rad[vb[ok], ub[ok]] = rb[ok]
        depth[vb[ok], ub[ok]] = db[ok]
        done = np.zeros_like(edge_in)
        done[bv[ok], bu[ok]] = True
        edge_in &= ~done
    ev_, eu_ = np.nonzero(edge_in)
    u = (eu_ + x0).astype(np.intp)
    v = (ev_ + y0).astype(np.intp)
    k = ss * ss
    step = max(1, chunk // k)
    for i in range(0, len(u), step):
        uc, vc = u[i : i + step], v[i : i + step]
        xy9 = r.pixel_samples(uc, vc, ss)
        tid9 = np.repeat((vc // T) * r.ntx + uc // T, k)
        r9, d9 = _trace(r, xy9, tid9, all_tiles, quads, boxes, tables)
        rad[vc, uc] = r9.reshape(-1, k).mean(axis=1, dtype=np.float32)
        depth[vc, uc] = d9.reshape(-1, k).min(axis=1)
    return int(draw.sum()), len(u) + len(bu)


def _offsets(ss: int) -> tuple[NDArray[np.int64], NDArray[np.int64], F32, F32]:
    """The sample offsets of :meth:`CameraRenderer.pixel_samples` as integer and fractional
    parts."""
    oa, ob = sample_offsets(ss)
    ia, ib = np.floor(oa).astype(np.int64), np.floor(ob).astype(np.int64)
    fa = np.array([np.float32(a - i) for a, i in zip(oa, ia, strict=True)], np.float32)
    fb = np.array([np.float32(b - i) for b, i in zip(ob, ib, strict=True)], np.float32)
    return ia, ib, fa, fb


STATIC_TILES_KEPT = 4096
"""Supersampled static tiles kept per camera (:func:`_static_supersampled`; 8 KB each)."""


def _static_supersampled(r: CameraRenderer, tiles: NDArray[np.intp], x0: int, y0: int,
                         x1: int, y1: int) -> tuple[F32, F32]:  # fmt: skip
    """The static scene supersampled as the full render does in a moving part's tiles (the
    static layer keeps one ray per pixel where no static quad is), over the rectangle
    ``[x0, x1) x [y0, y1)`` in the listed tiles: each tile is rendered once and kept (the
    platform moves by a few pixels per period)."""
    T = r.tile
    cache = r.static_ss
    need = np.array([t for t in tiles.tolist() if t not in cache], dtype=np.intp)
    if len(need):
        ss = r.sensor.supersample
        xy, tid, uu, vv = r._samples(need, ss)
        r9, d9 = _trace(r, xy, tid, need, r._static_quads, [], [])
        rr = r9.reshape(-1, ss * ss).mean(axis=1, dtype=np.float32)
        dd = d9.reshape(-1, ss * ss).min(axis=1)
        tl_of = (vv // T) * r.ntx + uu // T
        order = np.argsort(tl_of, kind="stable")
        starts = np.searchsorted(tl_of[order], need)
        ends = np.searchsorted(tl_of[order], need, side="right")
        for t, a, b in zip(need.tolist(), starts.tolist(), ends.tolist(), strict=True):
            idx = order[a:b]
            tr = np.zeros((T, T), np.float32)
            td = np.zeros((T, T), np.float32)
            tr[vv[idx] % T, uu[idx] % T] = rr[idx]
            td[vv[idx] % T, uu[idx] % T] = dd[idx]
            if len(cache) >= STATIC_TILES_KEPT:
                cache.pop(next(iter(cache)))
            cache[t] = (tr, td)
    out_r = np.zeros((y1 - y0, x1 - x0), np.float32)
    out_d = np.zeros_like(out_r)
    for t in tiles.tolist():
        ty, tx = divmod(t, r.ntx)
        u0, v0 = tx * T, ty * T
        w, h = min(T, r.w - u0), min(T, r.h - v0)
        tr, td = cache[t]
        out_r[v0 - y0 : v0 - y0 + h, u0 - x0 : u0 - x0 + w] = tr[:h, :w]
        out_d[v0 - y0 : v0 - y0 + h, u0 - x0 : u0 - x0 + w] = td[:h, :w]
    return out_r, out_d


def _fine_faces(r: CameraRenderer, box: BoxPrim, D: list[F32], s: F32,
                box_face: NDArray[np.int8], sel: NDArray[np.intp], tid: NDArray[np.intp],
                every: int = 7) -> NDArray[np.bool_]:  # fmt: skip
    """Which of the centre rays ``sel`` (on the faces of ``box``) fall on a face whose printed
    features (marker bits) are smaller than :data:`FEATURE_MIN_PX` anywhere, in pixels along
    its most foreshortened direction (the smallest over every ``every``-th ray of the face)."""
    out = np.zeros(len(sel), dtype=bool)
    f_sel = box_face[sel]
    for f, (tex, _) in box.face_boards.items():
        on = np.flatnonzero(f_sel == f)
        if len(on) == 0:
            continue
        i = sel[on[::every]]
        d = np.stack([D[0][i], D[1][i], D[2][i]], axis=1).astype(np.float64)
        dnorm = np.linalg.norm(d, axis=1)
        n = box.T_base_box[:3, f // 2] * (1.0 if f % 2 else -1.0)
        cos = np.abs(d @ n) / dnorm
        px = float(getattr(tex, "bit", 0.0)) * cos / (
            s[i].astype(np.float64) * dnorm * r.tile_pitch.ravel()[tid[i]])
        if float(px.min()) < FEATURE_MIN_PX:
            out[on] = True
    return out


def _box_rad(r: CameraRenderer, box: BoxPrim, tables: BoxTables | None, D: list[F32], s: F32,
             box_face: NDArray[np.int8], sel: NDArray[np.intp]) -> F32:
    """Radiance of the rays ``sel`` that hit ``box`` (compiled when its tables exist)."""
    if tables is not None:
        return shade_box_rays(tables, D[0][sel], D[1][sel], D[2][sel], s[sel], box_face[sel])
    return r._box_radiance(box, [D[0][sel], D[1][sel], D[2][sel]], s[sel], box_face[sel])


def _trace(r: CameraRenderer, xy: F32, tid: NDArray[np.intp], tiles: NDArray[np.intp],
           quads: Sequence[_Prepared], boxes: Sequence[tuple[BoxPrim, NDArray[np.bool_]]],
           tables: list[BoxTables | None]) -> tuple[F32, F32]:  # fmt: skip
    """:meth:`CameraRenderer._trace` with the hall and the boxes shaded by the compiled
    kernels (the quads by the numpy form)."""
    D, s, face, hit, box_face = r._intersect(xy, tid, tiles, quads, boxes)
    rad = np.empty(len(s), dtype=np.float32)
    ht = hall_tables(r.scene.hall, AMBIENT)
    env = np.flatnonzero(hit == -1)
    if ht is not None and len(env):
        rad[env] = shade_hall_rays(ht, r.C, D[0][env], D[1][env], D[2][env], s[env], face[env])
    for bi, (box, _) in enumerate(boxes):
        sel = np.flatnonzero(hit == -2 - bi)
        if len(sel):
            rad[sel] = _box_rad(r, box, tables[bi], D, s, box_face, sel)
    rest = np.flatnonzero((hit >= 0) | ((hit == -1) & (ht is None)))
    if len(rest):
        rad[rest] = r._shade([d[rest] for d in D], s[rest], face[rest], hit[rest],
                             box_face[rest], quads, boxes)
    return rad, s
