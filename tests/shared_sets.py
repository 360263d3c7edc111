"""Small data sets rendered once per test run and shared by the tests that only read them.

Several test modules read the same small rendered set (the 2-frame sequence of the cogiro
site, the 3-camera calibration set). :func:`shared_set` renders it the first time a test asks,
in the run's temporary directory, and hands every later caller, in any pytest-xdist worker of
the same run, the same directory and a fresh copy of what the builder returned. Tests that
write must copy the set first (``shutil.copytree``); :func:`check_unchanged`, called by
``tests/conftest.py`` at the end of the session, fails the run if a shared set was modified.
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import pickle
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

_USED: dict[Path, dict[str, tuple[int, int]]] = {}


def _run_root(factory: pytest.TempPathFactory) -> Path:
    """The directory of this test run that every xdist worker shares (the workers' base
    temporary directories are ``<run>/popen-gwN``); without xdist, the run's own."""
    base = factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


def _snapshot(root: Path) -> dict[str, tuple[int, int]]:
    """Relative path -> (size, mtime in ns) of every file under ``root``."""
    return {str(p.relative_to(root)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in sorted(root.rglob("*")) if p.is_file()}


def shared_set(factory: pytest.TempPathFactory, build: Callable[..., Any], **kwargs: Any
               ) -> tuple[Path, Any]:  # fmt: skip
    """``build(out, **kwargs)`` run once per test run; returns ``(out, what build returned)``.

    ``out`` is the same directory for every caller with the same builder and arguments (do not
    write into it: copy it); the returned value is unpickled afresh for each caller. A file
    lock makes the xdist workers wait for the one that renders."""
    key = f"{build.__module__}.{build.__qualname__}({sorted(kwargs.items())!r})"
    name = f"{build.__name__}-{hashlib.sha1(key.encode()).hexdigest()[:12]}"
    root = _run_root(factory) / "shared-sets"
    root.mkdir(exist_ok=True)
    here = root / name
    out, done = here / "set", here / "built.pickle"
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            shutil.rmtree(here, ignore_errors=True)  # a build that failed half way
            here.mkdir()
            value = build(out, **kwargs)
            done.write_bytes(pickle.dumps((key, value, _snapshot(out))))
        got_key, value, snap = pickle.loads(done.read_bytes())
    assert got_key == key, (got_key, key)
    _USED.setdefault(out, snap)
    return out, value


def check_unchanged() -> list[str]:
    """The files of the shared sets this process used that a test added, removed or
    rewrote (empty when none was)."""
    changed: list[str] = []
    for out, snap in _USED.items():
        now = _snapshot(out) if out.exists() else {}
        changed += [f"{out}/{f}" for f in sorted(set(snap) | set(now)) if snap.get(f) != now.get(f)]
    return changed
