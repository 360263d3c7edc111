"""``cdpr bench executor``: what it reports and that its timed sections are warm.

Wall-clock values are not asserted (they depend on the machine's load); the structure, the
byte identity of the cases and the absence of first-time work in the timed runs are.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest

from cdpr_core.executor import LocalExecutor
from cdpr_datasets.bench_accounting import LOSS_TERMS
from cdpr_datasets.bench_executor import _probe, bench_executor, on_each_worker, timed_case
from cdpr_datasets.make_sets import SetSpec, make_set

FIRST_TIME = ("modules", "jit_signatures", "ray_maps", "static_layers", "new_workers")


def test_bench_reports_warm_cases_side_by_side() -> None:
    res = bench_executor(frames=1, resolution_scale=0.05, sweep_runs=2, sweep_duration_s=0.5,
                         executors=("local",), full_res=False)  # fmt: skip
    assert len(res["machine_load"]["before"]) == 3 and len(res["machine_load"]["after"]) == 3
    for part in ("render", "sweep"):
        r = res[part]
        assert set(r["cases"]) == {"local_1", "local_2"} and r["work"]
        for c in r["cases"].values():
            assert c["wall_s"] > 0 and c["cpu_s"] > 0
            assert abs(c["cpu_s"] - c["cpu_s_driver"] - c["cpu_s_workers"]) < 1e-9
            assert len(c["load_before"]) == 3 and len(c["load_after"]) == 3
            # the warm-up did the one-off work: nothing is imported, compiled or built from
            # scratch while the clock runs
            assert all(c["first_time_work"][k] == 0 for k in FIRST_TIME), c["first_time_work"]
            # the timeline: every task seen, its CPU that of the processes that ran it
            t = c["timeline"]
            assert t["tasks"] == (12 if part == "render" else 2)
            assert t["serial_s"] + t["window_s"] == pytest.approx(t["wall_s"])
            assert t["wall_s"] == pytest.approx(c["wall_s"], abs=0.05)
            assert sum(w["busy_s"] for w in t["workers"]) == pytest.approx(t["task_busy_s"])
            assert sum(w["tasks"] for w in t["workers"]) == t["tasks"]
            assert 0 < t["task_cpu_fraction_of_process_cpu"] <= 1 + 1e-3
            assert 1.0 - 1e-9 <= t["load_balance_bound"] <= len(t["workers"]) + 1e-9
        one, two = r["cases"]["local_1"], r["cases"]["local_2"]
        loss = r["loss_local_2_vs_1"]
        assert sum(loss[f"{k}_s"] for k in LOSS_TERMS) == pytest.approx(loss["loss_s"])
        assert len(two["timeline"]["workers"]) == 2 and len(one["timeline"]["workers"]) == 1
        assert r["speedup_local_2_vs_1"] == one["wall_s"] / two["wall_s"]
        assert r["efficiency_local_2_workers"] == r["speedup_local_2_vs_1"] / 2
        assert one["cpu_s_workers"] == 0.0 and two["cpu_s_workers"] > 0  # pool's CPU counted
        # the same work in both: as many per-set renderers built from the memoised ray maps;
        # the set's static scene once per worker (one more with 2 workers)
        assert two["first_time_work"]["worker_cache_builds"] == \
            one["first_time_work"]["worker_cache_builds"] + (part == "render")  # fmt: skip
    assert res["render"]["identical_bytes_across_cases"]
    assert res["sweep"]["identical_results_across_cases"]
    assert res["sweep"]["steps_per_run"] == 5 and "5 control periods" in res["sweep"]["work"]


def _nothing(_: Any) -> None:
    return None


def test_probe_sees_first_time_work_of_a_cold_worker(tmp_path: Path) -> None:
    # without a warm-up, the timed run builds the cameras' ray maps: the probe must see it
    spec = SetSpec("cogiro", "sequence", 0, 1, 0.06, "ideal", cameras=["cam00", "cam04"])

    def work(ex: Any, warm_up: bool) -> None:
        if not warm_up:
            make_set(spec, tmp_path / "set", overwrite=True, progress=False, executor=ex)

    with LocalExecutor(2) as ex:
        pids = on_each_worker(ex, _probe, None)
        assert len(pids) == 2 and os.getpid() not in pids
        cold = timed_case(ex, work, _nothing, None)
    assert cold["first_time_work"]["ray_maps"] == 2
    assert cold["first_time_work"]["static_layers"] == 2
