"""YAML files of the project (rig, targets, exports): reading with clear errors, atomic writing.

Each file kind has its own error class (``RigFileError``, ``TargetFileError`` ...); the readers
here take it as an argument, so every kind words a missing file, invalid YAML and a top level
that is not a mapping in the same way, naming the file.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from cdpr_core.atomic_io import write_text_atomic

SAFE_LOADER: type[yaml.SafeLoader] = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
"""PyYAML's safe loader on libyaml (``yaml.CSafeLoader``) where PyYAML was built with it, as
the wheels are, else the pure-Python ``yaml.SafeLoader``: the same documents and errors
(``yaml.YAMLError``), about 8 times faster (a 12-camera ``rig.yaml``: 10 ms against 77 ms)."""


def load_yaml_file(path: str | Path, what: str, error: type[Exception]) -> Any:
    """Parse the YAML file ``path`` with the safe loader (:data:`SAFE_LOADER`).

    Parameters
    ----------
    path : str or Path
        The file.
    what : str
        The kind of file for the messages, e.g. ``"rig file"``.
    error : type of Exception
        Raised (``from None``) as ``cannot read <what> <path>: <reason>`` when the file cannot
        be read or is not UTF-8 text, and ``<what> <path> is not valid YAML: <reason>`` when
        it does not parse (or nests deeper than the parser can).

    Returns
    -------
    Any
        The parsed document (not yet validated; see :func:`top_level_mapping`).
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc}") from None
    except UnicodeDecodeError as exc:
        raise error(f"cannot read {what} {path}: not UTF-8 text ({exc.reason} at byte "
                    f"{exc.start})") from None
    return parse_yaml_text(text, what, str(path), error)


def parse_yaml_text(text: str, what: str, source: str, error: type[Exception]) -> Any:
    """Parse ``text`` with the safe loader (:data:`SAFE_LOADER`), for YAML that is not read
    from a file by name (a packaged preset): ``error("<what> <source> is not valid YAML:
    <reason>")`` (``from None``) when it does not parse, as :func:`load_yaml_file` words it.
    """
    try:
        return yaml.load(text, Loader=SAFE_LOADER)  # a safe loader (SafeLoader or its C twin)
    except yaml.YAMLError as exc:
        raise error(f"{what} {source} is not valid YAML: {exc}") from None
    except RecursionError:
        raise error(f"{what} {source} is not valid YAML: nested too deeply") from None


def top_level_mapping(data: Any, source: str, error: type[Exception]) -> dict[str, Any]:
    """``data`` if it is a mapping, else ``error("<source>: top level must be a mapping")``."""
    if not isinstance(data, dict):
        raise error(f"{source}: top level must be a mapping")
    return data


def write_yaml_atomic(data: Any, path: str | Path) -> None:
    """Write ``data`` as YAML to ``path`` atomically (temp file in the same folder, then rename).

    Block style for mappings, flow style for lists of scalars (matrices stay one row a line),
    keys in insertion order, lines up to 120 characters.
    """
    write_text_atomic(
        path, yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=120)
    )
