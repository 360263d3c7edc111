"""What each imperfection of a real site costs in calibration, pose and tangent error.

    PYTHONPATH=... python scripts/realism_costs.py [--scale 0.5] [--calib-frames 16]
        [--sequence-frames 4] [--only defocus jpeg ...] [--cameras ...] [--work DIR]
        [--stage all|render|measure] [--md TABLE.md] [--png RATIOS.png]

Renders one small calibration set and one short sequence once, runs every variant's sensor
chain on the same radiance (``clean``; sensor noise; each knob of the ``nominal`` preset
alone; all together), calibrates and perceives each, and prints one JSON object: per
variant the camera rotation / centre errors, the RMS reprojection residual, the platform
pose and cable tangent errors, each with its ratio to ``clean``
(:mod:`cdpr_datasets.realism_bench`). ``--md`` also writes the table in markdown.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cdpr_core.atomic_io import write_text_atomic
from cdpr_datasets.realism_bench import markdown_table, plot_ratios, run_realism_bench


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; prints the JSON."""
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scale", type=float, default=0.5, help="resolution scale (default 0.5)")
    p.add_argument("--calib-frames", type=int, default=16, help="calibration frame sets")
    p.add_argument("--sequence-frames", type=int, default=4, help="sequence frame sets")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--only", nargs="*", default=None,
                   help="variants to run (measure: clean always, first; render: exactly these)")
    p.add_argument("--work", type=Path, default=None, help="keep the sets in this folder")
    p.add_argument("--md", type=Path, default=None, help="write the markdown table here")
    p.add_argument("--png", type=Path, default=None, help="write the ratio bar chart here")
    p.add_argument("--cameras", nargs="*", default=None,
                   help="cameras (default: the 4 pose cameras and stereo pair 0)")
    p.add_argument("--stage", choices=("all", "render", "measure"), default="all",
                   help="render the sets into --work, measure the sets in --work, or both")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    a = p.parse_args(argv)
    res = run_realism_bench(a.scale, a.calib_frames, a.sequence_frames, a.seed, a.only,
                            a.work, progress=not a.quiet, cameras=a.cameras,
                            stage=a.stage)  # fmt: skip
    if a.md is not None and "rows" in res:
        write_text_atomic(a.md, markdown_table(res))
    if a.png is not None and "rows" in res:
        plot_ratios(res, a.png)
    json.dump(res, sys.stdout)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
