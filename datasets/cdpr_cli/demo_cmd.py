"""Command group registration (filled in by its owner)."""

from __future__ import annotations

from typing import Any


def register(commands: Any, bench: Any) -> None:
    """Register this group's commands on the top-level and ``bench`` sub-parsers."""
    del commands, bench
