"""perceive_set / measurements.csv / run_perception_bench / CLI on a small rendered set."""

from __future__ import annotations

import csv
import json
import shutil

import numpy as np
import pytest
import yaml

from cdpr_cli.main import main as cdpr_main
from cdpr_perception import synthetic as S
from cdpr_perception.bench import run_perception_bench
from cdpr_perception.perceive import (
    PerceptionError,
    csv_header,
    perceive_set,
    read_measurements_csv,
)
from cdpr_perception.pose_fusion import pose_error_base


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    out = tmp_path_factory.mktemp("perc") / "seq"
    S.write_sequence_set(out, n_frames=2, seed=3, pose_scale=0.5, stereo_scale=0.4)
    return out


def test_perceive_set_writes_readable_csv(seq, tmp_path):
    out = tmp_path / "m.csv"
    summary = perceive_set(seq, None, out, log=lambda s: None)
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
    r = run_perception_bench(seq)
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
    perceive_set(broken, None, tmp_path / "m.csv", log=msgs.append)
    meas = read_measurements_csv(tmp_path / "m.csv")
    assert meas[0].pose_valid and meas[1].pose_valid
    from cdpr_perception.perceive import iter_measurements

    diags = {fid: {d.camera: d.message for d in m.cameras}
             for fid, m, _ in iter_measurements(broken, None)}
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

    reader, cams, targets, robot, _ = open_set(seq, None)
    gt = DatasetReader(seq).groundtruth_platform()
    gtc = DatasetReader(seq).groundtruth_cables()
    fps = {m: FrameProcessor(cams, targets, robot,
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

    reader, cams, targets, robot, _ = open_set(seq, None)
    gtc = DatasetReader(seq).groundtruth_cables()
    frames = reader.frames()
    assert len(frames) == 2
    out = {}
    for threads in (1, 2):
        fp = FrameProcessor(cams, targets, robot,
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
