"""Closed-loop simulation: convergence, estimator benefit, safe stops, outputs."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cdpr_servo import plots
from cdpr_servo.closed_loop import SimConfig, SimResult, run, run_seeds, save_result
from cdpr_servo.measurement_noise import NoiseModel
from cdpr_servo.pbvs import PBVSOptions
from cdpr_servo.robot import RobotModel

FAST = SimConfig(
    duration_s=30.0,
    pbvs=PBVSOptions(gain=0.5),
    noise=NoiseModel.none(),
    tension_gain_per_s=1.0,
)


@pytest.fixture(scope="module")
def fast_run(cogiro: RobotModel) -> SimResult:
    """The noise-free FAST run (deterministic; read, never modified, by the tests using it)."""
    return run(FAST, cogiro)


def test_paper_law_alone_converges_noise_free(cogiro: RobotModel) -> None:
    """The paper's law without the internal-force loop, Table III gain and period."""
    res = run(SimConfig(duration_s=60.0, noise=NoiseModel.none(), tension_gain_per_s=0.0), cogiro)
    assert res.summary["status"] == "completed"
    assert res.summary["final_translation_error_m"] < 1e-4
    assert res.summary["final_rotation_error_rad"] < 1e-5


def test_noise_free_loop_converges_below_0_1_mm(cogiro: RobotModel, fast_run: SimResult) -> None:
    res = fast_run
    s = res.summary
    assert s["status"] == "completed"
    assert s["final_translation_error_m"] < 1e-4
    assert s["final_rotation_error_rad"] < 1e-5
    assert s["converged"]
    lo, hi = cogiro.tension_limits_N
    assert lo < s["tension_min_N"] < s["tension_max_N"] < hi
    # exponential decrease of the feature once the twist is no longer saturated:
    # ‖s‖ ratio over 50 periods = (1 - λT)^50 for the discrete law
    n = np.linalg.norm(res.history["s"], axis=1)
    assert n[150] / n[100] == pytest.approx((1 - 0.5 * 0.1) ** 50, rel=0.05)
    assert res.history["cond_D_a"].shape == (300,)


def test_straight_feature_follows_the_line_and_paper_feature_curves(
    cogiro: RobotModel, fast_run: SimResult
) -> None:
    straight = run(replace(FAST, pbvs=PBVSOptions(gain=0.5, feature="straight")), cogiro)
    paper = fast_run
    assert straight.summary["final_translation_error_m"] < 1e-4
    assert straight.summary["path_deviation_m"] < 1e-2  # zero-order hold at 0.5 m/s, 10 Hz
    assert paper.summary["path_deviation_m"] > 0.05


def test_massless_law_converges_on_the_sagging_plant(cogiro: RobotModel) -> None:
    res = run(replace(FAST, control_law="massless"), cogiro)
    assert res.summary["status"] == "completed"
    assert res.summary["final_translation_error_m"] < 1e-4


def test_smoother_beats_raw_pose_while_holding(cogiro: RobotModel) -> None:
    """Holding at the goal under the paper's noise, same seeds: the smoother averages."""
    hold = SimConfig(
        initial_position_task_m=(2.0, 1.0, 1.0),
        initial_euler_xyz_deg=(0.0, 10.0, 20.0),
        duration_s=60.0,
        tension_gain_per_s=1.0,
    )
    err: dict[str, list[float]] = {"none": [], "smoother": []}
    rot: dict[str, list[float]] = {"none": [], "smoother": []}
    for est in ("none", "smoother"):
        for seed in (0, 1):
            r = run(replace(hold, estimator=est, seed=seed), cogiro)  # type: ignore[arg-type]
            assert r.summary["status"] == "completed"
            err[est].append(float(np.mean(r.history["err_t_true_m"][-200:])))
            rot[est].append(float(np.mean(r.history["err_r_true_rad"][-200:])))
    assert np.mean(err["smoother"]) < np.mean(err["none"]) / 1.5
    assert np.mean(rot["smoother"]) < np.mean(rot["none"]) / 1.5
    # the raw law sits at its noise floor a sqrt(λT / (2 - λT)) (module docs): order check
    floor = 0.05 / math.sqrt(5) * math.sqrt(0.022 / 1.978) * math.sqrt(8 / math.pi)
    assert 0.5 * floor < np.mean(err["none"]) < 2.0 * floor


def test_invalid_measurement_stops_the_servo_safely(cogiro: RobotModel) -> None:
    cfg = replace(FAST, noise=replace(NoiseModel(), translation_max_m=float("nan")))
    res = run(cfg, cogiro)
    assert res.summary["status"] == "measurement_invalid"
    assert "invalid" in res.summary["message"]
    assert res.summary["steps"] == 0
    # the winches never moved: the platform is still at the start
    assert res.summary["final_translation_error_m"] == pytest.approx(math.sqrt(6.0), rel=1e-6)


def test_lost_target_stops_raw_law_but_smoother_predicts_through(cogiro: RobotModel) -> None:
    noise = replace(NoiseModel(), lost_probability=0.2)
    raw = run(replace(FAST, noise=noise, duration_s=10.0), cogiro)
    assert raw.summary["status"] == "measurement_invalid"
    sm = run(
        replace(FAST, noise=noise, duration_s=10.0, estimator="smoother", max_lost_measurements=5),
        cogiro,
    )
    assert sm.summary["status"] == "completed"


def test_slack_cable_stops_the_run_with_a_clear_message(cogiro: RobotModel) -> None:
    tight = cogiro.model_copy(update={"tension_limits_N": [300.0, 5000.0]})
    res = run(replace(FAST, tension_gain_per_s=0.0), tight)
    assert res.summary["status"] == "tension_limit"
    assert "slack" in res.summary["message"]
    assert res.summary["tension_min_N"] < 300.0
    assert res.summary["steps"] < 300


def test_outputs_are_written_and_seeds_are_deterministic(
    cogiro: RobotModel, tmp_path: Path
) -> None:
    cfg = replace(FAST, duration_s=3.0, noise=NoiseModel())
    res = run(cfg, cogiro)
    files = save_result(res, tmp_path, "x") + plots.plot_run(res, tmp_path, "x")
    for f in files:
        assert f.exists() and f.stat().st_size > 0
    data = np.load(tmp_path / "x_history.npz")
    np.testing.assert_array_equal(data["p_true_m"], res.history["p_true_m"])
    header = (tmp_path / "x_history.csv").read_text().splitlines()[0].split(",")
    assert "t_s" in header and "tension_A_N_7" in header
    js = json.loads((tmp_path / "x_summary.json").read_text())
    assert js["summary"]["steps"] == 30
    a = run_seeds(cfg, [0, 1])
    b = run_seeds(cfg, [0, 1])
    assert a["final_translation_error_mm_mean"] == b["final_translation_error_mm_mean"]
    c = run_seeds(cfg, [2, 3])
    assert a["final_translation_error_mm_mean"] != c["final_translation_error_mm_mean"]


def test_run_demo_writes_plots_and_summary(tmp_path: Path) -> None:
    from cdpr_servo.closed_loop import run_demo

    summary = run_demo(tmp_path, seeds=1, duration_s=2.0)
    assert set(summary) == {"none", "smoother"}
    assert summary["smoother"]["steps"] == 20
    assert json.loads((tmp_path / "summary.json").read_text()) == summary
    for est in ("none", "smoother"):
        assert (tmp_path / f"{est}_seed0_errors.png").exists()
        assert (tmp_path / f"{est}_seed0_history.npz").exists()


@pytest.mark.slow
def test_table3_goals_reached_with_documented_settings() -> None:
    """The paper's law within 3× of 8.2 mm / 0.051°, the smoother ≥ 5× better."""
    from cdpr_servo.closed_loop import run_seeds

    seeds = list(range(10))
    raw = run_seeds(SimConfig(estimator="none"), seeds)
    sm = run_seeds(SimConfig(estimator="smoother"), seeds)
    assert raw["converged_runs"] == sm["converged_runs"] == 10
    assert 8.2 / 3 < raw["final_translation_error_mm_mean"] < 8.2 * 3
    assert 0.051 / 3 < raw["final_rotation_error_deg_mean"] < 0.051 * 3
    assert sm["final_translation_error_mm_mean"] * 5 < raw["final_translation_error_mm_mean"]
    assert sm["final_rotation_error_deg_mean"] * 5 < raw["final_rotation_error_deg_mean"]
