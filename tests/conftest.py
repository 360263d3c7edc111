"""Test-run wide settings: how pytest-xdist shares the tests out, and the shared sets' check.

- With ``-n N`` and no ``--dist`` given, the tests of one file run in one worker
  (``--dist loadfile``): a module's fixtures (a rendered set, a calibration) are then built
  once, not once in each worker that draws one of its tests. ``--dist load`` (or any other)
  on the command line still wins.
- The sets that :func:`tests.shared_sets.shared_set` renders once per run must come out of the
  run as they went in.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from tests.shared_sets import check_unchanged


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_make_scheduler(config: pytest.Config, log: Any) -> Any:
    if config.getvalue("dist") != "load" or any(
        a == "-d" or a.startswith("--dist") for a in config.invocation_params.args
    ):
        return None  # the user's choice (or xdist's own default for it)
    from xdist.scheduler import LoadFileScheduling

    return LoadFileScheduling(config, log)


@pytest.fixture(scope="session", autouse=True)
def _shared_sets_stay_unchanged() -> Iterator[None]:
    yield
    changed = check_unchanged()
    assert not changed, f"tests modified shared sets (copy them before writing): {changed}"
