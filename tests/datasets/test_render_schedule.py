"""How a set's rendering is cut into tasks, ordered and written: none of it changes a byte.

Render tasks run longest first (LPT), may be split and run in any order, and write their
PNG images themselves when they run on the host of the set being written; the images must
be the same bytes whatever of these happens.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import pytest

from cdpr_core.executor import LocalExecutor
from cdpr_datasets.bench_executor import _render_context, _robot
from cdpr_datasets.dataset_io import image_file
from cdpr_datasets.make_sets import (
    RESULT_BUDGET_PX,
    SetSpec,
    _render_chunk,
    _RenderTask,
    make_set,
    render_tasks,
    sequence_plan,
)

SCALE = 0.05
CAMS = ["cam04", "cam00", "cam05"]  # stereo, pose (2.5x the pixels), stereo


def _images(ctx: object, tasks: list[_RenderTask]) -> dict[tuple[str, int], bytes]:
    out = {}
    for t in tasks:
        for fid, _, png in _render_chunk(ctx, t):  # type: ignore[arg-type]
            assert png is not None
            out[(t.camera, fid)] = png
    return out


@pytest.mark.parametrize("jobs", [1, 2, 7, 40])
def test_render_tasks_are_longest_first_and_cover_every_image_once(jobs: int) -> None:
    ctx = _render_context(1.0, "schedule")  # full resolution: the pixel budget splits cameras
    plans = sequence_plan(_robot(), 9)
    tasks = render_tasks(ctx.rig, CAMS, plans, jobs)
    cost = [ctx.rig[t.camera].width * ctx.rig[t.camera].height * len(t.plans) for t in tasks]
    assert cost == sorted(cost, reverse=True)
    assert cost[0] > cost[-1]  # not all equal: the order is the cost's, not the cameras'
    assert all(c <= max(RESULT_BUDGET_PX, ctx.rig[t.camera].width * ctx.rig[t.camera].height)
               for c, t in zip(cost, tasks, strict=True))  # fmt: skip
    got = sorted((t.camera, p.frame_id) for t in tasks for p in t.plans)
    assert got == sorted((c, p.frame_id) for c in CAMS for p in plans)  # each image once
    assert len(tasks) >= min(jobs, len(CAMS) * len(plans))  # every worker has a task
    for t in tasks:  # a task is consecutive frames of one camera
        ids = [p.frame_id for p in t.plans]
        assert ids == list(range(ids[0], ids[0] + len(ids)))
    # ties (the two stereo cameras' tasks of as many frames) keep the camera order
    for k in range(len(tasks) - 1):
        if cost[k] == cost[k + 1]:
            assert CAMS.index(tasks[k].camera) <= CAMS.index(tasks[k + 1].camera)


def test_split_and_order_of_tasks_do_not_change_the_bytes() -> None:
    ctx = _render_context(SCALE, "schedule-bytes")
    plans = sequence_plan(_robot(), 3)
    default = _images(ctx, render_tasks(ctx.rig, CAMS, plans, 1))
    # one frame per task, in the reverse order: other renderer builds, other noise order
    split = [_RenderTask(c, [p]) for c in reversed(CAMS) for p in reversed(plans)]
    assert _images(ctx, split) == default
    assert len(default) == len(CAMS) * len(plans)


def test_a_worker_on_the_sets_host_writes_its_images(tmp_path: Path) -> None:
    ctx = _render_context(SCALE, "schedule-write")
    task = _RenderTask("cam04", sequence_plan(_robot(), 2))
    sent = _render_chunk(ctx, task)  # no set folder: the bytes come back
    for cam in CAMS:
        (tmp_path / cam / "data").mkdir(parents=True)
    here = replace(ctx, out_root=str(tmp_path), out_host=os.uname().nodename)
    written = _render_chunk(here, task)
    assert [(f, t) for f, t, _ in written] == [(f, t) for f, t, _ in sent]
    assert all(png is None for _, _, png in written)
    for fid, _, png in sent:
        assert image_file(tmp_path, "cam04", fid).read_bytes() == png
    # a worker on another node (no shared disk assumed) sends the bytes back instead
    for p in tmp_path.rglob("*.png"):
        p.unlink()
    far = replace(here, out_host="another-node")
    assert _render_chunk(far, task) == sent
    assert not list(tmp_path.rglob("*.png"))
    # and so does one that does not see the set's folder (the same name, another disk)
    assert _render_chunk(replace(here, out_root=str(tmp_path / "elsewhere")), task) == sent


def test_set_rendered_by_pool_workers_equals_the_in_process_set(tmp_path: Path) -> None:
    spec = SetSpec("cogiro", "sequence", 0, 2, SCALE, "harsh", cameras=CAMS)
    a = make_set(spec, tmp_path / "one", progress=False, jobs=1)
    with LocalExecutor(2) as ex:  # its workers write the images into the set's folder
        b = make_set(spec, tmp_path / "two", progress=False, executor=ex)
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert sum(f.suffix == ".png" for f in files) == 2 * len(CAMS)
    for f in files:
        if f.name != "manifest.yaml":  # which differs by its render time
            assert (a / f).read_bytes() == (b / f).read_bytes(), f
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left
