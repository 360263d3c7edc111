"""Camera health monitor on projection-only frames: the test statistic of every pose camera.

The ``cogiro-12`` preset, a short-calibration rig refined from 150 frames, then ``--frames``
frames of a smooth platform motion; at ``--bump-frame`` camera ``--camera`` turns by
``--bump-deg`` about its x axis. Plots the per-camera chi-square statistic against the
threshold, with the flag and re-admission events, and prints one JSON object (the events).

Usage: .venv/bin/python scripts/camera_health_plot.py --out docs/figures/calib
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from cdpr_calib import camera_health
from cdpr_calib.atomic_io import save_figure_atomic
from cdpr_datasets import refine_bench as B


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="folder for camera_health.png")
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--bump-frame", type=int, default=80)
    ap.add_argument("--bump-deg", type=float, default=0.05)
    ap.add_argument("--camera", default="cam02")
    args = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rig, targets, T_c = B.preset_site()
    stats: list[dict[str, float]] = []
    orig = camera_health.CameraHealthMonitor.update

    def recording(self: Any, *a: Any, **k: Any) -> camera_health.HealthStatus:
        st = orig(self, *a, **k)
        stats.append(dict(st.statistic))
        return st

    camera_health.CameraHealthMonitor.update = recording  # type: ignore[method-assign]
    a = rig.camera(args.camera).T_base_cam[:3, 0]
    r = B.health_case(rig, targets, T_c, n_frames=args.frames, bump_frame=args.bump_frame,
                      bump_camera=args.camera,
                      bump_xi_base=np.r_[np.radians(args.bump_deg) * a, 0, 0, 0],
                      rig_sigma=(0.016, 0.5), refine_frames=150, seed=1)
    camera_health.CameraHealthMonitor.update = orig  # type: ignore[method-assign]
    fig, ax = plt.subplots(figsize=(9, 4))
    for name in [c.name for c in rig.by_role("pose")]:
        v = np.array([s.get(name, np.nan) for s in stats])
        v[v <= 0] = np.nan  # not tested (learning its reference, or excluded)
        ax.semilogy(np.arange(len(v)), v, label=name, lw=1)
    ax.axhline(r["threshold"], color="k", ls="--", lw=1, label="threshold (P_fa 1e-6)")
    ax.axvline(args.bump_frame, color="r", lw=0.8)
    for e in r["events"]:
        ax.axvline(e["frame_id"], color="g" if e["kind"] == "readmitted" else "m", ls=":",
                   lw=1)
    ax.set_xlabel("frame")
    ax.set_ylabel("chi-square statistic (6 dof)")
    ax.set_title(f"{args.camera} turned {args.bump_deg} deg at frame {args.bump_frame} "
                 "(red); flagged (magenta), re-admitted (green)")
    ax.legend(fontsize=8, ncol=3)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    save_figure_atomic(fig, out / "camera_health.png", dpi=110, bbox_inches="tight")
    print(json.dumps({"events": r["events"], "detection_delay_frames":
                      r["detection_delay_frames"], "false_alarms": r["false_alarms"]}))


if __name__ == "__main__":
    main()
