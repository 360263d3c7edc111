"""One progress bar for the project's long loops (detection, rendering, simulations).

A tqdm bar on stderr (stdout stays free for JSON), refreshed at most once a second, that
disappears when ``enabled`` is False (``--quiet``, tests, a single item).
"""

from __future__ import annotations

import sys
from collections.abc import Iterable
from typing import Any


def progress_bar(
    iterable: Iterable[Any] | None = None,
    *,
    total: int | None = None,
    desc: str = "",
    enabled: bool = True,
    unit: str = "it",
    leave: bool = False,
    initial: int = 0,
) -> Any:
    """A ``tqdm`` bar over ``iterable`` (or a manual one of ``total`` steps, advanced with
    ``bar.update(n)``), written to stderr, silent when ``enabled`` is False.

    Parameters
    ----------
    iterable : iterable, optional
        Items to iterate over with progress.
    total : int, optional
        Number of steps (taken from ``len(iterable)`` when it has one).
    desc : str
        Label in front of the bar.
    enabled : bool
        False gives a bar that prints nothing (iteration and ``update`` still work).
    unit : str
        Name of one step (``"img"``, ``"run"``).
    leave : bool
        Keep the finished bar on screen.
    initial : int
        Steps already done (a resumed run).

    Returns
    -------
    tqdm.tqdm
        Use it as an iterator, or as a context manager with ``update``.
    """
    from tqdm import tqdm

    return tqdm(
        iterable, total=total, desc=desc, file=sys.stderr, disable=not enabled, unit=unit,
        leave=leave, mininterval=1.0, initial=initial,
    )  # fmt: skip


__all__ = ["progress_bar"]
