"""Frame processor on rendered platform-target images of the cogiro-12 site (full resolution,
distortion-free cameras so the planar-warp test renderer is exact)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cdpr_datasets.site_presets import load_site_preset
from cdpr_perception import synthetic as S
from cdpr_perception.frame_processor import FrameProcessor, ProcessorConfig
from cdpr_perception.pose_fusion import pose_error_base
from cdpr_servo.robot import load_robot


@pytest.fixture(scope="module")
def site():
    rig, targets, _ = load_site_preset()
    cams = [dataclasses.replace(c, dist=np.zeros(5)) for c in rig.cameras]
    robot = load_robot("cogiro")
    T = robot.home_T_base_platform.copy()
    T[:3, 3] += [0.2, -0.1, 0.3]
    imgs = {c.name: S.render_platform_boards(c, targets, T, rng=np.random.default_rng(i))
            for i, c in enumerate(cams) if c.role == "pose"}
    return cams, targets, T, imgs


def _proc(site, **kw):
    cams, targets, _, _ = site
    return FrameProcessor(cams, targets, None, ProcessorConfig(cables=False, **kw))


def test_pose_recovered_and_tracking_used(site):
    _, _, T, imgs = site
    fp = _proc(site, baselines=True)
    m, ex = fp.process(imgs, 123)
    assert m.pose_valid and m.timestamp_ns == 123
    e = pose_error_base(m.T_base_platform, T)
    assert np.linalg.norm(e[3:]) < 5e-3 and np.degrees(np.linalg.norm(e[:3])) < 0.2
    assert all(d.n_corners >= 4 for d in m.cameras)
    assert ex.generalized_pnp is not None and len(ex.single_camera) == 4
    m2, ex2 = fp.process(imgs)
    assert set(ex2.detection_modes.values()) == {"roi"}
    d = pose_error_base(m2.T_base_platform, m.T_base_platform)
    assert np.all(np.abs(d) < 3 * np.sqrt(np.diag(m.cov_pose)))


def test_target_hidden_from_cameras(site):
    _, _, T, imgs = site
    names = sorted(imgs)
    traces = []
    for n_hidden in range(4):
        fp = _proc(site)
        frame = {k: (None if k in names[:n_hidden] else v) for k, v in imgs.items()}
        m, _ = fp.process(frame)
        assert m.pose_valid, n_hidden
        e = pose_error_base(m.T_base_platform, T)
        assert np.all(np.abs(e) < 6 * np.sqrt(np.diag(m.cov_pose)) + 1e-6)
        traces.append(np.trace(m.cov_pose[3:, 3:]))
        for d in m.cameras[:n_hidden]:
            assert d.message == "no image" and d.n_corners == 0
    assert traces[3] > traces[0]
    # hidden from all four: no pose, and not the previous one passed as new
    fp = _proc(site)
    fp.process(imgs)
    blank = {k: np.full_like(v, 128) for k, v in imgs.items()}
    m, _ = fp.process(blank)
    assert m.T_base_platform is None and m.cov_pose is None
    assert all("target not found" in d.message for d in m.cameras)


def test_wrong_size_and_garbage_images_are_diagnosed(site):
    _, _, _, imgs = site
    names = sorted(imgs)
    frame = dict(imgs)
    frame[names[0]] = imgs[names[0]][::2, ::2]
    frame[names[1]] = np.zeros((0,), np.uint8)
    frame[names[2]] = np.random.default_rng(0).integers(0, 255, imgs[names[2]].shape,
                                                         dtype=np.uint8)
    m, _ = _proc(site).process(frame)
    assert "the rig says 4096x3000" in m.cameras[0].message
    assert "unusable image" in m.cameras[1].message
    assert m.cameras[2].n_corners == 0
    assert m.pose_valid  # from the one good camera


def test_marker_free_tracking_on_small_images():
    """At 0.2 resolution scale the markers are undecodable: with a prior pose (1 cm off) the
    predicted corners are refined directly; without one the pose is None."""
    rig, targets, _ = load_site_preset()
    cams = [dataclasses.replace(c, dist=np.zeros(5)).scaled(0.2) for c in rig.cameras
            if c.role == "pose"]
    T = load_robot("cogiro").home_T_base_platform.copy()
    imgs = {c.name: S.render_platform_boards(c, targets, T, px_per_square=40,
                                             rng=np.random.default_rng(i))
            for i, c in enumerate(cams)}
    m, _ = FrameProcessor(cams, targets, None, ProcessorConfig(cables=False)).process(imgs)
    assert m.T_base_platform is None
    prior = T.copy()
    prior[:3, 3] += [0.01, -0.01, 0.005]
    fp = FrameProcessor(cams, targets, None, ProcessorConfig(cables=False, initial_pose=prior))
    m, ex = fp.process(imgs)
    assert set(ex.detection_modes.values()) == {"predicted-corners"}
    e = pose_error_base(m.T_base_platform, T)
    assert np.linalg.norm(e[3:]) < 0.01
    assert np.all(np.abs(e) < 6 * np.sqrt(np.diag(m.cov_pose)))
