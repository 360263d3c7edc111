"""The camera health monitor inside the frame processor (``ProcessorConfig.monitor_cameras``):
a bumped pose camera is left out of the pose and named in ``Measurement.degraded_cameras``."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cdpr_datasets import refine_bench as B
from cdpr_perception import synthetic as S
from cdpr_perception.frame_processor import FrameExtras, FrameProcessor, ProcessorConfig
from cdpr_perception.pose_fusion import pose_error_base
from cdpr_perception.target_detection import PlatformTarget
from cdpr_servo.robot import load_robot


@pytest.fixture(scope="module")
def site():
    rig, targets, T_c = B.preset_site()
    cams = [dataclasses.replace(c, dist=np.zeros(5)) for c in rig.cameras]
    return cams, targets, T_c


def test_monitor_is_off_by_default(site) -> None:
    cams, targets, _ = site
    assert FrameProcessor(cams, targets, None, ProcessorConfig(cables=False)).monitor is None


def test_a_bumped_camera_is_left_out_of_the_pose_and_reported(site) -> None:
    """Projection-only frames through the processor's monitor step (the fused pose and its
    corners as :meth:`FrameProcessor.process` hands them over): cam01 turns by 0.1 deg at
    frame 40 (about 3 px: the fusion's outlier rejection drops its corners, the monitor,
    which sees every detected corner, reports it)."""
    cams, targets, T_c = site
    fp = FrameProcessor(cams, targets, None, ProcessorConfig(cables=False, sigma_px=0.08,
                                                            monitor_cameras=True))
    pose = [c for c in cams if c.role == "pose"]
    names = [c.name for c in pose]
    bumped = [B.perturb_camera(c, np.r_[np.radians(0.1) * c.T_base_cam[:3, 0], 0, 0, 0])
              if c.name == "cam01" else c for c in pose]
    tgt = S.target_from_platform(PlatformTarget.from_targets(targets))
    rng = np.random.default_rng(4)
    flagged = None
    for f, T in enumerate(B.sequence_poses(60, T_c, rng)):
        obs = B.project_frames(bumped if f >= 40 else pose, tgt, [T], 0.08, rng)[0]
        fused = fp.fusion.fuse(obs, T)
        ex = FrameExtras(fused_corners=fused.inliers, detected_corners=obs)
        T_m, cov, excluded = fp.monitor_frame(fused.T_base_platform, fused.cov_pose, ex,
                                              int(f * 1e9 / 30))
        if f < 40:
            assert excluded == [], f
        elif excluded and flagged is None:
            flagged = f
            assert excluded == ["cam01"] and T_m is not None and cov is not None
            assert all(names[o.cam_index] != "cam01" for o in ex.fused_corners)
            # the fusion's own rejection had dropped the moved camera's corners already:
            # only the monitor, fed every detected corner, reports it
            assert all(names[o.cam_index] != "cam01" for o in fused.inliers)
            e_all = np.linalg.norm(pose_error_base(fused.T_base_platform, T)[3:])
            assert np.linalg.norm(pose_error_base(T_m, T)[3:]) <= e_all + 1e-9
            assert "health" in ex.cpu_s and ex.health.degraded
    assert flagged is not None and flagged - 40 <= 30


def test_process_runs_the_monitor_on_a_rendered_frame(site) -> None:
    cams, targets, _ = site
    cams = [c.scaled(0.5) if c.role == "pose" else c for c in cams]
    T = load_robot("cogiro").home_T_base_platform.copy()
    T[:3, 3] += [0.2, -0.1, 0.3]
    imgs = {c.name: S.render_platform_boards(c, targets, T, rng=np.random.default_rng(i))
            for i, c in enumerate(cams) if c.role == "pose"}
    fp = FrameProcessor(cams, targets, None, ProcessorConfig(cables=False,
                                                            monitor_cameras=True))
    m, ex = fp.process(imgs, 10)
    assert m.pose_valid and not m.degraded and ex.health is not None
    assert "health" in ex.cpu_s and ex.cpu_s["total"] >= ex.cpu_s["health"]


@pytest.mark.slow
def test_cli_perceive_monitor_cameras_reports_no_degraded_frame_on_an_unmoved_rig(
        tmp_path, capsys) -> None:
    import json

    from cdpr_cli.main import main as cdpr_main

    from .sequence_set import write_sequence_set

    seq = write_sequence_set(tmp_path / "seq", n_frames=2, seed=3, pose_scale=0.5,
                             stereo_scale=0.1)
    rc = cdpr_main(["perceive", str(seq), "--out", str(tmp_path / "m.csv"), "--robot",
                    "cogiro", "--monitor-cameras", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["poses"] == 2 and out["degraded_frames"] == []


def test_online_refinement_in_the_loop_swaps_the_refined_rig_into_the_pose(site) -> None:
    """Rendered half-resolution frames of a rig whose pose cameras carry a short
    calibration's error: the background refinement (every 8 frames over the last 8) is
    swapped into the processor's pose cameras, which then point closer to the truth."""
    cams, targets, T_c = site
    true_pose = [c.scaled(0.5) for c in cams if c.role == "pose"]
    rng = np.random.default_rng(3)
    cov = B.calibration_cov(0.016, 0.5)
    drawn = [dataclasses.replace(B.perturb_camera(c, np.linalg.cholesky(cov)
                                                  @ rng.normal(size=6)), cov_T_base_cam=cov)
             for c in true_pose]
    fp = FrameProcessor(drawn, targets, None, ProcessorConfig(
        cables=False, online_refine_every=8, online_refine_window=8, online_refine_stride=1))
    try:
        for f, T in enumerate(B.sequence_poses(8, T_c, rng)):
            imgs = {c.name: S.render_platform_boards(c, targets, T,
                                                     rng=np.random.default_rng(f * 10 + i))
                    for i, c in enumerate(true_pose)}
            m, ex = fp.process(imgs, f)
            assert m.pose_valid and "online_refine" in ex.cpu_s
        assert fp.online.wait() or fp.online.version == 1
        fp.process(imgs, 99)  # the next frame picks up the refined rig
    finally:
        fp.close()
    assert fp.online.version == 1 and not fp.online.errors

    def rot_err(cs) -> float:
        return float(np.median([np.degrees(np.linalg.norm(pose_error_base(
            c.T_base_cam, t.T_base_cam)[:3])) for c, t in zip(cs, true_pose, strict=True)]))

    assert [c.name for c in fp.pose_cams] == [c.name for c in true_pose]
    assert fp.pose_cams[0] is not drawn[0]
    assert rot_err(fp.pose_cams) < 0.6 * rot_err(drawn), (rot_err(fp.pose_cams), rot_err(drawn))


def test_online_refinement_needs_the_rig_covariances(site) -> None:
    cams, targets, _ = site
    bare = [dataclasses.replace(c, cov_T_base_cam=None) for c in cams]
    with pytest.raises(ValueError, match="cov_T_base_cam"):
        FrameProcessor(bare, targets, None, ProcessorConfig(cables=False,
                                                            online_refine_every=10))
