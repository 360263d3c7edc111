"""Write an image set of the project's layout in the other input formats of ``cdpr calibrate``:
EuRoC/ASL, image folders, videos (FFV1, lossless), ROS 1 bag, ROS 2 bag (sqlite3), MCAP, and
OpenCV detections files. Used to test that every reader gives the same frames (and so the same
calibration), and to make example recordings.

Images are written as they are (8-bit grey); bag images as ``sensor_msgs/Image`` in the
chosen encoding or ``sensor_msgs/CompressedImage`` (PNG), stamped with the set's timestamps.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from cdpr_calib.image_set import DatasetReader

BAG_KINDS = ("rosbag1", "rosbag2", "mcap")
VIDEO_FOURCC = "FFV1"
"""Lossless codec of OpenCV's wheel that reads back bit-exactly (also 'png ' in .avi)."""


def write_euroc(reader: DatasetReader, out: Path) -> Path:
    """``out/mav0/<camera>/data.csv`` (``#timestamp [ns],filename``), ``data/<ns>.png`` and
    ``sensor.yaml`` per camera, as the ASL tools write them; returns ``out``."""
    rig = reader.rig() if reader.has("rig.yaml") else None
    for cam in reader.cameras:
        d = out / "mav0" / cam
        (d / "data").mkdir(parents=True, exist_ok=True)
        lines = ["#timestamp [ns],filename"]
        for f in reader.camera_frames(cam):
            e = reader.entry(cam, f)
            name = f"{e.timestamp_ns}.png"
            (d / "data" / name).write_bytes(e.path.read_bytes())
            lines.append(f"{e.timestamp_ns},{name}")
        (d / "data.csv").write_text("\n".join(lines) + "\n")
        h, w = reader.image(cam, reader.camera_frames(cam)[0]).shape
        sensor: dict[str, Any] = {
            "sensor_type": "camera", "comment": f"{cam} (written by cdpr)",
            "T_BS": {"cols": 4, "rows": 4, "data": np.eye(4).ravel().tolist()},
            "rate_hz": 20, "resolution": [int(w), int(h)], "camera_model": "pinhole",
        }
        if rig is not None and cam in rig.names:
            c = rig.camera(cam)
            sensor["intrinsics"] = [float(c.K[0, 0]), float(c.K[1, 1]), float(c.K[0, 2]),
                                    float(c.K[1, 2])]
            sensor["distortion_model"] = "radial-tangential"
            sensor["distortion_coefficients"] = [float(v) for v in np.ravel(c.dist)[:4]]
        (d / "sensor.yaml").write_text("%YAML:1.0\n" + yaml.safe_dump(sensor, sort_keys=False))
    return out


def write_folders(reader: DatasetReader, out: Path) -> Path:
    """``out/<camera>/<timestamp_ns>.png``; returns ``out``."""
    for cam in reader.cameras:
        (out / cam).mkdir(parents=True, exist_ok=True)
        for f in reader.camera_frames(cam):
            e = reader.entry(cam, f)
            (out / cam / f"{e.timestamp_ns}.png").write_bytes(e.path.read_bytes())
    return out


def write_videos(reader: DatasetReader, out: Path, fps: float = 10.0,
                 fourcc: str = VIDEO_FOURCC, suffix: str = ".mkv") -> Path:
    """``out/<camera><suffix>``, one frame per image in frame order; returns ``out``.

    The decoder's timestamps are ``i / fps``: all cameras must have every frame (a missing
    frame would shift the later ones), which is checked.
    """
    frames = reader.frames()
    out.mkdir(parents=True, exist_ok=True)
    for cam in reader.cameras:
        if reader.camera_frames(cam) != frames:
            raise ValueError(f"camera {cam} lacks frames: a video cannot hold the gaps")
        first = reader.image(cam, frames[0])
        h, w = first.shape
        vw = cv2.VideoWriter(str(out / f"{cam}{suffix}"), cv2.VideoWriter.fourcc(*fourcc), fps,
                             (w, h), isColor=False)
        if not vw.isOpened():
            raise RuntimeError(f"OpenCV cannot write {fourcc} into {suffix}")
        for f in frames:
            vw.write(reader.image(cam, f))
        vw.release()
    return out


def _image_msg(ts: Any, ros1: bool, gray: np.ndarray, stamp_ns: int, frame: str,
               encoding: str) -> Any:
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    t = ts.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
    header_t = ts.types["std_msgs/msg/Header"]
    header = header_t(seq=0, stamp=t, frame_id=frame) if ros1 else \
        header_t(stamp=t, frame_id=frame)
    if encoding == "png":
        ok, buf = cv2.imencode(".png", gray)
        assert ok
        return ts.types["sensor_msgs/msg/CompressedImage"](header=header, format="mono8; png",
                                                           data=buf.ravel())
    h, w = gray.shape
    if encoding == "mono8":
        data, step = gray, w
    elif encoding in ("bgr8", "rgb8"):
        data, step = np.repeat(gray[..., None], 3, axis=2), 3 * w
    elif encoding == "mono16":
        data, step = (gray.astype("<u2") * 256).view(np.uint8), 2 * w
    elif encoding.startswith("bayer_"):
        data, step = gray, w  # a grey scene: every Bayer site holds the same value
    else:
        raise ValueError(f"cannot write encoding {encoding!r}")
    return ts.types["sensor_msgs/msg/Image"](
        header=header, height=h, width=w, encoding=encoding, is_bigendian=0, step=step,
        data=np.ascontiguousarray(data).ravel())


def write_bag(reader: DatasetReader, out: Path, kind: str = "rosbag1",
              encoding: str = "mono8", topic: str = "/{camera}/image_raw") -> Path:
    """The set as a bag: ``kind`` ``rosbag1`` (``out`` a ``.bag`` file), ``rosbag2``
    (``out`` a folder, sqlite3) or ``mcap`` (a ROS 2 bag folder with MCAP storage; the
    returned path is its ``.mcap`` file). One topic per camera; ``encoding`` one of mono8,
    bgr8, rgb8, mono16, bayer_rggb8 or png (CompressedImage)."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.typesys import Stores, get_typestore

    if kind not in BAG_KINDS:
        raise ValueError(f"kind must be one of {BAG_KINDS}")
    ros1 = kind == "rosbag1"
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    msgtype = "sensor_msgs/msg/CompressedImage" if encoding == "png" else "sensor_msgs/msg/Image"
    writer: Any = (Writer1(out) if ros1 else
                   Writer2(out, version=9, storage_plugin=StoragePlugin.MCAP if kind == "mcap"
                           else StoragePlugin.SQLITE3))
    events = sorted((reader.timestamp_ns(c, f), i, c, f) for i, c in enumerate(reader.cameras)
                    for f in reader.camera_frames(c))
    with writer:
        conns = {c: writer.add_connection(topic.format(camera=c), msgtype, typestore=ts)
                 for c in reader.cameras}
        for t, _, c, f in events:
            msg = _image_msg(ts, ros1, reader.image(c, f), t, c, encoding)
            raw = ts.serialize_ros1(msg, msgtype) if ros1 else ts.serialize_cdr(msg, msgtype)
            writer.write(conns[c], int(t), raw)
    if kind == "mcap":
        return next(out.glob("*.mcap"))
    return out


def write_detections_files(set_dir: Path, targets_path: Path, out: Path,
                           cache_dir: Path | None = None) -> Path:
    """Detect the boards of the set (``cdpr_calib.detect``) and write them as OpenCV
    detections files (:mod:`cdpr_calib.detections_io`); returns ``out``."""
    from cdpr_calib.detect import detect_images
    from cdpr_calib.detections_io import write_detections
    from cdpr_calib.targets import load_targets

    reader = DatasetReader(set_dir)
    targets = load_targets(targets_path)
    images = [(c, f, reader.entry(c, f).path) for c in reader.cameras
              for f in reader.camera_frames(c)]
    dets = detect_images(images, targets, None, cache_dir, 1)
    sizes = {c: reader.image(c, reader.camera_frames(c)[0]).shape[::-1] for c in reader.cameras}
    write_detections(dets, targets, out, {c: (int(w), int(h)) for c, (w, h) in sizes.items()})
    return out


def write_all_formats(set_dir: Path, out: Path, cache_dir: Path | None = None
                      ) -> dict[str, Path]:
    """The set in every input format under ``out``: ``{format name: SOURCE path}``."""
    reader = DatasetReader(set_dir)
    out.mkdir(parents=True, exist_ok=True)
    return {
        "project": Path(set_dir),
        "euroc": write_euroc(reader, out / "euroc"),
        "folders": write_folders(reader, out / "folders"),
        "video_ffv1": write_videos(reader, out / "video"),
        "rosbag1": write_bag(reader, out / "set.bag", "rosbag1"),
        "rosbag2": write_bag(reader, out / "rosbag2", "rosbag2"),
        "mcap": write_bag(reader, out / "mcap", "mcap"),
        "detections": write_detections_files(Path(set_dir), Path(set_dir) / "targets.yaml",
                                              out / "detections", cache_dir),
    }
