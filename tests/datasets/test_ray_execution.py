"""The execution layer on a real local Ray (started here with 2 CPUs, once for the module).

Ray results must equal the local ones byte for byte: a rendered set, the detections of a set,
the cables of a sequence, a sweep's table (with a failed run recorded). Kept few: starting
Ray costs a few seconds.
"""

from __future__ import annotations

import filecmp
import json
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from cdpr_calib.detect import detect_images
from cdpr_calib.image_set import DatasetReader
from cdpr_cli.main import main as cdpr_main
from cdpr_core.executor import LocalExecutor, RayExecutor
from cdpr_datasets.bench_executor import bench_executor
from cdpr_datasets.make_sets import SetSpec, make_set
from cdpr_datasets.sweep import parse_spec, read_records, run_sweep
from cdpr_perception.perceive import perceive_set
from cdpr_servo.perception_cable_prior import priors_of_set
from tests.calib.calib_images import make_image_set
from tests.core import executor_tasks as tasks
from tests.perception.sequence_set import write_sequence_set
from tests.shared_sets import shared_set

ray = pytest.importorskip("ray")


@pytest.fixture(scope="module")
def ray_ex() -> Iterator[RayExecutor]:
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield RayExecutor(2)
    finally:
        ray.shutdown()


def _same_tree(a: Path, b: Path, skip: set[str]) -> list[str]:
    """Relative paths of files that differ (or exist on one side only)."""
    fa = {p.relative_to(a) for p in a.rglob("*") if p.is_file()}
    fb = {p.relative_to(b) for p in b.rglob("*") if p.is_file()}
    diff = [str(p) for p in fa ^ fb]
    diff += [str(p) for p in fa & fb if str(p) not in skip
             and not filecmp.cmp(a / p, b / p, shallow=False)]  # fmt: skip
    return diff


def test_ray_executor_orders_records_failures_and_retries_dead_workers(
        ray_ex: RayExecutor, tmp_path: Path) -> None:  # fmt: skip
    res = list(ray_ex.map(tasks.scaled, range(6), shared={"factor": 2, "fail_on_3": True}))
    assert [r.index for r in res] == list(range(6))
    assert [r.value for r in res if r.ok] == [0, 2, 4, 8, 10]
    assert res[3].error == "ValueError: item 3 is bad" and "item 3" in (res[3].traceback or "")
    again = list(ray_ex.map(tasks.dies_once, range(3), shared=str(tmp_path)))
    assert all(r.ok for r in again) and [r.value[0] for r in again] == [0, 1, 2]
    assert (tmp_path / "ran-1").is_file()  # item 1 did kill a worker once


def test_ray_refills_a_finished_slot_before_handing_back_its_result(
        ray_ex: RayExecutor, tmp_path: Path) -> None:  # fmt: skip
    # one task in flight: while the caller handles result 0 (writes it, say), task 1 runs
    one = RayExecutor(1)
    seen = []
    for r in one.map(tasks.marks_start, range(3), shared=str(tmp_path)):
        nxt = tmp_path / f"started-{r.index + 1}"
        for _ in range(400 if r.index < 2 else 0):
            if nxt.exists():
                break
            time.sleep(0.025)
        seen.append(nxt.exists())
    assert seen == [True, True, False]


def test_set_rendered_and_detected_through_ray_is_identical(
        ray_ex: RayExecutor, tmp_path: Path, tmp_path_factory: pytest.TempPathFactory
) -> None:  # fmt: skip
    spec = SetSpec("cogiro", "calibration", 5, 4, 0.2, "ideal", cameras=["cam00", "cam04"])
    local = make_set(spec, tmp_path / "local", jobs=1, progress=False,
                     executor=LocalExecutor(1))  # fmt: skip
    remote = make_set(spec, tmp_path / "ray", progress=False, executor=ray_ex)
    assert _same_tree(local, remote, skip={"manifest.yaml"}) == []
    # the manifest differs only by the render time
    ml = (local / "manifest.yaml").read_text().splitlines()
    mr = (remote / "manifest.yaml").read_text().splitlines()
    assert [a for a, b in zip(ml, mr, strict=True) if a != b and "render_time_s" not in a] == []
    # detection needs larger boards than a 0.2-scale site shows: the calibration tests' images
    root, _ = shared_set(tmp_path_factory, make_image_set, n_cams=2, n_frames=3, seed=3)
    r = DatasetReader(root)
    images = [(c, f, r.entry(c, f).path) for c in r.cameras for f in r.camera_frames(c)]
    d_local = detect_images(images, r.targets(), jobs=1)
    d_ray = detect_images(images, r.targets(), executor=ray_ex)
    assert sum(len(d.boards) for d in d_local) >= 4
    for a, b in zip(d_local, d_ray, strict=True):
        assert (a.camera, a.frame_id, sorted(a.boards)) == (b.camera, b.frame_id, sorted(b.boards))
        for k in a.boards:
            assert np.array_equal(a.boards[k][0], b.boards[k][0])
            assert np.array_equal(a.boards[k][1], b.boards[k][1])


@pytest.mark.slow
def test_cables_of_a_sequence_through_ray_equal_local(
        ray_ex: RayExecutor, tmp_path: Path) -> None:  # fmt: skip
    seq = write_sequence_set(tmp_path / "seq", n_frames=2, seed=3, pose_scale=0.5,
                             stereo_scale=0.4)  # fmt: skip
    pri = priors_of_set(seq)
    perceive_set(seq, None, tmp_path / "local.csv", log=lambda s: None, priors=pri,
                 executor=LocalExecutor(2))  # fmt: skip
    s = perceive_set(seq, None, tmp_path / "ray.csv", log=lambda s: None, priors=pri,
                     executor=ray_ex)  # fmt: skip
    assert s["poses"] == 2 and s["cable_tangents"] >= 12
    assert (tmp_path / "local.csv").read_bytes() == (tmp_path / "ray.csv").read_bytes()


def test_sweep_through_ray_equals_local_and_records_failures(
        ray_ex: RayExecutor, tmp_path: Path) -> None:  # fmt: skip
    spec = parse_spec({"seeds": 2, "base": {"duration_s": 1.0},
                       "parameters": {"robot": ["cogiro", "no-such-robot"],
                                      "noise_scale": [1.0, 2.0]}})  # fmt: skip
    a = run_sweep(spec, tmp_path / "local", jobs=2, plots=False)
    b = run_sweep(spec, tmp_path / "ray", executor=ray_ex, plots=False)
    assert (a.ran, a.failed, b.ran, b.failed) == (8, 4, 8, 4)
    for name in ("results.csv", "results.json"):
        assert (tmp_path / "local" / name).read_bytes() == (tmp_path / "ray" / name).read_bytes()
    recs = read_records(tmp_path / "ray" / "runs.jsonl")
    assert sum(r["status"] == "failed" for r in recs.values()) == 4
    # resumed on Ray: nothing runs again
    assert run_sweep(spec, tmp_path / "ray", executor=ray_ex, plots=False).ran == 0


def test_render_sweep_through_ray_equals_local(ray_ex: RayExecutor, tmp_path: Path) -> None:
    # vision in the loop: 12 cameras at quarter resolution, 3 periods
    spec = parse_spec({"measure": "render", "seeds": 1, "base": {"duration_s": 0.3},
                       "parameters": {"resolution_scale": [0.25]},
                       "figures": ["final_translation_error_mm", "perception_pose_err_mm"]})
    a = run_sweep(spec, tmp_path / "local", jobs=1, plots=False)
    b = run_sweep(spec, tmp_path / "ray", executor=ray_ex, plots=False)
    assert (a.ran, a.failed, b.ran, b.failed) == (1, 0, 1, 0)
    for name in ("results.csv", "results.json"):
        assert (tmp_path / "local" / name).read_bytes() == (tmp_path / "ray" / name).read_bytes()
    rec = next(iter(read_records(tmp_path / "ray" / "runs.jsonl").values()))
    assert rec["status"] == "completed" and rec["perception_pose_err_mm"] is not None
    assert rec["worker"] != next(iter(read_records(tmp_path / "local" / "runs.jsonl")
                                      .values()))["worker"]  # it did run in a Ray worker


def test_executor_bench_on_ray_times_warm_workers(ray_ex: RayExecutor) -> None:
    res = bench_executor(frames=1, resolution_scale=0.05, sweep_runs=2, sweep_duration_s=0.5,
                         executors=("ray",), full_res=False)  # fmt: skip
    assert res["ray_task_overhead_ms"] > 0 and res["ray_tasks_per_s_2_workers"] > 0
    for part in ("render", "sweep"):
        cases = res[part]["cases"]
        assert set(cases) == {"ray_1", "ray_2"}
        for c in cases.values():
            # both Ray workers were warmed and probed: no new worker, nothing built from scratch
            assert c["cpu_s_workers"] > 0
            assert all(c["first_time_work"][k] == 0 for k in (
                "modules", "jit_signatures", "ray_maps", "static_layers", "new_workers")), c
        one, two = cases["ray_1"]["wall_s"], cases["ray_2"]["wall_s"]
        assert res[part]["speedup_ray_2_vs_1"] == one / two
    assert res["render"]["identical_bytes_across_cases"]
    assert res["sweep"]["identical_results_across_cases"]
    assert ray.is_initialized()  # the bench left the test's Ray up


def test_cli_servo_sim_on_ray_equals_local(ray_ex: RayExecutor,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    args = ["servo", "sim", "--seeds", "3", "--duration", "1", "--json"]
    got = []
    for extra in ([], ["--jobs", "2", "--executor", "ray"]):
        assert cdpr_main(args + extra) == 0
        out = json.loads(capsys.readouterr().out)
        out.pop("wall_time_per_step_ms")
        got.append(out)
    assert got[0] == got[1] and got[0]["runs"] == 3
    assert ray.is_initialized()  # the CLI joined the running Ray and left it up


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as fh:  # a zombie (killed, not reaped) is not alive
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def test_a_ray_map_left_early_stops_its_tasks_before_returning(ray_ex: RayExecutor,
                                                               tmp_path: Path) -> None:
    # what make_set relies on when a render task fails: the other tasks, which write into the
    # set's temporary folder, have stopped before that folder is removed (the last test of
    # the module: it kills a Ray worker, which Ray replaces)
    res = ray_ex.map(tasks.pid_then_sleep, [0, 1], shared=str(tmp_path), ordered=False)
    assert next(res).index == 0
    t_end = time.monotonic() + 20
    while not (tmp_path / "pid-1").exists() and time.monotonic() < t_end:
        time.sleep(0.05)
    pid = int((tmp_path / "pid-1").read_text())
    assert _alive(pid)
    res.close()  # type: ignore[attr-defined]
    # close() returns once Ray reports the cancelled task stopped; the killed worker process
    # itself exits moments later (seen still running right after close() at load ~3 in CI),
    # so its exit is awaited for a few seconds, far below the task's 30 s of sleep
    t_end = time.monotonic() + 5.0
    while _alive(pid) and time.monotonic() < t_end:
        time.sleep(0.05)
    assert not _alive(pid)
