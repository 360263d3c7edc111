"""``--executor local|ray`` and ``--ray-address``: the execution layer of a command.

``add_executor_args`` adds both options next to the command's ``--jobs``; ``cli_executor``
opens the layer once for the command (a local Ray is started once, not per library call),
installs it as the default of :mod:`cdpr_core.executor` and closes it at the end.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from contextlib import contextmanager

from cdpr_core.executor import (
    EXECUTOR_KINDS,
    Executor,
    ExecutorError,
    default_executor,
    make_executor,
)


def add_executor_args(p: argparse.ArgumentParser) -> None:
    """Add ``--executor`` and ``--ray-address`` to a command that has ``--jobs``."""
    p.add_argument("--executor", choices=list(EXECUTOR_KINDS), default="local",
                   help="where the parallel tasks run: local (this process for --jobs 1, "
                   "else a process pool) or ray (a local Ray started on demand with --jobs "
                   "CPUs, or the cluster of --ray-address)")  # fmt: skip
    p.add_argument("--ray-address", default=None, metavar="auto|HOST:PORT",
                   help="join this Ray cluster (with --executor ray; --jobs = tasks in flight, "
                   "0 = all the cluster's CPUs)")  # fmt: skip


@contextmanager
def cli_executor(args: argparse.Namespace) -> Iterator[Executor]:
    """The executor of ``args`` (``--executor``, ``--jobs``, ``--ray-address``), installed as
    the default for the library calls inside the block; a bad option is a ``CliError``."""
    from cdpr_cli.main import CliError

    jobs = int(getattr(args, "jobs", 1))
    if jobs < 0 or (jobs == 0 and args.ray_address is None):
        raise CliError("--jobs must be >= 1 (0 only with --ray-address: all the cluster's CPUs)")
    try:
        ex = make_executor(args.executor, jobs, args.ray_address)
    except ExecutorError as exc:
        raise CliError(str(exc)) from None
    try:
        with default_executor(ex):
            yield ex
    finally:
        ex.close()
