"""Validation of the project's file formats with pydantic: one way to check a file, one way
to word what is wrong with it.

Every format (``robot.yaml``, ``rig.yaml``, ``targets.yaml``, ``site.yaml``,
``manifest.yaml``) is a pydantic model; :func:`validate_document` checks a parsed document
against it and raises the format's own error class with one line per problem, each naming the
file and the field path, e.g. ``rig.yaml: cameras[3].K: must have shape (3, 3), got (2, 3)``.
Array fields go through :func:`finite_array`, which turns anything numpy cannot read as the
expected array into a ``ValueError`` (the error pydantic reports as a field error).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, TypeVar

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError

from cdpr_core.types import FloatArray
from cdpr_core.yaml_io import top_level_mapping

M = TypeVar("M", bound=BaseModel)


class StrictModel(BaseModel):
    """Base of the format models: unknown keys are errors, validated models are frozen."""

    model_config = ConfigDict(extra="forbid", frozen=True)


def finite_array(value: Any, shape: Sequence[int], what: str) -> FloatArray:
    """``value`` as a float array of ``shape`` with finite entries, else ``ValueError``.

    Parameters
    ----------
    value : Any
        Parsed YAML (nested lists of numbers, normally).
    shape : sequence of int
        The expected shape, e.g. ``(3, 3)``.
    what : str
        The field's name for the message.
    """
    if isinstance(value, str | bytes | dict) or (isinstance(value, bool)):
        raise ValueError(f"{what} must be numbers of shape {tuple(shape)}, got {value!r:.60}")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(
            f"{what} must be numbers of shape {tuple(shape)}, got {value!r:.60}"
        ) from None
    if arr.shape != tuple(shape):
        raise ValueError(f"{what} must have shape {tuple(shape)}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be finite")
    return arr


def field_path(loc: Sequence[int | str]) -> str:
    """A pydantic error location as a field path: ``("cameras", 3, "K")`` -> ``cameras[3].K``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out or "<top level>"


def validation_message(err: ValidationError, source: str) -> str:
    """One line per error of ``err``: ``<source>: <field path>: <message>``."""
    lines = []
    for e in err.errors():
        msg = str(e["msg"]).removeprefix("Value error, ")
        lines.append(f"{source}: {field_path(e['loc'])}: {msg}")
    return "\n".join(lines)


def validate_document(
    model: type[M], data: Any, source: str, error: type[Exception], what: str = ""
) -> M:
    """Validate a parsed document against ``model``.

    Parameters
    ----------
    model : pydantic model class
        The format.
    data : Any
        The parsed YAML; its top level must be a mapping.
    source : str
        The file (or preset) it came from, for the messages.
    error : type of Exception
        The format's error class, raised (``from None``) with :func:`validation_message`.
    what : str, optional
        A first line for the message, e.g. ``"invalid robot file x.yaml:"``.

    Returns
    -------
    The validated model.
    """
    top_level_mapping(data, source, error)
    try:
        return model.model_validate(data)
    except ValidationError as err:
        msg = validation_message(err, source)
        raise error(f"{what}\n{msg}" if what else msg) from None
