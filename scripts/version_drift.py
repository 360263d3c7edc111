"""Print the installed packages whose versions differ from ``constraints.txt``.

``python scripts/version_drift.py [constraints.txt] [--quiet]`` run with the interpreter of the
environment to compare (``.venv-latest/bin/python``); one line per package, ``tested -> installed``.
"""

from __future__ import annotations

import argparse
import importlib.metadata as md
import re
import sys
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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("constraints", nargs="?", default="constraints.txt", type=Path)
    parser.add_argument("--quiet", action="store_true", help="print nothing when none differ")
    args = parser.parse_args()
    pins = pinned_versions(args.constraints)
    installed = {_key(d.metadata["Name"]): d.version for d in md.distributions()}
    rows = [f"  {name}: {pins.get(name, 'not pinned')} -> {version}"
            for name, version in sorted(installed.items())
            if pins.get(name) != version and name not in _TOOLING]
    if rows or not args.quiet:
        print("\n".join(rows) if rows else "  none: the installed versions are the tested ones")
    return 0


if __name__ == "__main__":
    sys.exit(main())
