"""perceive_set / measurements.csv / run_perception_bench / CLI on a small rendered set."""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest
import yaml

from cdpr_cli.main import main as cdpr_main
from cdpr_perception.bench import run_perception_bench
from cdpr_perception.perceive import (
    PerceptionError,
    csv_header,
    perceive_set,
    read_measurements_csv,
)
from cdpr_perception.pose_fusion import pose_error_base
from cdpr_servo.perception_cable_prior import RobotCablePrior, priors_of_set
from cdpr_servo.robot import load_robot
from tests.shared_sets import shared_set

from .sequence_set import write_sequence_set


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    return shared_set(tmp_path_factory, write_sequence_set, n_frames=2, seed=3, pose_scale=0.5,
                      stereo_scale=0.4)[0]


def test_perceive_set_writes_readable_csv(seq, tmp_path):
    out = tmp_path / "m.csv"
    summary = perceive_set(seq, None, out, log=lambda s: None, priors=priors_of_set(seq))
    assert summary["frames"] == 2 and summary["poses"] == 2
    assert summary["cable_tangents"] >= 12
    with open(out) as f:
        header = next(csv.reader(f))
    assert header == csv_header(8)
    meas = read_measurements_csv(out)
    from cdpr_datasets.dataset_io import DatasetReader

    gt = DatasetReader(seq).groundtruth_platform()
    gtc = DatasetReader(seq).groundtruth_cables()
    for fid, m in meas.items():
        e = pose_error_base(m.T_base_platform, gt[fid])
        assert np.linalg.norm(e[3:]) < 5e-3
        assert np.all(np.linalg.eigvalsh(m.cov_pose) > 0)
        for i, c in enumerate(m.cables):
            if c.u_A_base is not None:
                ang = np.degrees(np.arccos(np.clip(c.u_A_base @ gtc[fid].u_A_base[i], -1, 1)))
                assert ang < 0.05, (fid, i)


def test_bench_keys_and_baselines(seq):
    r = run_perception_bench(seq, priors=priors_of_set(seq))
    for k in ["pose_trans_err_mm_mean", "pose_trans_err_mm_median", "pose_trans_err_mm_p95",
              "pose_rot_err_deg_mean", "tangent_err_deg_mean", "tangent_err_deg_p95",
              "pose_detect_rate", "tangent_detect_rate", "latency_ms_mean", "latency_ms_p95",
              "cold_latency_ms", "pose_nees_mean", "single_cam_pose_trans_err_mm_mean",
              "gpnp_pose_trans_err_mm_mean", "line_tangent_err_deg_mean",
              "time_detection_ms_mean", "time_cables_ms_mean"]:
        assert r[k] is not None, k
    assert r["pose_detect_rate"] == 1.0
    assert r["pose_trans_err_mm_mean"] < r["single_cam_pose_trans_err_mm_mean"]
    assert r["tangent_err_deg_mean"] * 2 < r["line_tangent_err_deg_mean"]


def test_cli_perceive_and_bench(seq, tmp_path, capsys):
    out = tmp_path / "cli.csv"
    assert cdpr_main(["perceive", str(seq), "--rig", str(seq / "rig.yaml"), "--out", str(out),
                      "--json", "--jobs", "2"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["frames"] == 2 and got["poses"] == 2 and got["cable_tangents"] >= 12
    assert out.is_file()
    assert cdpr_main(["bench", "perception", str(seq), "--json", "--max-frames", "1"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["frames"] == 1 and "pose_trans_err_mm_mean" in got


def test_rig_not_matching_set(seq, tmp_path, capsys):
    rig = yaml.safe_load((seq / "rig.yaml").read_text())
    for c in rig["cameras"]:
        c["name"] = "x" + c["name"]
    bad = tmp_path / "bad_rig.yaml"
    bad.write_text(yaml.safe_dump(rig))
    with pytest.raises(PerceptionError, match="no pose camera in common"):
        perceive_set(seq, bad, tmp_path / "m.csv", log=lambda s: None)
    assert cdpr_main(["perceive", str(seq), "--rig", str(bad), "--out",
                      str(tmp_path / "m.csv")]) == 2
    assert "does not match" in capsys.readouterr().err
    assert not (tmp_path / "m.csv").exists()


def test_missing_and_corrupt_images(seq, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(seq, broken)
    (broken / "cam00" / "data" / "000000.png").write_bytes(b"not a png")
    rows = (broken / "cam01" / "data.csv").read_text().splitlines()
    (broken / "cam01" / "data.csv").write_text("\n".join(rows[:-1]) + "\n")  # drop frame 1
    (broken / "cam01" / "data" / "000001.png").unlink()
    msgs = []
    perceive_set(broken, None, tmp_path / "m.csv", log=msgs.append, priors=priors_of_set(broken))
    meas = read_measurements_csv(tmp_path / "m.csv")
    assert meas[0].pose_valid and meas[1].pose_valid
    from cdpr_perception.perceive import iter_measurements

    diags = {fid: {d.camera: d.message for d in m.cameras}
             for fid, m, _ in iter_measurements(broken, None, priors=priors_of_set(broken))}
    assert "cannot decode" in diags[0]["cam00"]
    assert diags[1]["cam01"] == "missing image"


def test_bench_without_ground_truth_is_a_clear_error(seq, tmp_path, capsys):
    no_gt = tmp_path / "no_gt"
    shutil.copytree(seq, no_gt)
    (no_gt / "groundtruth" / "platform.csv").unlink()
    with pytest.raises(PerceptionError, match="ground truth"):
        run_perception_bench(no_gt)
    assert cdpr_main(["bench", "perception", str(no_gt), "--json"]) == 2
    assert "platform.csv" in capsys.readouterr().err


def test_sparse_cable_path_agrees_with_full_path_on_rendered_set(seq):
    """Both cable paths on the same rendered frame sets at the true pose: each within 0.05 deg
    of the truth and within 0.02 deg of each other."""
    from cdpr_datasets.dataset_io import DatasetReader
    from cdpr_perception.cable_tangent import TangentConfig
    from cdpr_perception.frame_processor import FrameProcessor, ProcessorConfig
    from cdpr_perception.perceive import load_frame, open_set

    reader, cams, targets, _ = open_set(seq, None)
    prior = RobotCablePrior(load_robot(seq / "robot.yaml"))
    gt = DatasetReader(seq).groundtruth_platform()
    gtc = DatasetReader(seq).groundtruth_cables()
    fps = {m: FrameProcessor(cams, targets, prior,
                             ProcessorConfig(tangent=TangentConfig(method=m)))
           for m in ("sparse", "full")}
    n_both = 0
    for fid in reader.frames():
        imgs, _, _ = load_frame(reader, cams, fid)
        obs = {m: fp.measure_cables(imgs, gt[fid])[0] for m, fp in fps.items()}
        for i, (a, b) in enumerate(zip(obs["sparse"], obs["full"], strict=True)):
            assert (a.u_A_base is None) == (b.u_A_base is None), (fid, i, a.reason, b.reason)
            if a.u_A_base is None:
                continue
            n_both += 1
            truth = gtc[fid].u_A_base[i]
            for u in (a.u_A_base, b.u_A_base):
                assert np.degrees(np.arccos(np.clip(u @ truth, -1, 1))) < 0.05, (fid, i)
            assert np.degrees(np.arccos(np.clip(a.u_A_base @ b.u_A_base, -1, 1))) < 0.02
    assert n_both >= 12


def test_cables_at_the_predicted_pose_match_those_at_the_estimated_pose(seq):
    """With worker threads the second frame's cables are measured concurrently with the pose,
    around the pose predicted from the first frame (5 cm off here: the re-measurement
    threshold is lifted): same tangents (within 0.005 deg, about the tangents' noise on these
    0.4-scale images) as the sequential processor's, measured around the estimated pose."""
    from cdpr_datasets.dataset_io import DatasetReader
    from cdpr_perception.frame_processor import FrameProcessor, ProcessorConfig
    from cdpr_perception.perceive import load_frame, open_set

    reader, cams, targets, _ = open_set(seq, None)
    prior = RobotCablePrior(load_robot(seq / "robot.yaml"))
    gtc = DatasetReader(seq).groundtruth_cables()
    frames = reader.frames()
    assert len(frames) == 2
    out = {}
    for threads in (1, 2):
        fp = FrameProcessor(cams, targets, prior,
                            ProcessorConfig(threads=threads, cable_repredict_m=1.0))
        for fid in frames:
            m, ex = fp.process(load_frame(reader, cams, fid)[0])
        fp.close()
        out[threads] = m.cables
    moved = np.linalg.norm(np.diff([DatasetReader(seq).groundtruth_platform()[f][:3, 3]
                                    for f in frames], axis=0))
    assert moved > 1e-3  # the prediction (the first frame's pose) is off by the motion
    n = 0
    for i, (a, b) in enumerate(zip(out[1], out[2], strict=True)):
        assert (a.u_A_base is None) == (b.u_A_base is None), i
        if a.u_A_base is None:
            continue
        n += 1
        assert np.degrees(np.arccos(np.clip(a.u_A_base @ b.u_A_base, -1, 1))) < 0.005, i
        truth = gtc[frames[1]].u_A_base[i]
        assert np.degrees(np.arccos(np.clip(b.u_A_base @ truth, -1, 1))) < 0.05, i
    assert n >= 6


def test_cli_without_or_with_a_bad_robot_file_measures_the_pose_only(seq, tmp_path, capsys):
    """The CLI builds the cable prior from the set's robot.yaml; without one, or with one that
    does not load, the cables are disabled with a warning naming why."""
    no_robot = tmp_path / "no_robot"
    shutil.copytree(seq, no_robot)
    (no_robot / "robot.yaml").unlink()
    out = tmp_path / "a.csv"
    assert cdpr_main(["perceive", str(no_robot), "--out", str(out), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["poses"] == 2 and got["cables"] == 0 and got["cable_tangents"] == 0
    assert got["warnings"] == [f"{no_robot} has no robot.yaml: cable tangents disabled"]
    with open(out) as f:
        assert next(csv.reader(f)) == csv_header(0)
    (no_robot / "robot.yaml").write_text("name: broken\n")
    assert cdpr_main(["bench", "perception", str(no_robot), "--json", "--max-frames", "1"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["tangent_err_deg_mean"] is None and got["pose_trans_err_mm_mean"] is not None
    (w,) = got["warnings"]
    assert str(no_robot / "robot.yaml") in w and w.endswith(": cable tangents disabled")


def test_cables_where_the_prior_cannot_predict_them_are_reported(seq):
    """A pose where the robot's cable prior raises (no tension distribution far outside the
    workspace): every cable is reported as not measured with the model's message, the pose
    camera path is unaffected and the processor's own copy of the prior is used."""
    from cdpr_perception.frame_processor import FrameProcessor, ProcessorConfig
    from cdpr_perception.perceive import load_frame, open_set

    reader, cams, targets, _ = open_set(seq, None)
    robot = load_robot(seq / "robot.yaml")
    prior = RobotCablePrior(robot)
    fp = FrameProcessor(cams, targets, prior, ProcessorConfig())
    assert fp.cable_prior is not prior
    imgs, _, _ = load_frame(reader, cams, reader.frames()[0])
    T_far = robot.task_pose([6.5, 0.0, -1.0], [0.0, 0.0, 0.0])
    obs, diags = fp.measure_cables(imgs, T_far)
    assert len(obs) == robot.n_cables and diags == []
    for o in obs:
        assert o.u_A_base is None
        assert o.reason.startswith("cable model failed at this pose:")
        assert "position (6.500" in o.reason
