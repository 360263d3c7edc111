"""The packages form layers, each importing only the ones below it:

``cdpr_core`` <- ``cdpr_calib`` <- ``cdpr_perception`` <- ``cdpr_servo`` <- ``cdpr_datasets``
<- ``cdpr_cli``.

Checked twice for every package: on the sources (no import of a package above, not even
inside a function) and by importing every module, bottom layer first, in a fresh interpreter
(after a package's modules are imported, nothing above it is loaded).
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LAYERS = ["cdpr_core", "cdpr_calib", "cdpr_perception", "cdpr_servo", "cdpr_datasets",
          "cdpr_cli"]  # fmt: skip
SRC = {
    "cdpr_core": REPO / "calib" / "cdpr_core",
    "cdpr_calib": REPO / "calib" / "cdpr_calib",
    "cdpr_perception": REPO / "perception" / "cdpr_perception",
    "cdpr_servo": REPO / "servo" / "cdpr_servo",
    "cdpr_datasets": REPO / "datasets" / "cdpr_datasets",
    "cdpr_cli": REPO / "datasets" / "cdpr_cli",
}


def above(pkg: str) -> set[str]:
    """The packages of the layers above ``pkg``."""
    return set(LAYERS[LAYERS.index(pkg) + 1 :])


def imported_packages(path: Path) -> set[str]:
    """Top-level packages of every absolute import in a source file (any scope)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module.split(".")[0])
    return out


def test_the_checker_sees_an_upward_import(tmp_path: Path) -> None:
    bad = tmp_path / "bad.py"
    bad.write_text("def f():\n    from cdpr_servo.robot import load_robot\n    import cdpr_cli\n")
    assert imported_packages(bad) & above("cdpr_calib") == {"cdpr_servo", "cdpr_cli"}
    assert above("cdpr_cli") == set() and above("cdpr_core") == set(LAYERS[1:])


@pytest.mark.parametrize("pkg", LAYERS)
def test_sources_import_nothing_above_them(pkg: str) -> None:
    files = sorted(SRC[pkg].rglob("*.py"))
    assert files, SRC[pkg]
    offenders = [
        f"{path.relative_to(REPO).as_posix()} imports {imported}"
        for path in files
        for imported in sorted(imported_packages(path) & above(pkg))
    ]
    assert offenders == []


_CHILD = """
import importlib, json, pkgutil, sys
LAYERS = sys.argv[1:]
out = {}
for pkg in LAYERS:  # bottom layer first: each must load without anything above it
    root = importlib.import_module(pkg)
    names = [m.name for m in pkgutil.walk_packages(root.__path__, pkg + ".")]
    for name in names:
        importlib.import_module(name)
    loaded = sorted({m.split(".")[0] for m in sys.modules if m.startswith("cdpr_")})
    out[pkg] = {"modules": len(names), "loaded": loaded}
print(json.dumps(out))
"""


def test_importing_every_module_loads_nothing_above() -> None:
    res = subprocess.run([sys.executable, "-c", _CHILD, *LAYERS], capture_output=True, text=True,
                         cwd=REPO)  # fmt: skip
    assert res.returncode == 0, res.stderr
    got = json.loads(res.stdout.strip().splitlines()[-1])
    for i, pkg in enumerate(LAYERS):
        assert got[pkg]["modules"] >= 3, got
        assert set(got[pkg]["loaded"]) <= set(LAYERS[: i + 1]), (pkg, got[pkg]["loaded"])
    assert got["cdpr_core"]["loaded"] == ["cdpr_core"]
