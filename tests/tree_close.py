"""Compare nested data (dicts, lists, arrays, numbers, strings) with a float tolerance.

Numbers a computation produced agree across machines only to rounding: the last bits of a
trigonometric function or a BLAS reduction depend on the CPU, the libm and the BLAS build.
Everything that is not a float (keys, strings, integers, booleans, lengths) must match exactly.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np


def tree_mismatches(a: Any, b: Any, *, rtol: float, atol: float, path: str = "") -> list[str]:
    """Return the paths (``rig.cameras[3].T_base_cam[0][3]``) where ``a`` and ``b`` differ.

    Floats (and integers compared with floats) agree when ``|a - b| <= atol + rtol * |b|``;
    every other leaf must be equal.
    """
    here = path or "<root>"
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a).tolist(), np.asarray(b).tolist()
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        only = sorted(set(a) ^ set(b), key=str)
        out = [f"{here}: keys {only} in one side only"] if only else []
        for k in sorted(set(a) & set(b), key=str):
            out += tree_mismatches(a[k], b[k], rtol=rtol, atol=atol, path=f"{path}.{k}")
        return out
    if (isinstance(a, Sequence) and isinstance(b, Sequence)
            and not isinstance(a, str) and not isinstance(b, str)):
        if len(a) != len(b):
            return [f"{here}: length {len(a)} != {len(b)}"]
        out = []
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            out += tree_mismatches(x, y, rtol=rtol, atol=atol, path=f"{path}[{i}]")
        return out
    floats = (float, np.floating)
    if isinstance(a, floats) or isinstance(b, floats):
        if isinstance(a, bool) or isinstance(b, bool) or not all(
                isinstance(v, (int, float, np.integer, np.floating)) for v in (a, b)):
            return [f"{here}: {a!r} != {b!r}"]
        x, y = float(a), float(b)
        if math.isnan(x) and math.isnan(y):
            return []
        return [] if abs(x - y) <= atol + rtol * abs(y) else [f"{here}: {x!r} != {y!r}"]
    return [] if a == b else [f"{here}: {a!r} != {b!r}"]


def assert_tree_close(a: Any, b: Any, *, rtol: float, atol: float) -> None:
    """Assert :func:`tree_mismatches` is empty, listing the first mismatching paths."""
    bad = tree_mismatches(a, b, rtol=rtol, atol=atol)
    assert not bad, f"{len(bad)} mismatches, first: " + "; ".join(bad[:5])
