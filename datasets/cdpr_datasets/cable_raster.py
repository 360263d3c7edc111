"""Cable drawing: tubes of the real diameter along the centreline polylines.

Each segment's pixels get an analytic coverage from the exact ray-to-axis distance (the ray of
the pixel from the ray map, the segment's closest point, the angular radius of the tube seen
from there); the nearest-axis segment wins per pixel, and a pixel is drawn where the tube is
in front of the depth already there.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cdpr_calib.camera_model import CameraModel
from cdpr_core.types import FloatArray
from cdpr_datasets.cable_kernel import draw_segments
from cdpr_datasets.ray_map import NEAR_M
from cdpr_datasets.scene import AMBIENT, CABLE_ALBEDO

F32 = NDArray[np.float32]


@dataclass(frozen=True)
class CableView:
    """What the cable drawing needs of one camera.

    Attributes
    ----------
    cam : the camera (projection through its lens model).
    rays : (h + 2, w + 2, 2) ray map (:func:`cdpr_datasets.ray_map.ray_map`).
    R, C : camera orientation (3, 3) and centre (3,), base frame.
    r_valid : largest normalised radius of the image (with a margin): points beyond it are
        not projected (the lens model folds back there).
    tile_pitch : (nty, ntx) angular size of a pixel per tile, rad.
    tile : tile size, px.
    tile_xy : (nty, ntx, 4) normalised bounds ``(x_min, x_max, y_min, y_max)`` of each tile's
        rays, or None; with ``norm_step`` (the largest normalised size of a pixel) they let a
        tile-masked drawing drop the segments far from the masked tiles before projecting.
    """

    cam: CameraModel
    rays: F32
    R: FloatArray
    C: FloatArray
    r_valid: float
    tile_pitch: FloatArray
    tile: int
    tile_xy: FloatArray | None = None
    norm_step: float = 0.0

    @property
    def w(self) -> int:
        """Image width, px."""
        return int(self.cam.resolution[0])

    @property
    def h(self) -> int:
        """Image height, px."""
        return int(self.cam.resolution[1])


def draw_cable(view: CableView, rad: F32, depth: F32, poly_base: FloatArray, radius: float,
               touched: NDArray[np.bool_], tile_mask: NDArray[np.bool_] | None = None
               ) -> int:  # fmt: skip
    """Composite one cable tube over ``rad`` where it is in front of ``depth``.

    Parameters
    ----------
    view : the camera's geometry.
    rad, depth : (h, w) radiance and camera depth (m), modified in place.
    poly_base : (n, 3) centreline polyline, base frame, m.
    radius : tube radius, m.
    touched : (nty, ntx) tiles, set where a pixel changed.
    tile_mask : (nty, ntx) tiles to draw (``None``: all): the segments whose pixel box
        touches none of them are dropped before any pixel is visited, so the cost follows
        the drawn area, not the cable's length in the image.

    Returns
    -------
    The number of pixels changed.
    """
    return draw_cables(view, rad, depth, [poly_base], radius, touched, tile_mask)


def draw_cables(view: CableView, rad: F32, depth: F32, polys_base: Sequence[FloatArray],
                radius: float, touched: NDArray[np.bool_],
                tile_mask: NDArray[np.bool_] | None = None) -> int:  # fmt: skip
    """:func:`draw_cable` of each polyline in turn (the same pixels), with the segments of
    all of them projected and clipped at once."""
    K = view.cam.K
    f = 0.5 * (K[0, 0] + K[1, 1])
    seg_a, seg_b, seg_id = [], [], []
    for i, poly in enumerate(polys_base):
        p = (np.asarray(poly, float) - view.C) @ view.R  # camera frame
        a, b = p[:-1], p[1:]
        za, zb = a[:, 2], b[:, 2]
        keep = (za > NEAR_M) & (zb > NEAR_M)
        with np.errstate(divide="ignore", invalid="ignore"):
            ra = np.linalg.norm(a[:, :2] / za[:, None], axis=1)
            rb = np.linalg.norm(b[:, :2] / zb[:, None], axis=1)
        keep &= (ra < view.r_valid) & (rb < view.r_valid)
        if tile_mask is not None and view.tile_xy is not None and np.any(keep):
            keep &= _near_masked_tiles(view, tile_mask, a, b, radius * f)
        if np.any(keep):
            seg_a.append(a[keep])
            seg_b.append(b[keep])
            seg_id.append(np.full(int(keep.sum()), i))
    if not seg_a:
        return 0
    a, b, ids = np.concatenate(seg_a), np.concatenate(seg_b), np.concatenate(seg_id)
    pa, pb = view.cam.project_cam(a), view.cam.project_cam(b)  # through the lens model
    zmin = np.minimum(a[:, 2], b[:, 2])
    half_px = radius * f / zmin
    m = half_px + 2.5
    x0 = np.floor(np.minimum(pa[:, 0], pb[:, 0]) - m).astype(np.int64)
    x1 = np.ceil(np.maximum(pa[:, 0], pb[:, 0]) + m).astype(np.int64)
    y0 = np.floor(np.minimum(pa[:, 1], pb[:, 1]) - m).astype(np.int64)
    y1 = np.ceil(np.maximum(pa[:, 1], pb[:, 1]) + m).astype(np.int64)
    x0 = np.clip(x0, 0, view.w)
    x1 = np.clip(x1, 0, view.w)
    y0 = np.clip(y0, 0, view.h)
    y1 = np.clip(y1, 0, view.h)
    live = (x1 > x0) & (y1 > y0)
    if tile_mask is None:
        tile_mask = np.ones(touched.shape, dtype=bool)
    elif np.any(live):
        live &= _boxes_touch_tiles(tile_mask, view.tile, x0, x1, y0, y1)
    val = np.float32(CABLE_ALBEDO * (AMBIENT + 0.5 * (1 - AMBIENT)))
    pitch = np.ascontiguousarray(view.tile_pitch, dtype=np.float64)
    n = 0
    for i in np.unique(ids[live]).tolist():  # in the polylines' order
        sel = live & (ids == i)
        n += int(draw_segments(
            np.ascontiguousarray(a[sel]), np.ascontiguousarray(b[sel]), x0[sel], x1[sel],
            y0[sel], y1[sel], view.rays, tile_mask, view.tile, pitch, float(radius), val, rad,
            depth, touched))
    return n


def _near_masked_tiles(view: CableView, tile_mask: NDArray[np.bool_], a: FloatArray,
                       b: FloatArray, radius_f: float) -> NDArray[np.bool_]:
    """Whether each camera-frame segment ``a -> b`` can reach the bounding box of the masked
    tiles in normalised coordinates, with a margin of its tube's half width plus 6.5 px
    (more than the 2.5 px of its pixel box): a cheap, conservative cut before projecting."""
    assert view.tile_xy is not None
    tb = view.tile_xy[tile_mask]
    if len(tb) == 0:
        return np.zeros(len(a), dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        na = a[:, :2] / a[:, 2:3]
        nb = b[:, :2] / b[:, 2:3]
        m = (radius_f / np.minimum(a[:, 2], b[:, 2]) + 6.5) * view.norm_step
    lo = np.minimum(na, nb) - m[:, None]
    hi = np.maximum(na, nb) + m[:, None]
    return np.asarray((hi[:, 0] >= tb[:, 0].min()) & (lo[:, 0] <= tb[:, 1].max())
                      & (hi[:, 1] >= tb[:, 2].min()) & (lo[:, 1] <= tb[:, 3].max()))


def _boxes_touch_tiles(tile_mask: NDArray[np.bool_], tile: int, x0: NDArray[np.int64],
                       x1: NDArray[np.int64], y0: NDArray[np.int64], y1: NDArray[np.int64]
                       ) -> NDArray[np.bool_]:  # fmt: skip
    """Whether each pixel box ``[x0, x1) x [y0, y1)`` (non-empty, inside the image) overlaps a
    tile of ``tile_mask`` (a summed-area table of the mask: O(1) per box)."""
    sat = np.zeros((tile_mask.shape[0] + 1, tile_mask.shape[1] + 1), dtype=np.int32)
    sat[1:, 1:] = np.cumsum(np.cumsum(tile_mask, axis=0, dtype=np.int32), axis=1)
    tx0, ty0 = x0 // tile, y0 // tile
    tx1, ty1 = (x1 - 1) // tile + 1, (y1 - 1) // tile + 1
    n = sat[ty1, tx1] - sat[ty0, tx1] - sat[ty1, tx0] + sat[ty0, tx0]
    return np.asarray(n > 0)
