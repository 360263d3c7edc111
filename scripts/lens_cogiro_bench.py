"""Equidistant-lens stereo cameras on the cogiro-12 site against the preset's radtan ones.

Projection-only simulation (the test scene of ``tests/calib/calib_synth.py``: the carried
board in front of each camera in turn, fixed boards every 10th frame, 0.04 px corner noise):
the same views calibrated twice, once with the preset's radtan stereo lenses and once with a
128 deg equidistant lens on every stereo camera (``f = 1100 px`` on 2448 x 2048 px). For the
stereo cameras it prints one JSON object with, per lens, the NEES and the ratios of the RMS
rotation / camera-centre errors to the RMS sigma the BA predicts, the RMS errors themselves,
and the equidistant / radtan ratios.

Usage: .venv/bin/python scripts/lens_cogiro_bench.py --frames 300 [--seeds 0 1 2]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.calib.calib_synth import cogiro_scene  # noqa: E402
from tests.calib.test_lens_cogiro_sim import (  # noqa: E402
    FISHEYE,
    calibrate_lenses,
    extrinsic_figures,
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300, help="frames per set (default 300)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0], help="seeds (default 0)")
    args = ap.parse_args()
    from cdpr_calib.rig_io import load_rig
    from cdpr_datasets.site_presets import preset_dir

    rig = load_rig(preset_dir() / "rig.yaml")
    out: dict[str, dict[str, float]] = {}
    runs = [(lens, seed) for seed in args.seeds for lens in ("radtan", "equidistant")]
    per: dict[str, list[dict[str, float]]] = {"radtan": [], "equidistant": []}
    for lens, seed in tqdm(runs, desc="calibrations"):
        s = cogiro_scene(n_frames=args.frames, sigma_px=0.04, seed=seed,
                         stereo_intrinsics=FISHEYE if lens == "equidistant" else None)
        stereo = [c.name for c in rig.cameras if c.role == "stereo"]
        per[lens].append(extrinsic_figures(s, calibrate_lenses(s), stereo))
    for lens, rows in per.items():
        out[lens] = {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}
    out["equidistant_over_radtan"] = {
        k: out["equidistant"][k] / out["radtan"][k] for k in out["radtan"]
    }
    print(json.dumps({"frames": args.frames, "seeds": args.seeds, **out}, indent=2))


if __name__ == "__main__":
    main()
