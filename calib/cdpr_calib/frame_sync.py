"""Group the images of several cameras into frame sets, by timestamp or by index.

A recording gives each camera its own stream of images with timestamps (ns). Calibration
and perception need *frame sets*: the images that the cameras took at the same instant.

- :func:`group_by_timestamp`: images of different cameras whose timestamps lie within
  ``tolerance_ns`` of the set's first image are one frame set (greedy over the sorted union,
  at most one image per camera in a set). An image with no partner stays a frame set of its
  own camera (it still counts for that camera's intrinsics and for fixed boards) and is
  counted *unmatched*; it is never paired with an image outside the tolerance.
- :func:`group_by_index`: image ``i`` of every camera is frame set ``i`` (hardware-triggered
  cameras, or streams without timestamps); streams of different lengths are reported.

Both count per camera the images, the matched and unmatched ones and the *dropped* frames
(gaps in a camera's timestamps longer than 1.5 of its median period), so that the report says
what was paired and what was not.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

DEFAULT_TOLERANCE_NS = 5_000_000
"""Default grouping tolerance, 5 ms: within a frame period of cameras up to 100 fps."""


class FrameSyncError(ValueError):
    """The cameras' streams cannot be grouped (the message names the cameras and times)."""


@dataclass
class FrameSets:
    """The frame sets of a recording.

    Attributes
    ----------
    members : list[dict[str, int]]
        Per frame set (frame id = list index), camera -> index of its image in that camera's
        stream.
    timestamps_ns : list[int]
        Per frame set, the timestamp of its earliest image (ns).
    report : dict
        ``mode``, ``tolerance_ns``, ``frame_sets``, ``frame_sets_with_all_cameras`` and per
        camera (``cameras``) ``images``, ``matched``, ``unmatched``, ``dropped``,
        ``first_ns``, ``last_ns``.
    warnings : list[str]
    """

    members: list[dict[str, int]]
    timestamps_ns: list[int]
    report: dict[str, Any]
    warnings: list[str] = field(default_factory=list)


def dropped_frames(timestamps_ns: list[int]) -> int:
    """Frames missing from one camera's stream: gaps longer than 1.5 median periods count
    ``round(gap / period) - 1`` frames each (0 for fewer than 3 images)."""
    t = np.sort(np.asarray(timestamps_ns, dtype=np.int64))
    if len(t) < 3:
        return 0
    dt = np.diff(t).astype(float)
    period = float(np.median(dt))
    if period <= 0:
        return 0
    gaps = dt[dt > 1.5 * period]
    return int(np.sum(np.round(gaps / period) - 1))


def _camera_report(ts: list[int], matched: int) -> dict[str, int]:
    return {
        "images": len(ts),
        "matched": matched,
        "unmatched": len(ts) - matched,
        "dropped": dropped_frames(ts),
        "first_ns": int(min(ts)) if ts else 0,
        "last_ns": int(max(ts)) if ts else 0,
    }


def _warn_counts(report: dict[str, Any], out: list[str]) -> None:
    for cam, r in report["cameras"].items():
        if r["unmatched"]:
            out.append(
                f"camera {cam}: {r['unmatched']} of {r['images']} images have no image of "
                f"another camera within {report['tolerance_ns'] / 1e6:g} ms: kept as frames "
                "of this camera alone (not paired)"
            )
        if r["dropped"]:
            out.append(f"camera {cam}: about {r['dropped']} frames dropped (gaps in its "
                       "timestamps)")


def _check_overlap(streams: dict[str, list[int]], members: list[dict[str, int]]) -> None:
    """Raise when a camera shares no frame set with any other camera."""
    if len(streams) < 2:
        return
    shared: dict[str, int] = {c: 0 for c in streams}
    for m in members:
        if len(m) > 1:
            for c in m:
                shared[c] += 1
    alone = [c for c, n in shared.items() if n == 0 and streams[c]]
    if alone:
        spans = ", ".join(
            f"{c} {min(ts) / 1e9:.6f}..{max(ts) / 1e9:.6f} s"
            for c, ts in streams.items() if ts
        )
        raise FrameSyncError(
            f"the timestamps of camera(s) {', '.join(alone)} never overlap those of the "
            f"other cameras ({spans}): their clocks differ or the recordings are of different "
            "times; give a larger --sync-tolerance, or --sync index for triggered cameras"
        )


def group_by_timestamp(
    streams: dict[str, list[int]], tolerance_ns: int = DEFAULT_TOLERANCE_NS,
    *, require_overlap: bool = True,
) -> FrameSets:
    """Frame sets of images within ``tolerance_ns`` of each other.

    Parameters
    ----------
    streams : dict
        Camera -> timestamps (ns) of its images, in stream order (index = position).
    tolerance_ns : int
        Largest difference between the first and any other image of a frame set, ns.
    require_overlap : bool
        Raise :class:`FrameSyncError` when a camera shares no frame set with another one.

    Returns
    -------
    FrameSets
    """
    if tolerance_ns < 0:
        raise FrameSyncError(f"sync tolerance must be >= 0 ns, got {tolerance_ns}")
    events = sorted(
        (int(t), cam, i) for cam, ts in streams.items() for i, t in enumerate(ts)
    )
    members: list[dict[str, int]] = []
    stamps: list[int] = []
    cur: dict[str, int] = {}
    t0 = 0
    for t, cam, i in events:
        if cur and (t - t0 > tolerance_ns or cam in cur):
            members.append(cur)
            stamps.append(t0)
            cur = {}
        if not cur:
            t0 = t
        cur[cam] = i
    if cur:
        members.append(cur)
        stamps.append(t0)
    if require_overlap:
        _check_overlap(streams, members)
    matched = {c: sum(1 for m in members if c in m and len(m) > 1) for c in streams}
    report: dict[str, Any] = {
        "mode": "timestamp",
        "tolerance_ns": int(tolerance_ns),
        "frame_sets": len(members),
        "frame_sets_with_all_cameras": sum(1 for m in members if len(m) == len(streams)),
        "cameras": {c: _camera_report(ts, matched[c]) for c, ts in streams.items()},
    }
    out = FrameSets(members, stamps, report)
    _warn_counts(report, out.warnings)
    return out


def group_by_index(streams: dict[str, list[int]]) -> FrameSets:
    """Frame set ``i`` = image ``i`` of every camera that has one (timestamp: the earliest).

    Streams of unequal length are reported: the extra images of the longer streams are frame
    sets without the shorter cameras, counted unmatched.
    """
    n = max((len(ts) for ts in streams.values()), default=0)
    members = [{c: i for c, ts in streams.items() if i < len(ts)} for i in range(n)]
    stamps = [min(int(streams[c][i]) for c in m) if m else 0
              for i, m in enumerate(members)]  # fmt: skip
    matched = {c: sum(1 for m in members if c in m and len(m) > 1) for c in streams}
    report: dict[str, Any] = {
        "mode": "index",
        "tolerance_ns": 0,
        "frame_sets": n,
        "frame_sets_with_all_cameras": sum(1 for m in members if len(m) == len(streams)),
        "cameras": {c: _camera_report(ts, matched[c]) for c, ts in streams.items()},
    }
    out = FrameSets(members, stamps, report)
    lengths = {c: len(ts) for c, ts in streams.items()}
    if len(set(lengths.values())) > 1:
        out.warnings.append(
            f"--sync index: the cameras have different numbers of images ({lengths}); frame i "
            "of each camera is grouped with frame i of the others"
        )
    for cam, r in report["cameras"].items():
        if r["dropped"]:
            out.warnings.append(f"camera {cam}: about {r['dropped']} frames dropped (gaps in "
                                "its timestamps): with --sync index the frames after the "
                                "gap are grouped with the wrong frames of the others")
    return out
