"""Hypothesis strategies for malformed YAML documents, shared by the file-format fuzz tests.

Two kinds of input: random YAML structures whose keys are drawn from the format's own
vocabulary (so they reach past the first ``missing field`` check), and valid documents with a
few random mutations (a value replaced by a random one or by NaN/inf, a key deleted, an
unknown key added, a list shortened or lengthened). :func:`assert_reader_error` writes the
document to a file and checks that the reader accepts it or raises the project's error naming
the file, never anything else.
"""

from __future__ import annotations

import copy
import functools
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import yaml
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

FUZZ_SETTINGS = settings(
    max_examples=int(os.environ.get("CDPR_FUZZ_EXAMPLES", "150")),
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
"""Bounded runs: 150 documents, a few seconds a reader (``CDPR_FUZZ_EXAMPLES=5000`` for a
deeper search)."""

_DUMPER: type[yaml.SafeDumper] = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
"""libyaml's safe dumper where PyYAML has it: the same documents, several times faster."""

SCALARS = (
    st.none()
    | st.booleans()
    | st.integers(-(10**4), 10**4)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.sampled_from([0, 1, -1, 2, 3, 4, 0.5, float("nan"), float("inf"), "", "x", "left",
                       "a\x00b", "../x"])
    | st.text(max_size=6)
)


def yaml_values(keys: list[str]) -> st.SearchStrategy[Any]:
    """Random nested YAML values whose mapping keys mostly come from ``keys``."""
    return _yaml_values(tuple(keys))


@functools.cache
def _yaml_values(keys: tuple[str, ...]) -> st.SearchStrategy[Any]:
    # built once per vocabulary: mutated_documents asks for it in every example, and building
    # a recursive strategy costs more than drawing from it
    key = st.sampled_from(keys) | st.text(max_size=5)
    return st.recursive(
        SCALARS,
        lambda inner: st.lists(inner, max_size=5) | st.dictionaries(key, inner, max_size=6),
        max_leaves=25,
    )


def random_documents(keys: list[str]) -> st.SearchStrategy[Any]:
    """Top-level documents: mostly mappings over ``keys``, sometimes anything."""
    values = yaml_values(keys)
    return st.dictionaries(st.sampled_from(keys), values, max_size=len(keys)) | values


def _slots(doc: Any, path: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    """Every path (tuple of keys / indices) to a value inside ``doc``."""
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield (*path, k)
            yield from _slots(v, (*path, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield (*path, i)
            yield from _slots(v, (*path, i))


def _parent(doc: Any, path: tuple[Any, ...]) -> Any:
    for p in path[:-1]:
        doc = doc[p]
    return doc


@st.composite
def mutated_documents(draw: st.DrawFn, valid: Any, keys: list[str], n_max: int = 3) -> Any:
    """``valid`` with 1..``n_max`` random mutations."""
    doc = copy.deepcopy(valid)
    values = yaml_values(keys)
    for _ in range(draw(st.integers(1, n_max))):
        slots = list(_slots(doc))
        if not slots:
            return draw(values)
        path = draw(st.sampled_from(slots))
        parent, last = _parent(doc, path), path[-1]
        op = draw(st.sampled_from(["replace", "nonfinite", "delete", "extra", "resize"]))
        if op == "replace":
            parent[last] = draw(values)
        elif op == "nonfinite":
            parent[last] = draw(st.sampled_from([float("nan"), float("inf"), -float("inf")]))
        elif op == "delete":
            del parent[last]
        elif op == "extra" and isinstance(parent, dict):
            parent[draw(st.sampled_from(keys) | st.text(max_size=5))] = draw(values)
        elif isinstance(parent[last], list) and parent[last]:
            lst = parent[last]
            if draw(st.booleans()):
                del lst[draw(st.integers(0, len(lst) - 1)):]
            else:
                lst.append(copy.deepcopy(lst[-1]) if draw(st.booleans()) else draw(values))
    return doc


def malformed_documents(valid: Any, keys: list[str]) -> st.SearchStrategy[Any]:
    """Random documents over ``keys`` or mutations of ``valid``, half and half."""
    return random_documents(keys) | mutated_documents(valid, keys)


def keys_of(doc: Any) -> list[str]:
    """All mapping keys inside ``doc`` (the vocabulary of its format)."""
    out: set[str] = set()
    if isinstance(doc, dict):
        for k, v in doc.items():
            out.add(str(k))
            out.update(keys_of(v))
    elif isinstance(doc, list):
        for v in doc:
            out.update(keys_of(v))
    return sorted(out)


def assert_reader_error(
    doc: Any, path: Path, read: Callable[[Path], Any], error: type[Exception],
    names: str | None = None,
) -> None:
    """Write ``doc`` to ``path`` and read it: it loads, or raises ``error`` whose message
    contains ``names`` (default: the file's name)."""
    path.write_text(yaml.dump(doc, Dumper=_DUMPER, sort_keys=False))
    try:
        read(path)
    except error as exc:
        want = path.name if names is None else names
        assert want in str(exc), f"error does not name {want}: {exc}"
