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


def _tracked(site, **kw):
    """A processor after three frames of the site: the velocity is known, so the third and
    later frames track with the predicted corners."""
    _, _, _, imgs = site
    fp = _proc(site, **kw)
    for _ in range(3):
        m, ex = fp.process(imgs)
    assert set(ex.detection_modes.values()) == {"predicted-corners"}
    assert ex.lock_check.endswith(": ok")
    return fp, m


def test_predicted_corners_of_all_cameras_at_once_equal_one_camera_at_a_time(site):
    cams, _, T, imgs = site
    fp = _proc(site)
    pose = [c for c in cams if c.role == "pose"]
    views = [(imgs[c.name], c, j) for j, c in enumerate(pose)]
    together = fp.detector.predicted_corners_multi(views, T, min_cos=0.15)
    for (img, c, j), a in zip(views, together, strict=True):
        b = fp.detector.predicted_corners(img, c, j, T, min_cos=0.15)
        assert a is not None and b is not None and a.n >= 4
        assert np.array_equal(a.corner_id, b.corner_id)
        assert np.abs(a.uv - b.uv).max() < 1e-9


def test_verification_turns_round_robin_and_catches_a_slipped_lock(site):
    """Each tracked frame verifies the next pose camera; a prediction one square off (the
    predicted corners then lock onto the neighbouring saddles) is caught by the verified
    camera's markers and the frame is detected again from the markers."""
    _, _, T, imgs = site
    fp, _ = _tracked(site)
    turns = []
    for _ in range(4):
        _, ex = fp.process(imgs)
        turns.append(ex.lock_check.split(":")[0])
    assert sorted(turns) == sorted(imgs)  # every camera once in four frames
    b = 0
    shift = fp.target.specs[b].square_m * (T[:3, :3] @ fp.target.T_platform_board[b][:3, 0])
    T_slip = T.copy()
    T_slip[:3, 3] += shift
    # the slipped prediction alone gives a pose a square off
    pose = fp.pose_cams
    slipped = [o for o in fp.detector.predicted_corners_multi(
        [(imgs[c.name], c, j) for j, c in enumerate(pose)], T_slip, min_cos=0.15)
        if o is not None]
    init = fp.gpnp.estimate(slipped)
    assert init is not None
    assert np.linalg.norm(pose_error_base(init.T_base_platform, T)[3:]) > 0.1
    fp.last_pose, fp.prev_pose = T_slip.copy(), T_slip.copy()
    m, ex = fp.process(imgs)
    assert "conflict" in ex.lock_check
    assert "predicted-corners" not in ex.detection_modes.values()
    assert np.linalg.norm(pose_error_base(m.T_base_platform, T)[3:]) < 5e-3


def test_threaded_detection_equals_sequential(site):
    _, _, _, imgs = site
    names = sorted(imgs)
    frames = [imgs, {**imgs, names[1]: None}, imgs]  # a camera missing in one frame
    out = {}
    for threads in (1, 2):
        fp, m0 = _tracked(site, threads=threads)
        out[threads] = [m0] + [fp.process(f)[0] for f in frames]
        fp.close()
    for a, b in zip(out[1], out[2], strict=True):
        assert np.array_equal(a.T_base_platform, b.T_base_platform)
        assert np.array_equal(a.cov_pose, b.cov_pose)
        assert [d.n_corners for d in a.cameras] == [d.n_corners for d in b.cameras]
