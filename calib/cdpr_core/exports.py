"""Lazy package-level names: ``from cdpr_calib import run_calibration`` without importing every
module (and OpenCV, GTSAM, matplotlib) whenever one light module of the package is used.

A package's ``__init__`` lists its public names and the module each comes from; the module is
imported on first access (PEP 562). The command line stays fast to start, and a package's
``__all__`` is its documented API.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any


def lazy_exports(
    package: str, exports: Mapping[str, str]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package`` exposing ``exports`` (name -> module).

    Parameters
    ----------
    package : str
        The package's ``__name__`` (for the error message).
    exports : mapping of str to str
        Public name -> absolute module name that defines it.

    Returns
    -------
    (callable, callable)
        Assign them to the package's ``__getattr__`` and ``__dir__``. An unknown name raises
        ``AttributeError`` naming the package, as a plain module does.
    """

    def __getattr__(name: str) -> Any:
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(module), name)

    def __dir__() -> list[str]:
        return sorted(exports)

    return __getattr__, __dir__


__all__ = ["lazy_exports"]
