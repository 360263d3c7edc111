"""``cdpr servo sim --measure render`` and ``cdpr bench loop``: the noise-model run's JSON keys
plus perception's figures, plots, clear errors (quarter resolution, a few periods)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from cdpr_calib.rig_io import save_rig
from cdpr_cli.main import main
from cdpr_datasets.site_presets import load_site_preset


def _json(capsys: pytest.CaptureFixture[str], argv: list[str]) -> dict:
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_sim_render_prints_the_noise_run_keys_and_perception(
        capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    common = ["servo", "sim", "--plant", "catenary", "--duration", "0.4", "--gain", "0.5",
              "--json", "--jobs", "1"]  # one seed: in process, no worker pool to start
    noise = _json(capsys, [*common, "--measure", "noise"])
    d = _json(capsys, [*common, "--measure", "render", "--resolution-scale", "0.25",
                       "--fault", "lost:cam00:0.1:0.1", "--out", str(tmp_path)])
    assert set(noise) <= set(d)
    assert d["measure"] == "render" and d["rig"] == "true" and d["latency_periods"] == 1
    assert d["statuses"] == ["completed"] and d["steps"] == 3  # the first period waits
    assert 0 < d["perception_pose_err_mm_mean"] < 5
    assert d["perception_pose_rate"] == 1.0
    assert set(d["cpu_per_period_s"]) == {"render", "detection", "fusion", "tangents",
                                          "smoother", "D_a", "plant"}
    assert any("camera cam00 lost" in e for e in d["events"][0])
    eq = d["equivalent_noise_model"]
    assert 0 < eq["translation_max_mm"] < 10 and 0 < eq["tangent_max_deg"] < 1
    for name in ("seed0_errors.png", "seed0_sensor.png", "seed0_history.npz", "summary.json"):
        assert (tmp_path / name).exists(), name


def test_sim_render_seeds_run_in_parallel_workers_with_the_same_results(
        capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """``--jobs 2`` runs the seeds in the executor's worker processes (it used to run them one
    after the other in this process, whatever ``--jobs`` said); each seed's run is the one
    ``--jobs 1`` makes here."""
    argv = ["servo", "sim", "--measure", "render", "--plant", "catenary", "--duration", "0.3",
            "--gain", "0.5", "--resolution-scale", "0.25", "--seeds", "2", "--json", "--quiet"]
    serial = _json(capsys, [*argv, "--jobs", "1"])
    parallel = _json(capsys, [*argv, "--jobs", "2", "--out", str(tmp_path)])
    assert parallel["runs"] == 2 and parallel["statuses"] == serial["statuses"]
    here = f"{os.getpid()}@{os.uname().nodename}"
    assert serial["run_workers"] == [here, here]
    assert len(set(parallel["run_workers"])) == 2 and here not in parallel["run_workers"]
    for key in ("final_translation_error_mm_mean", "final_rotation_error_deg_mean",
                "perception_pose_err_mm_mean", "perception_tangent_err_deg_mean"):
        assert parallel[key] == pytest.approx(serial[key], rel=1e-9, abs=1e-12), key
    for name in ("seed0_history.npz", "seed1_history.npz", "seed0_sensor.png"):
        assert (tmp_path / name).exists(), name
    # a bad option inside the workers is still the CLI's error, naming the seed
    assert main([*argv, "--jobs", "2", "--robot", "paper-10.8x14x5.5"]) == 2
    err = capsys.readouterr().err
    assert "no rendered site" in err and "(seed 0)" in err
    assert "CliError" not in err and "cannot run the simulation" not in err  # one prefix


def test_sim_render_errors(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    rig, _, _ = load_site_preset("cogiro-12")
    save_rig(rig, tmp_path / "rig.yaml")  # full resolution: does not match a 0.25 render
    argv = ["servo", "sim", "--measure", "render", "--resolution-scale", "0.25",
            "--duration", "0.2"]
    assert main([*argv, "--rig", str(tmp_path / "rig.yaml")]) == 2
    assert "calibrated at the same --resolution-scale" in capsys.readouterr().err
    assert main([*argv, "--rig", str(tmp_path / "missing.yaml")]) == 2
    assert main([*argv, "--robot", "paper-10.8x14x5.5"]) == 2
    assert "no rendered site" in capsys.readouterr().err
    assert main([*argv, "--latency", "-1"]) == 2


def test_bench_loop_json(capsys: pytest.CaptureFixture[str]) -> None:
    d = _json(capsys, ["bench", "loop", "--duration", "0.3", "--resolution-scale", "0.25",
                       "--json"])
    assert d["periods"] == 2
    for stage in ("render", "detection", "fusion", "tangents", "smoother", "D_a", "plant"):
        assert d["cpu_per_period_s"][stage] >= 0
    assert d["render_full_cpu_s_mean"] > 0 and d["render_roi_cpu_s_mean"] > 0
    assert d["roi_to_full_render_ratio"] > 0
    assert d["roi_supersample"] == "adaptive" and d["render_cpu_s_first_period"] > 0
    assert d["roi_vs_full_pose_diff_mm_mean"] < 5
