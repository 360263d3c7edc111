"""Per-camera, per-frame trigger jitter (cdpr_datasets.trigger_jitter) against exact truth:
the draws, the carried board and the platform each camera sees, the set's sync_truth.yaml."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from cdpr_datasets.make_sets import (
    SEQUENCE_GAIN_PER_S,
    SEQUENCE_PERIOD_S,
    FramePlan,
    SetSpec,
    _render_chunk,
    _RenderContext,
    _RenderTask,
    decay_poses,
    make_set,
    sequence_plan,
    set_plans,
    sync_truth,
    wand_bursts,
)
from cdpr_datasets.render import NOISE_PRESETS
from cdpr_datasets.site_presets import CARRIED_BOARD, load_site_preset
from cdpr_datasets.trigger_jitter import capture_jitter_s, jitter_table
from cdpr_servo.robot import euler_xyz_deg_to_rotvec, load_robot

from .test_moving_wand import _plans


def test_jitter_is_seeded_per_frame_and_camera_with_the_stated_sigma() -> None:
    sigma = 2e-3
    draws = np.array([[capture_jitter_s(3, f, c, sigma) for c in range(4)] for f in range(500)])
    assert draws.std() == pytest.approx(sigma, rel=0.05)  # 2000 draws: 1.6 % standard error
    assert abs(draws.mean()) < 4 * sigma / np.sqrt(draws.size)
    assert abs(np.corrcoef(draws[:, 0], draws[:, 1])[0, 1]) < 0.15  # cameras independent
    assert capture_jitter_s(3, 7, 2, sigma) == capture_jitter_s(3, 7, 2, sigma)
    assert capture_jitter_s(4, 7, 2, sigma) != capture_jitter_s(3, 7, 2, sigma)
    assert capture_jitter_s(3, 7, 2, 0.0) == 0.0
    # a camera's draws do not depend on which other cameras the set renders
    full = jitter_table([0, 1, 2], ["cam00", "cam01"], {"cam00": 0, "cam01": 1}, 3, sigma)
    alone = jitter_table([0, 1, 2], ["cam01"], {"cam01": 1}, 3, sigma)
    assert alone["cam01"] == full["cam01"]


def test_moving_board_seen_at_each_cameras_jittered_capture_time() -> None:
    """With jitter, camera c sees frame k's board where a camera with the constant offset
    dt_c + j_ck would see it (another path through the same trajectory)."""
    sigma, dt = 3e-3, 0.01
    cams = {"cam00": 0, "cam01": 1}
    plans = wand_bursts(_plans() * 4, 20.0, {"cam01": dt}, 0, sigma, cams)
    for pl in plans:
        if not pl.boards:
            assert not pl.camera_boards
            continue
        for c, ci in cams.items():
            delay = (dt if c == "cam01" else 0.0) + capture_jitter_s(0, pl.frame_id, ci, sigma)
            ref = wand_bursts(_plans() * 4, 20.0, {c: delay}, 0)[pl.frame_id]
            np.testing.assert_allclose(pl.camera_boards[c][0][1], ref.camera_boards[c][0][1],
                                       atol=1e-12)  # fmt: skip
            # the truth stays at the time stamp
            np.testing.assert_allclose(pl.boards[0][1], ref.boards[0][1], atol=1e-12)
    # no jitter: unchanged from the offsets-only plans
    same = wand_bursts(_plans() * 4, 20.0, {"cam01": dt}, 0, 0.0, cams)
    base = wand_bursts(_plans() * 4, 20.0, {"cam01": dt}, 0)
    assert all(a.camera_boards.keys() == b.camera_boards.keys()
               for a, b in zip(same, base, strict=True))


def test_sequence_cameras_see_the_platform_at_their_capture_time() -> None:
    robot = load_robot("cogiro")
    sigma = 5e-3
    cams = {"cam00": 0, "cam03": 3}
    plans = sequence_plan(robot, 4, jitter_s=sigma, cam_index=cams, seed=1)
    T0 = robot.task_pose([0.0, 0.0, 0.0], np.zeros(3))
    T1 = robot.task_pose([2.0, 1.0, 1.0], euler_xyz_deg_to_rotvec([0.0, 10.0, 20.0]))
    plain = sequence_plan(robot, 4)
    for pl, ref in zip(plans, plain, strict=True):
        np.testing.assert_allclose(pl.T_base_platform, ref.T_base_platform, atol=1e-12)
        t = pl.frame_id * SEQUENCE_PERIOD_S
        for c, ci in cams.items():
            own = pl.camera_plans[c]
            j = capture_jitter_s(1, pl.frame_id, ci, sigma)
            (T_j,) = decay_poses(T0, T1, np.array([t + j]), SEQUENCE_GAIN_PER_S)
            np.testing.assert_allclose(own.T_base_platform, T_j, atol=1e-12)
            assert own.timestamp_ns == pl.timestamp_ns  # stamped at the trigger
            # the platform moves at up to 0.54 m/s: a few-ms jitter moves it by mm
            d = np.linalg.norm(own.T_base_platform[:3, 3] - pl.T_base_platform[:3, 3])
            assert d == pytest.approx(0.0, abs=0.6 * abs(j) + 1e-9)
    assert not plain[0].camera_plans
    with pytest.raises(ValueError, match="--poses"):
        sequence_plan(robot, 2, poses=[T0, T0], jitter_s=sigma, cam_index=cams)


def test_jitter_needs_something_that_moves() -> None:
    rig, targets, site = load_site_preset("cogiro-12")
    spec = SetSpec("cogiro", "calibration", 0, 4, 0.25, "clean", trigger_jitter_s=1e-3)
    with pytest.raises(ValueError, match="moving board"):
        set_plans(spec, load_robot("cogiro"), rig.scaled(0.25), targets, site)
    with pytest.raises(ValueError, match="20"):
        SetSpec(trigger_jitter_s=0.05).validate()


def test_sync_truth_lists_the_exact_jitter() -> None:
    spec = SetSpec("cogiro", "sequence", 2, 2, 0.05, "clean", trigger_jitter_s=2e-3)
    truth = sync_truth(spec, ["cam01", "cam04"], {"cam01": 1, "cam04": 4}, [0, 1])
    assert truth["frame_ids"] == [0, 1]
    assert truth["trigger_jitter_sigma_s"] == 2e-3
    assert truth["trigger_jitter_s"]["cam04"] == [capture_jitter_s(2, f, 4, 2e-3) for f in (0, 1)]
    assert truth["camera_time_offset_s"] == {"cam01": 0.0, "cam04": 0.0}
    assert "board_scale" not in truth and "trigger_jitter_s[camera][k]" in truth["convention"]
    cal = sync_truth(SetSpec(board_scale=1.01), ["cam01"], {"cam01": 1}, [0])
    assert "trigger_jitter_s" not in cal and cal["board_scale"][CARRIED_BOARD] == 1.01


def test_rendered_camera_sees_its_own_capture(tmp_path: Path) -> None:
    """The renderer draws a jittered camera's frame exactly as the frame at its capture time,
    and the set ships that jitter in sync_truth.yaml."""
    robot = load_robot("cogiro")
    rig_full, targets, site = load_site_preset("cogiro-12")
    rig = rig_full.scaled(0.1)
    ctx = _RenderContext("jitter-test", rig, targets, site, robot, NOISE_PRESETS["clean"], 0,
                         {c: i for i, c in enumerate(rig.names)})  # fmt: skip
    late = sequence_plan(robot, 3)[2]  # the platform 0.2 s later: far off in the image
    early = sequence_plan(robot, 1)[0]
    jittered = FramePlan(0, 0, early.T_base_platform, camera_plans={"cam00": replace(late,
                         frame_id=0, timestamp_ns=0)})  # fmt: skip
    (got,) = _render_chunk(ctx, _RenderTask("cam00", [jittered]))
    (want,) = _render_chunk(ctx, _RenderTask("cam00", [replace(late, frame_id=0,
                                                               timestamp_ns=0)]))
    (plain,) = _render_chunk(ctx, _RenderTask("cam00", [early]))
    assert got[2] == want[2] and got[2] != plain[2]
    spec = SetSpec("cogiro", "sequence", 2, 2, 0.05, "clean", cameras=["cam01"],
                   trigger_jitter_s=2e-3)
    out = make_set(spec, tmp_path / "s", jobs=1, progress=False)
    truth = yaml.safe_load((out / "sync_truth.yaml").read_text())
    ci = rig_full.names.index("cam01")
    assert truth["trigger_jitter_s"]["cam01"] == [capture_jitter_s(2, f, ci, 2e-3) for f in (0, 1)]
    manifest = yaml.safe_load((out / "manifest.yaml").read_text())
    assert manifest["generator"]["trigger_jitter_s"] == 2e-3
