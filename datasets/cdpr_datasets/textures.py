"""Surface textures of the synthetic site: exact ChArUco boards and AprilGrids, smooth noise.

A texture maps local surface coordinates (m) to an albedo in [0, 1]. The ChArUco texture is
evaluated analytically from OpenCV's own board description (square colours from the marker
layout of ``CharucoBoard.getObjPoints()``, marker bits from ``generateImageMarker``), so it is
exact at any magnification: a board seen from 1 m or from 15 m has its edges where OpenCV puts
them, and anti-aliasing comes from supersampling the pixel. The AprilGrid texture is Kalibr's
printed target (createTargetPDF.py): tags of 2-bit border turned by 180 deg, a black square of
side ``tagSpacing * tagSize`` at every tag corner.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from cdpr_calib.targets import BoardSpec, cv_board

F32 = NDArray[np.float32]
BLACK_ALBEDO = 0.04
WHITE_ALBEDO = 0.85


class Texture:
    """Base class: ``albedo(lx, ly)`` for local coordinates (n,) in metres."""

    def albedo(self, lx: F32, ly: F32) -> F32:  # pragma: no cover - interface
        raise NotImplementedError


@dataclass
class ConstantTexture(Texture):
    """A uniform albedo."""

    value: float

    def albedo(self, lx: F32, ly: F32) -> F32:
        return np.full(lx.shape, self.value, dtype=np.float32)


class NoiseTexture(Texture):
    """Smooth random texture: a random grid of albedos with cell ``cell_m``, bilinear.

    ``mean`` and ``contrast`` set the albedo range; the grid repeats every ``n`` cells.
    Smooth at the scale of a pixel for every camera of the site, so it needs no filtering.
    """

    def __init__(self, seed: int, cell_m: float, mean: float, contrast: float, n: int = 256):
        rng = np.random.default_rng(seed)
        grid = rng.normal(size=(n, n)).astype(np.float32)
        big = np.tile(grid, (3, 3))
        grid = np.asarray(cv2.GaussianBlur(big, (0, 0), 1.5), dtype=np.float32)[
            n : 2 * n, n : 2 * n
        ]
        grid = grid.copy()
        grid /= float(np.std(grid)) + 1e-12
        self.grid = np.clip(mean + contrast * grid, 0.02, 0.98).astype(np.float32)
        self.cell = float(cell_m)
        self.n = n

    def albedo(self, lx: F32, ly: F32) -> F32:
        gx = lx / self.cell
        gy = ly / self.cell
        x0 = np.floor(gx)
        y0 = np.floor(gy)
        fx = (gx - x0).astype(np.float32)
        fy = (gy - y0).astype(np.float32)
        i0 = x0.astype(np.int64) % self.n
        j0 = y0.astype(np.int64) % self.n
        i1 = (i0 + 1) % self.n
        j1 = (j0 + 1) % self.n
        g = self.grid
        top = g[j0, i0] * (1 - fx) + g[j0, i1] * fx
        bot = g[j1, i0] * (1 - fx) + g[j1, i1] * fx
        return np.asarray(top * (1 - fy) + bot * fy, dtype=np.float32)


class CharucoTexture(Texture):
    """The printed side of a ChArUco board with a white margin of ``margin_m`` around it.

    Local coordinates are board-frame ``(X, Y)`` shifted by the margin: ``lx = X + margin``.
    """

    def __init__(self, spec: BoardSpec, margin_m: float):
        board = cv_board(spec)
        nx, ny = spec.squares
        sq = spec.square_m
        self.spec = spec
        self.margin = float(margin_m)
        self.size = (nx * sq, ny * sq)
        dic = board.getDictionary()
        nbits = int(dic.markerSize) + 2
        self.nbits = nbits
        self.bit = spec.marker_m / nbits
        obj = [np.asarray(p, dtype=float).reshape(4, 3) for p in board.getObjPoints()]
        ids = np.asarray(board.getIds()).ravel()
        self.marker_of = np.full((ny, nx), -1, dtype=np.int64)
        self.x0 = np.zeros((len(obj), 2))
        self.bits = np.zeros((len(obj), nbits, nbits), dtype=bool)
        for k, (pts, mid) in enumerate(zip(obj, ids, strict=True)):
            self.x0[k] = pts[0, :2]
            i = int(np.floor((pts[0, 0] + 0.5 * spec.marker_m) / sq))
            j = int(np.floor((pts[0, 1] + 0.5 * spec.marker_m) / sq))
            self.marker_of[j, i] = k
            img = cv2.aruco.generateImageMarker(dic, int(mid), nbits, borderBits=1)
            self.bits[k] = img > 127

    @property
    def plate_size(self) -> tuple[float, float]:
        """Plate extent including margins (m)."""
        return (self.size[0] + 2 * self.margin, self.size[1] + 2 * self.margin)

    def albedo(self, lx: F32, ly: F32) -> F32:
        X = lx.astype(np.float64) - self.margin
        Y = ly.astype(np.float64) - self.margin
        sq = self.spec.square_m
        nx, ny = self.spec.squares
        inside = (X >= 0) & (Y >= 0) & (X < self.size[0]) & (Y < self.size[1])
        i = np.clip(np.floor(X / sq).astype(np.int64), 0, nx - 1)
        j = np.clip(np.floor(Y / sq).astype(np.int64), 0, ny - 1)
        k = self.marker_of[j, i]
        white = ~inside | (k >= 0)
        m = inside & (k >= 0)
        if np.any(m):
            km = k[m]
            bx = np.floor((X[m] - self.x0[km, 0]) / self.bit).astype(np.int64)
            by = np.floor((Y[m] - self.x0[km, 1]) / self.bit).astype(np.int64)
            in_marker = (bx >= 0) & (by >= 0) & (bx < self.nbits) & (by < self.nbits)
            val = np.ones(len(km), dtype=bool)
            val[in_marker] = self.bits[km[in_marker], by[in_marker], bx[in_marker]]
            white[m] = val
        return np.where(white, np.float32(WHITE_ALBEDO), np.float32(BLACK_ALBEDO)).astype(
            np.float32
        )


class AprilGridTexture(Texture):
    """The printed side of a Kalibr AprilGrid with a white margin of ``margin_m`` around it.

    Local coordinates are board-frame ``(X, Y)`` (see ``aprilgrid_corner_points``)
    shifted to the plate's corner: ``lx = X - spec.origin_m[0] + margin``, same for ``ly``. The
    board is seen from its ``+z`` side. Tag ``i`` (column ``i % cols``, row ``i // cols``)
    shows OpenCV's marker image of id ``first_marker_id + i`` (border 2 bits) turned by 180 deg,
    its image row 0 toward ``-y``: at ``(u, v)`` from the tag's corner the bit is
    ``image[floor(v / bit), n - 1 - floor(u / bit)]`` (Kalibr's ``rotation=2``).
    """

    def __init__(self, spec: BoardSpec, margin_m: float):
        if spec.type != "aprilgrid":
            raise ValueError(f"board '{spec.name}' is not an aprilgrid")
        dic = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, spec.dictionary))
        self.spec = spec
        self.margin = float(margin_m)
        self.size = spec.size_m
        self.nbits = spec.marker_bits
        self.bit = spec.marker_m / self.nbits
        self.bits = np.stack([
            cv2.aruco.generateImageMarker(dic, int(mid), self.nbits, borderBits=spec.border_bits)
            > 127
            for mid in spec.marker_ids
        ])  # fmt: skip

    @property
    def plate_size(self) -> tuple[float, float]:
        """Plate extent including margins (m)."""
        return (self.size[0] + 2 * self.margin, self.size[1] + 2 * self.margin)

    def albedo(self, lx: F32, ly: F32) -> F32:
        spec = self.spec
        ox, oy = spec.origin_m
        X = lx.astype(np.float64) - self.margin + ox
        Y = ly.astype(np.float64) - self.margin + oy
        pitch = spec.square_m
        cols, rows = spec.squares
        # cell (c, r) spans [c pitch - gap, (c + 1) pitch - gap): corner square, then the tag
        c = np.floor((X - ox) / pitch).astype(np.int64)
        r = np.floor((Y - oy) / pitch).astype(np.int64)
        u = X - c * pitch  # in [-gap, tag)
        v = Y - r * pitch
        inside = (c >= 0) & (r >= 0) & (c <= cols) & (r <= rows)
        black = inside & (u < 0) & (v < 0)  # the corner square of intersection (c, r)
        in_tag = inside & (u >= 0) & (v >= 0) & (c < cols) & (r < rows)
        if np.any(in_tag):
            k = r[in_tag] * cols + c[in_tag]
            by = np.clip(np.floor(v[in_tag] / self.bit).astype(np.int64), 0, self.nbits - 1)
            bx = np.clip(np.floor(u[in_tag] / self.bit).astype(np.int64), 0, self.nbits - 1)
            black[in_tag] = ~self.bits[k, by, self.nbits - 1 - bx]
        return np.where(black, np.float32(BLACK_ALBEDO), np.float32(WHITE_ALBEDO)).astype(
            np.float32
        )
