"""Test-run wide settings: how pytest-xdist shares the tests out, and the shared sets' check.

- With ``-n N`` and no ``--dist`` given, the tests of a module that has module-scoped fixtures
  (a rendered set, a calibration) run in one worker, so the fixture is built once, not once
  in each worker that draws one of its tests; every other test goes to whichever worker is
  free (pytest-xdist's ``--dist loadgroup``, the group being the module). ``--dist load``
  (or any other) on the command line still wins.
- With ``-n N``, each worker's numerical libraries use ``cores // N`` threads (OpenBLAS,
  OpenMP, OpenCV; unless the environment sets them): the workers are the parallelism, as the
  project's own process pools do it (``cdpr_core.executor``). N workers each starting a
  thread per core would oversubscribe the cores, and OpenBLAS's threads spin while they wait.
- The sets that :func:`tests.shared_sets.shared_set` renders once per run must come out of the
  run as they went in.
- The renderer's set-up cache (``CDPR_RENDER_CACHE``) is the run's temporary folder.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from typing import Any

import pytest

from tests.shared_sets import check_unchanged

_GROUP_SCOPES = {"module", "class", "package"}
_GROUP_MODULES = "cdpr_group_modules"  # workerinput key: the controller chose the grouping
_auto_group = pytest.StashKey[bool]()


def pytest_configure(config: pytest.Config) -> None:
    if getattr(config.option, "dist", None) == "load" and not any(
        a == "-d" or a.startswith("--dist") for a in config.invocation_params.args
    ):
        config.option.dist = "loadgroup"  # xdist's default for -n is "load": not asked for
        config.stash[_auto_group] = True
    if getattr(config, "workerinput", {}).get(_GROUP_MODULES):
        config.option.loadgroup = True  # a worker parses the arguments itself: no -n, no --dist
    workers = getattr(config.option, "numprocesses", None)
    if isinstance(workers, int) and workers > 1:  # the controller: the workers inherit these
        threads = str(max(1, (os.cpu_count() or 1) // workers))
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "OPENCV_FOR_THREADS_NUM"):
            os.environ.setdefault(var, threads)


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node: Any) -> None:  # the controller, once per worker
    node.workerinput[_GROUP_MODULES] = node.config.stash.get(_auto_group, False)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if not getattr(config, "workerinput", {}).get(_GROUP_MODULES):
        return  # not an xdist worker of a run grouped here
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        if info is not None and any(d.scope in _GROUP_SCOPES
                                    for defs in info.name2fixturedefs.values() for d in defs):
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))


@pytest.fixture(scope="session", autouse=True)
def _shared_sets_stay_unchanged() -> Iterator[None]:
    yield
    changed = check_unchanged()
    assert not changed, f"tests modified shared sets (copy them before writing): {changed}"


@pytest.fixture(scope="session", autouse=True)
def _render_cache_in_a_temporary_folder(tmp_path_factory: pytest.TempPathFactory
                                        ) -> Iterator[None]:  # fmt: skip
    """Commands run by the tests keep the renderer's set-up cache in the run's temporary
    folder, not in the user's ``$XDG_CACHE_HOME`` (unless the environment names one)."""
    var = "CDPR_RENDER_CACHE"
    before = os.environ.get(var)
    if before is None:
        os.environ[var] = str(tmp_path_factory.mktemp("render-cache"))
    yield
    if before is None:
        os.environ.pop(var, None)
