"""``cdpr demo`` orchestration on a tiny site: every stage runs or is reported, report written.

At 1/10 resolution the pose cameras cannot be calibrated: the demo must say so in its report,
carry on with the stages that can run, and exit non-zero. (The full demo, at the README's
defaults, is run by hand: ~15-25 min on this 2-core machine.)
"""

from __future__ import annotations

import json
from pathlib import Path

from cdpr_cli.main import main


def test_tiny_demo_reports_every_stage(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    status = main([
        "demo", "--out", str(out), "--resolution-scale", "0.1", "--calib-frames", "6",
        "--sequence-frames", "4", "--servo-seeds", "1", "--servo-duration", "5", "--jobs", "1",
        "--loop-duration", "0.2",
    ])
    assert status == 1  # calibration cannot succeed on such a set, and says so
    summary = json.loads((out / "summary.json").read_text())
    assert {"sets", "servo"} <= set(summary)
    assert summary["noise"] == "nominal"  # the default site errs like a real one
    assert summary["servo"]["none"]["steps"] == 50
    report = (out / "report.md").read_text()
    assert "2. rig calibration [FAILED]" in report
    # the failure says why: here no board is found at all (the wand's 12.5 mm bits are
    # 0.4 px at 1/10 resolution), else it would name the cameras it could not calibrate
    assert "no board of" in report or "cam0" in report
    # and how large a marker must be at this resolution (410x300 px: 3 px across)
    assert "410x300 px images a marker under 3 px across is not found" in report
    assert "4. closed-loop servo [ok]" in report
    # the vision-in-the-loop run is reported (at 1/10 resolution perception finds no pose)
    assert "5. vision in the loop [ok]" in report
    assert summary["vision_loop"]["true rig"]["status"] in ("completed", "measurement_invalid")
    assert (out / "index.html").exists()
    # an existing, non-empty output folder is refused without --overwrite
    assert main(["demo", "--out", str(out)]) == 2
    # the former name of the nominal site is refused with the new one named
    assert main(["demo", "--out", str(tmp_path / "x"), "--noise", "realistic"]) == 2
    assert not (tmp_path / "x").exists()
