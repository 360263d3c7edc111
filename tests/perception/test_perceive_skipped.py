"""``cdpr perceive`` names every image it skips (camera, frame, file, why) on stderr and in
``measurements.csv``, and still measures the pose without it; it reads recordings of other
layouts (here EuRoC) with ``--rig`` and ``--targets``."""

from __future__ import annotations

import csv
import shutil

import cv2
import numpy as np
import pytest

from cdpr_calib.image_set import DatasetReader
from cdpr_cli.main import main
from cdpr_datasets.recording_formats import write_euroc
from cdpr_perception.perceive import perceive_set, read_measurements_csv
from cdpr_servo.perception_cable_prior import priors_of_set
from tests.shared_sets import shared_set

from .sequence_set import write_sequence_set


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    return shared_set(tmp_path_factory, write_sequence_set, n_frames=2, seed=3, pose_scale=0.5,
                      stereo_scale=0.4)[0]


def test_truncated_and_wrong_size_images_are_named(seq, tmp_path, capsys) -> None:
    broken = tmp_path / "broken"
    shutil.copytree(seq, broken)
    png = broken / "cam03" / "data" / "000000.png"
    png.write_bytes(png.read_bytes()[: png.stat().st_size // 2])  # truncated PNG
    small = broken / "cam01" / "data" / "000001.png"
    img = cv2.imread(str(small), cv2.IMREAD_GRAYSCALE)
    h, w = img.shape
    cv2.imwrite(str(small), cv2.resize(img, (w // 2, h // 2)))
    msgs: list[str] = []
    out = tmp_path / "m.csv"
    summary = perceive_set(broken, None, out, log=msgs.append, priors=priors_of_set(broken))
    skipped = summary["skipped_images"]
    assert len(skipped) == 2, skipped
    assert skipped[0].startswith("cam03 frame 0: skipped image ") and str(png) in skipped[0]
    assert "cannot decode" in skipped[0]
    assert skipped[1].startswith("cam01 frame 1: skipped image ") and str(small) in skipped[1]
    assert f"it is {w // 2}x{h // 2} px, the rig says {w}x{h}" in skipped[1]
    assert all(any(s in m for m in msgs) for s in skipped)  # logged
    with open(out) as f:
        rows = list(csv.DictReader(f))
    assert rows[0]["skipped_images"] == skipped[0] and rows[1]["skipped_images"] == skipped[1]
    meas = read_measurements_csv(out)
    assert meas[0].pose_valid and meas[1].pose_valid  # degraded, not lost
    # the command line says it on stderr
    assert main(["perceive", str(broken), "--out", str(tmp_path / "m2.csv"), "--jobs", "1"]) == 0
    err = capsys.readouterr().err
    assert "cam03 frame 0: skipped image" in err and "cam01 frame 1: skipped image" in err


def test_perceive_reads_a_euroc_recording(seq, tmp_path) -> None:
    src = write_euroc(DatasetReader(seq), tmp_path / "euroc")
    ref = tmp_path / "ref.csv"
    perceive_set(seq, None, ref, log=lambda s: None)
    got = tmp_path / "got.csv"
    s = perceive_set(src, seq / "rig.yaml", got, log=lambda s: None,
                     targets_path=seq / "targets.yaml")
    assert s["recording"]["format"] == "euroc" and s["poses"] == 2
    a, b = read_measurements_csv(ref), read_measurements_csv(got)
    for fid in a:
        assert a[fid].T_base_platform is not None and b[fid].T_base_platform is not None
        np.testing.assert_allclose(b[fid].T_base_platform, a[fid].T_base_platform, atol=1e-12)


def test_cli_perceive_recording_with_robot_option(seq, tmp_path, capsys) -> None:
    import json

    src = write_euroc(DatasetReader(seq), tmp_path / "euroc")
    base = ["perceive", str(src), "--rig", str(seq / "rig.yaml"), "--targets",
            str(seq / "targets.yaml"), "--json", "--jobs", "1"]
    assert main([*base, "--out", str(tmp_path / "a.csv")]) == 0
    no_robot = json.loads(capsys.readouterr().out)
    assert no_robot["cable_tangents"] == 0  # the EuRoC folder has no robot.yaml
    assert main([*base, "--robot", str(seq / "robot.yaml"), "--out", str(tmp_path / "b.csv")]) == 0
    with_robot = json.loads(capsys.readouterr().out)
    assert with_robot["cable_tangents"] >= 12 and with_robot["poses"] == 2
    assert main([*base, "--robot", str(tmp_path / "none.yaml"), "--out",
                 str(tmp_path / "c.csv")]) == 2
    assert "none.yaml" in capsys.readouterr().err
