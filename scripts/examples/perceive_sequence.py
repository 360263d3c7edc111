"""Perceive a sequence from Python: the platform pose and the cable tangents of every frame.

Without ``--set``, a short synthetic sequence of the CoGiRo task is rendered first
(``cdpr_datasets.make_set``). Each frame's images go through ``cdpr_perception.perceive_set``
with the set's rig (or ``--rig``, e.g. a calibrated one) and the robot's cable prior
(``cdpr_servo.priors_of_set``); ``measurements.csv`` is written, and when the set holds the
truth (synthetic sets do) the pose and tangent errors are printed, as JSON.

    python scripts/examples/perceive_sequence.py --out out/example_perceive
    python scripts/examples/perceive_sequence.py --set path/to/sequence --rig rig.yaml --out out/p
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from cdpr_calib import DatasetReader
from cdpr_core import pose_error_base
from cdpr_perception import perceive_set, read_measurements_csv
from cdpr_servo import priors_of_set


def render_set(out: Path, frames: int, scale: float) -> Path:
    """A synthetic sequence of the paper's task on the CoGiRo site."""
    from cdpr_datasets import SetSpec, make_set

    spec = SetSpec("cogiro", "sequence", seed=0, frames=frames, resolution_scale=scale)
    return make_set(spec, out / "set", overwrite=True, jobs=1, progress=True)


def main(argv: list[str] | None = None) -> dict[str, object]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--set", type=Path, default=None,
                    help="sequence set (default: render a synthetic one into --out)")
    ap.add_argument("--rig", type=Path, default=None,
                    help="rig.yaml to perceive with (default: the set's own)")
    ap.add_argument("--out", type=Path, default=Path("out/example_perceive"), help="output folder")
    ap.add_argument("--frames", type=int, default=5, help="frames to render without --set")
    ap.add_argument("--resolution-scale", type=float, default=0.5,
                    help="image scale to render without --set")
    args = ap.parse_args(argv)

    set_dir = args.set or render_set(args.out, args.frames, args.resolution_scale)
    csv_path = args.out / "measurements.csv"
    summary = perceive_set(set_dir, args.rig, csv_path, priors=priors_of_set(set_dir))
    out: dict[str, object] = {"measurements": str(csv_path), "frames": summary["frames"],
                              "poses": summary["poses"],
                              "cable_tangents": summary["cable_tangents"]}
    reader = DatasetReader(set_dir)
    if reader.has("groundtruth/platform.csv") and reader.has("groundtruth/cables.csv"):
        truth = reader.groundtruth_platform()
        cables = reader.groundtruth_cables()
        trans_mm, rot_deg, tangent_deg = [], [], []
        for fid, m in read_measurements_csv(csv_path).items():
            if m.T_base_platform is None:
                continue
            e = pose_error_base(m.T_base_platform, truth[fid])  # (dtheta, dt), base frame
            trans_mm.append(1e3 * float(np.linalg.norm(e[3:])))
            rot_deg.append(float(np.degrees(np.linalg.norm(e[:3]))))
            for i, c in enumerate(m.cables):
                if c.u_A_base is not None:
                    cos = float(np.clip(c.u_A_base @ cables[fid].u_A_base[i], -1.0, 1.0))
                    tangent_deg.append(float(np.degrees(np.arccos(cos))))
        out["pose_trans_err_mm_max"] = max(trans_mm) if trans_mm else None
        out["pose_rot_err_deg_max"] = max(rot_deg) if rot_deg else None
        out["tangent_err_deg_median"] = float(np.median(tangent_deg)) if tangent_deg else None
    print(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
