"""The tolerant comparison used where floats were computed on another machine."""

from __future__ import annotations

import numpy as np

from tests.tree_close import tree_mismatches


def test_floats_within_tolerance_agree_and_others_must_match_exactly() -> None:
    a = {"cams": [{"name": "cam00", "T": np.eye(4).tolist(), "w": 1920}], "k": 3.6004325234984673}
    b = {"cams": [{"name": "cam00", "T": np.eye(4), "w": 1920}], "k": 3.6004325234984664}
    assert tree_mismatches(a, b, rtol=1e-12, atol=0.0) == []
    assert tree_mismatches(a, {**b, "k": 3.6005}, rtol=1e-12, atol=0.0) == [
        ".k: 3.6004325234984673 != 3.6005"]
    c = {"cams": [{"name": "cam01", "T": np.eye(4), "w": 1920}], "k": 3.6}
    assert tree_mismatches(a, c, rtol=1e-3, atol=0.0) == [".cams[0].name: 'cam00' != 'cam01'"]
    assert tree_mismatches([1, 2], [1, 2, 3], rtol=1, atol=1) == ["<root>: length 2 != 3"]
    assert tree_mismatches({"a": 1}, {"b": 1}, rtol=1, atol=1) == [
        "<root>: keys ['a', 'b'] in one side only"]
    assert tree_mismatches({"n": 1920}, {"n": 1921}, rtol=1e-3, atol=0.0) == [".n: 1920 != 1921"]
    assert tree_mismatches("x", 1.0, rtol=1, atol=1) == ["<root>: 'x' != 1.0"]
