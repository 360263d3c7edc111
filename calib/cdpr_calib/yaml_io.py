"""YAML reading and writing; the helpers live in :mod:`cdpr_core.yaml_io` (re-exported here)."""

from cdpr_core.yaml_io import (
    load_yaml_file,
    parse_yaml_text,
    top_level_mapping,
    write_yaml_atomic,
)

__all__ = ["load_yaml_file", "parse_yaml_text", "top_level_mapping", "write_yaml_atomic"]
