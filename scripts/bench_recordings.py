"""One synthetic calibration set written in every input format of ``cdpr calibrate``, each
calibrated on its own (own detection cache): detections and calibration compared with the
project's layout, side by side, as one JSON object on stdout.

    PYTHONPATH=... python scripts/bench_recordings.py [--cams 3] [--frames 8] [--out DIR]

Formats: project layout, EuRoC, image folders, FFV1 video (lossless), ROS 1 bag, ROS 2 bag
(sqlite3), MCAP, OpenCV detections files, and an MJPG video as the lossy contrast. Per format:
images read, board views and corners detected, the largest corner difference (px) and whether
the detections are identical, the largest relative difference of every camera's intrinsics
and ``T_base_cam`` to the project layout's, and the wall time (with its ratio to the project
layout's). The test renderer of ``tests/calib/calib_images.py`` draws the set (3 cameras
around a fixed board and a carried one).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cdpr_calib.image_set import DatasetReader  # noqa: E402
from cdpr_calib.pipeline import run_calibration  # noqa: E402
from cdpr_datasets.recording_formats import write_all_formats, write_videos  # noqa: E402
from tests.calib.calib_images import make_image_set  # noqa: E402


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(a - b)) / max(float(np.max(np.abs(b))), 1e-12))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cams", type=int, default=3)
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--width", type=int, default=480)
    ap.add_argument("--height", type=int, default=360)
    ap.add_argument("--out", default=None, help="work folder (default: temporary)")
    args = ap.parse_args()
    work = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench-rec-"))
    make_image_set(work / "set", n_cams=args.cams, n_frames=args.frames,
                   resolution=(args.width, args.height), seed=2)
    sources = write_all_formats(work / "set", work / "fmt")
    sources["video_mjpg_lossy"] = write_videos(DatasetReader(work / "set"), work / "mjpg",
                                               fourcc="MJPG", suffix=".avi")
    targets = work / "set" / "targets.yaml"
    outs, times = {}, {}
    for name, src in sources.items():
        t0 = time.perf_counter()
        outs[name] = run_calibration(src, targets, cache_dir=work / f"cache-{name}")
        times[name] = time.perf_counter() - t0
    base = outs["project"]
    key = {(d.camera, d.frame_id, d.board): d for d in base.board_detections}
    report: dict[str, object] = {"set": {"cameras": args.cams, "frames": args.frames,
                                         "resolution_px": [args.width, args.height]}}
    for name, out in outs.items():
        diffs, same = [], len(out.board_detections) == len(base.board_detections)
        for d in out.board_detections:
            b = key.get((d.camera, d.frame_id, d.board))
            if b is None or not np.array_equal(b.corner_ids, d.corner_ids):
                same = False
                continue
            diffs.append(float(np.max(np.abs(d.pixels - b.pixels))))
            same = same and bool(np.array_equal(d.pixels, b.pixels))
        cams = base.cameras
        report[name] = {
            "images": out.summary["n_images"],
            "board_views": len(out.board_detections),
            "corners": out.summary["n_corners"],
            "detections_identical": same,
            "max_corner_diff_px": max(diffs) if diffs else None,
            "max_rel_diff_intrinsics": max(_rel(out.result.intrinsics[c],
                                                base.result.intrinsics[c]) for c in cams),
            "max_rel_diff_T_base_cam": max(_rel(out.result.T_base_cam[c],
                                                base.result.T_base_cam[c]) for c in cams),
            "time_s": times[name],
            "time_ratio_vs_project": times[name] / times["project"],
        }
    print(json.dumps(report))


if __name__ == "__main__":
    main()
