"""Renderer: pixel convention and exactness against projected truth, ROI mode, sensor noise."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np

from cdpr_calib.camera_model import CameraModel
from cdpr_calib.targets import BoardSpec, FixedBoard, Targets, cv_board
from cdpr_datasets.corner_check import corner_errors, detect_charuco, true_corners_px
from cdpr_datasets.render import NOISE_PRESETS, CameraRenderer
from cdpr_datasets.scene import FrameState, build_static_scene
from cdpr_datasets.site_presets import SiteGeometry, _board_pose_facing, look_at
from cdpr_datasets.textures import CharucoTexture

BOARD = BoardSpec("b", "charuco", (7, 5), 0.06, 0.04, "DICT_5X5_1000", False, 0)


def _camera(center: np.ndarray, target: np.ndarray, res: tuple[int, int] = (800, 600)
            ) -> CameraModel:  # fmt: skip
    w, h = res
    K = np.array([[700.0, 0, (w - 1) / 2 + 3.3], [0, 702.0, (h - 1) / 2 - 2.1], [0, 0, 1]])
    dist = np.array([-0.15, 0.05, 1e-3, -5e-4, 0.0])
    return CameraModel("cam00", "pose", None, "opencv", res, K, dist,
                       look_at(center, target, x_hint=np.array([1.0, 0.2, 0.0])))  # fmt: skip


def _site() -> SiteGeometry:
    return SiteGeometry(hall_min=np.array([-6.0, -6, 0]), hall_max=np.array([6.0, 6, 6]))


def _board_pose() -> np.ndarray:
    """A board at the origin of the test, tilted ~31 deg."""
    return _board_pose_facing(
        np.array([0.0, 0.0, 1.1]),
        np.array([0.6, -0.1, 1.0]),
        np.array([1.0, 0.3, 0.0]),
        BOARD.size_m,
    )


def _board_camera(direction: np.ndarray, distance: float) -> CameraModel:
    """A camera ``distance`` from the board centre along ``direction`` (squares ~30-50 px)."""
    c = np.array([0.0, 0.0, 1.1])
    return _camera(c + distance * direction / np.linalg.norm(direction), c)


def test_charuco_corners_match_projected_truth() -> None:
    """Noise-free views: OpenCV's corners vs the projected truth pin the pixel convention.

    What remains is OpenCV's own ``cornerSubPix`` error (~0.03-0.06 px even on an exactly
    shifted, area-averaged ``generateImage`` board), so the views are pooled.
    """
    T_bb = _board_pose()
    targets = Targets([BOARD], [], [FixedBoard("b", T_bb)])
    scene = build_static_scene(_site(), targets)
    sensor = replace(NOISE_PRESETS["clean"], supersample=4)
    d_all = []
    for direction, distance in (([0.6, -0.55, 1.0], 0.7), ([0.6, -0.55, 1.0], 0.85),
                                ([0.6, -0.3, 1.0], 0.85), ([0.3, -0.5, 1.0], 0.7)):  # fmt: skip
        cam = _board_camera(np.array(direction), distance)
        r = CameraRenderer(cam, scene, sensor)
        img = r.render(FrameState(), np.random.default_rng(0))
        ids, uv = detect_charuco(img, BOARD)
        assert len(ids) >= 20
        d_all.append(uv - true_corners_px(cam, BOARD, T_bb)[ids])
        np.testing.assert_allclose(
            corner_errors(img, cam, BOARD, T_bb), np.linalg.norm(d_all[-1], axis=1)
        )
    d = np.concatenate(d_all)
    err = np.linalg.norm(d, axis=1)
    assert np.median(err) <= 0.05, np.median(err)
    assert np.percentile(err, 95) <= 0.12
    # no systematic offset: a half-pixel convention error would show here
    assert np.all(np.abs(d.mean(axis=0)) <= 0.01), d.mean(axis=0)


def test_cable_centreline_matches_projected_curve() -> None:
    scene = build_static_scene(_site(), Targets([BOARD]))
    # a sagging cable across the view, ~2 m away
    s = np.linspace(0, 1, 300)
    a, b = np.array([-1.5, 0.0, 3.0]), np.array([1.5, 0.4, 2.6])
    poly = a + s[:, None] * (b - a) + np.array([0, 0, -0.15])[None] * (4 * s * (1 - s))[:, None]
    cam = _camera(np.array([0.0, -2.0, 2.6]), np.array([0.0, 0.2, 2.75]), res=(640, 480))
    r = CameraRenderer(cam, scene, NOISE_PRESETS["clean"])
    rad_bg, _ = r.radiance(FrameState())
    rad, _ = r.radiance(FrameState(cables=[poly], cable_diameter_m=0.006))
    diff = cv2.GaussianBlur(rad_bg - rad, (0, 0), 0.8)
    # projected true centreline, densely
    dense = a + np.linspace(0, 1, 20000)[:, None] * (b - a)
    sd = np.linspace(0, 1, 20000)
    dense = dense + np.array([0, 0, -0.15])[None] * (4 * sd * (1 - sd))[:, None]
    uv = cam.project(dense)
    errs = []
    for u in range(60, 580, 7):
        v_true = np.interp(u, uv[:, 0], uv[:, 1])
        v0 = int(round(v_true))
        win = np.arange(v0 - 8, v0 + 9)
        prof = diff[win, u].astype(float)
        prof = np.clip(prof - 0.02 * prof.max(), 0, None)
        errs.append(float(np.sum(win * prof) / np.sum(prof)) - v_true)
    abs_err = np.abs(np.array(errs))
    assert np.median(abs_err) <= 0.05, np.median(abs_err)


def _cable_and_carried_board() -> tuple[CameraRenderer, FrameState]:
    """A noise-free renderer of a fixed board and a frame with a cable and a carried board."""
    T_bb = _board_pose()
    scene = build_static_scene(_site(), Targets([BOARD], [], [FixedBoard("b", T_bb)]))
    cam = _camera(np.array([0.1, -1.2, 2.2]), T_bb[:3, 3])
    r = CameraRenderer(cam, scene, NOISE_PRESETS["clean"])
    s = np.linspace(0, 1, 100)
    cable = np.array([-1.0, 0.2, 1.3]) + s[:, None] * np.array([2.0, 0.0, 0.2])
    carried = np.eye(4)
    carried[:3, 3] = [-0.3, -0.3, 1.3]
    state = FrameState(cables=[cable], boards=[("b", carried)])
    return r, state


def test_roi_mode_matches_full_render() -> None:
    r, state = _cable_and_carried_board()
    full = r.render(state, np.random.default_rng(0))
    rad, _ = r.radiance(state)
    np.testing.assert_array_equal(full, r.sensor_image(rad, np.random.default_rng(0)))
    rois = [(100, 80, 300, 260), (500, 300, 640, 420)]
    part = r.render(state, np.random.default_rng(0), rois=rois)
    for x0, y0, x1, y1 in rois:
        np.testing.assert_array_equal(part[y0:y1, x0:x1], full[y0:y1, x0:x1])
    mask = np.ones_like(part, dtype=bool)
    for x0, y0, x1, y1 in rois:
        mask[y0:y1, x0:x1] = False
    assert np.all(part[mask] == 0)
    assert np.any(full[mask] > 0)


def test_render_into_applies_the_nominal_frame_effects() -> None:
    """ROI mode with the ``nominal`` sensor (defocus, illumination, JPEG): the written tiles
    are the full render's pixels (same noise draws). Before, ROI mode left those effects out:
    its tiles were the ``ideal`` sensor's image."""
    r0, state = _cable_and_carried_board()
    r = CameraRenderer(r0.cam, r0.scene, NOISE_PRESETS["nominal"])
    full = r.render(state, np.random.default_rng(7))
    out = np.zeros_like(full)
    written = r.render_into(state, np.random.default_rng(7), [(100, 80, 300, 260)], out)
    assert written
    for x0, y0, x1, y1 in written:
        np.testing.assert_array_equal(out[y0:y1, x0:x1], full[y0:y1, x0:x1])
    plain = CameraRenderer(r0.cam, r0.scene, NOISE_PRESETS["ideal"])
    ideal = np.zeros_like(full)
    plain.render_into(state, np.random.default_rng(7), [(100, 80, 300, 260)], ideal)
    x0, y0, x1, y1 = written[0]
    assert np.mean(np.abs(ideal[y0:y1, x0:x1].astype(int) - out[y0:y1, x0:x1])) > 0.5


def test_sensor_noise_statistics() -> None:
    scene = build_static_scene(_site(), Targets([BOARD]))
    cam = _camera(np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 1.0]), res=(400, 300))
    sensor = replace(NOISE_PRESETS["ideal"], psf_sigma_px=0.0, vignetting=0.0)
    r = CameraRenderer(cam, scene, sensor)
    rad = np.full((300, 400), 0.5, dtype=np.float32)
    img = r.sensor_image(rad, np.random.default_rng(3)).astype(float)
    e = 0.5 * sensor.white_level * sensor.full_well_e
    scale = 255.0 / sensor.full_well_e
    assert abs(img.mean() - e * scale) < 0.05
    sigma_dn = np.sqrt((e + sensor.read_noise_e**2) * scale**2 + 1 / 12)
    assert abs(img.std() / sigma_dn - 1) < 0.03


def test_charuco_texture_is_opencv_board() -> None:
    spec = BoardSpec("a", "charuco", (6, 5), 0.2, 0.15, "DICT_5X5_1000", False, 40)
    ppsq = 280  # squares, markers and bits fall on whole texels
    img = cv_board(spec).generateImage((6 * ppsq, 5 * ppsq), marginSize=0, borderBits=1)
    tex = CharucoTexture(spec, 0.0)
    v, u = np.mgrid[0 : img.shape[0], 0 : img.shape[1]]
    X = ((u + 0.5) / ppsq * spec.square_m).astype(np.float32).ravel()
    Y = ((v + 0.5) / ppsq * spec.square_m).astype(np.float32).ravel()
    mine = tex.albedo(X, Y).reshape(img.shape) > 0.5
    np.testing.assert_array_equal(mine, img > 127)


def test_render_into_matches_full_render_in_its_tiles() -> None:
    """ROI mode draws only the tiles of the ROIs (the cable clipped to them, the moving
    board in its dirty tiles) and what it draws is the full frame's noise-free image."""
    r, state = _cable_and_carried_board()
    full = r.render(state, np.random.default_rng(0))
    out = np.full_like(full, 7)
    rois = [(100, 80, 300, 260), (500, 300, 640, 420)]
    written = r.render_into(state, np.random.default_rng(0), rois, out)
    mask = np.zeros(full.shape, dtype=bool)
    for x0, y0, x1, y1 in written:
        mask[y0:y1, x0:x1] = True
    for x0, y0, x1, y1 in rois:
        assert mask[y0:y1, x0:x1].all()  # every ROI pixel written
    np.testing.assert_array_equal(out[mask], full[mask])
    assert np.all(out[~mask] == 7)  # nothing else touched
    assert r.stats.cable_pixels > 0 and r.stats.cable_pixels < 0.5 * int(np.sum(full != 0))
    # the same frame twice into the same buffers (work layers restored from the static scene)
    out2 = np.full_like(full, 7)
    r.render_into(state, np.random.default_rng(0), rois, out2)
    np.testing.assert_array_equal(out2, out)


def test_cable_cut_before_projection_keeps_every_pixel() -> None:
    """A tile-masked cable drawing drops the segments far from the masked tiles before
    projecting them: the drawing is the same as without that cut."""
    from dataclasses import replace as dc_replace

    from cdpr_datasets.cable_raster import _near_masked_tiles, draw_cable

    r, state = _cable_and_carried_board()
    poly = np.asarray(state.cables[0], float)
    every = np.zeros((r.nty, r.ntx), dtype=bool)
    draw_cable(r.cable_view, r.static_rad.copy(), r.static_depth.copy(), poly, 0.003, every)
    ty, tx = np.nonzero(every)
    mask = np.zeros_like(every)
    mask[ty[:3], tx[:3]] = True  # a few of the cable's tiles
    assert 2 <= mask.sum() < 0.5 * every.sum()
    out = []
    for view in (r.cable_view, dc_replace(r.cable_view, tile_xy=None)):
        rad, depth = r.static_rad.copy(), r.static_depth.copy()
        touched = np.zeros_like(mask)
        n = draw_cable(view, rad, depth, poly, 0.003, touched, mask)
        out.append((n, rad, touched))
    assert out[0][0] == out[1][0] > 0
    p = (poly - r.C) @ r.R
    near = _near_masked_tiles(r.cable_view, mask, p[:-1], p[1:], 0.003 * r.cam.K[0, 0])
    assert 0 < near.sum() < 0.5 * len(near)  # the cut drops most segments
    np.testing.assert_array_equal(out[0][1], out[1][1])
    np.testing.assert_array_equal(out[0][2], out[1][2])


def test_cameras_sharing_the_sensor_scratch_render_as_alone() -> None:
    """Two cameras of one resolution share the sensor model's work arrays: rendering one
    between two frames of the other changes nothing (the ``ideal`` sensor, whose image is
    ``sensor_image`` of the radiance; full frames)."""
    r, state = _cable_and_carried_board()
    r = CameraRenderer(r.cam, r.scene, NOISE_PRESETS["ideal"])
    other = CameraRenderer(_camera(np.array([0.8, -1.0, 2.0]), _board_pose()[:3, 3]), r.scene,
                           NOISE_PRESETS["ideal"])
    first = r.render(state, np.random.default_rng(4))
    between = other.render(state, np.random.default_rng(5))
    again = r.render(state, np.random.default_rng(4))
    np.testing.assert_array_equal(first, again)
    rad, _ = r.radiance(state)
    np.testing.assert_array_equal(first, r.sensor_image(rad, np.random.default_rng(4)))
    assert not np.array_equal(first, between)
