"""yaml_io: YAML readers word a missing file, invalid YAML and a wrong top level alike."""

from __future__ import annotations

import pytest

from cdpr_core.yaml_io import load_yaml_file, parse_yaml_text, top_level_mapping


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
