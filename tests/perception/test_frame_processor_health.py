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
