"""Dataset layout: write a small set, read it back, refuse malformed and unsafe sets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cdpr_calib.camera_model import CameraModel
from cdpr_calib.rig_io import Rig
from cdpr_calib.targets import BoardSpec, FixedBoard, Targets
from cdpr_datasets.dataset_io import DatasetError, DatasetReader, DatasetWriter
from cdpr_servo.robot import load_robot, robot_to_dict


def _pose(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
    T[:3, 3] = rng.normal(size=3)
    return T


def _write(out: Path, **kw: bool) -> None:
    K = np.array([[50.0, 0, 31.5], [0, 50.0, 23.5], [0, 0, 1]])
    rig = Rig(
        [
            CameraModel(f"cam0{i}", "pose", None, "opencv", (64, 48), K, np.zeros(5), _pose(i))
            for i in range(2)
        ]
    )
    board = BoardSpec("b", "charuco", (4, 3), 0.1, 0.07, "DICT_5X5_1000")
    targets = Targets([board], [], [FixedBoard("b", _pose(5))])
    rng = np.random.default_rng(0)
    with DatasetWriter(out, "sequence", rig.names, **kw) as w:
        w.write_rig(rig)
        w.write_targets(targets)
        w.write_robot(robot_to_dict(load_robot("cogiro")))
        for f in range(3):
            for cam in rig.names:
                if cam == "cam01" and f == 1:
                    continue  # a missing frame
                w.add_image(cam, f, 1000 * f, rng.integers(0, 255, (48, 64), dtype=np.uint8))
            w.add_platform(f, _pose(10 + f))
            u = rng.normal(size=(8, 3))
            u /= np.linalg.norm(u, axis=1, keepdims=True)
            w.add_cables(f, u, np.full(8, 500.0 + f), np.full(8, 510.0), np.full(8, 9.0))
            w.add_board(f, "b", _pose(20 + f))
        w.set_manifest(generator={"name": "test", "seed": 0})


def test_round_trip(tmp_path: Path) -> None:
    out = tmp_path / "set"
    _write(out)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    r = DatasetReader(out)
    assert r.kind == "sequence"
    assert r.cameras == ["cam00", "cam01"]
    assert r.frames() == [0, 1, 2]
    assert r.camera_frames("cam01") == [0, 2]
    assert not r.has_image("cam01", 1)
    img = r.image("cam00", 2)
    assert img.shape == (48, 64) and img.dtype == np.uint8
    plat = r.groundtruth_platform()
    np.testing.assert_allclose(plat[1], _pose(11), atol=1e-12)
    cab = r.groundtruth_cables()
    assert cab[2].u_A_base.shape == (8, 3)
    np.testing.assert_allclose(cab[2].tension_A_N, 502.0)
    boards = r.groundtruth_boards()
    np.testing.assert_allclose(boards[0]["b"], _pose(20), atol=1e-12)
    assert r.rig().names == ["cam00", "cam01"]
    assert r.targets().board("b").squares == (4, 3)
    robot = load_robot(r.root / "robot.yaml")
    assert robot.name == "cogiro"
    np.testing.assert_array_equal(r.drawing_points(), robot.A_base)
    assert r.manifest["frame_count"] == 3


def test_refuses_existing_output_unless_overwrite(tmp_path: Path) -> None:
    out = tmp_path / "set"
    _write(out)
    with pytest.raises(DatasetError, match="exists"):
        _write(out)
    _write(out, overwrite=True)
    assert DatasetReader(out).frames() == [0, 1, 2]


def test_failure_leaves_nothing(tmp_path: Path) -> None:
    out = tmp_path / "set"
    with pytest.raises(RuntimeError):
        with DatasetWriter(out, "calibration", ["cam00"]) as w:
            w.add_image("cam00", 0, 0, np.zeros((4, 4), np.uint8))
            raise RuntimeError("disk full")
    assert list(tmp_path.iterdir()) == []


def test_refuses_filename_outside_set(tmp_path: Path) -> None:
    out = tmp_path / "set"
    _write(out)
    (tmp_path / "secret.png").write_bytes(b"x")
    csv = out / "cam00" / "data.csv"
    csv.write_text(csv.read_text() + "7,7000,../../../secret.png\n")
    with pytest.raises(DatasetError, match="outside the set"):
        DatasetReader(out)
    csv.write_text("frame_id,timestamp_ns,filename\n0,0,/etc/passwd\n")
    with pytest.raises(DatasetError, match="relative"):
        DatasetReader(out)


def test_malformed_files_are_named(tmp_path: Path) -> None:
    out = tmp_path / "set"
    _write(out)
    csv = out / "cam01" / "data.csv"
    csv.write_text("frame,ts,file\n")
    with pytest.raises(DatasetError, match=r"cam01/data.csv.*header"):
        DatasetReader(out)
    csv.write_text("frame_id,timestamp_ns,filename\nx,0,000000.png\n")
    with pytest.raises(DatasetError, match=r"line 2.*frame_id"):
        DatasetReader(out)
    csv.write_text("frame_id,timestamp_ns,filename\n5,0,000005.png\n")
    with pytest.raises(DatasetError, match="does not exist"):
        DatasetReader(out)
    csv.write_text("frame_id,timestamp_ns,filename\n0,0,000000.png\n")
    gt = out / "groundtruth" / "platform.csv"
    gt.write_text(gt.read_text().replace("\n1,", "\n1,nan_is_bad,", 1))
    r = DatasetReader(out)
    with pytest.raises(DatasetError, match="platform.csv"):
        r.groundtruth_platform()
    (out / "manifest.yaml").write_text("kind: movie\n")
    with pytest.raises(DatasetError, match="kind"):
        DatasetReader(out)


def test_png_encoding_is_lossless_and_smaller_than_zlib_level_1_on_noisy_images() -> None:
    """The sets' PNG settings on a noisy rendered-like image: the same pixels back, and no
    larger than OpenCV's level-1 encoding with its adaptive filters."""
    import cv2

    from cdpr_datasets.dataset_io import encode_png

    rng = np.random.default_rng(3)
    yy, xx = np.mgrid[0:240, 0:320]
    img = np.clip(90 + 60 * np.sin(xx / 17.0) * np.cos(yy / 23.0) + rng.normal(0, 2.5, xx.shape),
                  0, 255).astype(np.uint8)
    img[60:120, 80:200] = np.where((xx[60:120, 80:200] // 12 + yy[60:120, 80:200] // 12) % 2,
                                   230, 12)  # a checker patch: sharp edges
    png = encode_png(img)
    np.testing.assert_array_equal(cv2.imdecode(np.frombuffer(png, np.uint8),
                                               cv2.IMREAD_UNCHANGED), img)
    ok, old = cv2.imencode(".png", img, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    assert ok and len(png) <= len(old)
