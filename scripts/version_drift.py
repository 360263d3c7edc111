"""Print the packages whose versions differ from ``constraints.txt``.

``python scripts/version_drift.py [constraints.txt] [--quiet]`` run with the interpreter of the
environment to compare (``.venv-latest/bin/python``); one line per package, ``tested -> installed``.

``--newest``: instead of an environment's installed versions, the newest releases that
``pyproject.toml`` allows (its dependencies and the ``dev`` extra), as pip resolves them for a
fresh environment, without installing anything (``pip install --dry-run --report``); one line
per package, ``tested -> newest``. CI uses it to see whether the newest releases are the tested
ones.
"""

from __future__ import annotations

import argparse
import importlib.metadata as md
import json
import re
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path


def pinned_versions(path: Path) -> dict[str, str]:
    """Package name (lower case, ``-`` for ``_``) -> pinned version from a constraints file."""
    out: dict[str, str] = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if "==" in line:
            name, version = line.split("==", 1)
            out[_key(name)] = version.strip()
    return out


def _key(name: str) -> str:
    """PEP 503 normalised name: ``PyYAML`` and ``pyyaml``, ``ruamel_yaml`` and ``ruamel.yaml``."""
    return re.sub(r"[-_.]+", "-", name.strip()).lower()


_TOOLING = {"cdpr-vision", "pip", "setuptools", "wheel"}  # the venv's own, or the project


def newest_versions(pyproject: Path) -> dict[str, str]:
    """Package name -> version of the newest releases ``pyproject``'s dependencies and ``dev``
    extra allow, resolved by pip for a fresh environment (nothing is installed)."""
    project = tomllib.loads(pyproject.read_text())["project"]
    reqs = [*project["dependencies"], *project["optional-dependencies"]["dev"]]
    with tempfile.TemporaryDirectory() as tmp:
        report = Path(tmp) / "report.json"
        subprocess.run([sys.executable, "-m", "pip", "install", "--dry-run", "--ignore-installed",
                        "--quiet", "--report", str(report), *reqs], check=True)  # fmt: skip
        doc = json.loads(report.read_text())
    return {_key(i["metadata"]["name"]): i["metadata"]["version"] for i in doc["install"]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("constraints", nargs="?", default="constraints.txt", type=Path)
    parser.add_argument("--quiet", action="store_true", help="print nothing when none differ")
    parser.add_argument("--newest", action="store_true",
                        help="compare the newest releases pyproject.toml allows (resolved by pip, "
                             "not installed) instead of the installed versions")  # fmt: skip
    args = parser.parse_args()
    pins = pinned_versions(args.constraints)
    if args.newest:
        installed = newest_versions(args.constraints.resolve().parent / "pyproject.toml")
    else:
        installed = {_key(d.metadata["Name"]): d.version for d in md.distributions()}
    rows = [f"  {name}: {pins.get(name, 'not pinned')} -> {version}"
            for name, version in sorted(installed.items())
            if pins.get(name) != version and name not in _TOOLING]
    if rows or not args.quiet:
        what = "newest releases" if args.newest else "installed versions"
        print("\n".join(rows) if rows else f"  none: the {what} are the tested ones")
    return 0


if __name__ == "__main__":
    sys.exit(main())
