"""``cdpr refine`` on a small rendered sequence set, and the health monitor in the loop."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from cdpr_calib.camera_health import CameraHealthMonitor
from cdpr_calib.image_set import DatasetReader
from cdpr_calib.projection import K_dist_to_intrinsics
from cdpr_calib.rig_io import load_rig, save_rig
from cdpr_cli.main import main as cdpr_main
from cdpr_datasets import refine_bench as B
from cdpr_perception import synthetic as S
from cdpr_perception.camera_health_loop import apply_health
from cdpr_perception.measurement import CameraDiagnostics, Measurement
from cdpr_perception.pose_fusion import PoseFusion, pose_error_base
from cdpr_perception.target_detection import PlatformTarget

from .sequence_set import write_sequence_set


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    root = tmp_path_factory.mktemp("refine")
    out = write_sequence_set(root / "seq", n_frames=2, seed=1, pose_scale=0.5,
                             stereo_scale=0.1, step_m=0.05)
    rig = DatasetReader(out).rig()
    init = root / "init.yaml"
    save_rig(B.draw_rig(rig, B.calibration_cov(0.016, 0.5), np.random.default_rng(0)), init)
    return out, init


def _digest(p: Path) -> str:
    return hashlib.sha1(p.read_bytes()).hexdigest()


def test_cli_refine_writes_the_rig_and_a_summary_with_truth(seq, tmp_path, capsys) -> None:
    set_dir, init = seq
    before = _digest(init)
    out = tmp_path / "refined.yaml"
    assert cdpr_main(["refine", str(set_dir), "--init", str(init), "--out", str(out),
                      "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert _digest(init) == before  # input untouched
    refined = load_rig(out)
    r = summary["refinement"]
    assert r["refined_cameras"] == ["cam00", "cam01", "cam02", "cam03"]
    assert len(r["held_by_prior"]) == 8
    assert "base frame held by the prior" in refined.metadata["refinement"]["gauge"]
    for k in ("rig_before", "rig_after", "pose_before", "pose_after"):
        assert k in summary
    assert summary["pose_after"]["frames"] == 2
    # posterior never less certain than the prior
    for n in r["refined_cameras"]:
        c = r["cameras"][n]
        assert c["posterior_sigma_deg"] <= c["prior_sigma_deg"] * 1.0001
    # stereo cameras unchanged
    init_rig = load_rig(init)
    np.testing.assert_array_equal(refined.camera("cam05").T_base_cam,
                                  init_rig.camera("cam05").T_base_cam)


def test_cli_refine_bad_input_is_a_clear_error(seq, tmp_path, capsys) -> None:
    set_dir, init = seq
    out = tmp_path / "r.yaml"
    assert cdpr_main(["refine", str(tmp_path / "none"), "--init", str(init), "--out",
                      str(out)]) == 2
    assert "does not exist" in capsys.readouterr().err
    truth = DatasetReader(set_dir).rig()  # no covariances
    bare = tmp_path / "bare.yaml"
    save_rig(truth, bare)
    assert cdpr_main(["refine", str(set_dir), "--init", str(bare), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "cam00" in err and "cov_T_base_cam" in err
    assert not out.exists()


def test_apply_health_refuses_the_bumped_camera_and_marks_the_measurement() -> None:
    rig_true, targets, T_c = B.preset_site()
    pose = rig_true.by_role("pose")
    names = [c.name for c in pose]
    bumped = [B.perturb_camera(c, np.r_[np.radians(0.1) * c.T_base_cam[:3, 0], 0, 0, 0])
              if c.name == "cam01" else c for c in pose]
    mon = CameraHealthMonitor({c.name: {"T_base_cam": c.T_base_cam, "sigma_px": 0.08,
                                        "intrinsics": K_dist_to_intrinsics(c.K, c.dist)}
                               for c in pose})
    fu = PoseFusion(pose, sigma_px=0.08)
    tgt = S.target_from_platform(PlatformTarget.from_targets(targets))
    rng = np.random.default_rng(2)
    poses = B.sequence_poses(50, T_c, rng)
    flagged_at = None
    for f, T in enumerate(poses):
        obs = B.project_frames(bumped if f >= 40 else pose, tgt, [T], 0.08, rng)[0]
        fused = fu.fuse(obs, T)
        m = Measurement(f, fused.T_base_platform, fused.cov_pose,
                        cameras=[CameraDiagnostics(n) for n in names])
        st = apply_health(mon, names, fu, m, obs, f / 30.0, f)
        if st.degraded and flagged_at is None:
            flagged_at = f
            err_all = np.linalg.norm(pose_error_base(fused.T_base_platform, T)[3:])
            assert m.T_base_platform is not None
            err_kept = np.linalg.norm(pose_error_base(m.T_base_platform, T)[3:])
            assert m.degraded and m.degraded_cameras == ["cam01"]
            assert "excluded" in m.cameras[1].message
            assert err_kept < err_all
    assert flagged_at is not None and flagged_at - 40 <= 30


def test_cli_refine_uses_the_fixed_boards_seen_in_the_images(tmp_path, capsys) -> None:
    """A set whose pose images show a fixed floor board (the planner's what-if board under
    the workspace, at half resolution; the platform hides part of it): ``cdpr refine`` detects
    it in at least 3 of the 4 pose cameras, the base frame is observed, and the pose
    cameras' common motion is less uncertain than with the platform views alone."""
    from cdpr_datasets.site_presets import load_site_preset

    _, targets, _ = load_site_preset()
    set_dir = write_sequence_set(tmp_path / "seq", n_frames=2, seed=1, pose_scale=0.5,
                                 stereo_scale=0.1, step_m=0.05,
                                 targets=B.with_floor_board(targets), fixed_boards=True)
    rig = DatasetReader(set_dir).rig()
    init = tmp_path / "init.yaml"
    save_rig(B.draw_rig(rig, B.calibration_cov(0.016, 0.5), np.random.default_rng(0)), init)
    res = {}
    for key, extra in (("alone", ["--no-fixed-boards"]), ("fixed", [])):
        out = tmp_path / f"{key}.yaml"
        assert cdpr_main(["refine", str(set_dir), "--init", str(init), "--out", str(out),
                          "--json", *extra]) == 0
        res[key] = json.loads(capsys.readouterr().out)
    r = res["fixed"]["refinement"]
    seen = {c for c, b in r["fixed_boards"].items() if "floor4" in b}
    assert len(seen) >= 3 and seen <= {"cam00", "cam01", "cam02", "cam03"}, r["fixed_boards"]
    assert r["gauge_held_by_prior"] is None
    assert "observed through the fixed boards" in \
        load_rig(tmp_path / "fixed.yaml").metadata["refinement"]["gauge"]
    alone = res["alone"]["refinement"]["common_motion_sigma"]["trans_mm"]
    assert r["common_motion_sigma"]["trans_mm"] < 0.8 * alone
    assert res["alone"]["refinement"]["fixed_boards"] == {}
