"""DESIGN §2: ``cdpr_calib`` <- ``cdpr_perception`` <- ``cdpr_servo``; ``cdpr_datasets`` above.

Neither ``cdpr_calib`` nor ``cdpr_perception`` imports ``cdpr_servo`` or ``cdpr_datasets``, not
even inside a function (checked on the source), and importing every one of their modules
loads neither (checked in a fresh interpreter); ``cdpr_calib`` does not import
``cdpr_perception`` either.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
ABOVE = {"cdpr_calib": {"cdpr_perception", "cdpr_servo", "cdpr_datasets", "cdpr_cli"},
         "cdpr_perception": {"cdpr_servo", "cdpr_datasets", "cdpr_cli"},
         "cdpr_servo": {"cdpr_datasets", "cdpr_cli"}}
SRC = {"cdpr_calib": REPO / "calib" / "cdpr_calib",
       "cdpr_perception": REPO / "perception" / "cdpr_perception",
       "cdpr_servo": REPO / "servo" / "cdpr_servo"}


def _imported_packages(path: Path) -> set[str]:
    """Top-level packages of every absolute import in a source file (any scope)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module.split(".")[0])
    return out


def test_sources_import_nothing_above_them() -> None:
    offenders = []
    for pkg, src in SRC.items():
        files = sorted(src.rglob("*.py"))
        assert len(files) > 5, src
        for path in files:
            for imported in sorted(_imported_packages(path) & ABOVE[pkg]):
                offenders.append(f"{path.relative_to(REPO).as_posix()} imports {imported}")
    assert offenders == []


_CHILD = """
import importlib, json, pkgutil, sys
out = {}
for pkg in ("cdpr_calib", "cdpr_perception", "cdpr_servo"):  # bottom first
    root = importlib.import_module(pkg)
    names = [m.name for m in pkgutil.walk_packages(root.__path__, pkg + ".")]
    for name in names:
        importlib.import_module(name)
    loaded = sorted({m.split(".")[0] for m in sys.modules if m.startswith("cdpr_")})
    out[pkg] = {"modules": len(names), "loaded": loaded}
print(json.dumps(out))
"""


def test_importing_every_module_loads_nothing_above() -> None:
    res = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True,
                         cwd=REPO)
    assert res.returncode == 0, res.stderr
    got = json.loads(res.stdout.strip().splitlines()[-1])
    for pkg in SRC:
        assert got[pkg]["modules"] > 5, got
        assert not set(got[pkg]["loaded"]) & ABOVE[pkg], (pkg, got[pkg]["loaded"])
    assert got["cdpr_calib"]["loaded"] == ["cdpr_calib"]
