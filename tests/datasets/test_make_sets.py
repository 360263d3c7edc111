"""Image sets end to end: layout, ground truth, determinism, CLI errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cdpr_cli.main import main
from cdpr_datasets.dataset_io import DatasetError, DatasetReader
from cdpr_datasets.make_sets import SetSpec, cable_truth, make_set, paper_task_poses
from cdpr_servo.robot import load_robot


def test_calibration_set(tmp_path: Path) -> None:
    out = make_set(SetSpec("cogiro", "calibration", 3, 6, 0.06, "nominal"), tmp_path / "cal",
                   jobs=2, progress=False)  # fmt: skip
    r = DatasetReader(out)
    assert r.kind == "calibration" and len(r.cameras) == 12
    assert r.frames() == list(range(6))
    img = r.image("cam00", 0)
    assert img.shape == (180, 246)
    boards = r.groundtruth_boards()
    notes = r.manifest["frame_notes"]
    wand_frames = [f for f, n in notes.items() if n.startswith("wand")]
    assert wand_frames and all("wand" in boards[f] for f in wand_frames)
    assert {"plat_top", "plat_px"} <= set(boards[0])
    assert r.rig().camera("cam04").pair == {"index": 0, "side": "left"}
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    # deterministic from the seed, whatever the number of jobs
    again = make_set(SetSpec("cogiro", "calibration", 3, 6, 0.06, "nominal"), tmp_path / "cal2",
                     jobs=1, progress=False)  # fmt: skip
    np.testing.assert_array_equal(DatasetReader(again).image("cam07", 4), r.image("cam07", 4))


def test_sequence_truth_is_the_cable_model(tmp_path: Path) -> None:
    out = make_set(SetSpec("cogiro", "sequence", 0, 3, 0.05, "clean"), tmp_path / "seq",
                   jobs=1, progress=False)  # fmt: skip
    r = DatasetReader(out)
    robot = load_robot("cogiro")
    poses = paper_task_poses(robot, 3)
    plat = r.groundtruth_platform()
    cables = r.groundtruth_cables()
    for f in r.frames():
        np.testing.assert_allclose(plat[f], poses[f], atol=1e-12)
        st = cable_truth(robot, poses[f])
        np.testing.assert_allclose(cables[f].u_A_base, st.u_A_base, atol=1e-12)
        np.testing.assert_allclose(cables[f].length_m, st.length_m, atol=1e-12)
        np.testing.assert_allclose(cables[f].tension_B_N, st.tension_B_N, atol=1e-9)
    assert r.timestamp_ns("cam03", 2) == 200_000_000
    set_robot = load_robot(r.root / "robot.yaml")
    assert set_robot.name == "cogiro"
    np.testing.assert_array_equal(r.drawing_points(), set_robot.A_base)


def test_cli_make_and_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "s"
    args = ["dataset", "make", "--kind", "sequence", "--frames", "2", "--resolution-scale",
            "0.04", "--noise", "clean", "--quiet", "--json", "--jobs", "1", str(out)]  # fmt: skip
    assert main(args) == 0
    assert json.loads(capsys.readouterr().out)["frames"] == 2
    assert main(args) == 2
    assert "exists" in capsys.readouterr().err
    assert main([*args[:-1], "--overwrite", str(out)]) == 0
    capsys.readouterr()
    assert main(["dataset", "make", "--preset", "mars", str(tmp_path / "x")]) == 2
    assert "unknown preset" in capsys.readouterr().err
    assert main(["dataset", "make", "--noise", "loud", str(tmp_path / "x")]) == 2
    capsys.readouterr()
    assert main(["dataset", "make", "--noise", "realistic", str(tmp_path / "x")]) == 2
    assert "'realistic' is now called 'nominal'" in capsys.readouterr().err
    assert main(["dataset", "make", "--frames", "0", str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x").exists()
    with pytest.raises(DatasetError):
        make_set(SetSpec("cogiro", "sequence", 0, 2, 0.04, "clean"), out, progress=False)
