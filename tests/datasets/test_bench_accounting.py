"""The timeline accounting of ``cdpr bench executor``: its figures add up, on a timeline
built by hand (exact values) and on real worker processes (the tasks' CPU against their
processes' CPU clocks)."""

from __future__ import annotations

import time
from typing import Any

import pytest

from cdpr_core.executor import LocalExecutor
from cdpr_datasets.bench_accounting import (
    LOSS_TERMS,
    MapWindow,
    RecordingExecutor,
    TaskSpan,
    accounting,
    loss_breakdown,
)
from cdpr_datasets.bench_executor import _probe, on_each_worker


def _by_hand() -> tuple[dict[str, Any], dict[str, Any]]:
    # 1 worker: 4 tasks back to back in [1, 9], serial 1 s before and 1 s after
    one = RecordingExecutor(None)
    one.windows = [MapWindow(1.0, 0.0, 9.0, 7.9)]
    one.tasks = [TaskSpan("a", 1.0 + 2 * k, 1.9, 1.8) for k in range(4)]
    # 2 workers: window [1, 6]; "a" busy 1.0-3.0 and 3.1-5.5, "b" busy 1.2-3.2 and 3.2-4.2
    two = RecordingExecutor(None)
    two.windows = [MapWindow(1.0, 0.1, 6.0, 0.5)]
    two.tasks = [TaskSpan("a", 1.0, 2.0, 1.9), TaskSpan("b", 1.2, 2.0, 2.0),
                 TaskSpan("a", 3.1, 2.4, 2.2), TaskSpan("b", 3.2, 1.0, 0.9)]  # fmt: skip
    return (accounting(one, 0.0, 10.0, 8.0, in_process=True),
            accounting(two, 0.0, 7.0, 0.6, in_process=False))  # fmt: skip


def test_accounting_of_a_timeline_built_by_hand() -> None:
    one, two = _by_hand()
    assert (one["wall_s"], one["serial_s"], one["window_s"]) == (10.0, 2.0, 8.0)
    assert one["task_busy_s"] == pytest.approx(7.6) and one["task_cpu_s"] == pytest.approx(7.2)
    # in-process, the tasks' CPU is not the driver's: 7.9 s in the map, 7.2 s of it tasks
    assert one["driver_cpu_s_window"] == pytest.approx(0.7)
    assert one["driver_cpu_s_serial"] == pytest.approx(0.1)
    assert (two["wall_s"], two["serial_s"], two["window_s"]) == (7.0, 2.0, 5.0)
    a, b = two["workers"]  # busiest first
    assert (a["worker"], a["tasks"], b["worker"], b["tasks"]) == ("a", 2, "b", 2)
    assert a["busy_s"] == pytest.approx(4.4) and b["busy_s"] == pytest.approx(3.0)
    assert a["cpu_s"] == pytest.approx(4.1) and b["cpu_s"] == pytest.approx(2.9)
    assert a["busy_fraction"] == pytest.approx(4.4 / 5.0)
    assert (a["idle_head_s"], a["idle_gap_s"], a["idle_tail_s"]) == pytest.approx((0, .1, .5))
    assert (b["idle_head_s"], b["idle_gap_s"], b["idle_tail_s"]) == pytest.approx((.2, 0, 1.8))
    for w in (a, b):  # a worker's window is busy or idle
        assert w["busy_s"] + w["idle_head_s"] + w["idle_gap_s"] + w["idle_tail_s"] == \
            pytest.approx(two["window_s"])  # fmt: skip
    assert (two["task_cpu_s_min"], two["task_cpu_s_max"]) == (0.9, 2.2)
    assert two["max_worker_busy_s"] == pytest.approx(4.4)
    assert two["load_balance_bound"] == pytest.approx(7.4 / 4.4)
    assert two["cpu_balance_bound"] == pytest.approx(7.0 / 4.1)
    assert two["driver_cpu_s_window"] == pytest.approx(0.4)
    assert two["driver_cpu_s_serial"] == pytest.approx(0.2)
    assert two["driver_cpu_share_window"] == pytest.approx(0.4 / 5.0)


def test_loss_terms_add_up_to_the_loss_against_half_the_one_worker_time() -> None:
    one, two = _by_hand()
    loss = loss_breakdown(one, two)
    assert loss["loss_s"] == pytest.approx(7.0 - 10.0 / 2)
    assert sum(loss[f"{k}_s"] for k in LOSS_TERMS) == pytest.approx(loss["loss_s"], abs=1e-12)
    assert loss["serial_s"] == pytest.approx(2.0 - 1.0)
    assert loss["task_cpu_inflation_s"] == pytest.approx((7.0 - 7.2) / 2)
    assert loss["task_off_cpu_s"] == pytest.approx(((7.4 - 7.0) - (7.6 - 7.2)) / 2)
    assert loss["imbalance_s"] == pytest.approx(4.4 - 7.4 / 2)
    assert loss["worker_idle_s"] == pytest.approx((5.0 - 4.4) - (8.0 - 7.6) / 2)
    assert loss["speedup_without_serial"] == pytest.approx(10.0 / (7.0 - 1.0))


def _spin(_: Any, seconds: float) -> float:
    """Burn ``seconds`` of this process's CPU."""
    c0 = time.process_time()
    while time.process_time() - c0 < seconds:
        pass
    return seconds


def _import_here(_: Any) -> None:
    """Nothing, but a worker running it imports this module (where :func:`_spin` is)."""


def test_tasks_cpu_is_their_workers_cpu_on_real_processes() -> None:
    with LocalExecutor(2) as ex:
        on_each_worker(ex, _import_here, None)  # both workers started, this module imported
        before = on_each_worker(ex, _probe, None)
        rec = RecordingExecutor(ex)
        c0, t0 = time.process_time(), time.time()
        got = [r.value for r in rec.map(_spin, [0.05] * 8)]
        t1, cpu_driver = time.time(), time.process_time() - c0
        after = on_each_worker(ex, _probe, None)
    acc = accounting(rec, t0, t1, cpu_driver, in_process=False)
    assert got == [0.05] * 8 and acc["tasks"] == 8 and len(acc["workers"]) == 2
    workers_cpu = sum(after[p]["cpu_s"] - before[p]["cpu_s"] for p in before)
    # every task burnt its 50 ms; the workers' clocks also count the pool's plumbing and
    # the probes' own waiting: the tasks are at least 80 % of it, never more than all of it
    assert acc["task_cpu_s"] >= 8 * 0.05
    assert 0.8 * workers_cpu <= acc["task_cpu_s"] <= workers_cpu + 1e-3
    assert sum(w["busy_s"] for w in acc["workers"]) == pytest.approx(acc["task_busy_s"])
    assert acc["serial_s"] + acc["window_s"] == pytest.approx(acc["wall_s"])
    for w in acc["workers"]:
        assert 0 < w["busy_fraction"] <= 1 + 1e-6
        assert min(w["idle_head_s"], w["idle_gap_s"], w["idle_tail_s"]) >= 0
