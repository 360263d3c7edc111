"""One video file per camera (``cv2.VideoCapture``), decoded into 8-bit grey PNG frames.

The camera is named by the file's stem (``cam03.mkv`` -> ``cam03``); an image's timestamp is
the decoder's position (``CAP_PROP_POS_MSEC``) in ns, so the videos' starts are taken as
simultaneous (give ``--sync index`` for triggered cameras). A video whose decoder stops before
the frame count of its header is reported as truncated (file, frames read, frames declared);
the frames read are kept.

For exact results record with a lossless codec: OpenCV's wheel writes and reads back FFV1
(``.mkv``/``.avi``) and PNG-in-AVI bit-exactly; MJPG and H.264 are lossy.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from .atomic_io import write_bytes_atomic, write_text_atomic
from .image_set import DatasetError
from .recordings import VIDEO_SUFFIXES, CameraStream

DONE = "frames.json"


def _gray(frame: np.ndarray) -> np.ndarray:
    if frame.ndim == 2:
        return frame
    if frame.shape[2] == 1:
        return frame[..., 0]
    # an encoder given a grey image stores it as three equal channels: keep it exact
    if np.array_equal(frame[..., 0], frame[..., 1]) and np.array_equal(frame[..., 0],
                                                                       frame[..., 2]):
        return frame[..., 0]
    return cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)


def decode_video(path: Path, out_dir: Path, progress: Callable[[int], None] | None = None
                 ) -> tuple[CameraStream, list[str]]:
    """Decode ``path`` into ``out_dir/<index>.png``; reuse an earlier complete decoding.

    Raises
    ------
    DatasetError
        The file cannot be opened, or no frame can be decoded.
    """
    cam = path.stem
    done = out_dir / DONE
    if done.is_file():
        try:
            meta = json.loads(done.read_text())
            stream = CameraStream(cam, [int(t) for t in meta["timestamps_ns"]],
                                  [out_dir / f for f in meta["files"]],
                                  [f"{path} frame {i}" for i in range(len(meta["files"]))])
            if all(p.is_file() for p in stream.paths):
                return stream, list(meta.get("warnings", []))
        except (OSError, ValueError, KeyError, TypeError):
            pass  # decoded again
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise DatasetError(f"{path}: cannot open the video (camera {cam}); OpenCV's video "
                           "back-ends: " + ", ".join(
                               cv2.videoio_registry.getBackendName(b)
                               for b in cv2.videoio_registry.getBackends()))
    declared = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    out_dir.mkdir(parents=True, exist_ok=True)
    stream = CameraStream(cam)
    files = []
    warnings: list[str] = []
    i = 0
    while True:
        ok, frame = cap.read()
        if not ok or frame is None:
            break
        t_ms = float(cap.get(cv2.CAP_PROP_POS_MSEC))
        name = f"{i:06d}.png"
        ok_enc, buf = cv2.imencode(".png", _gray(frame))
        if not ok_enc:
            raise DatasetError(f"{path} frame {i}: cannot encode the decoded frame")
        write_bytes_atomic(out_dir / name, buf.tobytes())
        stream.timestamps_ns.append(int(round(t_ms * 1e6)))
        stream.paths.append(out_dir / name)
        stream.origin.append(f"{path} frame {i}")
        files.append(name)
        i += 1
        if progress:
            progress(1)
    cap.release()
    if i == 0:
        raise DatasetError(f"{path}: no frame could be decoded (camera {cam}): the file is "
                           "empty, truncated or of a codec OpenCV cannot read")
    if declared > 0 and i < declared:
        warnings.append(f"{path}: truncated video (camera {cam}): {i} of the {declared} "
                        f"frames of its header decoded; frames {i}..{declared - 1} missing")
    if len(set(stream.timestamps_ns)) < len(stream.timestamps_ns):
        warnings.append(f"{path}: the decoder gives repeated timestamps (camera {cam}): "
                        "frames grouped by their index in the file")
        stream.timestamps_ns = list(range(len(stream.paths)))
        stream.timestamps_known = False
    write_text_atomic(done, json.dumps({"timestamps_ns": stream.timestamps_ns,
                                        "files": files, "warnings": warnings}))
    return stream, warnings


def video_streams(source: Path, scratch: Path, progress: Callable[[int], None] | None = None
                  ) -> tuple[dict[str, CameraStream], list[str]]:
    """Streams of every video file of ``source`` (a folder, or one file), decoded into
    ``scratch/<camera>/``."""
    files = ([source] if source.is_file() else
             sorted(p for p in source.iterdir() if p.suffix.lower() in VIDEO_SUFFIXES))
    if not files:
        raise DatasetError(f"{source}: no video file ({', '.join(VIDEO_SUFFIXES)})")
    names = [p.stem for p in files]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise DatasetError(f"{source}: several videos for camera(s) {dup} (one file per camera)")
    streams: dict[str, CameraStream] = {}
    warnings: list[str] = []
    for p in files:
        s, w = decode_video(p, scratch / p.stem, progress)
        streams[s.name] = s
        warnings.extend(w)
    if not all(s.timestamps_known for s in streams.values()):
        for s in streams.values():
            s.timestamps_ns = list(range(len(s.paths)))
            s.timestamps_known = False
    return streams, warnings
