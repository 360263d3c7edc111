"""Atomic file output; the helpers live in :mod:`cdpr_core.atomic_io` (re-exported here)."""

from cdpr_core.atomic_io import (
    atomic_path,
    current_umask,
    save_figure_atomic,
    write_bytes_atomic,
    write_text_atomic,
)

__all__ = [
    "atomic_path",
    "current_umask",
    "save_figure_atomic",
    "write_bytes_atomic",
    "write_text_atomic",
]
