"""One execution layer for the project's embarrassingly parallel jobs.

Rendering a set, detecting its boards, measuring a sequence's cables and running servo
simulations over seeds or parameters are all "apply ``fn(shared, item)`` to many items". An
:class:`Executor` does that and streams the results back as they finish:

- :class:`LocalExecutor`: in this process for ``jobs = 1`` (no pickling, tracebacks as usual
  apart from being recorded), a ``forkserver`` process pool for ``jobs > 1`` (workers fork
  from a clean server process, not from one whose OpenCV / BLAS / GTSAM threads may hold
  locks). The pool is started by the first :meth:`~LocalExecutor.map` and kept until
  :meth:`~LocalExecutor.close`, so later maps reuse its workers (their imports, compiled
  kernels and per-process caches) as Ray reuses its workers;
- :class:`RayExecutor`: Ray tasks, on a local Ray started on demand (``num_cpus = jobs``) or
  on an existing cluster (``address="auto"`` or ``"HOST:PORT"``). The cluster's nodes must
  have the project installed (the same environment as the driver).

Common behaviour:

- ``shared`` (the large, per-job context: rig, scene, robot, plans ...) is sent once per
  worker and map (pool: pickled once to a temporary file each worker reads on its first task
  of the map; Ray: the object store), not once per task, and each worker keeps the
  last one it saw (:func:`worker_cache`), so per-worker set-up (a camera's ray map, a board
  detector) can be cached across tasks.
- At most ``max_in_flight`` tasks are submitted at a time (default ``2 x jobs`` for the pool,
  whose queue feeds ``jobs`` workers; ``jobs`` for Ray, where a submitted task runs as soon
  as the cluster has a free CPU, so a finished task's slot is refilled before its result is
  handed to the caller: the driver's handling of results overlaps the workers' next tasks)
  and results are yielded as they finish (``ordered=False``) or in item order
  (``ordered=True``, results that finish early are held until their turn): the driver holds
  a window of results, never all of them.
- An exception raised by ``fn`` is not raised: it is returned as a :class:`TaskResult` with
  ``error`` (``"TypeName: message"``) and ``traceback`` set, and the other tasks go on. The
  caller decides (a set writer aborts, a sweep records the failed run).
- A worker process that dies (killed, out of memory, segfault) is replaced and its tasks are
  run again, up to ``retries`` times; after that the task is returned with an error saying
  so.

Results are the same whatever the executor as long as ``fn`` is deterministic in its inputs
(every seeded job in the project is): the tests check that a set rendered through Ray and
locally is byte-identical.
"""

from __future__ import annotations

import contextlib
import itertools
import multiprocessing as mp
import os
import pickle
import tempfile
import time
import traceback as tb_mod
import uuid
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Literal, Protocol

ExecutorKind = Literal["local", "ray"]
EXECUTOR_KINDS: tuple[str, ...] = ("local", "ray")
DEFAULT_RETRIES = 2
"""Times a task whose worker died is run again."""
CANCEL_WAIT_S = 10.0
"""How long a Ray map left before its end waits for its cancelled tasks to stop."""


class ExecutorError(RuntimeError):
    """The execution layer cannot be set up (Ray missing, cluster unreachable, bad option)."""


@dataclass
class TaskResult:
    """The outcome of one task.

    Attributes
    ----------
    index : position of the item in the input.
    value : ``fn``'s return value (None when it failed).
    error : ``"TypeName: message"`` when ``fn`` raised or its worker died too often; else None.
    traceback : the formatted traceback of that exception (None when it did not raise).
    attempts : times the task was started (> 1 after a worker died; on Ray, which retries
        internally, 1 for a task that succeeded).
    exec_s : wall time of ``fn`` in the worker, s (0 when it never completed).
    worker : ``"pid@host"`` of the worker that ran it.
    start_s : when ``fn`` started, ``time.time()`` of the worker's host (s since the epoch;
        0 when it never completed): with ``exec_s``, a timeline of the workers.
    cpu_s : CPU time of the worker process while ``fn`` ran, s (``time.process_time``: all
        its threads).
    """

    index: int
    value: Any
    error: str | None = None
    traceback: str | None = None
    attempts: int = 1
    exec_s: float = 0.0
    worker: str = ""
    start_s: float = 0.0
    cpu_s: float = 0.0

    @property
    def ok(self) -> bool:
        """True when ``fn`` returned normally."""
        return self.error is None


class Executor(Protocol):
    """Maps ``fn(shared, item)`` over items; see the module docstring."""

    kind: str
    jobs: int

    def map(self, fn: Callable[[Any, Any], Any], items: Iterable[Any], *, shared: Any = None,
            ordered: bool = True, max_in_flight: int | None = None
            ) -> Iterator[TaskResult]:  # fmt: skip
        """Run ``fn(shared, item)`` for every item; yield one :class:`TaskResult` per item."""
        ...

    def close(self) -> None:
        """Release the workers (and a Ray this executor started)."""
        ...

    def __enter__(self) -> Executor: ...

    def __exit__(self, *exc: object) -> None: ...


# ---- worker side ----------------------------------------------------------------------------
_SHARED: dict[str, Any] = {}
_CACHE: dict[str, tuple[str, Any]] = {}


def _worker_id() -> str:
    return f"{os.getpid()}@{os.uname().nodename}"


_BUILDS: list[int] = [0]


def worker_cache(name: str, key: str, build: Callable[[], Any]) -> Any:
    """A per-worker-process cache with one entry per ``name``: the value built for ``key``.

    For set-up that tasks of the same job share (a camera's renderer, a board detector):
    the entry is rebuilt when ``key`` changes, so a worker holds one such object per name.
    Works the same in this process, in a pool worker and in a Ray worker (each reused across
    tasks).
    """
    hit = _CACHE.get(name)
    if hit is not None and hit[0] == key:
        return hit[1]
    _CACHE.pop(name, None)  # free the old one before building the new one
    value = build()
    _BUILDS[0] += 1
    _CACHE[name] = (key, value)
    return value


def worker_cache_builds() -> int:
    """Times :func:`worker_cache` built a value in this process (a benchmark checks that a
    timed section builds nothing its warm-up did not)."""
    return _BUILDS[0]


_Outcome = tuple[Any, str | None, str | None, float, str, float, float]
"""What a worker sends back: value, error, traceback, exec_s, worker, start_s, cpu_s."""


def _run_task(fn: Callable[[Any, Any], Any], shared: Any, item: Any) -> _Outcome:
    t_epoch, c0, t0 = time.time(), time.process_time(), time.perf_counter()
    try:
        value = fn(shared, item)
    except Exception as exc:  # recorded, not raised: the job goes on
        return (None, f"{type(exc).__name__}: {exc}", tb_mod.format_exc(),
                time.perf_counter() - t0, _worker_id(), t_epoch,
                time.process_time() - c0)  # fmt: skip
    return (value, None, None, time.perf_counter() - t0, _worker_id(), t_epoch,
            time.process_time() - c0)  # fmt: skip


def _result(i: int, out: _Outcome, attempts: int = 1) -> TaskResult:
    value, err, tb, dt, who, t_start, cpu = out
    return TaskResult(i, value, err, tb, attempts, dt, who, t_start, cpu)


def _pool_init() -> None:
    try:  # one OpenCV thread per worker: the pool is the parallelism
        import cv2

        cv2.setNumThreads(1)
    except ImportError:  # pragma: no cover - OpenCV is a dependency
        pass


def _pool_task(fn: Callable[[Any, Any], Any], token: str, shared_path: str | None, item: Any
               ) -> _Outcome:  # fmt: skip
    # the map's shared context is read from its file once per worker, not per task
    if token not in _SHARED:
        _SHARED.clear()
        if shared_path is None:
            _SHARED[token] = None
        else:
            with open(shared_path, "rb") as fh:
                _SHARED[token] = pickle.load(fh)
    return _run_task(fn, _SHARED[token], item)


def _ray_task(fn: Callable[[Any, Any], Any], token: str, shared_box: list[Any], item: Any
              ) -> _Outcome:  # fmt: skip
    # the shared context is fetched from the object store once per worker, not per task
    if token not in _SHARED:
        import ray

        _SHARED.clear()
        _SHARED[token] = ray.get(shared_box[0])
        try:
            import cv2

            cv2.setNumThreads(1)
        except ImportError:  # pragma: no cover
            pass
    return _run_task(fn, _SHARED[token], item)


# ---- ordering helper -------------------------------------------------------------------------
class _Reorder:
    """Yields results in index order from results arriving in any order."""

    def __init__(self, ordered: bool) -> None:
        self.ordered = ordered
        self.next = 0
        self.held: dict[int, TaskResult] = {}

    def push(self, r: TaskResult) -> Iterator[TaskResult]:
        if not self.ordered:
            yield r
            return
        self.held[r.index] = r
        while self.next in self.held:
            yield self.held.pop(self.next)
            self.next += 1


def _window(jobs: int, max_in_flight: int | None) -> int:
    if max_in_flight is not None:
        if max_in_flight < 1:
            raise ExecutorError(f"max_in_flight must be >= 1, got {max_in_flight}")
        return max_in_flight
    return max(2 * jobs, 1)


# ---- local ------------------------------------------------------------------------------------
class LocalExecutor:
    """In-process (``jobs = 1``) or a ``forkserver`` process pool (``jobs > 1``).

    The pool is started by the first :meth:`map` and reused by the following ones until
    :meth:`close` (or the executor is garbage-collected): its workers keep their imports and
    per-process caches from one map to the next. A map left before its end (an exception in
    the caller, Ctrl-C) and a pool whose worker died are shut down; the next map starts a new
    pool.

    Parameters
    ----------
    jobs : worker processes (1: this process).
    retries : times a task whose worker process died is run again (pool only).
    """

    kind = "local"

    def __init__(self, jobs: int = 1, retries: int = DEFAULT_RETRIES) -> None:
        if jobs < 1:
            raise ExecutorError(f"--jobs must be >= 1, got {jobs}")
        if retries < 0:
            raise ExecutorError(f"retries must be >= 0, got {retries}")
        self.jobs = int(jobs)
        self.retries = int(retries)
        self._pool: ProcessPoolExecutor | None = None

    def __enter__(self) -> LocalExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        pool = getattr(self, "_pool", None)
        if pool is not None:
            with contextlib.suppress(Exception):  # e.g. at interpreter exit
                pool.shutdown(wait=False, cancel_futures=True)

    def close(self) -> None:
        """Stop the pool's workers (a later :meth:`map` starts a new pool)."""
        self._drop_pool(wait=True)

    def _get_pool(self) -> ProcessPoolExecutor:
        if self._pool is None:
            ctx = mp.get_context("spawn" if os.name == "nt" else "forkserver")
            self._pool = ProcessPoolExecutor(self.jobs, mp_context=ctx, initializer=_pool_init)
        return self._pool

    def _drop_pool(self, wait: bool) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=wait, cancel_futures=True)
            self._pool = None

    def map(self, fn: Callable[[Any, Any], Any], items: Iterable[Any], *, shared: Any = None,
            ordered: bool = True, max_in_flight: int | None = None
            ) -> Iterator[TaskResult]:  # fmt: skip
        """See :meth:`Executor.map`."""
        if self.jobs == 1:
            for i, item in enumerate(items):
                yield _result(i, _run_task(fn, shared, item))
            return
        yield from self._pool_map(fn, items, shared, ordered, _window(self.jobs, max_in_flight))

    def _died(self, i: int, n: int) -> TaskResult:
        return TaskResult(i, None, f"WorkerDied: the worker process died {n} times running "
                          f"this task", None, n)  # fmt: skip

    def _pool_map(self, fn: Callable[[Any, Any], Any], items: Iterable[Any], shared: Any,
                  ordered: bool, window: int) -> Iterator[TaskResult]:  # fmt: skip
        token = uuid.uuid4().hex
        shared_path: str | None = None
        if shared is not None:  # pickled once; each worker reads it on its first task
            fd, shared_path = tempfile.mkstemp(prefix="cdpr-shared-", suffix=".pkl")
            with os.fdopen(fd, "wb") as fh:
                pickle.dump(shared, fh, protocol=pickle.HIGHEST_PROTOCOL)
        source = enumerate(items)
        retry: list[tuple[int, Any]] = []  # (index, item) to resubmit after a worker died
        attempts: dict[int, int] = {}
        pending: dict[Future[Any], tuple[int, Any]] = {}
        order = _Reorder(ordered)
        exhausted = False
        completed = False
        try:
            while True:
                pool = self._get_pool()
                # after a worker died, the tasks that were running with it are run again one
                # at a time, so a task that kills its worker uses up only its own retries
                while (len(pending) < (1 if retry else window)) and (retry or not exhausted):
                    if retry:
                        i, item = retry.pop(0)
                    else:
                        nxt = next(source, None)
                        if nxt is None:
                            exhausted = True
                            break
                        i, item = nxt
                    attempts[i] = attempts.get(i, 0) + 1
                    try:
                        fut = pool.submit(_pool_task, fn, token, shared_path, item)
                    except BrokenProcessPool:
                        retry.insert(0, (i, item))
                        attempts[i] -= 1
                        break
                    pending[fut] = (i, item)
                if not pending:
                    if retry:  # the pool broke while submitting: replace it
                        self._drop_pool(wait=False)
                        continue
                    break
                done, _ = wait(list(pending), return_when=FIRST_COMPLETED)
                broken = False
                for fut in done:
                    i, item = pending.pop(fut)
                    try:
                        out = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        if attempts[i] > self.retries:
                            yield from order.push(self._died(i, attempts[i]))
                        else:
                            retry.append((i, item))
                        continue
                    except Exception as exc:  # e.g. the item or the result cannot be pickled
                        yield from order.push(TaskResult(i, None, f"{type(exc).__name__}: {exc}",
                                                         tb_mod.format_exc(), attempts[i]))
                        continue
                    yield from order.push(_result(i, out, attempts[i]))
                if broken:  # every task still in the broken pool is lost: run them again
                    for fut, (i, item) in list(pending.items()):
                        try:
                            yield from order.push(_result(i, fut.result(), attempts[i]))
                        except BrokenProcessPool:
                            if attempts[i] > self.retries:
                                yield from order.push(self._died(i, attempts[i]))
                            else:
                                retry.append((i, item))
                        except Exception as exc:
                            yield from order.push(TaskResult(
                                i, None, f"{type(exc).__name__}: {exc}", tb_mod.format_exc(),
                                attempts[i]))  # fmt: skip
                    pending.clear()
                    retry.sort(key=lambda t: t[0])
                    self._drop_pool(wait=False)
            completed = True
        finally:
            # left before the end (also when every task in flight had finished, the results
            # held for ordering): the pool is stopped, and still runs this map's tasks if any
            if not completed:
                self._drop_pool(wait=True)
            if shared_path is not None:
                with contextlib.suppress(OSError):
                    os.unlink(shared_path)


# ---- Ray --------------------------------------------------------------------------------------
class RayExecutor:
    """Ray tasks (one CPU each) on a local Ray or a cluster.

    Parameters
    ----------
    jobs : tasks running at the same time; the local Ray is started with ``num_cpus = jobs``.
        0 with an ``address``: all the cluster's CPUs.
    address : None: use the Ray of this process if one is running, else start a local one;
        ``"auto"``: the cluster this machine belongs to (``ray start --head`` before);
        ``"HOST:PORT"``: that cluster's head (GCS port, 6379 by default).
    retries : Ray's ``max_retries``: times a task whose worker died is run again.
    """

    kind = "ray"

    def __init__(self, jobs: int = 1, address: str | None = None,
                 retries: int = DEFAULT_RETRIES) -> None:  # fmt: skip
        if jobs < 0 or (jobs == 0 and address is None):
            raise ExecutorError(f"--jobs must be >= 1 (0 only with --ray-address), got {jobs}")
        try:
            import ray
        except ImportError:
            raise ExecutorError("--executor ray needs the 'ray' package "
                                "(pip install 'cdpr-vision[ray]')") from None  # fmt: skip
        self._ray = ray
        self.started = False
        if address not in (None, "auto") and not ray.is_initialized():
            _check_reachable(str(address))
        if not ray.is_initialized():
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                      "configure_logging": False}  # fmt: skip
            try:
                if address is None:
                    ray.init(num_cpus=max(jobs, 1), **kwargs)
                else:
                    ray.init(address=address, **kwargs)
            except (ConnectionError, RuntimeError, ValueError) as exc:
                where = "a local Ray" if address is None else f"the Ray cluster at {address}"
                raise ExecutorError(f"cannot start or join {where}: {exc}") from None
            self.started = True
        if jobs == 0:
            jobs = int(ray.cluster_resources().get("CPU", 1))
        self.jobs = int(jobs)
        self.retries = int(retries)
        self._remote = ray.remote(num_cpus=1, max_retries=self.retries,
                                  retry_exceptions=False)(_ray_task)  # fmt: skip

    def __enter__(self) -> RayExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Shut down the local Ray this executor started (a joined cluster stays up)."""
        if self.started and self._ray.is_initialized():
            self._ray.shutdown()
        self.started = False

    def map(self, fn: Callable[[Any, Any], Any], items: Iterable[Any], *, shared: Any = None,
            ordered: bool = True, max_in_flight: int | None = None
            ) -> Iterator[TaskResult]:  # fmt: skip
        """See :meth:`Executor.map`."""
        ray = self._ray
        # on a cluster, tasks in flight are tasks running: ``jobs`` of them, not 2 x jobs
        window = _window(self.jobs, max_in_flight if max_in_flight is not None else self.jobs)
        token = uuid.uuid4().hex
        box = [ray.put(shared)]
        pending: dict[Any, int] = {}
        order = _Reorder(ordered)
        source = enumerate(items)
        exhausted = False
        def fill() -> None:
            nonlocal exhausted
            while not exhausted and len(pending) < window:
                nxt = next(source, None)
                if nxt is None:
                    exhausted = True
                    break
                i, item = nxt
                pending[self._remote.remote(fn, token, box, item)] = i

        try:
            fill()
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                got = []
                for ref in done:
                    i = pending.pop(ref)
                    try:
                        got.append(_result(i, ray.get(ref)))
                    except Exception as exc:  # the worker died more than `retries` times
                        got.append(TaskResult(i, None, f"{type(exc).__name__}: "
                                              f"{_first_line(exc)}", None, self.retries + 1))
                # the freed workers get their next task before the caller handles these
                # results (writes images, appends a record): the driver's work overlaps theirs
                fill()
                for r in got:
                    yield from order.push(r)
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
            if pending:  # the cancelled tasks stop (their workers killed) before the caller
                # goes on, e.g. removes the folder they were writing into
                with contextlib.suppress(Exception):
                    ray.wait(list(pending), num_returns=len(pending), timeout=CANCEL_WAIT_S)


def _check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """Raise :class:`ExecutorError` unless ``HOST:PORT`` accepts a TCP connection (Ray itself
    retries a wrong address for minutes)."""
    import socket

    addr = address.removeprefix("ray://")
    host, sep, port = addr.rpartition(":")
    if not sep or not port.isdigit() or not host:
        raise ExecutorError(f"--ray-address must be auto or HOST:PORT, got '{address}'")
    try:
        with socket.create_connection((host, int(port)), timeout=timeout_s):
            pass
    except OSError as exc:
        raise ExecutorError(f"no Ray cluster at {address}: {exc} (start one with "
                            f"'ray start --head', or use --ray-address auto)") from None


def _first_line(exc: BaseException) -> str:
    lines = [s for s in str(exc).splitlines() if s.strip()]
    return lines[0] if lines else type(exc).__name__


# ---- factory ----------------------------------------------------------------------------------
_DEFAULT: list[Executor] = []


@contextmanager
def default_executor(executor: Executor | None) -> Iterator[None]:
    """Within the block, library calls not given an executor use ``executor``.

    The CLI opens the layer picked by ``--executor`` / ``--ray-address`` once and installs it
    here, so that code deep in the calibration pipeline uses it without threading an argument
    through every call (and a local Ray is started once per command). None: no change.
    """
    if executor is None:
        yield
        return
    _DEFAULT.append(executor)
    try:
        yield
    finally:
        _DEFAULT.remove(executor)


def make_executor(kind: str = "local", jobs: int = 1, address: str | None = None,
                  retries: int = DEFAULT_RETRIES) -> LocalExecutor | RayExecutor:  # fmt: skip
    """An executor of ``kind`` (``"local"`` | ``"ray"``) with ``jobs`` workers.

    Raises
    ------
    ExecutorError
        Unknown kind, ``jobs < 1``, an address without Ray, Ray missing or unreachable.
    """
    if kind == "local":
        if address is not None:
            raise ExecutorError("--ray-address needs --executor ray")
        return LocalExecutor(jobs, retries)
    if kind == "ray":
        return RayExecutor(jobs, address, retries)
    raise ExecutorError(f"unknown executor '{kind}'; known: {list(EXECUTOR_KINDS)}")


@contextmanager
def executor_scope(jobs: int, executor: Executor | None = None) -> Iterator[Executor]:
    """The executor a library call runs on: ``executor`` if given, else the one installed by
    :func:`default_executor`, else a :class:`LocalExecutor` with ``jobs`` workers. Only an
    executor created here is closed on exit."""
    if executor is not None:
        yield executor
    elif _DEFAULT:
        yield _DEFAULT[-1]
    else:
        ex = LocalExecutor(jobs)
        try:
            yield ex
        finally:
            ex.close()


def chunks(items: list[Any], size: int) -> list[list[Any]]:
    """``items`` cut into consecutive lists of at most ``size``."""
    if size < 1:
        raise ValueError(f"chunk size must be >= 1, got {size}")
    it = iter(items)
    return [list(c) for c in iter(lambda: list(itertools.islice(it, size)), [])]
