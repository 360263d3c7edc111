"""Benchmark of the execution layer (``cdpr bench executor --json``): Ray against local.

Measured in one run, side by side:

- **per-task overhead**: wall time per empty task, through Ray (1 worker, one task in flight:
  submit, schedule, run, fetch) and through the local pool, against the wall time of a render
  task at full resolution (:data:`cdpr_datasets.make_sets.RESULT_BUDGET_PX` worth of frames of
  a 4096 x 3000 pose camera, timed in this process after the camera's set-up) plus the cost
  of moving that task's PNG bytes back through Ray (a task returning as many random bytes);
- **throughput**: empty tasks per second through Ray with 2 workers;
- **2 workers against 1** (``scaling``): the same small set rendered (``frames`` frames, 12
  cameras, ``resolution_scale``) and the same ``sweep_runs``-run sweep (``sweep_duration_s``
  of closed loop each), locally and on Ray, with 1 and 2 workers. The figure is the steady
  state of warm workers, so the one-off start-up of a worker is done before the clock starts,
  for every case alike: every worker process of the case (the bench's own process for the
  in-process case) first imports the project, loads the robot, compiles the kernels and
  builds the ray map and static layer of every camera (:func:`_warm_render`,
  :func:`_warm_sweep`, run once on each worker at the same time, :func:`on_each_worker`),
  then the driver renders the set (or runs the sweep) once untimed. Around the timed run,
  a probe of each worker (:func:`_probe`) records its CPU time and what it has built
  (modules imported, kernels compiled, ray maps, static layers, :func:`worker_cache`
  entries): ``first_time_work`` is the growth of those counts during the timed run, zero
  but for the per-set camera renderers that ``make_set`` builds from the memoised ray maps
  (the same number with 1 and 2 workers) and the set's static scene (once per worker).
  Per case: wall time, CPU time (driver, workers), speedup, parallel efficiency
  (speedup / workers) and the load average before and after;
  the sets are compared byte for byte, the sweep tables too;
- **where the 2-worker time goes** (``timeline`` per case, ``loss_<layer>_2_vs_1`` per job,
  :mod:`cdpr_datasets.bench_accounting`): the timed run goes through a
  :class:`~cdpr_datasets.bench_accounting.RecordingExecutor`, which records each task's
  worker, start, wall and CPU time and the driver's time inside and outside the maps; from
  them the driver's serial part, each worker's busy fraction and idle time (before its first
  task, between tasks, after its last), the load-balance bound, the driver's CPU share while
  the workers run, and what 2 workers lose against half the 1-worker time, split into terms
  that add up to it. These are CPU and timeline figures: they say why a ratio is what it is
  even on a loaded machine, where the ratio itself means little;
- **bytes per task**: pickled item and result of a render task and of a sweep run, and the
  shared context each worker receives once.

Wall-clock figures depend on the load of the machine: ``machine_load`` gives the 1, 5 and
15 min load averages before and after (and each case its own). CPU time of Ray's own
processes (raylet, GCS) is not counted.
"""

from __future__ import annotations

import os
import pickle
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from cdpr_core.executor import LocalExecutor, RayExecutor, TaskResult, worker_cache_builds
from cdpr_datasets.bench_accounting import RecordingExecutor, accounting, loss_breakdown

BARRIER_TIMEOUT_S = 600.0
"""How long a task of :func:`on_each_worker` waits for the other workers to start theirs."""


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


# ---- every worker once ---------------------------------------------------------------------
def _barrier_task(shared: tuple[str, int, Callable[[Any], Any], Any], item: int
                  ) -> tuple[int, Any]:  # fmt: skip
    """``fn(arg)``, then wait until ``n`` workers have started theirs: the ``n`` tasks in
    flight hold ``n`` distinct workers (a waiting worker takes no other task)."""
    folder, n, fn, arg = shared
    value = fn(arg)
    Path(folder, f"{os.getpid()}-{item}").write_text("")
    t_end = time.monotonic() + BARRIER_TIMEOUT_S
    while len(os.listdir(folder)) < n:
        if time.monotonic() > t_end:
            raise TimeoutError(f"only {len(os.listdir(folder))} of {n} workers started")
        time.sleep(0.005)
    return os.getpid(), value


def on_each_worker(ex: Any, fn: Callable[[Any], Any], arg: Any, workers: int | None = None
                   ) -> dict[int, Any]:  # fmt: skip
    """``fn(arg)`` once on each of the ``workers`` (default ``ex.jobs``) worker processes of
    ``ex``, all at the same time; {pid: value}. ``fn`` is called in this process for the
    in-process executor (``LocalExecutor(1)``).

    Raises
    ------
    RuntimeError
        A task failed, or fewer distinct workers answered than asked for.
    """
    n = ex.jobs if workers is None else workers
    if isinstance(ex, LocalExecutor) and ex.jobs == 1:
        return {os.getpid(): fn(arg)}
    folder = tempfile.mkdtemp(prefix="cdpr-barrier-")
    try:
        _, res = _time_map(ex, _barrier_task, list(range(n)), shared=(folder, n, fn, arg),
                           max_in_flight=n)  # fmt: skip
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    out = {int(r.value[0]): r.value[1] for r in res}
    if len(out) != n:
        raise RuntimeError(f"{n} workers asked for, {len(out)} answered")
    return out


def _jit_signatures() -> int:
    """Compiled signatures of the project's numba kernels loaded in this process."""
    n = 0
    for name, mod in list(sys.modules.items()):
        if not name.startswith("cdpr_") or mod is None:
            continue
        for v in list(vars(mod).values()):
            if hasattr(v, "py_func") and hasattr(v, "signatures"):
                n += len(v.signatures)
    return n


def _probe(_: Any = None) -> dict[str, float]:
    """CPU time and what this process has built so far (see the module docstring)."""
    render = sys.modules.get("cdpr_datasets.render")
    ray_map = sys.modules.get("cdpr_datasets.ray_map")
    return {"cpu_s": time.process_time(), "modules": len(sys.modules),
            "jit_signatures": _jit_signatures(), "worker_cache_builds": worker_cache_builds(),
            "ray_maps": len(getattr(ray_map, "_RAY_MAPS", {})),
            "static_layers": len(getattr(render, "_STATIC", {}))}  # fmt: skip


# ---- warm-ups --------------------------------------------------------------------------------
def _warm_render(arg: tuple[float, int]) -> int:
    """One frame of every camera of the bench's set, in this process: imports, the cameras'
    ray maps and static layers (memoised per process), the PNG encoder."""
    import cv2

    from cdpr_datasets.make_sets import _render_chunk, _RenderTask
    from cdpr_datasets.make_sets import sequence_plan as plan

    cv2.setNumThreads(1)
    scale, frames = arg
    ctx = _render_context(scale, "warm-up")
    plans = plan(_robot(), frames)
    for cam in ctx.rig.names:
        _render_chunk(ctx, _RenderTask(cam, plans[:1]))
    return len(ctx.rig.names)


def _warm_sweep(arg: tuple[list[str], float]) -> int:
    """A short closed-loop run of each robot, in this process: imports, the robot (cached
    per worker), the compiled kinematics kernels."""
    from cdpr_datasets.sweep import SweepRun, run_task

    robots, period_s = arg
    for r in robots:
        run_task(None, SweepRun(0, {"robot": r, "duration_s": 5 * period_s}, 0, "noise"))
    return len(robots)


def _robot() -> Any:
    from cdpr_servo.sim_tasks import worker_robot

    return worker_robot("cogiro")


def _render_context(scale: float, key: str) -> Any:
    from cdpr_datasets.make_sets import _RenderContext
    from cdpr_datasets.render import NOISE_PRESETS
    from cdpr_datasets.site_presets import load_site_preset

    rig_full, targets, site = load_site_preset("cogiro-12")
    rig = rig_full.scaled(scale)
    return _RenderContext(key, rig, targets, site, _robot(), NOISE_PRESETS["ideal"], 0,
                          {c: i for i, c in enumerate(rig.names)})  # fmt: skip


# ---- one case --------------------------------------------------------------------------------
def _probe_all(ex: Any, probe_ex: Any) -> dict[int, dict[str, float]]:
    if isinstance(ex, LocalExecutor) and ex.jobs == 1:
        return {os.getpid(): _probe()}
    return on_each_worker(probe_ex, _probe, None)


def timed_case(ex: Any, work: Callable[[Any, bool], Any], warm: Callable[[Any], Any],
               warm_arg: Any, probe_ex: Any | None = None) -> dict[str, Any]:  # fmt: skip
    """Warm every worker of ``ex``, then time ``work(ex, False)``.

    Warm-up: ``warm(warm_arg)`` on each worker process at the same time, then
    ``work(ex, True)`` (a small version of the work, through the executor: the driver's own
    code paths). ``probe_ex``: the executor whose workers are warmed and probed (default
    ``ex``; on Ray the 2-worker executor, whose two workers also serve the 1-worker one).
    Returns wall time, CPU time of the driver and of the workers, ``first_time_work`` (growth
    of each :func:`_probe` count during the timed run, summed over the workers;
    ``new_workers``: worker processes that appeared) and the load averages before and after.
    """
    probe_ex = probe_ex or ex
    on_each_worker(probe_ex, warm, warm_arg)
    work(ex, True)
    load0 = list(os.getloadavg())
    before = _probe_all(ex, probe_ex)
    rec = RecordingExecutor(ex)
    c0, t0, e0 = time.process_time(), time.perf_counter(), time.time()
    work(rec, False)
    wall, cpu_driver = time.perf_counter() - t0, time.process_time() - c0
    e1 = time.time()
    after = _probe_all(ex, probe_ex)
    in_process = isinstance(ex, LocalExecutor) and ex.jobs == 1
    keys = [k for k in next(iter(after.values())) if k != "cpu_s"]
    grown = {k: sum(int(a[k] - before[p][k]) for p, a in after.items() if p in before)
             for k in keys}  # fmt: skip
    grown["new_workers"] = sum(p not in before for p in after)
    cpu_workers = 0.0 if in_process else sum(
        a["cpu_s"] - before[p]["cpu_s"] for p, a in after.items() if p in before)
    acc = accounting(rec, e0, e1, cpu_driver, in_process)
    # the tasks' CPU against their processes' (the rest: the layer's plumbing in the worker,
    # reading the shared context; in-process, the driver's own work around the tasks)
    host_cpu = cpu_driver if in_process else cpu_workers
    acc["task_cpu_fraction_of_process_cpu"] = acc["task_cpu_s"] / host_cpu if host_cpu else 0.0
    return {"wall_s": wall, "cpu_s": cpu_driver + cpu_workers, "cpu_s_driver": cpu_driver,
            "cpu_s_workers": cpu_workers, "first_time_work": grown,
            "load_before": load0, "load_after": list(os.getloadavg()),
            "timeline": acc}  # fmt: skip


def _ratios(cases: dict[str, dict[str, Any]], kinds: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for kind in kinds:
        s = cases[f"{kind}_1"]["wall_s"] / cases[f"{kind}_2"]["wall_s"]
        out[f"speedup_{kind}_2_vs_1"] = s
        out[f"efficiency_{kind}_2_workers"] = s / 2.0
        out[f"loss_{kind}_2_vs_1"] = loss_breakdown(cases[f"{kind}_1"]["timeline"],
                                                    cases[f"{kind}_2"]["timeline"])
    if "ray" in kinds and "local" in kinds:
        out["ray_vs_local_1_worker"] = cases["ray_1"]["wall_s"] / cases["local_1"]["wall_s"]
    return out


# ---- parts -----------------------------------------------------------------------------------
def _full_res_render_task_s() -> dict[str, Any]:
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

    cv2.setNumThreads(1)
    robot = _robot()
    rig, targets, site = load_site_preset("cogiro-12")
    cam = next(c.name for c in rig.cameras if c.role == "pose")
    px = rig[cam].width * rig[cam].height
    n = max(1, RESULT_BUDGET_PX // px)
    plans = sequence_plan(robot, n + 1)
    ctx = _RenderContext("bench", rig, targets, site, robot, NOISE_PRESETS["ideal"], 0,
                         {c: i for i, c in enumerate(rig.names)})  # fmt: skip
    t0 = time.perf_counter()
    _render_chunk(ctx, _RenderTask(cam, plans[:1]))  # set-up (ray map, static layer) + 1 frame
    t_setup = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = _render_chunk(ctx, _RenderTask(cam, plans[1:]))
    t_task = time.perf_counter() - t0
    return {"camera": cam, "resolution": list(rig[cam].resolution), "frames_per_task": n,
            "task_s": t_task, "setup_plus_one_frame_s": t_setup,
            "png_bytes_per_task": int(sum(len(p or b"") for _, _, p in out))}  # fmt: skip


def _overhead(ray1: RayExecutor, ray2: RayExecutor, full: dict[str, Any] | None
              ) -> dict[str, Any]:  # fmt: skip
    res: dict[str, Any] = {}
    _time_map(ray2, _noop, list(range(4)))  # workers started, function exported
    n = 200
    t_ray1, _ = _time_map(ray1, _noop, list(range(n)), max_in_flight=1)
    t_ray2, _ = _time_map(ray2, _noop, list(range(n)), max_in_flight=8)
    with LocalExecutor(2) as loc2:
        _time_map(loc2, _noop, list(range(4)))  # pool started
        t_loc, _ = _time_map(loc2, _noop, list(range(n)), max_in_flight=1)
    per_task = t_ray1 / n
    res["ray_task_overhead_ms"] = 1e3 * per_task
    res["local_pool_task_overhead_ms"] = 1e3 * t_loc / n
    res["ray_tasks_per_s_2_workers"] = n / t_ray2
    if full is not None:
        nb = int(full["png_bytes_per_task"])
        t_b0 = time.perf_counter()
        _time_map(ray1, _payload, [nb] * 3, max_in_flight=1)
        t_bytes = (time.perf_counter() - t_b0) / 3
        t_gen0 = time.perf_counter()
        for _ in range(3):
            _payload(None, nb)
        t_gen = (time.perf_counter() - t_gen0) / 3
        move = max(t_bytes - t_gen - per_task, 0.0)
        res["ray_bytes_transfer_ms_per_render_task"] = 1e3 * move
        res["ray_overhead_fraction_of_full_res_render_task"] = (per_task + move) / full["task_s"]
        res["goal_overhead_fraction"] = 0.05
    return res


def _same_images(a: Path, b: Path) -> bool:
    files = sorted(p.relative_to(a) for p in a.rglob("*.png"))
    return bool(files) and all((a / f).read_bytes() == (b / f).read_bytes() for f in files)


def _render_part(execs: dict[str, Any], probe: dict[str, Any], tmp: Path, frames: int,
                 scale: float) -> dict[str, Any]:  # fmt: skip
    from cdpr_datasets.make_sets import SetSpec, make_set, render_tasks, sequence_plan

    # the executor's timings are of the sensor-noise-only renderer (its figures predate the
    # site errors of `nominal`)
    spec = SetSpec("cogiro", "sequence", 0, frames, scale, "ideal")
    small = SetSpec("cogiro", "sequence", 0, 1, scale, "ideal")
    cases: dict[str, dict[str, Any]] = {}
    for name, ex in execs.items():
        out = tmp / f"render_{name}"

        def work(e: Any, warm_up: bool, out: Path = out) -> None:
            make_set(small if warm_up else spec, tmp / "warm-up" if warm_up else out,
                     overwrite=True, progress=False, executor=e)  # fmt: skip

        cases[name] = timed_case(ex, work, _warm_render, (scale, frames), probe.get(name))
    ref = tmp / f"render_{next(iter(execs))}"
    ctx = _render_context(scale, "b")
    tasks = render_tasks(ctx.rig, ctx.rig.names, sequence_plan(_robot(), frames), 2)
    png = sum(p.stat().st_size for p in ref.rglob("*.png"))
    kinds = sorted({n.split("_")[0] for n in execs})
    return {
        "frames": frames, "cameras": len(ctx.rig.names), "resolution_scale": scale,
        "tasks": len(tasks), "work": f"make_set of {frames} frames x {len(ctx.rig.names)} "
        f"cameras at {scale} of the full resolution ({len(tasks)} tasks), PNGs written",
        "cases": cases, **_ratios(cases, kinds),
        "identical_bytes_across_cases": all(_same_images(ref, tmp / f"render_{n}")
                                            for n in execs),
        "bytes_per_task_in": float(np.mean([len(pickle.dumps(t)) for t in tasks])),
        "bytes_per_task_out": png / len(tasks),
        # what a task sends back on the set's host, where it writes its images itself
        "bytes_per_task_back_same_host": float(np.mean([len(pickle.dumps(
            [(p.frame_id, p.timestamp_ns, None) for p in t.plans])) for t in tasks])),
        "shared_context_bytes_once_per_worker": len(pickle.dumps(ctx)),
    }  # fmt: skip


def _sweep_part(execs: dict[str, Any], probe: dict[str, Any], tmp: Path, runs_n: int,
                duration_s: float) -> dict[str, Any]:  # fmt: skip
    from cdpr_datasets.sweep import parse_spec, read_records, run_sweep, sweep_runs

    seeds = max(1, runs_n // 2)
    spec = parse_spec({"seeds": seeds, "base": {"duration_s": duration_s},
                       "parameters": {"noise_scale": [1.0, 2.0]}})  # fmt: skip
    runs = sweep_runs(spec)
    period = 0.1
    small = parse_spec({"seeds": 2, "base": {"duration_s": 5 * period},
                        "parameters": {"noise_scale": [1.0]}})  # fmt: skip
    cases: dict[str, dict[str, Any]] = {}
    for name, ex in execs.items():
        out = tmp / f"sweep_{name}"

        def work(e: Any, warm_up: bool, out: Path = out) -> None:
            where = tmp / "warm-up-sweep" if warm_up else out
            shutil.rmtree(where, ignore_errors=True)  # every run is run (no resume)
            run_sweep(small if warm_up else spec, where, executor=e, plots=False)

        cases[name] = timed_case(ex, work, _warm_sweep, (["cogiro"], period), probe.get(name))
    ref = tmp / f"sweep_{next(iter(execs))}"
    recs = list(read_records(ref / "runs.jsonl").values())
    kinds = sorted({n.split("_")[0] for n in execs})
    steps = int(round(duration_s / period))
    return {
        "runs": len(runs), "duration_s_per_run": duration_s, "steps_per_run": steps,
        "work": f"{len(runs)} closed-loop runs (cogiro, noise model, {steps} control periods "
        f"= {duration_s:g} s simulated each), runs.jsonl and tables written, no plots",
        "cases": cases, **_ratios(cases, kinds),
        "run_wall_s_mean": float(np.mean([r["wall_time_s"] for r in recs])),
        "ms_per_step": 1e3 * float(np.mean([r["wall_time_s"] for r in recs])) / steps,
        "bytes_per_task_in": float(np.mean([len(pickle.dumps(r)) for r in runs])),
        "bytes_per_task_out": float(np.mean([len(line) for line in (
            ref / "runs.jsonl").read_text().splitlines()])),
        "identical_results_across_cases": all(
            (ref / f).read_bytes() == (tmp / f"sweep_{n}" / f).read_bytes()
            for n in execs for f in ("results.csv", "results.json")),
    }  # fmt: skip


def bench_executor(frames: int = 8, resolution_scale: float = 0.25, sweep_runs: int = 20,
                   sweep_duration_s: float = 60.0, address: str | None = None,
                   progress: bool = False, executors: tuple[str, ...] = ("local", "ray"),
                   full_res: bool = True) -> dict[str, Any]:  # fmt: skip
    """Run the benchmark; returns one JSON-ready dict (see the module docstring).

    ``executors``: the layers compared (``"local"``, ``"ray"``); ``full_res``: time the
    full-resolution render task (the overhead figure; ~1 min of the run).
    """
    load0 = list(os.getloadavg())
    res: dict[str, Any] = {"cpus": os.cpu_count(), "machine_load": {"before": load0}}
    tmp = Path(tempfile.mkdtemp(prefix="cdpr-bench-executor-"))
    opened: list[Any] = []
    say = (lambda s: print(f"bench executor: {s}", file=sys.stderr, flush=True)) if progress \
        else (lambda s: None)  # fmt: skip
    try:
        full = None
        if full_res:
            say("full-resolution render task")
            full = _full_res_render_task_s()
            res["full_res_render_task"] = full
        execs: dict[str, Any] = {}
        probe: dict[str, Any] = {}
        if "local" in executors:
            execs["local_1"], execs["local_2"] = LocalExecutor(1), LocalExecutor(2)
        if "ray" in executors:
            t0 = time.perf_counter()
            ray2 = RayExecutor(2, address)
            res["ray_start_s"] = time.perf_counter() - t0
            ray1 = RayExecutor(1, address)
            opened += [ray1, ray2]
            say("per-task overhead")
            res.update(_overhead(ray1, ray2, full))
            execs["ray_1"], execs["ray_2"] = ray1, ray2
            probe["ray_1"] = probe["ray_2"] = ray2  # the same 2 Ray workers serve both
        opened += [e for e in execs.values() if e not in opened]
        say(f"rendering, cases {list(execs)}")
        res["render"] = _render_part(execs, probe, tmp, frames, resolution_scale)
        say(f"sweep, cases {list(execs)}")
        res["sweep"] = _sweep_part(execs, probe, tmp, sweep_runs, sweep_duration_s)
        res["goal_speedup_2_vs_1"] = 1.8
        res["machine_load"]["after"] = list(os.getloadavg())
    finally:
        for ex in reversed(opened):  # Ray last: only a Ray this bench started is shut down
            ex.close()
        shutil.rmtree(tmp, ignore_errors=True)
    return res
