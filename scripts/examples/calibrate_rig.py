"""Calibrate a camera rig from Python and compare it with the truth.

Without ``--set``, a small synthetic calibration set of the CoGiRo site is rendered first
(``cdpr_datasets.make_set``; a few minutes at the default size). The set's images are
calibrated with ``cdpr_calib.calibrate_set``, which writes ``rig.yaml`` and an HTML report;
when the set holds its true rig (synthetic sets do, as ``<set>/rig.yaml``), each camera's
errors are printed next to its 1-sigma, as JSON.

    python scripts/examples/calibrate_rig.py --out out/example_calib
    python scripts/examples/calibrate_rig.py --set path/to/set --out out/example_calib
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from cdpr_calib import calibrate_set, load_rig
from cdpr_core import rotation_translation_error


def render_set(out: Path, frames: int, scale: float) -> Path:
    """A synthetic calibration set of the CoGiRo site (all 12 cameras)."""
    from cdpr_datasets import SetSpec, make_set

    spec = SetSpec("cogiro", "calibration", seed=0, frames=frames, resolution_scale=scale)
    return make_set(spec, out / "set", overwrite=True, jobs=1, progress=True)


def main(argv: list[str] | None = None) -> dict[str, object]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--set", type=Path, default=None,
                    help="calibration set (default: render a synthetic one into --out)")
    ap.add_argument("--out", type=Path, default=Path("out/example_calib"), help="output folder")
    ap.add_argument("--frames", type=int, default=48, help="frames to render without --set")
    ap.add_argument("--resolution-scale", type=float, default=0.5,
                    help="image scale to render without --set")
    args = ap.parse_args(argv)

    set_dir = args.set or render_set(args.out, args.frames, args.resolution_scale)
    summary = calibrate_set(set_dir, set_dir / "targets.yaml", args.out / "rig.yaml",
                            report_dir=args.out / "report")
    out: dict[str, object] = {"rig": str(args.out / "rig.yaml"),
                              "report": str(args.out / "report" / "index.html")}
    truth = set_dir / "rig.yaml"
    if truth.exists():
        true_rig = {c.name: c for c in load_rig(truth).cameras}
        cams = {}
        for cam in load_rig(args.out / "rig.yaml").cameras:
            rot, tr = rotation_translation_error(cam.T_base_cam, true_rig[cam.name].T_base_cam)
            s = summary["cameras"][cam.name]  # the calibration's own figures (1-sigma, RMS)
            cams[cam.name] = {
                "rot_err_deg": float(np.degrees(rot)),
                "rot_sigma_deg": s["rot_sigma_deg"],
                "trans_err_mm": 1e3 * tr,
                "trans_sigma_mm": s["trans_sigma_mm"],
                "focal_err_rel": float(cam.K[0, 0] / true_rig[cam.name].K[0, 0] - 1.0),
                "rms_px": s["rms_px"],
            }
        out["cameras"] = cams
    print(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
