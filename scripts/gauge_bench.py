"""Gauge without an exact survey: relative mode, and boards surveyed with an uncertainty.

Projection-only simulations (tests/calib/calib_synth.py) on two sites: ``circle`` (4 cameras
on a circle, one fixed board, 30 frames) and ``cogiro`` (the cogiro-12 preset's 12 cameras
and 4 fixed boards, 60 frames). Per site, over the seeds, one JSON object with:

- ``relative``: relative mode (the fixed boards unknown), errors against the truth in the
  reference camera's frame;
- ``surveyed``: the fixed boards surveyed corner by corner with ``--sigma-mm`` noise, their
  survey prior in the BA; errors in the base frame;
- ``exact``: baseline, the same surveyed poses taken as exact;
- ``aligned_after``: baseline, relative mode then a rigid fit of the boards onto the survey
  after the fact (covariance without the survey's part);

each with ``nees_mean`` and ``rot_ratio`` / ``pos_ratio`` (RMS error over RMS predicted sigma:
the issue's "within 1.2x of the bound"), and the baselines' ratios to ``surveyed``.

Usage: .venv/bin/python scripts/gauge_bench.py [--seeds 8] [--sites circle cogiro]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from tqdm import tqdm

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.calib.calib_synth import cogiro_scene, make_scene  # noqa: E402
from tests.calib.gauge_sim import (  # noqa: E402
    aligned_after_trial,
    relative_trial,
    summarise,
    survey_trial,
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8, help="Monte-Carlo trials per site")
    ap.add_argument("--sites", nargs="+", default=["circle", "cogiro"],
                    choices=["circle", "cogiro"])
    ap.add_argument("--sigma-mm", type=float, default=0.5, help="survey 1-sigma per corner")
    args = ap.parse_args()
    sigma = 1e-3 * args.sigma_mm
    out: dict[str, object] = {"sigma_survey_mm": args.sigma_mm, "seeds": args.seeds}
    for site in args.sites:
        acc: dict[str, list] = {"relative": [], "surveyed": [], "exact": [], "aligned_after": []}
        for s in tqdm(range(args.seeds), desc=site, file=sys.stderr):
            scene = make_scene(n_cams=4, n_frames=30, seed=s) if site == "circle" \
                else cogiro_scene(n_frames=60, seed=s)
            acc["relative"].append(relative_trial(scene)[1])
            acc["surveyed"].append(survey_trial(scene, sigma, np.random.default_rng([s, 1])))
            acc["exact"].append(survey_trial(scene, sigma, np.random.default_rng([s, 1]),
                                             exact=True))
            acc["aligned_after"].append(aligned_after_trial(scene, sigma,
                                                            np.random.default_rng([s, 1])))
        res = {k: summarise(v) for k, v in acc.items()}
        ours = res["surveyed"]
        for k in ("exact", "aligned_after"):
            res[k]["nees_vs_surveyed"] = res[k]["nees_mean"] / ours["nees_mean"]
            res[k]["pos_rms_vs_surveyed"] = res[k]["pos_rms_mm"] / ours["pos_rms_mm"]
        ours["within_1.2x"] = bool(ours["pos_ratio"] <= 1.2 and ours["rot_ratio"] <= 1.2)
        out[site] = res
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
