"""Task functions for the executor tests (module level: workers import them by name)."""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any


def scaled(shared: Any, item: int) -> int:
    """``item`` times ``shared['factor']``; raises on 3 when ``shared['fail_on_3']``."""
    if shared.get("fail_on_3") and item == 3:
        raise ValueError("item 3 is bad")
    if shared.get("sleep_first") and item == 0:
        time.sleep(float(shared["sleep_first"]))
    return int(item) * int(shared["factor"])


def dies_once(shared: Any, item: int) -> tuple[int, int]:
    """Kills its worker process the first time item 1 is run (marker file in ``shared``)."""
    marker = Path(shared) / f"ran-{item}"
    if item == 1 and not marker.exists():
        marker.write_text("x")
        os._exit(3)
    return item, os.getpid()


def always_dies(shared: Any, item: int) -> int:
    """Kills its worker on item 0, every time."""
    if item == 0:
        os._exit(3)
    return item


def marks_start(shared: Any, item: int) -> int:
    """Writes ``started-<item>`` in the folder ``shared`` when it starts; returns ``item``."""
    (Path(shared) / f"started-{item}").write_text("x")
    return item


def pid_then_sleep(shared: Any, item: int) -> int:
    """Writes its process id to ``pid-<item>`` in the folder ``shared``, then sleeps 30 s
    (item 0 returns at once)."""
    (Path(shared) / f"pid-{item}").write_text(str(os.getpid()))
    if item:
        time.sleep(30.0)
    return item
