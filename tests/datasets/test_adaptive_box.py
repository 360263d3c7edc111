"""Adaptive supersampling of the platform box (ROI mode) against the full supersampled render.

A small camera 2.4-3 m from the cogiro-12 platform (its ChArUco faces' squares ~60-90 px)
renders the same state with both paths and the same noise draws: the images agree pixel by
pixel up to the rare misses the adaptive path allows, the corners OpenCV finds agree within
0.02 px RMS, and the compiled shading equals the numpy form's on the rays of a frame.
"""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_calib.camera_model import CameraModel
from cdpr_calib.targets import Targets
from cdpr_datasets.corner_check import detect_charuco
from cdpr_datasets.render import NOISE_PRESETS, CameraRenderer
from cdpr_datasets.rendered_sensor import rois_of_points
from cdpr_datasets.scene import (
    AMBIENT,
    FrameState,
    StaticScene,
    build_static_scene,
    platform_box,
)
from cdpr_datasets.shade_kernel import box_tables, hall_tables, shade_box_rays, shade_hall_rays
from cdpr_datasets.site_presets import SiteGeometry, load_site_preset, look_at

ROBOT_HOME = np.array([0.0, 0.0, 2.0])
Site = tuple[Targets, SiteGeometry, StaticScene]


def _state(dz: float = 0.0, yaw_deg: float = 17.0) -> FrameState:
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    T = np.eye(4)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = ROBOT_HOME + [0.05, -0.03, dz]
    return FrameState(T, [], 0.006)


def _camera(center: np.ndarray) -> CameraModel:
    w, h = 640, 480
    K = np.array([[520.0, 0, (w - 1) / 2 + 2.1], [0, 521.0, (h - 1) / 2 - 1.3], [0, 0, 1]])
    dist = np.array([-0.12, 0.04, 5e-4, -3e-4, 0.0])
    return CameraModel("cam00", "pose", None, "opencv", (w, h), K, dist,
                       look_at(center, ROBOT_HOME + [0, 0, 0.5], x_hint=np.array([1.0, 0.2, 0.0])))


@pytest.fixture(scope="module")
def site() -> Site:
    _, targets, geo = load_site_preset("cogiro-12")
    return targets, geo, build_static_scene(geo, targets)


def _rois(geo: SiteGeometry, cam: CameraModel, st: FrameState) -> list[tuple[int, int, int, int]]:
    lo, hi = np.asarray(geo.platform_box_min), np.asarray(geo.platform_box_max)
    box = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                    for z in (lo[2], hi[2])])
    T = np.asarray(st.T_base_platform)
    return rois_of_points(cam, box @ T[:3, :3].T + T[:3, 3], 24)


@pytest.mark.parametrize("view", ["oblique", "steep"])
def test_adaptive_box_matches_full_supersampling(site: Site, view: str) -> None:
    targets, geo, scene = site
    center = {"oblique": [2.1, -1.3, 3.4], "steep": [0.6, 0.9, 5.2]}[view]
    cam = _camera(np.array(center))
    r = CameraRenderer(cam, scene, NOISE_PRESETS["ideal"])  # sensor noise, no frame effects
    st = _state()
    rois = _rois(geo, cam, st)
    ref = np.zeros((480, 640), np.uint8)
    fast = np.zeros_like(ref)
    written = r.render_into(st, np.random.default_rng(4), rois, ref)
    assert "supersampled_pixels" not in r.stats.extra
    assert r.render_into(st, np.random.default_rng(4), rois, fast, adaptive=True) == written
    drawn, sup = r.stats.extra["box_pixels"], r.stats.extra["supersampled_pixels"]
    assert 0.05 * drawn < sup < 0.5 * drawn, (drawn, sup)  # it skips most pixels, not all
    mask = np.zeros(ref.shape, bool)
    for x0, y0, x1, y1 in written:
        mask[y0:y1, x0:x1] = True
    assert np.all(fast[~mask] == 0)
    d = fast[mask].astype(int) - ref[mask]
    # the same noise draws: only the adaptive path's misses differ
    assert np.mean(d != 0) < 1e-3, np.mean(d != 0)
    assert np.mean(np.abs(d) > 2) < 1e-4
    assert abs(float(np.mean(d))) < 1e-3
    n = 0
    for pb in targets.platform:
        spec = targets.board(pb.board)
        ia, ca = detect_charuco(fast, spec)
        ir, cr = detect_charuco(ref, spec)
        np.testing.assert_array_equal(ia, ir)
        if len(ia):
            n += len(ia)
            assert float(np.sqrt(np.mean(np.sum((ca - cr) ** 2, axis=1)))) <= 0.02
    assert n >= 4  # the inner corners of a 3 x 3 board at least


def test_adaptive_falls_back_with_other_moving_quads(site: Site) -> None:
    """A carried board moves too: the adaptive request renders exactly the full path."""
    targets, geo, scene = site
    cam = _camera(np.array([2.1, -1.3, 3.4]))
    r = CameraRenderer(cam, scene, NOISE_PRESETS["clean"])
    st = _state()
    T_b = np.array(st.T_base_platform)
    T_b[:3, 3] += [0.0, 0.0, 1.3]
    st = FrameState(st.T_base_platform, [], 0.006, boards=[(targets.platform[0].board, T_b)])
    rois = _rois(geo, cam, st)
    a, b = np.zeros((480, 640), np.uint8), np.zeros((480, 640), np.uint8)
    r.render_into(st, np.random.default_rng(1), rois, a)
    r.render_into(st, np.random.default_rng(1), rois, b, adaptive=True)
    np.testing.assert_array_equal(a, b)


def test_compiled_shading_equals_numpy(site: Site) -> None:
    """The box and hall kernels against the numpy shading on every supersampled ray of the
    box's tiles (a ray within rounding of a texture edge may differ: at most 1e-4)."""
    _, _, scene = site
    cam = _camera(np.array([2.1, -1.3, 3.4]))
    r = CameraRenderer(cam, scene, NOISE_PRESETS["clean"])
    st = _state(yaw_deg=-8.0)
    _, boxes, dirty = r._dynamic(st)
    tl = np.flatnonzero(dirty.ravel())
    xy, tid, _, _ = r._samples(tl, 3)
    D, s, face, hit, bface = r._intersect(xy, tid, tl, r._static_quads, boxes)
    box = platform_box(scene, st)
    assert box is not None
    tables = box_tables(box, r.C)
    assert tables is not None
    sel = np.flatnonzero(hit == -2)
    env = np.flatnonzero(hit == -1)
    assert len(sel) > 50_000 and len(env) > 10_000
    Ds = [d[sel] for d in D]
    ours = shade_box_rays(tables, Ds[0], Ds[1], Ds[2], s[sel], bface[sel])
    theirs = r._box_radiance(box, Ds, s[sel], bface[sel])
    assert len(np.unique(theirs)) >= 4  # black, white, on several faces
    assert np.mean(ours != theirs) <= 1e-4
    ht = hall_tables(scene.hall, AMBIENT)
    assert ht is not None
    De = [d[env] for d in D]
    ours = shade_hall_rays(ht, r.C, De[0], De[1], De[2], s[env], face[env])
    theirs = r._shade(De, s[env], face[env], hit[env], bface[env], r._static_quads, boxes)
    np.testing.assert_allclose(ours, theirs, rtol=1e-6, atol=0)
