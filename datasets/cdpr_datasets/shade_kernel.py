"""Compiled shading of the platform box and the hall (numba, ``nogil``, cached on disk).

The per-ray part of :meth:`cdpr_datasets.render.CameraRenderer._shade` for the two primitives
that cover most of a pose camera's ROI, as loops without the numpy form's temporaries:

- :func:`shade_box`: the box faces with their printed ChArUco boards
  (:class:`~cdpr_datasets.textures.CharucoTexture`: square colours from the marker layout,
  marker bits) or the bare box, shaded per face;
- :func:`shade_hall`: the hall's smooth noise textures
  (:class:`~cdpr_datasets.textures.NoiseTexture`, bilinear) on floor, walls and ceiling.

The arithmetic follows the numpy form's (float32 geometry, the texture coordinates in float64
where it uses float64); the board's local coordinates are summed in order where numpy uses a
matrix product, so a ray within rounding of a texture edge may take the other colour (the
tests bound how often). Used by the adaptive ROI render (:mod:`cdpr_datasets.adaptive_box`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import NDArray

from cdpr_datasets.scene import BoxPrim, Hall
from cdpr_datasets.textures import BLACK_ALBEDO, WHITE_ALBEDO, CharucoTexture, NoiseTexture

F32 = NDArray[np.float32]


@dataclass(frozen=True)
class BoxTables:
    """The constants of :func:`shade_box` for one box pose (arrays per face ``f``, 0..5)."""

    Rb: F32  # (3, 3) box orientation in the base frame
    Cb: F32  # (3,) camera centre in the box frame
    albedo: np.float32
    shade: F32  # (6,)
    board: NDArray[np.bool_]  # (6,) a board printed on the face
    org: F32  # (6, 3) board origin (box frame)
    ax: F32  # (6, 2, 3) board x and y axes (box frame)
    margin32: F32  # (6,)
    margin: NDArray[np.float64]  # (6,)
    plate: F32  # (6, 2) plate extent with margins
    size: NDArray[np.float64]  # (6, 2) printed area
    square: NDArray[np.float64]  # (6,)
    bit: NDArray[np.float64]  # (6,)
    nsq: NDArray[np.int64]  # (6, 2) squares nx, ny
    marker_of: NDArray[np.int64]  # (6, NY, NX)
    x0: NDArray[np.float64]  # (6, K, 2)
    bits: NDArray[np.bool_]  # (6, K, nb, nb)
    nbits: NDArray[np.int64]  # (6,)
    lo: F32  # (3,) box extent, box frame
    hi: F32
    lo64: NDArray[np.float64]
    hi64: NDArray[np.float64]


def box_tables(box: BoxPrim, C_base: NDArray[np.float64]) -> BoxTables | None:
    """The tables of ``box`` seen from the camera centre ``C_base``; None when a face's board
    is not a ChArUco texture (the numpy form then shades it)."""
    texs = {f: tb for f, tb in box.face_boards.items()}
    if any(not isinstance(t, CharucoTexture) for t, _ in texs.values()):
        return None
    NY = max([t.marker_of.shape[0] for t, _ in texs.values()] + [1])
    NX = max([t.marker_of.shape[1] for t, _ in texs.values()] + [1])
    K = max([len(t.x0) for t, _ in texs.values()] + [1])
    NB = max([t.nbits for t, _ in texs.values()] + [1])
    board = np.zeros(6, dtype=bool)
    org = np.zeros((6, 3), np.float32)
    ax = np.zeros((6, 2, 3), np.float32)
    margin32 = np.zeros(6, np.float32)
    margin = np.zeros(6)
    plate = np.zeros((6, 2), np.float32)
    size = np.ones((6, 2))
    square = np.ones(6)
    bit = np.ones(6)
    nsq = np.ones((6, 2), np.int64)
    marker_of = np.full((6, NY, NX), -1, np.int64)
    x0 = np.zeros((6, K, 2))
    bits = np.zeros((6, K, NB, NB), bool)
    nbits = np.ones(6, np.int64)
    for f, (t, T_bb) in texs.items():
        board[f] = True
        org[f] = T_bb[:3, 3].astype(np.float32)
        ax[f, 0] = T_bb[:3, 0].astype(np.float32)
        ax[f, 1] = T_bb[:3, 1].astype(np.float32)
        margin32[f] = np.float32(t.margin)
        margin[f] = t.margin
        plate[f] = t.plate_size
        size[f] = t.size
        square[f] = t.spec.square_m
        bit[f] = t.bit
        nsq[f] = t.spec.squares
        ny, nx = t.marker_of.shape
        marker_of[f, :ny, :nx] = t.marker_of
        x0[f, : len(t.x0)] = t.x0
        bits[f, : len(t.bits), : t.nbits, : t.nbits] = t.bits
        nbits[f] = t.nbits
    Tb = box.T_base_box
    return BoxTables(
        Tb[:3, :3].astype(np.float32),
        (Tb[:3, :3].T @ (C_base - Tb[:3, 3])).astype(np.float32),
        np.float32(box.albedo),
        np.array([box.face_shade(f) for f in range(6)], np.float32),
        board, org, ax, margin32, margin, plate, size, square, bit, nsq, marker_of, x0, bits,
        nbits, np.asarray(box.lo, np.float32), np.asarray(box.hi, np.float32),
        np.asarray(box.lo, np.float64), np.asarray(box.hi, np.float64))  # fmt: skip


def shade_box_rays(t: BoxTables, D0: F32, D1: F32, D2: F32, s: F32,
                   fsel: NDArray[np.int8]) -> F32:  # fmt: skip
    """Radiance (n,) of the rays ``C + s D`` that hit the faces ``fsel`` of the box."""
    out = np.empty(len(s), np.float32)
    _shade_box(D0, D1, D2, s, fsel, t.Rb, t.Cb, t.albedo, t.shade, t.board, t.org, t.ax,
               t.margin32, t.margin, t.plate, t.size, t.square, t.bit, t.nsq, t.marker_of,
               t.x0, t.bits, t.nbits, np.float32(WHITE_ALBEDO), np.float32(BLACK_ALBEDO), out)
    return out


@numba.njit(cache=True, nogil=True)
def _shade_box(D0: F32, D1: F32, D2: F32, s: F32, fsel: NDArray[np.int8], Rb: F32, Cb: F32,
               albedo: np.float32, shade: F32, board: NDArray[np.bool_], org: F32, ax: F32,
               margin32: F32, margin: NDArray[np.float64], plate: F32,
               size: NDArray[np.float64], square: NDArray[np.float64],
               bit: NDArray[np.float64], nsq: NDArray[np.int64],
               marker_of: NDArray[np.int64], x0: NDArray[np.float64],
               bits: NDArray[np.bool_], nbits: NDArray[np.int64], white: np.float32,
               black: np.float32, out: F32) -> None:  # pragma: no cover - compiled
    for i in range(s.shape[0]):
        f = fsel[i]
        si, d0, d1, d2 = s[i], D0[i], D1[i], D2[i]
        v = albedo
        if board[f]:
            zero = np.float32(0.0)
            p0 = Cb[0] + si * (d0 * Rb[0, 0] + d1 * Rb[1, 0] + d2 * Rb[2, 0])
            p1 = Cb[1] + si * (d0 * Rb[0, 1] + d1 * Rb[1, 1] + d2 * Rb[2, 1])
            p2 = Cb[2] + si * (d0 * Rb[0, 2] + d1 * Rb[1, 2] + d2 * Rb[2, 2])
            r0, r1, r2 = p0 - org[f, 0], p1 - org[f, 1], p2 - org[f, 2]
            lx = r0 * ax[f, 0, 0] + r1 * ax[f, 0, 1] + r2 * ax[f, 0, 2] + margin32[f]
            ly = r0 * ax[f, 1, 0] + r1 * ax[f, 1, 1] + r2 * ax[f, 1, 2] + margin32[f]
            if lx >= zero and ly >= zero and lx < plate[f, 0] and ly < plate[f, 1]:
                X = np.float64(lx) - margin[f]
                Y = np.float64(ly) - margin[f]
                wh = True
                if X >= 0 and Y >= 0 and X < size[f, 0] and Y < size[f, 1]:
                    nx, ny = nsq[f, 0], nsq[f, 1]
                    ii = min(max(int(math.floor(X / square[f])), 0), nx - 1)
                    jj = min(max(int(math.floor(Y / square[f])), 0), ny - 1)
                    k = marker_of[f, jj, ii]
                    if k < 0:
                        wh = False
                    else:
                        bx = int(math.floor((X - x0[f, k, 0]) / bit[f]))
                        by = int(math.floor((Y - x0[f, k, 1]) / bit[f]))
                        nb = nbits[f]
                        if bx >= 0 and by >= 0 and bx < nb and by < nb:
                            wh = bits[f, k, by, bx]
                v = white if wh else black
        out[i] = v * shade[f]


def box_pixels(t: BoxTables, rays: F32, R: NDArray[np.float64], u: NDArray[np.intp],
               v: NDArray[np.intp], ia: NDArray[np.int64], ib: NDArray[np.int64], fa: F32,
               fb: F32, near: float) -> tuple[F32, F32, NDArray[np.bool_]]:  # fmt: skip
    """Supersampled radiance and depth (nearest sample) of pixels that see only the box.

    The sample rays of each pixel ``(u, v)`` are the ray map interpolated at the sub-pixel
    offsets ``(ia + fa, ib + fb)`` (as :func:`cdpr_datasets.trace_kernel.sample_rays`), cast
    against the box alone (the slab test of :func:`~cdpr_datasets.trace_kernel.intersect`) and
    shaded as :func:`shade_box_rays`. Returns radiance (n,), depth (n,) and whether every
    sample hit the box (where not, the caller casts the pixel against the whole scene).
    """
    n = len(u)
    rad = np.empty(n, np.float32)
    depth = np.empty(n, np.float32)
    ok = np.empty(n, np.bool_)
    _box_pixels(rays, np.asarray(u, np.int64), np.asarray(v, np.int64), ia, ib, fa, fb,
                np.asarray(R, np.float32), np.float32(near), t.lo, t.hi, t.lo64, t.hi64,
                t.Rb, t.Cb, t.albedo, t.shade, t.board, t.org, t.ax, t.margin32, t.margin,
                t.plate, t.size, t.square, t.bit, t.nsq, t.marker_of, t.x0, t.bits, t.nbits,
                np.float32(WHITE_ALBEDO), np.float32(BLACK_ALBEDO), rad, depth, ok)
    return rad, depth, ok


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _box_pixels(rays: F32, pu: NDArray[np.int64], pv: NDArray[np.int64], ia: NDArray[np.int64],
                ib: NDArray[np.int64], fa: F32, fb: F32, R: F32, near: np.float32, lo: F32,
                hi: F32, lo64: NDArray[np.float64], hi64: NDArray[np.float64], Rb: F32,
                Cb: F32, albedo: np.float32, shade: F32, board: NDArray[np.bool_], org: F32,
                ax: F32, margin32: F32, margin: NDArray[np.float64], plate: F32,
                size: NDArray[np.float64], square: NDArray[np.float64],
                bit: NDArray[np.float64], nsq: NDArray[np.int64],
                marker_of: NDArray[np.int64], x0: NDArray[np.float64],
                bits: NDArray[np.bool_], nbits: NDArray[np.int64], white: np.float32,
                black: np.float32, rad: F32, depth: F32,
                ok: NDArray[np.bool_]) -> None:  # pragma: no cover - compiled
    one = np.float32(1.0)
    inf = np.float32(np.inf)
    m = ia.shape[0]
    for i in range(pu.shape[0]):
        acc = np.float32(0.0)
        dmin = inf
        good = True
        for q in range(m):
            cu = pu[i] + 1 + ia[q]
            cv = pv[i] + 1 + ib[q]
            a, b = fa[q], fb[q]
            if a == 0 and b == 0:
                x = rays[cv, cu, 0]
                y = rays[cv, cu, 1]
            else:
                top = rays[cv, cu, 0] * (one - a) + rays[cv, cu + 1, 0] * a
                bot = rays[cv + 1, cu, 0] * (one - a) + rays[cv + 1, cu + 1, 0] * a
                x = top * (one - b) + bot * b
                top = rays[cv, cu, 1] * (one - a) + rays[cv, cu + 1, 1] * a
                bot = rays[cv + 1, cu, 1] * (one - a) + rays[cv + 1, cu + 1, 1] * a
                y = top * (one - b) + bot * b
            d0 = x * R[0, 0] + y * R[0, 1] + R[0, 2]
            d1 = x * R[1, 0] + y * R[1, 1] + R[1, 2]
            d2 = x * R[2, 0] + y * R[2, 1] + R[2, 2]
            t_in = -inf
            t_out = inf
            axis = 0
            neg = 0
            for kk in range(3):
                db = d0 * Rb[0, kk] + d1 * Rb[1, kk] + d2 * Rb[2, kk]
                t1 = (lo[kk] - Cb[kk]) / db
                t2 = (hi[kk] - Cb[kk]) / db
                lo_t = min(t1, t2)
                hi_t = max(t1, t2)
                if not (abs(db) > 0):
                    c64 = np.float64(Cb[kk])
                    inside_k = (c64 >= lo64[kk]) and (c64 <= hi64[kk])
                    lo_t = -inf if inside_k else inf
                    hi_t = inf if inside_k else -inf
                if lo_t > t_in:
                    t_in = lo_t
                    axis = kk
                    neg = 1 if db < 0 else 0
                t_out = min(t_out, hi_t)
            if not (t_in <= t_out and t_in > near):
                good = False
                break
            f = 2 * axis + neg
            si = t_in
            # the body of _shade_box (a numba function call per ray costs the array arguments'
            # reference counting: ~10x the shading itself)
            v = albedo
            if board[f]:
                zero = np.float32(0.0)
                p0 = Cb[0] + si * (d0 * Rb[0, 0] + d1 * Rb[1, 0] + d2 * Rb[2, 0])
                p1 = Cb[1] + si * (d0 * Rb[0, 1] + d1 * Rb[1, 1] + d2 * Rb[2, 1])
                p2 = Cb[2] + si * (d0 * Rb[0, 2] + d1 * Rb[1, 2] + d2 * Rb[2, 2])
                r0, r1, r2 = p0 - org[f, 0], p1 - org[f, 1], p2 - org[f, 2]
                lx = r0 * ax[f, 0, 0] + r1 * ax[f, 0, 1] + r2 * ax[f, 0, 2] + margin32[f]
                ly = r0 * ax[f, 1, 0] + r1 * ax[f, 1, 1] + r2 * ax[f, 1, 2] + margin32[f]
                if lx >= zero and ly >= zero and lx < plate[f, 0] and ly < plate[f, 1]:
                    X = np.float64(lx) - margin[f]
                    Y = np.float64(ly) - margin[f]
                    wh = True
                    if X >= 0 and Y >= 0 and X < size[f, 0] and Y < size[f, 1]:
                        nx, ny = nsq[f, 0], nsq[f, 1]
                        ii = min(max(int(math.floor(X / square[f])), 0), nx - 1)
                        jj = min(max(int(math.floor(Y / square[f])), 0), ny - 1)
                        k = marker_of[f, jj, ii]
                        if k < 0:
                            wh = False
                        else:
                            bx = int(math.floor((X - x0[f, k, 0]) / bit[f]))
                            by = int(math.floor((Y - x0[f, k, 1]) / bit[f]))
                            nb = nbits[f]
                            if bx >= 0 and by >= 0 and bx < nb and by < nb:
                                wh = bits[f, k, by, bx]
                    v = white if wh else black
            acc += v * shade[f]
            dmin = min(dmin, t_in)
        ok[i] = good
        rad[i] = acc / np.float32(m)
        depth[i] = dmin


@dataclass(frozen=True)
class HallTables:
    """The constants of :func:`shade_hall`: the floor, wall and ceiling noise grids."""

    grids: F32  # (3, n, n) floor, wall, ceiling
    cell: F32  # (3,)
    n: NDArray[np.int64]  # (3,)
    shade: F32  # (6,) per hall face 2 axis + (D > 0)


def hall_tables(hall: Hall, ambient: float) -> HallTables | None:
    """The tables of the hall's textures; None when one is not a :class:`NoiseTexture` of the
    same grid size (the numpy form then shades it)."""
    texs = (hall.floor, hall.wall, hall.ceiling)
    if not all(isinstance(t, NoiseTexture) for t in texs):
        return None
    ns = {t.n for t in texs if isinstance(t, NoiseTexture)}
    if len(ns) != 1:
        return None
    grids = np.stack([t.grid for t in texs if isinstance(t, NoiseTexture)]).astype(np.float32)
    cell = np.array([t.cell for t in texs if isinstance(t, NoiseTexture)], np.float32)
    shade = np.zeros(6, np.float32)
    for fc in range(6):
        k, pos = fc // 2, bool(fc % 2)
        normal = np.zeros(3)
        normal[k] = -1.0 if pos else 1.0
        shade[fc] = np.float32(ambient + (1 - ambient)
                               * max(0.0, float(normal @ hall.light_dir)))  # fmt: skip
    return HallTables(grids, cell, np.full(3, ns.pop(), np.int64), shade)


def shade_hall_rays(t: HallTables, C: NDArray[np.float64], D0: F32, D1: F32, D2: F32, s: F32,
                    face: NDArray[np.int8]) -> F32:  # fmt: skip
    """Radiance (n,) of the rays ``C + s D`` that end on the hall faces ``face``."""
    out = np.empty(len(s), np.float32)
    _shade_hall(C.astype(np.float32), D0, D1, D2, s, face, t.grids, t.cell, t.n, t.shade, out)
    return out


@numba.njit(cache=True, nogil=True)
def _shade_hall(C: F32, D0: F32, D1: F32, D2: F32, s: F32, face: NDArray[np.int8], grids: F32,
                cell: F32, n: NDArray[np.int64], shade: F32,
                out: F32) -> None:  # pragma: no cover - compiled
    one = np.float32(1.0)
    for i in range(s.shape[0]):
        fc = face[i]
        k = fc // 2
        p0 = C[0] + s[i] * D0[i]
        p1 = C[1] + s[i] * D1[i]
        p2 = C[2] + s[i] * D2[i]
        if k == 2:
            g = 2 if fc % 2 else 0
            a, b = p0, p1
        else:
            g = 1
            a = p1 if k == 0 else p0
            b = p2
        gx = a / cell[g]
        gy = b / cell[g]
        fx0 = np.float32(math.floor(gx))
        fy0 = np.float32(math.floor(gy))
        fx = gx - fx0
        fy = gy - fy0
        m = n[g]
        i0 = int(fx0) % m
        j0 = int(fy0) % m
        i1 = (i0 + 1) % m
        j1 = (j0 + 1) % m
        top = grids[g, j0, i0] * (one - fx) + grids[g, j0, i1] * fx
        bot = grids[g, j1, i0] * (one - fx) + grids[g, j1, i1] * fx
        out[i] = (top * (one - fy) + bot * fy) * shade[fc]
