"""cdpr_calib.image_set: reads a hand-written set without cdpr_datasets (the
import direction of all modules is checked in tests/perception/test_dependency_direction.py)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

import cdpr_calib.image_set as image_set
import cdpr_datasets.dataset_io as dataset_io


def _hand_written_set(root: Path) -> None:
    """A two-camera sequence set written without DatasetWriter (cam01 misses frame 7)."""
    (root / "manifest.yaml").write_text("kind: sequence\ncameras: [cam00, cam01]\n")
    for cam, frames in (("cam00", [3, 7]), ("cam01", [3])):
        (root / cam / "data").mkdir(parents=True)
        rows = ["frame_id,timestamp_ns,filename"]
        for f in frames:
            img = np.full((4, 6), 10 * f, np.uint8)
            assert cv2.imwrite(str(root / cam / "data" / f"{f:06d}.png"), img)
            rows.append(f"{f},{1000 * f},{f:06d}.png")
        (root / cam / "data.csv").write_text("\n".join(rows) + "\n")
    (root / "groundtruth").mkdir()
    # 90 deg about z, position (1, 2, 3) m; quaternion written non-normalised (x2)
    q = 2 * np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    (root / "groundtruth" / "platform.csv").write_text(
        "frame_id,x,y,z,qw,qx,qy,qz\n3,1,2,3," + ",".join(str(float(x)) for x in q) + "\n"
    )


_CHILD = """
import json, sys
from cdpr_calib.image_set import DatasetReader
r = DatasetReader(sys.argv[1])
T = r.groundtruth_platform()[3]
print(json.dumps({
    "frames": r.frames(), "cam01": r.camera_frames("cam01"),
    "pixel": int(r.image("cam00", 7)[0, 0]), "ts": r.timestamp_ns("cam00", 7),
    "T": T.tolist(), "datasets_loaded": any(m.startswith("cdpr_datasets") for m in sys.modules),
}))
"""


def test_reader_reads_a_hand_written_set_without_cdpr_datasets(tmp_path: Path) -> None:
    _hand_written_set(tmp_path)
    cmd = [sys.executable, "-c", _CHILD, str(tmp_path)]
    out = subprocess.run(cmd, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout)
    assert got["frames"] == [3, 7]
    assert got["cam01"] == [3]
    assert got["pixel"] == 70 and got["ts"] == 7000
    T_expected = np.eye(4)
    T_expected[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    T_expected[:3, 3] = [1, 2, 3]
    np.testing.assert_allclose(got["T"], T_expected, atol=1e-12)
    assert not got["datasets_loaded"]


def test_dataset_io_re_exports_the_reader() -> None:
    for name in ("DatasetError", "DatasetReader", "ImageEntry", "CableTruth", "row_to_pose"):
        assert getattr(dataset_io, name) is getattr(image_set, name)
        assert name in dataset_io.__all__


def test_drawing_points_of_the_robot_file(tmp_path: Path) -> None:
    """The report's drawing points are read from robot.yaml without the servo's model; a
    missing or malformed file is a DatasetError naming it."""
    _hand_written_set(tmp_path)
    r = image_set.DatasetReader(tmp_path)
    with pytest.raises(image_set.DatasetError, match="has no robot.yaml"):
        r.drawing_points()
    A = [[-7.0, -5.5, 5.0], [7.0, -5.5, 5.0], [7.0, 5.5, 5.5]]
    cables = [{"A_base": a, "B_platform": [0.5, 0.5, 0.0]} for a in A]
    (tmp_path / "robot.yaml").write_text(yaml.safe_dump({"name": "x", "cables": cables}))
    np.testing.assert_array_equal(r.drawing_points(), A)
    for bad in ({"name": "x"}, {"cables": [{"A_base": [1.0, 2.0]}]},
                {"cables": [{"A_base": [1.0, 2.0, float("nan")]}]}):
        (tmp_path / "robot.yaml").write_text(yaml.safe_dump(bad))
        with pytest.raises(image_set.DatasetError, match="robot.yaml"):
            r.drawing_points()
