"""Online rig refinement at a low rate, in the background of the perception loop.

:class:`OnlineRefiner` keeps the platform views of the last ``window`` frames (every
``stride``-th frame: the corners each pose camera contributed to the fused pose, and the
pose); every ``every_n`` frames it
hands them to a background worker process (:func:`cdpr_calib.rig_refine.refine_rig`; a
process, so that the solver never holds the tracking thread's interpreter lock) and goes on.
When the worker is done, the refined rig replaces the current one in a single reference
assignment (:attr:`OnlineRefiner.rig`, :attr:`OnlineRefiner.version`): the tracking loop reads
whichever rig is current and never waits. A refinement still running when the next is due is
not doubled: the next starts when it is done.

The prior of every refinement is the *calibration's* rig (with its joint covariance when it
has one), not the last refined one: successive windows share frames, and a refined rig as
prior would count them again (and, taken as per-camera marginals, the unobservable common
motion once per camera), making the rig look ever more certain.

In the perception loop: ``ProcessorConfig.online_refine_every`` (:mod:`cdpr_perception.
frame_processor`) runs one beside the tracking and swaps each refined rig into the pose.
"""

from __future__ import annotations

import time
from collections import deque
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from typing import Any

import numpy as np

from cdpr_calib.observations import BoardDetection
from cdpr_calib.rig_io import Rig
from cdpr_calib.rig_refine import PlatformView, RefineOptions, refine_rig
from cdpr_core.types import FloatArray
from cdpr_perception.observations import CameraCorners


def _refine_job(rig: Rig, views: list[PlatformView], poses: dict[int, FloatArray],
                options: RefineOptions, fixed: list[BoardDetection] | None = None,
                fixed_points_base: dict[str, FloatArray] | None = None,
                ) -> tuple[Rig, dict[str, Any], float]:  # fmt: skip
    """Worker: the refined rig, its summary and the CPU time the job took [s]."""
    t0 = time.process_time()
    res = refine_rig(rig, views, poses, options, fixed_views=fixed or None,
                     fixed_points_base=fixed_points_base if fixed else None)
    return res.rig, res.summary(), time.process_time() - t0


class OnlineRefiner:
    """Background refinement every ``every_n`` frames over the last ``window`` kept frames.

    Parameters
    ----------
    prior_rig : Rig
        The calibration's rig (with ``cov_T_base_cam``): the prior of every refinement and the
        rig until the first refinement is done.
    names : list[str]
        Pose camera names; ``CameraCorners.cam_index`` indexes it.
    every_n : int
        Frames between refinements.
    window : int
        Frames per refinement: the most recent of the frames kept.
    stride : int
        Keep every ``stride``-th frame (a window of 150 kept frames spans 600 frames: more
        varied platform poses for the same cost).
    executor : Executor, optional
        Where the refinement runs (default: one worker process, started on first use).
    options : RefineOptions, optional
    fixed_points_base : dict[str, (m, 3)], optional
        Every corner of each fixed board in the base frame [m]: with it, the fixed-board
        detections handed to :meth:`add_fixed` enter every refinement (the base frame).
    fixed_keep : int
        Detections kept per camera and fixed board (the most recent; merged per camera and
        board by the refinement).
    """

    def __init__(self, prior_rig: Rig, names: list[str], every_n: int = 600, window: int = 150,
                 stride: int = 4, executor: Executor | None = None,
                 options: RefineOptions | None = None,
                 fixed_points_base: dict[str, FloatArray] | None = None,
                 fixed_keep: int = 10) -> None:  # fmt: skip
        self.prior_rig = prior_rig
        self.names = list(names)
        self.every_n = int(every_n)
        self.stride = max(1, int(stride))
        self._count = 0
        self._frames: deque[tuple[int, FloatArray, list[PlatformView]]] = deque(
            maxlen=int(window))
        self._executor = executor
        self._own_executor = executor is None
        self.options = options or RefineOptions()
        self._rig = prior_rig
        self.version = 0
        self.summaries: list[dict[str, Any]] = []
        self.worker_cpu_s = 0.0
        self._future: Future[tuple[Rig, dict[str, Any], float]] | None = None
        self._since = 0
        self.errors: list[str] = []
        self.fixed_points_base = fixed_points_base
        self._fixed_keep = max(1, int(fixed_keep))
        self._fixed: dict[tuple[str, str], deque[BoardDetection]] = {}

    def add_fixed(self, detections: list[BoardDetection]) -> None:
        """Add fixed-board detections (any camera, a board of ``fixed_points_base``; e.g. a
        detection pass every few seconds: a static camera sees them the same way in every
        frame). Detections of other boards are ignored."""
        if self.fixed_points_base is None:
            return
        for d in detections:
            if d.board in self.fixed_points_base:
                self._fixed.setdefault((d.camera, d.board), deque(
                    maxlen=self._fixed_keep)).append(d)

    @property
    def rig(self) -> Rig:
        """The current rig (the prior until the first refinement is done)."""
        return self._rig

    def add(self, frame_id: int, T_base_platform: FloatArray | None,
            corners: list[CameraCorners]) -> bool:
        """Add one frame (the fused pose and the corners it came from); start a background
        refinement when one is due. Returns True when a refined rig was swapped in."""
        swapped = self.poll()
        self._count += 1
        if T_base_platform is not None and corners and (self._count - 1) % self.stride == 0:
            views = [PlatformView(self.names[o.cam_index], int(frame_id), o.corner_id,
                                  o.p_platform, o.uv) for o in corners]
            self._frames.append((int(frame_id), np.asarray(T_base_platform, float), views))
        self._since += 1
        if self._since >= self.every_n and self._future is None and self._frames:
            self._since = 0
            views_all = [v for _, _, vs in self._frames for v in vs]
            poses = {f: T for f, T, _ in self._frames}
            if self._executor is None:
                self._executor = ProcessPoolExecutor(max_workers=1)
            fixed = [d for q in self._fixed.values() for d in q]
            self._future = self._executor.submit(_refine_job, self.prior_rig, views_all, poses,
                                                 self.options, fixed, self.fixed_points_base)
        return swapped

    def poll(self) -> bool:
        """Swap in a finished refinement (non-blocking). Returns True when swapped."""
        fut = self._future
        if fut is None or not fut.done():
            return False
        self._future = None
        try:
            rig, summary, cpu = fut.result()
        except Exception as exc:  # noqa: BLE001 - a failed refinement keeps the current rig
            self.errors.append(str(exc))
            return False
        self.worker_cpu_s += cpu
        self.summaries.append(summary)
        self._rig = rig
        self.version += 1
        return True

    def wait(self) -> bool:
        """Block until a running refinement is done and swap it in (tests, shutdown)."""
        if self._future is not None:
            self._future.exception()
        return self.poll()

    def close(self) -> None:
        """Stop the worker process (if this refiner started it)."""
        if self._own_executor and self._executor is not None:
            self._executor.shutdown(wait=True)
            self._executor = None


__all__ = ["OnlineRefiner"]
