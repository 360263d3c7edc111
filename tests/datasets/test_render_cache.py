"""The renderer's set-up cache on disk: same images and perception from the cache as fresh,
keys that follow what the set-up depends on, damaged or foreign entries rebuilt (never used),
several processes building one entry at once."""

from __future__ import annotations

import multiprocessing
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cdpr_calib.camera_model import CameraModel
from cdpr_calib.targets import BoardSpec, FixedBoard, Targets
from cdpr_datasets import ray_map as ray_map_module
from cdpr_datasets import render as render_module
from cdpr_datasets.make_sets import cable_polylines, cable_truth
from cdpr_datasets.render import NOISE_PRESETS, CameraRenderer
from cdpr_datasets.render_cache import (
    CACHE_ENV,
    RenderCacheWarning,
    entry_path,
    load_setup,
    prune,
    resolve_cache_dir,
    setup_key,
)
from cdpr_datasets.rendered_sensor import RenderedSensorConfig, site_rendered_sensor
from cdpr_datasets.scene import FrameState, StaticScene, build_static_scene
from cdpr_datasets.site_presets import SiteGeometry, _board_pose_facing, look_at
from cdpr_servo.robot import load_robot
from cdpr_servo.sensor import TrueState

BOARD = BoardSpec("b", "charuco", (5, 4), 0.06, 0.04, "DICT_5X5_1000", False, 0)


def _forget_memory() -> None:
    """Empty the renderer's per-process caches, so the next build reads the disk (or not)."""
    ray_map_module._RAY_MAPS.clear()
    render_module._STATIC.clear()


def _small() -> tuple[CameraModel, StaticScene]:
    """A 160 x 120 camera looking at a fixed board in a small hall (a fraction of a second)."""
    w, h = 160, 120
    K = np.array([[140.0, 0, (w - 1) / 2 + 1.3], [0, 141.0, (h - 1) / 2 - 0.7], [0, 0, 1]])
    dist = np.array([-0.15, 0.05, 1e-3, -5e-4, 0.0])
    c = np.array([0.0, 0.0, 1.1])
    cam = CameraModel("cam00", "pose", None, "opencv", (w, h), K, dist,
                      look_at(c + np.array([0.8, -0.3, 0.4]), c, x_hint=np.array([1.0, 0.2, 0])))
    T_bb = _board_pose_facing(c, np.array([0.6, -0.1, 1.0]), np.array([1.0, 0.3, 0.0]),
                              BOARD.size_m)
    site = SiteGeometry(hall_min=np.array([-4.0, -4, 0]), hall_max=np.array([4.0, 4, 4]))
    return cam, build_static_scene(site, Targets([BOARD], [], [FixedBoard("b", T_bb)]))


def _arrays(r: CameraRenderer) -> dict[str, np.ndarray]:
    return {"rays": r.rays, "rad": r.static_rad, "depth": r.static_depth,
            "tile_xy": r.tile_xy, "tile_pitch": r.tile_pitch,
            "scalars": np.array([r.norm_step, r.r_valid])}


def _assert_same(a: CameraRenderer, b: CameraRenderer) -> None:
    for k, v in _arrays(a).items():
        w = _arrays(b)[k]
        assert v.dtype == w.dtype and v.shape == w.shape, k
        np.testing.assert_array_equal(v, w, err_msg=k)


def test_loop_images_and_perception_from_the_cache_equal_fresh(tmp_path: Path) -> None:
    """Quarter resolution, the 12 cameras of the site: a set-up built fresh (writing the
    cache) and one read from the cache give byte-identical full-frame and ROI images and the
    same measurement."""
    robot = load_robot("cogiro")
    cfg = RenderedSensorConfig(resolution_scale=0.25, roi_margin_px=24.0,
                               render_cache=tmp_path / "cache")
    T = robot.home_T_base_platform
    st = cable_truth(robot, T)
    polys = cable_polylines(st)
    truth = TrueState(0.0, T, st, np.zeros(6), lambda: polys)
    out = []
    for expect_hits in (0, 12):
        _forget_memory()
        sensor = site_rendered_sensor(robot, "cogiro", cfg)
        try:
            assert sensor.setup_cache_hits == expect_hits
            full = {k: v.copy() for k, v in sensor.render(truth, None).items()}
            roi = {k: v.copy() for k, v in sensor.render(truth, 24.0).items()}
            m, _ = sensor.processor.process(roi, 0)
        finally:
            sensor.close()
        out.append((full, roi, m))
    assert len(list((tmp_path / "cache").glob("setup-*.npz"))) == 12
    (f0, r0, m0), (f1, r1, m1) = out
    for name in f0:
        np.testing.assert_array_equal(f0[name], f1[name], err_msg=name)
        np.testing.assert_array_equal(r0[name], r1[name], err_msg=name)
    assert m0.pose_valid and m1.pose_valid
    np.testing.assert_array_equal(m0.T_base_platform, m1.T_base_platform)
    np.testing.assert_array_equal(m0.cov_pose, m1.cov_pose)
    for a, b in zip(m0.cables, m1.cables, strict=True):
        assert (a.u_A_base is None) == (b.u_A_base is None)
        if a.u_A_base is not None:
            np.testing.assert_array_equal(a.u_A_base, b.u_A_base)


def test_entry_is_used_bit_for_bit_and_keyed_on_what_the_set_up_depends_on(
        tmp_path: Path) -> None:  # fmt: skip
    cam, scene = _small()
    sensor = replace(NOISE_PRESETS["ideal"], supersample=3)
    _forget_memory()
    fresh = CameraRenderer(cam, scene, sensor)
    _forget_memory()
    first = CameraRenderer(cam, scene, sensor, cache_dir=tmp_path)
    assert not first.cache_hit
    _forget_memory()
    again = CameraRenderer(cam, scene, sensor, cache_dir=tmp_path)
    assert again.cache_hit
    _assert_same(fresh, again)
    img = [r.render(FrameState(None, []), np.random.default_rng(5)) for r in (fresh, again)]
    np.testing.assert_array_equal(img[0], img[1])
    key = setup_key(cam, scene.key, 3, 32)
    # what does not change the pixels' rays or the scene does not change the key
    assert setup_key(replace(cam, name="other"), scene.key, 3, 32) == key
    T2 = cam.T_base_cam.copy()
    T2[0, 3] += 1e-6
    K2 = cam.K.copy()
    K2[0, 0] += 1e-6
    d2 = cam.dist.copy()
    d2[0] += 1e-9
    others = [setup_key(replace(cam, T_base_cam=T2), scene.key, 3, 32),
              setup_key(replace(cam, K=K2), scene.key, 3, 32),
              setup_key(replace(cam, dist=d2), scene.key, 3, 32),
              setup_key(cam.scaled(0.5), scene.key, 3, 32),
              setup_key(cam, "another scene", 3, 32),
              setup_key(cam, scene.key, 2, 32),
              setup_key(cam, scene.key, 3, 16)]
    assert len({key, *others}) == 1 + len(others)


def _corrupt(path: Path) -> None:
    data = bytearray(path.read_bytes())
    i = len(data) // 2  # inside the arrays' bytes (the zip directory is at the end)
    data[i] ^= 0xFF
    path.write_bytes(bytes(data))


def test_damaged_or_foreign_entries_are_rebuilt_with_a_warning(tmp_path: Path) -> None:
    cam, scene = _small()
    sensor = NOISE_PRESETS["ideal"]
    _forget_memory()
    fresh = CameraRenderer(cam, scene, sensor, cache_dir=tmp_path)
    path = entry_path(tmp_path, setup_key(cam, scene.key, sensor.supersample, 32))
    good = path.read_bytes()
    damages = {
        "a flipped byte": _corrupt,
        "a truncated file": lambda p: p.write_bytes(good[: len(good) // 3]),
        "not a zip file": lambda p: p.write_text("junk"),
    }
    for what, damage in damages.items():
        path.write_bytes(good)
        damage(path)
        _forget_memory()
        with pytest.warns(RenderCacheWarning, match="cam00.*rebuilt"):
            r = CameraRenderer(cam, scene, sensor, cache_dir=tmp_path)
        assert not r.cache_hit, what
        _assert_same(fresh, r)
        assert path.read_bytes() == good, what  # rewritten whole
    # an entry of another camera under this one's name (a stale or foreign file)
    T_moved = cam.T_base_cam.copy()
    T_moved[2, 3] += 0.05
    other = replace(cam, T_base_cam=T_moved)
    _forget_memory()
    CameraRenderer(other, scene, sensor, cache_dir=tmp_path)
    other_path = entry_path(tmp_path, setup_key(other, scene.key, sensor.supersample, 32))
    assert other_path != path
    path.write_bytes(other_path.read_bytes())
    with pytest.warns(RenderCacheWarning, match="another key"):
        assert load_setup(tmp_path, setup_key(cam, scene.key, sensor.supersample, 32), cam,
                          32) is None
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert load_setup(tmp_path, "0" * 64, cam, 32) is None  # absent: no warning


def _build(args: tuple[str, int]) -> str:
    cache, _ = args
    cam, scene = _small()
    r = CameraRenderer(cam, scene, NOISE_PRESETS["ideal"], cache_dir=Path(cache))
    return f"{r.cache_hit}"


def test_processes_building_one_entry_at_once_leave_a_valid_entry(tmp_path: Path) -> None:
    ctx = multiprocessing.get_context("spawn")
    with ctx.Pool(2) as pool:
        hits = pool.map(_build, [(str(tmp_path), k) for k in range(2)])
    assert len(hits) == 2
    cam, scene = _small()
    files = list(tmp_path.iterdir())
    assert [f.name for f in files] == [entry_path(tmp_path, setup_key(
        cam, scene.key, NOISE_PRESETS["ideal"].supersample, 32)).name]  # no temporary left
    _forget_memory()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        r = CameraRenderer(cam, scene, NOISE_PRESETS["ideal"], cache_dir=tmp_path)
    assert r.cache_hit
    _forget_memory()
    _assert_same(CameraRenderer(cam, scene, NOISE_PRESETS["ideal"]), r)


def test_cache_folder_resolution(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv(CACHE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert resolve_cache_dir() == tmp_path / "xdg" / "cdpr-vision" / "render"
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "env"))
    assert resolve_cache_dir() == tmp_path / "env"
    assert resolve_cache_dir(tmp_path / "opt") == tmp_path / "opt"
    assert resolve_cache_dir(tmp_path / "opt", disabled=True) is None
    monkeypatch.setenv(CACHE_ENV, "off")
    assert resolve_cache_dir() is None


def test_size_limit_removes_the_least_recently_used_entries(tmp_path: Path) -> None:
    import os

    files = []
    for k in range(4):
        p = tmp_path / f"setup-{k:040d}.npz"
        p.write_bytes(b"x" * 1000)
        os.utime(p, (1000.0 + k, 1000.0 + k))
        files.append(p)
    removed = prune(tmp_path, keep=files[0], limit_bytes=2500)
    assert removed == [files[1], files[2]]
    assert sorted(tmp_path.iterdir()) == [files[0], files[3]]


def test_dataset_images_are_the_same_with_the_cache(tmp_path: Path) -> None:
    """``make_set`` with the set-up cache (cold, then warm) writes the same image bytes as
    without it."""
    from cdpr_datasets.make_sets import SetSpec, make_set

    spec = SetSpec("cogiro", "sequence", 0, 2, 0.05, "ideal", cameras=["cam00", "cam04"])
    outs = []
    for k, cache in enumerate((None, tmp_path / "cache", tmp_path / "cache")):
        _forget_memory()
        outs.append(make_set(spec, tmp_path / f"set{k}", jobs=1, progress=False,
                             render_cache=cache))
    assert len(list((tmp_path / "cache").glob("setup-*.npz"))) == 2
    pngs = [sorted(o.rglob("*.png")) for o in outs]
    assert len(pngs[0]) == 4
    for a, b, c in zip(*pngs, strict=True):
        assert a.read_bytes() == b.read_bytes() == c.read_bytes(), a.name
