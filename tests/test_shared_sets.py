"""The sets shared across test modules: built once per run, each caller gets a fresh copy of
the builder's value, and a test that writes into one is reported."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests import shared_sets
from tests.shared_sets import check_unchanged, shared_set

CALLS: list[int] = []


def _tiny(out: Path, n: int) -> dict[str, list[int]]:
    CALLS.append(n)
    out.mkdir(parents=True)
    (out / "a.txt").write_text("a" * n)
    return {"n": [n]}


def test_built_once_and_a_write_is_reported(tmp_path_factory: pytest.TempPathFactory) -> None:
    out, value = shared_set(tmp_path_factory, _tiny, n=3)
    again, value2 = shared_set(tmp_path_factory, _tiny, n=3)
    other, _ = shared_set(tmp_path_factory, _tiny, n=4)
    assert again == out != other and CALLS.count(3) <= 1  # another worker may have built it
    assert value == value2 == {"n": [3]} and value is not value2  # unpickled per caller
    value["n"].append(0)
    assert shared_set(tmp_path_factory, _tiny, n=3)[1] == {"n": [3]}
    assert check_unchanged() == []
    f = out / "a.txt"
    st = f.stat()
    try:
        f.write_text("b" * 3)  # same size, new content (and mtime)
        os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns + 1000))
        (out / "new.txt").write_text("x")
        assert check_unchanged() == [f"{out}/a.txt", f"{out}/new.txt"]
    finally:  # put it back as it was, for the end-of-session check
        (out / "new.txt").unlink()
        f.write_text("a" * 3)
        os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert check_unchanged() == []
    assert set(shared_sets._USED) >= {out, other}
