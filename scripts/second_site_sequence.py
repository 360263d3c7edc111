"""Render a sequence of the paper's task on the tests' second site, for the perception bench.

The site is ``tests/datasets/plan_sites.py``'s ``hall_site`` (the paper's 22 x 16 x 8 m robot,
six 2048 x 1536 pose cameras, two stereo pairs); ``cdpr dataset make`` renders the shipped
``cogiro`` preset only, so this script hands ``make_set`` that site's rig, targets and site
files in place of the preset's. Then ``cdpr bench perception OUT --json``.

    PYTHONPATH=... python scripts/second_site_sequence.py OUT [--frames 10] [--scale 1.0]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cdpr_calib.rig_io import Rig, load_rig  # noqa: E402
from cdpr_calib.targets import Targets, load_targets  # noqa: E402
from cdpr_datasets import make_sets  # noqa: E402
from cdpr_datasets.site_presets import SiteGeometry, load_site  # noqa: E402
from tests.datasets.plan_sites import ROBOT, hall_site  # noqa: E402


def main() -> None:
    """Write the site files next to OUT and render the sequence into OUT."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", help="folder of the sequence set to write (replaced)")
    ap.add_argument("--frames", type=int, default=10, help="frames (default: 10)")
    ap.add_argument("--scale", type=float, default=1.0, help="resolution scale (default: 1.0)")
    ap.add_argument("--seed", type=int, default=3, help="seed of the noise (default: 3)")
    ap.add_argument("--jobs", type=int, default=1, help="render workers (default: 1)")
    ap.add_argument("--noise", default="ideal",
                    help="noise preset (default: ideal, the sensor-noise-only site the speed "
                         "figures of docs/perception.md were measured on)")
    args = ap.parse_args()
    site_dir = Path(args.out).resolve().parent / (Path(args.out).name + "_site")
    hall_site(site_dir)
    make_sets.SITE_PRESETS["hall"] = (ROBOT, "hall-8")

    def hall_files(name: str = "hall-8") -> tuple[Rig, Targets, SiteGeometry]:
        return (load_rig(site_dir / "rig.yaml"), load_targets(site_dir / "targets.yaml"),
                load_site(site_dir / "site.yaml"))

    make_sets.load_site_preset = hall_files  # the site in place of the shipped preset
    spec = make_sets.SetSpec(preset="hall", kind="sequence", seed=args.seed,
                             frames=args.frames, resolution_scale=args.scale,
                             noise=args.noise)
    print(make_sets.make_set(spec, args.out, overwrite=True, jobs=args.jobs))


if __name__ == "__main__":
    main()
