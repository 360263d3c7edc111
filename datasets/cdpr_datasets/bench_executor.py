"""Benchmark of the execution layer (``cdpr bench executor --json``): Ray against local.

Measured in one run, side by side:

- **per-task overhead**: wall time per empty task, through Ray (1 worker, one task in flight:
  submit, schedule, run, fetch) and through the local pool, against the wall time of a render
  task at full resolution (:data:`cdpr_datasets.make_sets.RESULT_BUDGET_PX` worth of frames of
  a 4096 x 3000 pose camera, timed in this process after the camera's set-up) plus the cost
  of moving that task's PNG bytes back through Ray (a task returning as many random bytes);
- **throughput**: empty tasks per second through Ray with 2 workers;
- **2 workers against 1**: wall time of the same small set rendered (``frames`` frames, 12
  cameras, ``resolution_scale``) and of the same ``sweep_runs``-run sweep, locally and on Ray,
  with 1 and 2 workers; the sets are compared byte for byte;
- **bytes per task**: pickled item and result of a render task and of a sweep run, and the
  shared context each worker receives once.

Wall-clock figures depend on the load of the machine: ``load_average_1min`` is reported.
"""

from __future__ import annotations

import os
import pickle
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from cdpr_core.executor import LocalExecutor, RayExecutor, TaskResult


def _noop(shared: Any, item: Any) -> Any:
    return item


def _payload(shared: Any, n_bytes: int) -> bytes:
    return np.random.default_rng(n_bytes).integers(0, 255, n_bytes, dtype=np.uint8).tobytes()


def _time_map(ex: Any, fn: Any, items: list[Any], shared: Any = None,
              max_in_flight: int | None = None) -> tuple[float, list[TaskResult]]:  # fmt: skip
    t0 = time.perf_counter()
    res = list(ex.map(fn, items, shared=shared, max_in_flight=max_in_flight))
    dt = time.perf_counter() - t0
    bad = [r.error for r in res if not r.ok]
    if bad:
        raise RuntimeError(f"benchmark task failed: {bad[0]}")
    return dt, res


def _full_res_render_task_s(progress: bool) -> dict[str, Any]:
    """Wall time of one full-resolution render task of a pose camera (after its set-up)."""
    import cv2

    from cdpr_datasets.make_sets import (
        RESULT_BUDGET_PX,
        _render_chunk,
        _RenderContext,
        _RenderTask,
        sequence_plan,
    )
    from cdpr_datasets.render import NOISE_PRESETS
    from cdpr_datasets.site_presets import load_site_preset
    from cdpr_servo.robot import load_robot

    cv2.setNumThreads(1)
    robot = load_robot("cogiro")
    rig, targets, site = load_site_preset("cogiro-12")
    cam = next(c.name for c in rig.cameras if c.role == "pose")
    px = rig[cam].width * rig[cam].height
    n = max(1, RESULT_BUDGET_PX // px)
    plans = sequence_plan(robot, n + 1)
    ctx = _RenderContext("bench", rig, targets, site, robot, NOISE_PRESETS["nominal"], 0,
                         {c: i for i, c in enumerate(rig.names)})  # fmt: skip
    t0 = time.perf_counter()
    _render_chunk(ctx, _RenderTask(cam, plans[:1]))  # set-up (ray map, static layer) + 1 frame
    t_setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = _render_chunk(ctx, _RenderTask(cam, plans[1:]))
    t_task = time.perf_counter() - t0
    return {"camera": cam, "resolution": list(rig[cam].resolution), "frames_per_task": n,
            "task_s": t_task, "setup_plus_one_frame_s": t_setup,
            "png_bytes_per_task": int(sum(len(p) for _, _, p in out))}  # fmt: skip


def _render_set(ex: Any, out: Path, frames: int, scale: float) -> float:
    from cdpr_datasets.make_sets import SetSpec, make_set

    if out.exists():
        shutil.rmtree(out)
    t0 = time.perf_counter()
    make_set(SetSpec("cogiro", "sequence", 0, frames, scale, "nominal"), out, progress=False,
             executor=ex)  # fmt: skip
    return time.perf_counter() - t0


def _same_images(a: Path, b: Path) -> bool:
    files = sorted(p.relative_to(a) for p in a.rglob("*.png"))
    return bool(files) and all((a / f).read_bytes() == (b / f).read_bytes() for f in files)


def bench_executor(frames: int = 8, resolution_scale: float = 0.25, sweep_runs: int = 20,
                   sweep_duration_s: float = 20.0, address: str | None = None,
                   progress: bool = False) -> dict[str, Any]:  # fmt: skip
    """Run the benchmark; returns one JSON-ready dict (see the module docstring)."""
    import ray

    from cdpr_datasets.make_sets import render_tasks
    from cdpr_datasets.sweep import parse_spec, read_records, run_sweep
    from cdpr_datasets.sweep import sweep_runs as spec_runs

    res: dict[str, Any] = {"load_average_1min": os.getloadavg()[0], "cpus": os.cpu_count()}
    tmp = Path(tempfile.mkdtemp(prefix="cdpr-bench-executor-"))
    try:
        full = _full_res_render_task_s(progress)
        res["full_res_render_task"] = full
        t0 = time.perf_counter()
        ray2 = RayExecutor(2, address)
        res["ray_start_s"] = time.perf_counter() - t0
        ray1 = RayExecutor(1, address)
        # warm both: workers started, function exported
        _time_map(ray2, _noop, list(range(4)))
        n = 200
        t_ray1, _ = _time_map(ray1, _noop, list(range(n)), max_in_flight=1)
        t_ray2, _ = _time_map(ray2, _noop, list(range(n)), max_in_flight=8)
        loc2 = LocalExecutor(2)
        t_loc, _ = _time_map(loc2, _noop, list(range(n)))
        nb = int(full["png_bytes_per_task"])
        t_b0 = time.perf_counter()
        _time_map(ray1, _payload, [nb] * 3, max_in_flight=1)
        t_bytes = (time.perf_counter() - t_b0) / 3
        t_gen0 = time.perf_counter()
        for _ in range(3):
            _payload(None, nb)
        t_gen = (time.perf_counter() - t_gen0) / 3
        per_task = t_ray1 / n
        move = max(t_bytes - t_gen - per_task, 0.0)
        res["ray_task_overhead_ms"] = 1e3 * per_task
        res["local_pool_task_overhead_ms"] = 1e3 * t_loc / n
        res["ray_tasks_per_s_2_workers"] = n / t_ray2
        res["ray_bytes_transfer_ms_per_render_task"] = 1e3 * move
        res["ray_overhead_fraction_of_full_res_render_task"] = (per_task + move) / full["task_s"]
        res["goal_overhead_fraction"] = 0.05
        # rendering: 2 workers against 1, local and Ray, same bytes
        walls = {}
        for name, ex in (("local_1", LocalExecutor(1)), ("local_2", LocalExecutor(2)),
                         ("ray_1", ray1), ("ray_2", ray2)):  # fmt: skip
            walls[name] = _render_set(ex, tmp / name, frames, resolution_scale)
        res["render"] = {
            "frames": frames, "cameras": 12, "resolution_scale": resolution_scale,
            "wall_s": walls,
            "speedup_local_2_vs_1": walls["local_1"] / walls["local_2"],
            "speedup_ray_2_vs_1": walls["ray_1"] / walls["ray_2"],
            "ray_vs_local_1_worker": walls["ray_1"] / walls["local_1"],
            "identical_bytes_ray_vs_local": _same_images(tmp / "local_1", tmp / "ray_2"),
        }
        from cdpr_datasets.make_sets import _RenderContext, sequence_plan
        from cdpr_datasets.render import NOISE_PRESETS
        from cdpr_datasets.site_presets import load_site_preset
        from cdpr_servo.robot import load_robot

        rig_full, targets, site = load_site_preset("cogiro-12")
        rig = rig_full.scaled(resolution_scale)
        robot = load_robot("cogiro")
        plans = sequence_plan(robot, frames)
        tasks = render_tasks(rig, rig.names, plans, 2)
        ctx = _RenderContext("b", rig, targets, site, robot, NOISE_PRESETS["nominal"], 0, {})
        png = sum(p.stat().st_size for p in (tmp / "local_1").rglob("*.png"))
        res["render"]["tasks"] = len(tasks)
        res["render"]["bytes_per_task_in"] = float(np.mean([len(pickle.dumps(t)) for t in tasks]))
        res["render"]["bytes_per_task_out"] = png / len(tasks)
        res["render"]["shared_context_bytes_once_per_worker"] = len(pickle.dumps(ctx))
        res["full_res_render_task"]["bytes_per_task_out"] = nb
        # a sweep of `sweep_runs` runs
        seeds = max(1, sweep_runs // 2)
        spec = parse_spec({"seeds": seeds, "base": {"duration_s": sweep_duration_s},
                           "parameters": {"noise_scale": [1.0, 2.0]}})  # fmt: skip
        runs = spec_runs(spec)
        sw = {}
        for name, ex in (("local_1", LocalExecutor(1)), ("local_2", LocalExecutor(2)),
                         ("ray_1", ray1), ("ray_2", ray2)):  # fmt: skip
            t0 = time.perf_counter()
            run_sweep(spec, tmp / f"sweep_{name}", executor=ex, plots=False)
            sw[name] = time.perf_counter() - t0
        same = all((tmp / "sweep_local_1" / f).read_bytes() == (tmp / "sweep_ray_2" / f)
                   .read_bytes() for f in ("results.csv", "results.json"))  # fmt: skip
        run_walls = [r["wall_time_s"] for r in
                     read_records(tmp / "sweep_local_1" / "runs.jsonl").values()]
        res["sweep"] = {
            "runs": len(runs), "duration_s_per_run": sweep_duration_s,
            "steps_per_run": int(round(sweep_duration_s / 0.1)), "wall_s": sw,
            "speedup_local_2_vs_1": sw["local_1"] / sw["local_2"],
            "speedup_ray_2_vs_1": sw["ray_1"] / sw["ray_2"],
            "ray_vs_local_1_worker": sw["ray_1"] / sw["local_1"],
            "run_wall_s_mean": float(np.mean(run_walls)),
            "ms_per_step": 1e3 * float(np.mean(run_walls)) / (sweep_duration_s / 0.1),
            "bytes_per_task_in": float(np.mean([len(pickle.dumps(r)) for r in runs])),
            "bytes_per_task_out": float(np.mean([len(line) for line in (
                tmp / "sweep_local_1" / "runs.jsonl").read_text().splitlines()])),
            "identical_results_ray_vs_local": same,
        }
        res["goal_speedup_2_vs_1"] = 1.8
        res["load_average_1min_end"] = os.getloadavg()[0]
        ray1.close()
        ray2.close()
        if ray.is_initialized():
            ray.shutdown()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return res
