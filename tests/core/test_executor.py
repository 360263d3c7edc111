"""The local execution layer: ordering, streaming window, recorded failures, dead workers."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from cdpr_core.executor import (
    ExecutorError,
    LocalExecutor,
    chunks,
    default_executor,
    executor_scope,
    make_executor,
    worker_cache,
)
from tests.core import executor_tasks as tasks


@pytest.mark.parametrize("jobs", [1, 2])
def test_ordered_results_and_recorded_failure(jobs: int) -> None:
    ex = LocalExecutor(jobs)
    res = list(ex.map(tasks.scaled, range(8), shared={"factor": 3, "fail_on_3": True,
                                                       "sleep_first": 0.3}))  # fmt: skip
    assert [r.index for r in res] == list(range(8))
    assert [r.value for r in res if r.ok] == [3 * i for i in range(8) if i != 3]
    bad = res[3]
    assert not bad.ok and bad.value is None
    assert bad.error == "ValueError: item 3 is bad"
    assert bad.traceback is not None and "item 3 is bad" in bad.traceback


@pytest.mark.parametrize("jobs", [1, 2])
def test_each_result_has_its_start_wall_and_cpu_time(jobs: int) -> None:
    t0 = time.time()
    res = list(LocalExecutor(jobs).map(tasks.scaled, range(4), shared={
        "factor": 1, "sleep_first": 0.3, "fail_on_3": True}))  # fmt: skip
    t1 = time.time()
    for r in res:  # the failed one too
        assert t0 <= r.start_s <= r.start_s + r.exec_s <= t1 + 1e-3
        assert 0 <= r.cpu_s
    # item 0 sleeps 0.3 s: wall time, hardly any CPU
    assert res[0].exec_s >= 0.3 and res[0].cpu_s < 0.5 * res[0].exec_s
    assert not res[3].ok and res[3].exec_s >= 0


def test_unordered_streams_as_finished() -> None:
    # item 0 sleeps: with two workers, later items finish (and are yielded) before it
    res = list(LocalExecutor(2).map(tasks.scaled, range(6), shared={"factor": 1,
                                    "sleep_first": 1.5}, ordered=False))  # fmt: skip
    assert sorted(r.index for r in res) == list(range(6))
    assert res[0].index != 0
    assert len({r.worker for r in res}) == 2


def test_pool_is_kept_across_maps_each_with_its_shared_context() -> None:
    with LocalExecutor(2) as ex:
        a = list(ex.map(tasks.scaled, range(6), shared={"factor": 2, "sleep_first": 0.3}))
        b = list(ex.map(tasks.scaled, range(6), shared={"factor": 5, "sleep_first": 0.3}))
        assert [r.value for r in a] == [2 * i for i in range(6)]
        assert [r.value for r in b] == [5 * i for i in range(6)]
        assert len({r.worker for r in a}) == 2
        assert {r.worker for r in b} == {r.worker for r in a}  # the same two processes
        # a map left before its end stops its pool; the next map starts a new one
        it = ex.map(tasks.scaled, range(50), shared={"factor": 1})
        next(it)
        it.close()
        c = list(ex.map(tasks.scaled, range(4), shared={"factor": 3}))
        assert [r.value for r in c] == [0, 3, 6, 9]
        assert not {r.worker for r in c} & {r.worker for r in a}
    assert list(ex.map(tasks.scaled, [2], shared={"factor": 4}))[0].value == 8  # after close


def test_dead_worker_is_replaced_and_its_task_retried(tmp_path: Path) -> None:
    res = list(LocalExecutor(2, retries=2).map(tasks.dies_once, range(5), shared=str(tmp_path)))
    assert all(r.ok for r in res), [r.error for r in res]
    assert [r.value[0] for r in res] == list(range(5))
    assert res[1].attempts == 2


def test_worker_dying_every_time_is_recorded(tmp_path: Path) -> None:
    res = list(LocalExecutor(2, retries=1).map(tasks.always_dies, range(4)))
    assert not res[0].ok and res[0].error is not None and "died" in res[0].error
    assert res[0].attempts == 2
    assert [r.value for r in res[1:]] == [1, 2, 3]


def test_worker_cache_rebuilds_on_a_new_key() -> None:
    built: list[str] = []

    def build(k: str) -> str:
        built.append(k)
        return k.upper()

    assert worker_cache("t", "a", lambda: build("a")) == "A"
    assert worker_cache("t", "a", lambda: build("a")) == "A"
    assert worker_cache("t", "b", lambda: build("b")) == "B"
    assert built == ["a", "b"]


def test_scope_prefers_given_then_installed_executor() -> None:
    mine = LocalExecutor(2)
    with executor_scope(1) as ex:
        assert isinstance(ex, LocalExecutor) and ex.jobs == 1
    with default_executor(mine):
        with executor_scope(1) as ex:
            assert ex is mine
    with executor_scope(1, mine) as ex:
        assert ex is mine


def test_bad_options_are_clear_errors() -> None:
    with pytest.raises(ExecutorError, match="--jobs"):
        make_executor("local", 0)
    with pytest.raises(ExecutorError, match="unknown executor"):
        make_executor("dask", 1)
    with pytest.raises(ExecutorError, match="--ray-address needs --executor ray"):
        make_executor("local", 1, "auto")
    with pytest.raises(ExecutorError, match="must be auto or HOST:PORT"):
        make_executor("ray", 1, "nowhere")
    with pytest.raises(ExecutorError, match="no Ray cluster at 127.0.0.1:9"):
        make_executor("ray", 1, "127.0.0.1:9")
    assert chunks(list(range(5)), 2) == [[0, 1], [2, 3], [4]]
