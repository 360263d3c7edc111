"""Sensor-chain imperfections against exact truth: thin-lens defocus, illumination, JPEG."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest
from scipy.optimize import minimize_scalar
from scipy.spatial.transform import Rotation

from cdpr_calib.camera_model import CameraModel
from cdpr_calib.targets import BoardSpec, FixedBoard, Targets
from cdpr_datasets.corner_check import corner_errors
from cdpr_datasets.depth_of_field import blur_circle_px, defocus_sigma_px, varying_blur
from cdpr_datasets.frame_effects import illumination_field, jpeg_roundtrip
from cdpr_datasets.render import NOISE_PRESETS, CameraRenderer
from cdpr_datasets.scene import FrameState, StaticScene, build_static_scene
from cdpr_datasets.sensor_model import SensorParams
from cdpr_datasets.site_presets import SiteGeometry, _board_pose_facing, look_at

BOARD = BoardSpec("b", "charuco", (7, 5), 0.06, 0.04, "DICT_5X5_1000", False, 0)
SITE = SiteGeometry(hall_min=np.array([-6.0, -6, 0]), hall_max=np.array([6.0, 6, 6]))


def _scene_and_camera(yaw_deg: float, distance: float, res: tuple[int, int] = (400, 300)
                      ) -> tuple[StaticScene, CameraModel]:  # fmt: skip
    """A board at (0, 0, 1.1) seen from ``distance`` m, turned ``yaw_deg`` about the vertical."""
    c = np.array([0.0, 0.0, 1.1])
    a = np.radians(yaw_deg)
    T_bb = _board_pose_facing(c, c + np.array([np.cos(a), np.sin(a), 0.0]),
                              np.array([0.0, 0.0, 1.0]), BOARD.size_m)  # fmt: skip
    w, h = res
    K = np.array([[700.0, 0, (w - 1) / 2], [0, 700.0, (h - 1) / 2], [0, 0, 1]])
    cam = CameraModel("cam00", "pose", None, "opencv", res, K, np.zeros(5),
                      look_at(c + np.array([distance, 0, 0]), c, x_hint=np.array([0, 1.0, 0])))
    return build_static_scene(SITE, Targets([BOARD], [], [FixedBoard("b", T_bb)])), cam


def _fit_sigma(img: np.ndarray, e0: np.ndarray, scale: float, win: tuple[slice, slice]) -> float:
    """Gaussian sigma that best maps the unblurred electrons ``e0`` onto ``img`` in ``win``."""
    def cost(s: float) -> float:
        b = cv2.GaussianBlur(e0, (0, 0), s, borderType=cv2.BORDER_REPLICATE) * scale
        return float(np.mean((b[win] - img[win].astype(np.float32)) ** 2))

    return float(minimize_scalar(cost, bounds=(0.2, 6.0), method="bounded").x)


def test_thin_lens_formula() -> None:
    # f = 8 mm at f/2 focused at 9 m, a point at 3 m: c = (f/N) f |d - s| / (d (s - f))
    f, N, s, d = 8e-3, 2.0, 9.0, 3.0
    c_m = (f / N) * f * abs(d - s) / (d * (s - f))
    fx = f / 3.45e-6
    assert blur_circle_px(d, fx, f, N, s) == pytest.approx(c_m / 3.45e-6, rel=1e-6)
    assert float(blur_circle_px(s, fx, f, N, s)) == pytest.approx(0.0, abs=1e-9)
    assert float(blur_circle_px(d, fx, f, 0.0, s)) == 0.0  # f_number 0: pinhole


def test_scaled_cameras_keep_the_lens_blur_in_proportion() -> None:
    """A camera rendered at half resolution with the sensor of :func:`at_resolution` has the
    same physical lens: its blur circle in px is half the full-resolution one. The corner
    benchmark (and the closed loop's renderer) used the full-resolution pitch on scaled rigs:
    half the focal length in metres at half scale, a quarter of the full-resolution defocus in
    px instead of half; they now use the scaled one."""
    from cdpr_datasets.bench import bench_corners
    from cdpr_datasets.depth_of_field import defocus_sigma_px
    from cdpr_datasets.sensor_model import at_resolution

    nominal = NOISE_PRESETS["nominal"]
    K = np.array([[1739.0, 0, 2047.5], [0, 1739.0, 1499.5], [0, 0, 1]])
    full = CameraModel("cam00", "pose", None, "opencv", (4096, 3000), K, np.zeros(5), np.eye(4))
    half = full.scaled(0.5)
    no_psf = replace(nominal, psf_sigma_px=0.0)
    s_full = float(defocus_sigma_px(3.0, full, no_psf))
    s_half = float(defocus_sigma_px(3.0, half, at_resolution(no_psf, 0.5)))
    assert s_half == pytest.approx(0.5 * s_full, rel=1e-5)
    res = bench_corners(["nominal"], frames=1, resolution_scale=0.1)
    assert res["nominal"]["sensor"]["pixel_pitch_um"] == pytest.approx(34.5)


def test_defocus_blur_matches_thin_lens_on_rendered_edges() -> None:
    """A board turned 50 deg (depth 0.35-0.65 m), camera focused at 3 m: the blur sigma fitted
    on the rendered edges in a near and a far window matches the thin-lens prediction at the
    window's depth within 5 %."""
    scene, cam = _scene_and_camera(50.0, 0.5)
    base = replace(NOISE_PRESETS["clean"], psf_sigma_px=0.5, supersample=2)
    dof = replace(base, f_number=2.0, pixel_pitch_um=20.0, focus_pose_m=3.0)
    r = CameraRenderer(cam, scene, dof)
    img = r.render(FrameState(), np.random.default_rng(0))
    rad, depth = r.radiance(FrameState())
    e0 = np.asarray(rad * r.gain, dtype=np.float32)
    scale = 255.0 / dof.full_well_e
    sig = defocus_sigma_px(depth, cam, dof)
    checked = 0
    for v0, u0 in ((135, 85), (85, 215)):  # near (0.42 m) and far (0.62 m) part of the board
        win = (slice(v0, v0 + 30), slice(u0, u0 + 30))
        d = float(np.median(depth[win]))
        f = 700.0 * 20e-6  # fx * pitch
        c_px = 700.0 * (f / 2.0) * abs(d - 3.0) / (d * (3.0 - f))  # thin lens, f/2 at 3 m
        pred = float(np.hypot(0.5, c_px / 4.0))  # disc of diameter c: per-axis sigma c / 4
        assert float(np.median(sig[win])) == pytest.approx(pred, rel=0.01)
        assert np.ptp(sig[win]) < 0.3 * pred  # the window is at one depth, roughly
        fit = _fit_sigma(img, e0, scale, win)
        assert fit == pytest.approx(pred, rel=0.05), (u0, fit, pred)
        checked += 1
    assert checked == 2
    assert float(np.median(sig[135:165, 85:115])) > 1.2 * float(np.median(sig[85:115, 215:245]))
    # in focus (board at the focus distance) the PSF is the lens PSF alone
    focused = replace(dof, focus_pose_m=0.5)
    assert float(defocus_sigma_px(0.5, cam, focused)) == pytest.approx(0.5, rel=1e-6)


def test_varying_blur_variance_is_exact() -> None:
    """A delta blurred with a per-pixel sigma between ladder levels has variance sigma^2."""
    e = np.zeros((81, 81), dtype=np.float32)
    e[40, 40] = 1.0
    for s in (0.7, 1.13, 2.9):
        sig = np.full_like(e, s)
        sig[0, 0] = 0.5  # a non-constant map: the ladder path
        b = varying_blur(e, sig)
        y, x = np.mgrid[0:81, 0:81]
        var = float((b * (x - 40.0) ** 2).sum() / b.sum())
        assert var == pytest.approx(s**2, rel=0.01), (s, var)


def test_illumination_field_statistics_and_exact_image() -> None:
    s = SensorParams(illum_gain_sigma=0.05, illum_gradient=0.1)
    rng = np.random.default_rng(1)
    fields = [illumination_field(s, 64, 48, rng) for _ in range(400)]
    centre = np.array([f[24, 32] for f in fields if f is not None])
    assert len(centre) == 400
    assert abs(centre.mean() - 1.0) < 0.01
    assert centre.std() == pytest.approx(0.05, rel=0.15)
    ramp = np.array([f[24, -1] - f[24, 0] for f in fields if f is not None]) / 2
    assert np.sqrt(np.mean(ramp**2)) == pytest.approx(0.1 / np.sqrt(2), rel=0.15)
    assert illumination_field(SensorParams(), 64, 48, rng) is None
    # the frame's exposure is the field exactly (clean sensor, no PSF, no vignetting)
    scene, cam = _scene_and_camera(0.0, 1.0, res=(160, 120))
    sens = replace(NOISE_PRESETS["clean"], psf_sigma_px=0.0, illum_gain_sigma=0.05,
                   illum_gradient=0.1)  # fmt: skip
    r = CameraRenderer(cam, scene, sens)
    img = r.render(FrameState(), np.random.default_rng(7)).astype(float)
    f = illumination_field(sens, 160, 120, np.random.default_rng(7))
    assert f is not None
    want = r.static_rad * r.gain * f * 255.0 / sens.full_well_e
    assert np.max(np.abs(img - np.clip(want, 0, 255))) <= 0.5 + 1e-3


def test_jpeg_keeps_corners_near_truth() -> None:
    """JPEG q=80 changes the pixels but the ChArUco corners stay near the projected truth."""
    scene, cam = _scene_and_camera(20.0, 0.9, res=(640, 480))
    c = np.array([0.0, 0.0, 1.1])
    a = np.radians(20.0)
    T = _board_pose_facing(c, c + np.array([np.cos(a), np.sin(a), 0.0]),
                           np.array([0.0, 0.0, 1.0]), BOARD.size_m)  # fmt: skip
    clean = NOISE_PRESETS["clean"]
    img0 = CameraRenderer(cam, scene, clean).render(FrameState(), np.random.default_rng(0))
    img = CameraRenderer(cam, scene, replace(clean, jpeg_quality=80)).render(
        FrameState(), np.random.default_rng(0))
    assert np.array_equal(jpeg_roundtrip(img0, 0), img0)
    diff = np.abs(img.astype(int) - img0.astype(int))
    assert 0 < diff.mean() < 2.0
    e0 = corner_errors(img0, cam, BOARD, T)
    e = corner_errors(img, cam, BOARD, T)
    assert len(e) >= 20 and len(e) >= len(e0) - 2
    assert np.median(e) <= 0.1, np.median(e)


def test_surveyed_targets_error_statistics() -> None:
    """Survey noise on the corners, pose refitted: the shipped poses differ from the truth by
    the amount the per-corner sigma predicts (position ~ sigma / sqrt(n)); truth untouched."""
    from cdpr_calib.targets import corner_points_board
    from cdpr_datasets.site_errors import SiteErrors, surveyed_targets
    from cdpr_datasets.site_presets import load_site_preset

    _, targets, _ = load_site_preset()
    before = [fb.T_base_board.copy() for fb in targets.fixed]
    errors = SiteErrors(survey_sigma_mm=2.0)
    rng = np.random.default_rng(0)
    d_centre: list[float] = []
    for _ in range(60):
        shipped = surveyed_targets(targets, errors, rng)
        for fb, fs in zip(targets.fixed, shipped.fixed, strict=True):
            p = corner_points_board(targets.board(fb.board))
            c = p.mean(axis=0)
            true_c = fb.T_base_board[:3, :3] @ c + fb.T_base_board[:3, 3]
            ship_c = fs.T_base_board[:3, :3] @ c + fs.T_base_board[:3, 3]
            d_centre.append(float(np.linalg.norm(ship_c - true_c)) ** 2 / 3 * len(p))
            assert fs.survey_sigma_mm == 2.0
    # centroid error per axis: sigma / sqrt(n)  ->  n |d|^2 / 3 has mean sigma^2
    assert np.sqrt(np.mean(d_centre)) * 1e3 == pytest.approx(2.0, rel=0.1)
    for fb, T in zip(targets.fixed, before, strict=True):
        np.testing.assert_array_equal(fb.T_base_board, T)
    assert surveyed_targets(targets, SiteErrors(), rng) is targets
    assert surveyed_targets(targets, SiteErrors(board_bow_mm=1.0), rng) is targets


def test_nominal_set_ships_surveyed_boards_and_keeps_truth(tmp_path: object) -> None:
    """The default ``nominal`` site: surveyed fixed boards shipped, the truth kept apart, the
    image knobs (JPEG) in the manifest; ``ideal`` (the former nominal) ships the exact site."""
    from pathlib import Path

    import yaml

    from cdpr_calib.image_set import DatasetReader
    from cdpr_calib.targets import load_targets
    from cdpr_datasets.make_sets import SetSpec, make_set

    assert SetSpec().noise == "nominal"
    out = make_set(SetSpec("cogiro", "calibration", 1, 2, 0.05, "nominal",
                           cameras=["cam04"]), Path(str(tmp_path)) / "s", progress=False,
                   jobs=1)  # fmt: skip
    shipped = load_targets(out / "targets.yaml")
    truth = load_targets(out / "groundtruth" / "targets.yaml")
    d = [np.linalg.norm(a.T_base_board[:3, 3] - b.T_base_board[:3, 3]) * 1e3
         for a, b in zip(shipped.fixed, truth.fixed, strict=True)]  # fmt: skip
    assert 0.05 < float(np.median(d)) < 2.0  # 1 mm per corner, 12-15 corners per board
    assert all(f.survey_sigma_mm == 1.0 for f in shipped.fixed)
    man = yaml.safe_load((out / "manifest.yaml").read_text())["generator"]
    assert man["site_errors"]["survey_sigma_mm"] == 1.0
    assert man["sensor"]["pixel_pitch_um"] == pytest.approx(3.45 / 0.05)
    assert man["sensor"]["jpeg_quality"] == 90
    assert len(DatasetReader(out).camera_frames("cam04")) == 2
    ideal = make_set(SetSpec("cogiro", "calibration", 1, 1, 0.05, "ideal", cameras=["cam04"]),
                     Path(str(tmp_path)) / "i", progress=False, jobs=1)  # fmt: skip
    assert not (ideal / "groundtruth" / "targets.yaml").exists()
    exact = load_targets(ideal / "targets.yaml")
    for a, b in zip(exact.fixed, truth.fixed, strict=True):
        np.testing.assert_array_equal(a.T_base_board, b.T_base_board)
    man = yaml.safe_load((ideal / "manifest.yaml").read_text())["generator"]
    assert man["sensor"]["jpeg_quality"] == 0 and man["sensor"]["f_number"] == 0


def test_former_preset_names_point_to_the_new_ones() -> None:
    from cdpr_datasets.make_sets import SetSpec
    from cdpr_datasets.sensor_model import SensorParams, sensor_preset

    assert sensor_preset("ideal") == SensorParams()  # the former nominal: sensor noise only
    nominal = sensor_preset("nominal")
    assert nominal.frame_effects and nominal.jpeg_quality == 90
    with pytest.raises(ValueError, match="'realistic' is now called 'nominal'"):
        sensor_preset("realistic")
    with pytest.raises(ValueError, match="'realistic' is now called 'nominal'"):
        SetSpec(noise="realistic").validate()
    with pytest.raises(ValueError, match="unknown noise preset 'loud'"):
        sensor_preset("loud")


def test_bowed_board_corners_match_bowed_truth() -> None:
    """A hand-held board bowed by 15 mm: OpenCV's corners sit on the projected bowed truth
    (as flat boards on the flat truth), and far from the flat board's projection."""
    from cdpr_calib.targets import corner_points_board
    from cdpr_datasets.corner_check import detect_charuco
    from cdpr_datasets.scene import bowed_points_board

    scene = build_static_scene(SITE, Targets([BOARD]), bow_m={"b": 0.015})
    flat_scene = build_static_scene(SITE, Targets([BOARD]))
    assert scene.key == flat_scene.key  # the static layers do not depend on carried boards
    c = np.array([0.0, 0.0, 1.1])
    T = _board_pose_facing(c, c + np.array([0.6, -0.55, 1.0]), np.array([1.0, 0.3, 0.0]),
                           BOARD.size_m)  # fmt: skip
    d = np.array([0.6, -0.3, 1.0])
    K = np.array([[700.0, 0, 319.5], [0, 700.0, 239.5], [0, 0, 1]])
    cam = CameraModel("cam00", "pose", None, "opencv", (640, 480), K, np.zeros(5),
                      look_at(c + 0.8 * d / np.linalg.norm(d), c, x_hint=np.array([1.0, 0.2, 0])))
    sensor = replace(NOISE_PRESETS["clean"], supersample=4)
    img = CameraRenderer(cam, scene, sensor).render(FrameState(boards=[("b", T)]),
                                                    np.random.default_rng(0))  # fmt: skip
    ids, uv = detect_charuco(img, BOARD)
    assert len(ids) >= 20
    p = corner_points_board(BOARD)
    bowed = bowed_points_board(scene.textures["b"], 0.015, p)
    assert float(np.max(-bowed[:, 2])) > 0.01  # the middle corners move ~12-15 mm
    def proj(q: np.ndarray) -> np.ndarray:
        return cam.project(q @ T[:3, :3].T + T[:3, 3])

    e_bowed = np.linalg.norm(uv - proj(bowed)[ids], axis=1)
    e_flat = np.linalg.norm(uv - proj(p)[ids], axis=1)
    assert np.median(e_bowed) <= 0.06, np.median(e_bowed)
    assert np.median(e_flat) >= 5 * np.median(e_bowed), (np.median(e_flat), np.median(e_bowed))


def test_realism_bench_variants_isolate_one_knob() -> None:
    from dataclasses import asdict

    from cdpr_datasets.realism_bench import markdown_table, variants

    vs = {v.name: v for v in variants()}
    clean = asdict(vs["clean"].sensor)
    changed = {n: {k for k, x in asdict(v.sensor).items() if clean[k] != x}
               for n, v in vs.items()}  # fmt: skip
    assert changed["defocus"] == {"f_number"}
    assert changed["illumination"] == {"illum_gain_sigma", "illum_gradient"}
    assert changed["jpeg"] == {"jpeg_quality"}
    assert changed["survey"] == changed["bow"] == set()
    assert vs["survey"].errors.survey_sigma_mm > 0 and vs["survey"].errors.board_bow_mm == 0
    assert vs["bow"].errors.board_bow_mm > 0 and vs["bow"].errors.survey_sigma_mm == 0
    assert vs["nominal"].sensor == NOISE_PRESETS["nominal"]
    assert changed["noise"] == {"shot_noise", "read_noise_e", "vignetting"}
    rows = [{"variant": "clean", "what": "x", "rms_px_median": 0.02, "rms_px_median_ratio": 1.0},
            {"variant": "jpeg", "what": "y", "error": "CalibrationError: boom"}]
    md = markdown_table({"rows": rows})
    assert "0.020 (×1.00)" in md and "CalibrationError: boom" in md


def test_rolling_shutter_rows_see_the_board_at_their_readout_time() -> None:
    """A board sliding at 1 m/s seen by a rolling shutter (30 ms readout, 48 bands): each
    corner sits on the truth of its band's readout time, not on the frame-start truth."""
    from cdpr_calib.targets import corner_points_board
    from cdpr_datasets.corner_check import detect_charuco
    from cdpr_datasets.rolling_shutter import band_rows, band_times, render_rolling

    _, cam = _scene_and_camera(0.0, 1.0, res=(480, 360))
    c = np.array([0.0, 0.0, 1.1])
    T0 = _board_pose_facing(c, c + np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]),
                            BOARD.size_m)  # fmt: skip
    v = np.array([0.0, 1.0, 0.0])  # m/s, across the image

    def at(t: float) -> np.ndarray:
        T = T0.copy()
        T[:3, 3] += v * t
        return T

    board_scene = build_static_scene(SITE, Targets([BOARD]))
    sensor = replace(NOISE_PRESETS["clean"], rolling_shutter_s=0.03, rolling_bands=48)
    r = CameraRenderer(cam, board_scene, sensor)
    times = band_times(0.0, 0.03, 48)
    img = render_rolling(r, [FrameState(boards=[("b", at(t))]) for t in times],
                         np.random.default_rng(0))  # fmt: skip
    ids, uv = detect_charuco(img, BOARD)
    assert len(ids) >= 20
    p = corner_points_board(BOARD)
    rows = band_rows(360, 48)
    err_band, err_start = [], []
    for i, q in zip(ids, uv, strict=True):
        k = next(j for j, (a, b) in enumerate(rows) if a <= round(q[1]) < b)
        T = at(times[k])
        err_band.append(np.linalg.norm(q - cam.project(p[i] @ T[:3, :3].T + T[:3, 3])))
        err_start.append(np.linalg.norm(q - cam.project(p[i] @ T0[:3, :3].T + T0[:3, 3])))
    assert np.median(err_band) <= 0.15, np.median(err_band)
    assert np.median(err_start) >= 10 * np.median(err_band)


def test_rolling_shutter_sequence_set(tmp_path: object) -> None:
    """A sequence with a 30 ms readout: the bands follow the task's motion (images differ
    from the global-shutter set's; same truth)."""
    from pathlib import Path

    from cdpr_calib.image_set import DatasetReader
    from cdpr_datasets.make_sets import SetSpec, make_set

    root = Path(str(tmp_path))
    base = NOISE_PRESETS["clean"]
    sets = [make_set(SetSpec("cogiro", "sequence", 0, 2, 0.1, "clean", cameras=["cam00"],
                             sensor=replace(base, rolling_shutter_s=ro)), root / f"s{k}",
                     progress=False, jobs=1) for k, ro in enumerate((0.0, 0.03))]  # fmt: skip
    a, b = (DatasetReader(s) for s in sets)
    diff = np.abs(a.image("cam00", 0).astype(int) - b.image("cam00", 0).astype(int))
    assert diff.max() > 5 and int((diff > 2).sum()) > 50  # it moved ~16 mm during the readout
    np.testing.assert_allclose(a.groundtruth_platform()[1], b.groundtruth_platform()[1])


def test_realism_bench_timing_and_scale_variants_against_exact_truth() -> None:
    """The time-offset, jitter and board-scale rows change one thing each: when a camera
    sees the moving board (offset + its own per-frame jitter) or the board's printed size;
    the board passes through the planned pose at the stamp, so the truth is clean's."""
    from cdpr_datasets.make_sets import FramePlan
    from cdpr_datasets.realism_bench import (
        BOARD_SCALE,
        JITTER_MS,
        moved_board,
        moving_view_twists,
        time_offsets,
        variants,
    )
    from cdpr_datasets.trigger_jitter import capture_jitter_s

    vs = {v.name: v for v in variants()}
    cams = ["cam00", "cam01", "cam02"]
    off = time_offsets(cams, 0, 5e-3)
    assert off["cam00"] == 0.0 and all(0 < abs(off[c]) <= 5e-3 for c in cams[1:])
    v_off = replace(vs["time_offset"], time_offset_s=off)
    assert v_off.delay_s("cam02", 2, 7, 0) == off["cam02"]
    assert vs["jitter"].delay_s("cam02", 2, 7, 0) == capture_jitter_s(0, 7, 2, 1e-3 * JITTER_MS)
    assert vs["board_scale"].board_scale == BOARD_SCALE
    assert vs["board_scale"].delay_s("cam02", 2, 7, 0) == 0.0
    for name in ("time_offset", "jitter", "board_scale"):
        assert vs[name].sensor == vs["clean"].sensor and not vs[name].errors.any
    T = np.eye(4)
    T[:3, 3] = [1.0, 2.0, 1.5]
    plans = [FramePlan(0, 0, np.eye(4), [("wand", T)]), FramePlan(1, 0, np.eye(4), [])]
    tw = moving_view_twists(plans, 0)
    assert list(tw) == [0]  # only the frames with a carried board move
    v, w = tw[0]
    assert 0.2 <= np.linalg.norm(v) <= 0.4 and 0.2 <= np.linalg.norm(w) <= 0.3
    np.testing.assert_allclose(moved_board(T, tw[0], 0.0), T, atol=1e-15)
    T_later = moved_board(T, tw[0], 4e-3)
    np.testing.assert_allclose(T_later[:3, 3] - T[:3, 3], 4e-3 * v, atol=1e-15)
    angle = np.linalg.norm(Rotation.from_matrix(T[:3, :3].T @ T_later[:3, :3]).as_rotvec())
    assert angle == pytest.approx(4e-3 * np.linalg.norm(w), rel=1e-9)
