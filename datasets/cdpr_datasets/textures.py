"""Surface textures of the synthetic site: exact ChArUco boards and smooth procedural noise.

A texture maps local surface coordinates (m) to an albedo in [0, 1]. The ChArUco texture is
evaluated analytically from OpenCV's own board description (square colours from the marker
layout of ``CharucoBoard.getObjPoints()``, marker bits from ``generateImageMarker``), so it is
exact at any magnification: a board seen from 1 m or from 15 m has its edges where OpenCV puts
them, and anti-aliasing comes from supersampling the pixel.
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
