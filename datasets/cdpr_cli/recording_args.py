"""Command-line options that say how to read a recording (``cdpr calibrate``,
``cdpr perceive``): ``--format``, ``--topics``, ``--sync``, ``--sync-tolerance-ms``."""

from __future__ import annotations

import argparse
from typing import Any


def add_recording_options(p: Any) -> None:
    """Add the recording options to parser ``p``."""
    from cdpr_calib.frame_sync import DEFAULT_TOLERANCE_NS
    from cdpr_calib.recordings import FORMATS, SYNC_MODES

    g = p.add_argument_group("recording (SOURCE's layout is recognised; these override)")
    g.add_argument("--format", choices=FORMATS, default=None,
                   help="read SOURCE as this format (default: recognised from its content)")
    g.add_argument("--topics", nargs="+", default=None, metavar="TOPIC",
                   help="bags: image topics to read, as for Kalibr (/cam0/image_raw ...); "
                        "name=/topic names the camera (default: every image topic)")
    g.add_argument("--sync", choices=SYNC_MODES, default="timestamp",
                   help="group the cameras' images into frame sets by timestamp (default) or "
                        "by index (hardware-triggered cameras)")
    g.add_argument("--sync-tolerance-ms", type=float, default=DEFAULT_TOLERANCE_NS / 1e6,
                   help="largest timestamp difference within a frame set, ms (default "
                        f"{DEFAULT_TOLERANCE_NS / 1e6:g})")


def recording_options(args: argparse.Namespace) -> Any:
    """The :class:`cdpr_calib.recordings.RecordingOptions` of parsed ``args``."""
    from cdpr_calib.recordings import RecordingOptions, SyncOptions
    from cdpr_cli.main import CliError

    if not args.sync_tolerance_ms >= 0:
        raise CliError("--sync-tolerance-ms must be >= 0")
    return RecordingOptions(args.format, args.topics,
                            SyncOptions(args.sync, int(round(args.sync_tolerance_ms * 1e6))))
