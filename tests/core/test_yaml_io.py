"""yaml_io: YAML readers word a missing file, invalid YAML and a wrong top level alike."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cdpr_core.yaml_io import SAFE_LOADER, load_yaml_file, parse_yaml_text, top_level_mapping
from tests.fuzz_docs import random_documents


class _KindError(ValueError):
    pass


def test_file_and_text_readers_name_the_source(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [1, 2\n")
    with pytest.raises(_KindError, match=r"^cannot read thing file .*missing\.yaml: "):
        load_yaml_file(tmp_path / "missing.yaml", "thing file", _KindError)
    with pytest.raises(_KindError) as from_file:
        load_yaml_file(bad, "thing file", _KindError)
    with pytest.raises(_KindError) as from_text:
        parse_yaml_text(bad.read_text(), "thing file", str(bad), _KindError)
    assert str(from_file.value).startswith(f"thing file {bad} is not valid YAML: ")
    assert str(from_text.value) == str(from_file.value)
    assert from_text.value.__cause__ is None and from_text.value.__suppress_context__
    assert parse_yaml_text("a: 1\n", "thing file", "preset 'x'", _KindError) == {"a": 1}


def test_top_level_mapping():
    assert top_level_mapping({"a": 1}, "src", _KindError) == {"a": 1}
    with pytest.raises(_KindError, match=r"^src: top level must be a mapping$"):
        top_level_mapping([1], "src", _KindError)


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=64) | st.text(max_size=64).map(str.encode)
       | st.sampled_from([10, 200]).map(lambda n: b"[" * n))
def test_any_bytes_parse_or_raise_the_kind_error(tmp_path, data: bytes) -> None:
    # not UTF-8, control characters, unclosed nesting: the file's error (nesting deeper than
    # the parser's stack, 0.7 s a document: test_deep_nesting_and_binary_are_the_kind_error)
    path = tmp_path / "fuzz.yaml"
    path.write_bytes(data)
    try:
        load_yaml_file(path, "thing file", _KindError)
    except _KindError as exc:
        assert str(path) in str(exc)


def test_deep_nesting_and_binary_are_the_kind_error(tmp_path) -> None:
    path = tmp_path / "deep.yaml"
    path.write_bytes(b"[" * 3000)
    with pytest.raises(_KindError, match="not valid YAML"):
        load_yaml_file(path, "thing file", _KindError)
    path.write_bytes(b"\xff\xfe\x00a: 1")
    with pytest.raises(_KindError, match=r"cannot read thing file .*deep\.yaml"):
        load_yaml_file(path, "thing file", _KindError)


def _load_or_error(text: str, loader: type) -> str:
    try:
        return repr(yaml.load(text, Loader=loader))  # repr: NaN equals NaN
    except yaml.YAMLError:
        return "YAMLError"
    except RecursionError:
        return "YAMLError"  # both are "not valid YAML" to the readers


def test_the_fast_loader_reads_the_project_files_as_the_python_loader_does():
    root = Path(__file__).resolve().parents[2]
    files = [p for d in ("calib", "perception", "servo", "datasets") for p in
             sorted((root / d).rglob("*.yaml"))]
    assert len(files) >= 10
    for p in files:
        text = p.read_text()
        assert _load_or_error(text, SAFE_LOADER) == _load_or_error(text, yaml.SafeLoader), p


@settings(max_examples=60, deadline=None)  # the readers' fuzz tests go through it as well
@given(text=st.text(max_size=64) | random_documents(["a", "b", "cameras", "K"]).map(
    lambda d: yaml.safe_dump(d, sort_keys=False)))
def test_the_fast_loader_parses_or_rejects_as_the_python_loader_does(text: str) -> None:
    assert _load_or_error(text, SAFE_LOADER) == _load_or_error(text, yaml.SafeLoader)
