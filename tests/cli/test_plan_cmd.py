"""``cdpr plan`` and ``cdpr bench plan`` end to end on a small grid."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from cdpr_cli.main import main

from ..datasets.plan_sites import hall_site


def test_plan_site_file_writes_maps_report_and_json(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    site = hall_site(tmp_path / "site", grid=(3, 2, 2), frames=24)
    out = tmp_path / "plan"
    assert main(["plan", str(site), "--out", str(out), "--json", "--quiet",
                 "--what-if-grid", "2", "2", "1"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["site"] == "hall-8"
    assert summary["grid"] == [3, 2, 2]
    assert [c["camera"] for c in summary["calibration"]][:2] == ["wall0", "wall1"]
    assert all(c["rotation_deg"] is not None and c["rotation_deg"] > 0
               for c in summary["calibration"])
    assert summary["figures"]["pose_coverage"] > 0.5
    assert [w["name"] for w in summary["what_if"]] and \
        {w["name"] for w in summary["what_if"]} == {"drop wall1", "wall cameras at 0.5 resolution"}
    for name in ("summary.json", "maps.json", "report.md", "calibration.png",
                 "pose_translation.png", "pose_rotation.png", "pose_cameras.png",
                 "pose_corners.png", "tangent_worst.png"):
        assert (out / name).stat().st_size > 0, name
    maps = json.loads((out / "maps.json").read_text())
    assert maps["shape"] == [3, 2, 2] and len(maps["pose_translation_sigma_m"]) == 12
    report = (out / "report.md").read_text()
    assert "## What if" in report and "drop wall1" in report
    assert [c["cable"] for c in summary["cables"]] == list(range(1, 9))
    assert summary["cables"][0]["coverage"] == 1.0 and summary["cables"][7]["coverage"] == 0.0


def test_plan_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot: cogiro\npreset: cogiro-12\nnoise: {ridge_px: zero}\n")
    assert main(["plan", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "bad.yaml" in err and "noise.ridge_px" in err and "Traceback" not in err
    assert main(["plan", "--out", str(tmp_path / "o")]) == 2
    assert main(["plan", str(tmp_path / "missing.yaml"), "--out", str(tmp_path / "o")]) == 2
    assert "missing.yaml" in capsys.readouterr().err


def test_bench_plan_prints_runtime_and_ratios(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "plan", "--preset", "cogiro", "--grid", "2", "2", "1", "--frames",
                 "20", "--trials", "5", "--poses", "2", "--check-frames", "20",
                 "--calib-trials", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["grid_poses"] == 4 and out["plan_runtime_s"] > 0
    assert len(out["pose_measured_over_predicted_t_min_med_max"]) == 3
    assert out["calib_rotation_ratio_pooled"] > 0
