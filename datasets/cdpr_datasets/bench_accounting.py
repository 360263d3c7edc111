"""Where a parallel job's wall time goes: the timeline of its tasks, per worker and driver.

:class:`RecordingExecutor` wraps an executor and records, for every task of every
:meth:`~RecordingExecutor.map`, the worker that ran it, when it started, its wall time and
the CPU time its worker spent on it (:class:`cdpr_core.executor.TaskResult`), and for the
driver the time and CPU it spent inside each map (submitting, collecting, handling the
results: writing images, appending records) against outside (its serial part, where no task
runs). :func:`accounting` turns that into figures a reader can check against the wall time,
:func:`loss_breakdown` splits what 2 workers lose against half the 1-worker wall time into
terms that add up to it.

Timestamps are ``time.time()`` of the host: comparable between the processes of one machine
(the benchmark's case), not between the nodes of a cluster.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

from cdpr_core.executor import TaskResult


@dataclass
class TaskSpan:
    """One finished task: ``worker`` (``pid@host``), ``start_s`` (epoch, s), ``exec_s`` (wall,
    s) and ``cpu_s`` (its worker's CPU time while it ran, s)."""

    worker: str
    start_s: float
    exec_s: float
    cpu_s: float

    @property
    def end_s(self) -> float:
        """When the task ended (epoch, s)."""
        return self.start_s + self.exec_s


@dataclass
class MapWindow:
    """One :meth:`RecordingExecutor.map`: from the call to the last result handled (epoch
    seconds) and the driver's CPU clock at both ends (``time.process_time``, s)."""

    t_call: float
    cpu_call: float
    t_end: float = 0.0
    cpu_end: float = 0.0


@dataclass
class RecordingExecutor:
    """An executor that runs everything on ``inner`` and records the timeline (see the module
    docstring); usable wherever the project takes ``executor=``."""

    inner: Any
    tasks: list[TaskSpan] = field(default_factory=list)
    windows: list[MapWindow] = field(default_factory=list)

    @property
    def kind(self) -> str:
        """The wrapped executor's kind."""
        return str(self.inner.kind)

    @property
    def jobs(self) -> int:
        """The wrapped executor's workers."""
        return int(self.inner.jobs)

    def map(self, fn: Callable[[Any, Any], Any], items: Iterable[Any], **kwargs: Any
            ) -> Iterator[TaskResult]:  # fmt: skip
        """``inner.map``, recording each result's span and the driver's time in the map."""
        w = MapWindow(time.time(), time.process_time())
        try:
            for r in self.inner.map(fn, items, **kwargs):
                if r.start_s > 0:
                    self.tasks.append(TaskSpan(r.worker, r.start_s, r.exec_s, r.cpu_s))
                yield r
        finally:
            w.t_end, w.cpu_end = time.time(), time.process_time()
            self.windows.append(w)

    def close(self) -> None:
        """Nothing: the wrapped executor belongs to the caller."""

    def __enter__(self) -> RecordingExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def accounting(rec: RecordingExecutor, t0: float, t1: float, cpu_driver_s: float,
               in_process: bool) -> dict[str, Any]:  # fmt: skip
    """The timeline of a timed section ``[t0, t1]`` (epoch s) run on ``rec``.

    Parameters
    ----------
    rec : the executor the section ran on (its maps ended within ``[t0, t1]``).
    t0, t1 : the section's start and end, ``time.time()``, s.
    cpu_driver_s : the driver's CPU time over the section, s.
    in_process : the tasks ran in the driver (``LocalExecutor(1)``): their CPU is then not
        the driver's own.

    Returns
    -------
    dict
        ``wall_s``; ``serial_s`` (outside every map: the driver alone, no task can run) and
        ``window_s`` (inside the maps), adding up to ``wall_s``; ``tasks``, ``task_busy_s``
        (sum of the tasks' wall times) and ``task_cpu_s`` (their CPU; ``task_cpu_s_min`` /
        ``_max``: the cheapest and the costliest task, the spread of the work); per worker
        (``workers``, busiest first): tasks, ``busy_s``, ``cpu_s``, ``busy_fraction``
        (``busy_s / window_s``) and its idle time in the window, split into ``idle_head_s``
        (before its first task), ``idle_gap_s`` (between tasks) and ``idle_tail_s`` (after
        its last task: nothing left to run, the load imbalance); ``max_worker_busy_s``;
        ``load_balance_bound`` (``task_busy_s / max_worker_busy_s``: the speedup this split
        of the work allows, at most the number of workers) and ``cpu_balance_bound`` (the
        same from the workers' task CPU: what the split allows on an otherwise idle machine,
        whatever the load was); ``driver_cpu_s_serial``,
        ``driver_cpu_s_window`` (the driver's CPU in the maps, the tasks' own CPU excluded
        in-process) and ``driver_cpu_share_window`` (``driver_cpu_s_window / window_s``: the
        share of a core the driver takes while the workers run).
    """
    wall = t1 - t0
    window = sum(w.t_end - w.t_call for w in rec.windows)
    w0 = min((w.t_call for w in rec.windows), default=t0)
    w1 = max((w.t_end for w in rec.windows), default=t0)
    cpu_window = sum(w.cpu_end - w.cpu_call for w in rec.windows)
    task_cpu = sum(t.cpu_s for t in rec.tasks)
    per: dict[str, list[TaskSpan]] = {}
    for t in rec.tasks:
        per.setdefault(t.worker, []).append(t)
    workers: list[dict[str, Any]] = []
    for name, spans in per.items():
        spans.sort(key=lambda s: s.start_s)
        busy = sum(s.exec_s for s in spans)
        head = max(spans[0].start_s - w0, 0.0)
        tail = max(w1 - max(s.end_s for s in spans), 0.0)
        workers.append({"worker": name, "tasks": len(spans), "busy_s": busy,
                        "cpu_s": sum(s.cpu_s for s in spans),
                        "busy_fraction": busy / window if window > 0 else 0.0,
                        "idle_head_s": head, "idle_tail_s": tail,
                        "idle_gap_s": max(window - busy - head - tail, 0.0)})  # fmt: skip
    workers.sort(key=lambda w: -w["busy_s"])
    busy_sum = sum(t.exec_s for t in rec.tasks)
    max_busy = workers[0]["busy_s"] if workers else 0.0
    max_cpu = max((w["cpu_s"] for w in workers), default=0.0)
    driver_window = cpu_window - (task_cpu if in_process else 0.0)
    return {
        "wall_s": wall, "serial_s": wall - window, "window_s": window,
        "tasks": len(rec.tasks), "task_busy_s": busy_sum, "task_cpu_s": task_cpu,
        "task_cpu_s_min": min((t.cpu_s for t in rec.tasks), default=0.0),
        "task_cpu_s_max": max((t.cpu_s for t in rec.tasks), default=0.0),
        "workers": workers, "max_worker_busy_s": max_busy,
        "load_balance_bound": busy_sum / max_busy if max_busy > 0 else 0.0,
        "cpu_balance_bound": task_cpu / max_cpu if max_cpu > 0 else 0.0,
        "driver_cpu_s_serial": cpu_driver_s - cpu_window,
        "driver_cpu_s_window": driver_window,
        "driver_cpu_share_window": driver_window / window if window > 0 else 0.0,
    }  # fmt: skip


LOSS_TERMS = ("serial", "task_cpu_inflation", "task_off_cpu", "imbalance", "worker_idle")
"""The terms of :func:`loss_breakdown`, in the order they are reported."""


def loss_breakdown(one: dict[str, Any], two: dict[str, Any]) -> dict[str, float]:
    """What the 2-worker run loses against half the 1-worker wall time, in seconds of its
    wall time, from the :func:`accounting` of each; the terms add up to ``loss_s``.

    - ``serial``: the driver's serial part, which 2 workers do not shorten
      (``serial_2 - serial_1 / 2``);
    - ``task_cpu_inflation``: the same tasks cost more CPU with both cores busy (caches,
      memory bandwidth, frequency): ``(task_cpu_2 - task_cpu_1) / 2``;
    - ``task_off_cpu``: a running task waiting for a core (the driver, the system or other
      processes have it): the growth of ``task_busy - task_cpu``, halved;
    - ``imbalance``: the busiest worker's excess over the mean (``max_busy - busy / 2``);
    - ``worker_idle``: the busiest worker's idle time in the window (dispatch, gaps between
      its tasks, the driver handling the last result), against the 1-worker run's, halved.

    ``speedup_without_<term>``: the 1-worker wall time over the 2-worker one without that
    term.
    """
    terms = {
        "serial": two["serial_s"] - one["serial_s"] / 2,
        "task_cpu_inflation": (two["task_cpu_s"] - one["task_cpu_s"]) / 2,
        "task_off_cpu": ((two["task_busy_s"] - two["task_cpu_s"])
                         - (one["task_busy_s"] - one["task_cpu_s"])) / 2,
        "imbalance": two["max_worker_busy_s"] - two["task_busy_s"] / 2,
        "worker_idle": (two["window_s"] - two["max_worker_busy_s"])
        - (one["window_s"] - one["task_busy_s"]) / 2,
    }  # fmt: skip
    out: dict[str, float] = {"loss_s": two["wall_s"] - one["wall_s"] / 2}
    out.update({f"{k}_s": v for k, v in terms.items()})
    for k, v in terms.items():
        rest = two["wall_s"] - v
        out[f"speedup_without_{k}"] = one["wall_s"] / rest if rest > 0 else 0.0
    return out
