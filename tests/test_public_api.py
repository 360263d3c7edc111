"""Each package declares its public API: a docstring saying what it offers, ``__all__``, every
name resolvable, and importing the package alone stays light (names load on first use)."""

from __future__ import annotations

import importlib
import inspect
import subprocess
import sys

import pytest

PACKAGES = ["cdpr_core", "cdpr_calib", "cdpr_perception", "cdpr_servo", "cdpr_datasets",
            "cdpr_cli"]  # fmt: skip


@pytest.mark.parametrize("name", PACKAGES)
def test_package_declares_and_resolves_its_api(name: str) -> None:
    pkg = importlib.import_module(name)
    assert pkg.__doc__ and len(pkg.__doc__.strip().splitlines()) >= 3, name
    assert pkg.__all__ and len(set(pkg.__all__)) == len(pkg.__all__)
    for attr in pkg.__all__:
        obj = getattr(pkg, attr)
        if inspect.isclass(obj) or inspect.isfunction(obj):  # not the array type aliases
            assert obj.__module__.startswith(name), (attr, obj)
    assert set(pkg.__all__) <= set(dir(pkg))
    with pytest.raises(AttributeError, match=f"{name}.*no_such_name"):
        pkg.no_such_name  # noqa: B018


def test_importing_a_package_loads_none_of_its_heavy_modules() -> None:
    code = (
        "import sys, cdpr_calib, cdpr_perception, cdpr_servo, cdpr_datasets, cdpr_cli;"
        "print(sorted(m for m in sys.modules if m.startswith('cdpr_') and m.count('.') == 1))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    loaded = eval(out.stdout)  # a list of module names
    assert not {"cdpr_calib.pipeline", "cdpr_perception.frame_processor",
                "cdpr_servo.closed_loop", "cdpr_datasets.make_sets"} & set(loaded), loaded


def test_the_core_docstring_example_runs() -> None:
    import doctest

    import cdpr_core

    result = doctest.testmod(cdpr_core)
    assert result.attempted >= 5 and result.failed == 0
