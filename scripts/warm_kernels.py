"""Compile the project's numba kernels into their on-disk cache, once, before the tests run.

The kernels (``cache=True``) compile on first use in each process until the cache beside
their source holds them; in a fresh clone every pytest-xdist worker would compile the same
kernels at the same time. CI runs this on its second core while mypy runs on the first, so the
test workers, the CLI's subprocesses and the Ray workers load them from the cache instead.

Each kernel is reached through the code that uses it, with the argument types it is used
with: the saddle refinement and the cable ridge (their own ``warm_up``), one period of the
closed-loop simulation (the D_a blocks and the minimum-norm tension rate), and a one-frame
sequence set of a pose and a stereo camera at 5 % resolution (the renderer's ray casting and
cable drawing). Prints one JSON line: seconds per part.

Usage: .venv/bin/python scripts/warm_kernels.py
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path


def main() -> int:
    seconds: dict[str, float] = {}
    t0 = time.perf_counter()
    from cdpr_calib.saddle_kernel import warm_up as warm_saddles
    from cdpr_perception.ridge_kernel import warm_up as warm_ridge

    warm_saddles()
    warm_ridge()
    seconds["calib_perception"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    from cdpr_servo.closed_loop import SimConfig, run

    run(SimConfig(duration_s=0.2))
    seconds["servo"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    from cdpr_datasets.make_sets import SetSpec, make_set
    from cdpr_datasets.site_presets import load_site_preset

    rig, _, _ = load_site_preset()
    cams = [next(c.name for c in rig.cameras if c.role == role) for role in ("pose", "stereo")]
    with tempfile.TemporaryDirectory() as tmp:
        make_set(SetSpec("cogiro", "sequence", 0, 1, 0.05, "clean", cameras=cams),
                 Path(tmp) / "set", jobs=1, progress=False)  # fmt: skip
    seconds["datasets"] = time.perf_counter() - t0
    print(json.dumps({"warm_kernels_s": {k: round(v, 2) for k, v in seconds.items()}}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
