"""The perception speed-ups keep the accuracy: on one small rendered sequence, in one run, the
cable tangents with the reused (equilibrium-corrected) tension distribution against those with
a distribution solved afresh at every frame, and the bench's per-stage CPU figures."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cdpr_perception.bench import STAGES, run_perception_bench, stage_table
from cdpr_perception.cable_prior import PerceptionPriors
from cdpr_servo.perception_cable_prior import RobotCablePrior
from cdpr_servo.robot import load_robot

from .sequence_set import write_sequence_set


@pytest.fixture(scope="module")
def seq(tmp_path_factory):  # type: ignore[no-untyped-def]
    out = tmp_path_factory.mktemp("speed") / "seq"
    # 10 cm steps: every frame after the first reuses the first frame's distribution
    write_sequence_set(out, n_frames=3, seed=5, pose_scale=0.4, stereo_scale=0.3, step_m=0.1)
    return out


def _priors(seq, reuse_m: float) -> PerceptionPriors:  # type: ignore[no-untyped-def]
    robot = load_robot(seq / "robot.yaml")
    return PerceptionPriors(RobotCablePrior(robot, tension_reuse_m=reuse_m),
                            np.asarray(robot.home_T_base_platform, dtype=np.float64))


def test_reused_tensions_keep_the_tangent_and_pose_accuracy(seq) -> None:  # type: ignore[no-untyped-def]
    """Same sequence, same run: the default prior (the first frame's tension distribution
    moved to each pose's equilibrium) against one solving the distribution at every frame
    (``tension_reuse_m=0``, the prior before the change). The pose does not depend on the
    cable prior (identical errors); the tangent errors stay within 0.001 deg of the exact
    prior's, mean below 0.02 deg, and every tangent is measured in both."""
    from cdpr_datasets.dataset_io import DatasetReader

    gt = DatasetReader(seq).groundtruth_platform()
    probe = _priors(seq, 0.5).cables
    assert isinstance(probe, RobotCablePrior)
    for fid in sorted(gt):
        probe.curves(gt[fid])
    assert probe._H_cache is not None  # the set's poses all reuse the first one's solve
    np.testing.assert_array_equal(probe._H_cache[0], gt[min(gt)])
    exact = run_perception_bench(seq, priors=_priors(seq, 0.0))
    reused = run_perception_bench(seq, priors=_priors(seq, 0.5))
    for key in ("pose_trans_err_mm_mean", "pose_rot_err_deg_mean", "pose_nees_mean"):
        assert reused[key] == exact[key], key
    assert reused["tangent_detect_rate"] == exact["tangent_detect_rate"]
    assert reused["tangent_detect_rate"] > 0.7
    assert reused["tangent_err_deg_mean"] < 0.02
    assert abs(reused["tangent_err_deg_mean"] - exact["tangent_err_deg_mean"]) < 1e-3
    assert abs(reused["tangent_err_deg_p95"] - exact["tangent_err_deg_p95"]) < 2e-3


def test_bench_reports_the_cpu_of_every_stage(seq) -> None:  # type: ignore[no-untyped-def]
    """Mean and p95 CPU of each stage (the smoother included) and the frame-set rate one core
    sustains, consistent with each other; the text table lists every stage."""
    r = run_perception_bench(seq, priors=_priors(seq, 0.5))
    for name in STAGES:
        for stat in ("mean", "p95"):
            v = r[f"cpu_{name}_ms_{stat}"]
            assert v is not None and math.isfinite(v) and v >= 0, (name, stat)
    assert r["cpu_smoother_ms_mean"] > 0  # the smoother ran on every tracking frame
    assert r["cpu_pipeline_ms_mean"] >= r["latency_cpu_ms_mean"]
    assert r["cpu_frame_sets_per_s"] == pytest.approx(1e3 / r["cpu_pipeline_ms_mean"])
    table = stage_table(r)
    for name in (*STAGES, "pipeline"):
        assert name in table
