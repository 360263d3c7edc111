"""Closed-loop runs as tasks of the execution layer (:mod:`cdpr_core.executor`).

``run_seed(cfg, seed)`` is the task function of ``cdpr servo sim`` over seeds and of the
sweeps: the robot model is loaded once per worker (cached by name), and only the summary
travels back unless the history is asked for.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from cdpr_core.executor import worker_cache
from cdpr_servo.closed_loop import SimConfig, SimResult, run
from cdpr_servo.robot import RobotModel, load_robot


def worker_robot(name: str) -> RobotModel:
    """The robot ``name`` (preset or robot.yaml), loaded once per worker process."""
    return worker_cache("cdpr_servo.robot", name, lambda: load_robot(name))  # type: ignore[no-any-return]


def run_seed(shared: tuple[SimConfig, bool], seed: int) -> SimResult | dict[str, Any]:
    """Run ``cfg`` with ``seed``; ``shared = (cfg, keep_history)``.

    Returns the :class:`~cdpr_servo.closed_loop.SimResult` when ``keep_history``, else its
    summary dict (what a sweep records: ~1 kB instead of the ~2 MB history).
    """
    cfg, keep_history = shared
    res = run(replace(cfg, seed=int(seed)), worker_robot(cfg.robot))
    return res if keep_history else res.summary
