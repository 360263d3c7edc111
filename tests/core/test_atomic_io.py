"""Atomic output: complete file or the old one, never a partial one."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import numpy as np
import pytest

from cdpr_core.atomic_io import atomic_path, save_figure_atomic, write_text_atomic


def test_write_replaces_and_leaves_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "sub" / "rig.yaml"
    write_text_atomic(target, "a: 1\n")
    write_text_atomic(target, "a: 2\n")
    assert target.read_text() == "a: 2\n"
    assert sorted(p.name for p in target.parent.iterdir()) == ["rig.yaml"]


def test_failed_writer_keeps_the_old_file(tmp_path: Path) -> None:
    target = tmp_path / "history.npz"
    with atomic_path(target) as tmp:
        np.savez(tmp, x=np.arange(3))
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_bytes(b"partial")
        raise RuntimeError("disk full")
    assert np.load(target)["x"].tolist() == [0, 1, 2]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["history.npz"]


def test_file_gets_the_mode_of_an_ordinary_open(tmp_path: Path) -> None:
    """0o666 less the umask, as ``open(path, "w")`` would give (not mkstemp's private 0o600)."""
    old = os.umask(0o027)
    try:
        write_text_atomic(tmp_path / "a.txt", "x")
        with atomic_path(tmp_path / "b.npy") as tmp:
            np.save(tmp, np.zeros(2))
        with open(tmp_path / "c.txt", "w") as fh:
            fh.write("x")
    finally:
        os.umask(old)
    modes = {p.name: stat.S_IMODE(p.stat().st_mode) for p in tmp_path.iterdir()}
    assert modes == {"a.txt": 0o640, "b.npy": 0o640, "c.txt": 0o640}


def test_figure_format_follows_the_target_suffix(tmp_path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(2, 2))
    ax.plot([0, 1], [1, 0])
    save_figure_atomic(fig, tmp_path / "f.png", dpi=50)
    save_figure_atomic(fig, tmp_path / "f.svg")
    plt.close(fig)
    assert (tmp_path / "f.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert b"<svg" in (tmp_path / "f.svg").read_bytes()[:1000]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f.png", "f.svg"]


def test_cdpr_calib_names_are_the_core_helpers() -> None:
    """The older import paths keep working and are the same functions."""
    import cdpr_calib.atomic_io as old_atomic
    import cdpr_calib.yaml_io as old_yaml
    import cdpr_core.atomic_io as atomic
    import cdpr_core.yaml_io as yaml_io

    for name in old_atomic.__all__:
        assert getattr(old_atomic, name) is getattr(atomic, name)
    for name in old_yaml.__all__:
        assert getattr(old_yaml, name) is getattr(yaml_io, name)
