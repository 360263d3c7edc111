"""cdpr_core.progress: one bar on stderr, silent when disabled, iterating either way."""

from __future__ import annotations

import pytest

from cdpr_core.progress import progress_bar


def test_progress_bar_iterates_and_writes_to_stderr(capsys: pytest.CaptureFixture[str]) -> None:
    assert list(progress_bar(range(3), desc="work", leave=True)) == [0, 1, 2]
    out = capsys.readouterr()
    assert out.out == "" and "work" in out.err and "3/3" in out.err


def test_progress_bar_disabled_is_silent(capsys: pytest.CaptureFixture[str]) -> None:
    with progress_bar(total=4, desc="work", enabled=False) as bar:
        bar.update(4)
    assert list(progress_bar([1, 2], enabled=False)) == [1, 2]
    out = capsys.readouterr()
    assert out.out == "" and out.err == ""
