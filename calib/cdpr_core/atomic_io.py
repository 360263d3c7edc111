"""Atomic file output: a file appears complete under its name, or not at all.

Every output of the project (rig files, reports, measurement tables, dataset files) goes
through these helpers: the content is written to a temporary file in the same folder, flushed,
then renamed over the target with ``os.replace`` (atomic on POSIX within one file system).
An interrupted run leaves the previous file untouched and no half-written one. The file gets
the permissions an ordinary ``open(path, "w")`` would give it (``0o666`` less the umask), not
the private ``0o600`` of the temporary file.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any


def current_umask() -> int:
    """The process's file-creation mask (``os.umask`` can only be read by setting it)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it to ``path``.

    Use it for writers that want a file name (``np.savez``, ``cv2.imwrite``, ``savefig``).
    ``suffix`` defaults to the target's (some writers choose the format from it). On an
    exception the temporary file is removed and ``path`` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(
        prefix=f".{path.name}.", suffix=path.suffix if suffix is None else suffix,
        dir=path.parent,
    )
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~current_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def write_text_atomic(path: str | Path, text: str, *, durable: bool = True) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically.

    ``durable``: flush the content to the disk (``fsync``) before the rename, so the file
    survives a power loss too. False for caches, whose damaged entries are recomputed: the
    rename stays atomic for every other process, and the ~5 ms per file is saved (the
    detection cache writes one file per image).
    """
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            if durable:
                fh.flush()
                os.fsync(fh.fileno())


def write_bytes_atomic(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())


def save_figure_atomic(fig: Any, path: str | Path, **savefig_kw: Any) -> None:
    """``fig.savefig`` (a matplotlib ``Figure``) to ``path`` atomically; the format follows
    ``path``'s suffix (the temporary file keeps it). ``savefig_kw``: ``dpi`` etc. The figure
    is left open (the caller closes it)."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, **savefig_kw)
