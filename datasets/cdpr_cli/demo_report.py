"""The readable report of ``cdpr demo``: one ``index.html`` (and ``report.md``) over the stages.

Each stage contributes a :class:`StageReport`: a title, a status, a table of figures
(name, value, unit, target) and the PNG files it wrote. The page links the PNGs relative to
the report folder, so the folder can be zipped and sent.
"""

from __future__ import annotations

import html
import os
from dataclasses import dataclass, field
from pathlib import Path

from cdpr_core.atomic_io import write_text_atomic


@dataclass
class Figure:
    """One reported number: value in display units (mm, deg, px, s ...) and its target."""

    name: str
    value: float | str | None
    unit: str = ""
    target: str = ""


@dataclass
class StageReport:
    """What one stage of the demo produced."""

    title: str
    ok: bool = True
    message: str = ""
    figures: list[Figure] = field(default_factory=list)
    images: list[Path] = field(default_factory=list)
    links: list[tuple[str, Path]] = field(default_factory=list)
    seconds: float = 0.0


def _fmt(v: float | str | None) -> str:
    if isinstance(v, str):
        return v
    if v is None or v != v:  # missing or NaN
        return "—"
    a = abs(v)
    if a != 0 and (a < 1e-3 or a >= 1e5):
        return f"{v:.3g}"
    return f"{v:.4g}"


def write_report(out_dir: Path, stages: list[StageReport], title: str) -> tuple[Path, Path]:
    """Write ``index.html`` and ``report.md`` into ``out_dir``; return both paths."""
    out_dir.mkdir(parents=True, exist_ok=True)

    def rel(p: Path) -> str:
        return os.path.relpath(p, out_dir)

    h = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title>",
        "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto;}"
        "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:3px 8px}"
        "th{background:#eee}.bad{color:#b00}.ok{color:#070}img{max-width:100%;margin:4px 0}"
        "</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
    ]
    md = [f"# {title}", ""]
    for st in stages:
        status = "ok" if st.ok else "FAILED"
        cls = "ok" if st.ok else "bad"
        h.append(
            f"<h2>{html.escape(st.title)} <span class='{cls}'>[{status}]</span> "
            f"<small>{st.seconds:.1f} s</small></h2>"
        )
        md += [f"## {st.title} [{status}] ({st.seconds:.1f} s)", ""]
        if st.message:
            h.append(f"<p>{html.escape(st.message)}</p>")
            md += [st.message, ""]
        if st.figures:
            h.append("<table><tr><th>figure</th><th>value</th><th>unit</th><th>target</th></tr>")
            md += ["| figure | value | unit | target |", "|---|---|---|---|"]
            for f in st.figures:
                cells = [f.name, _fmt(f.value), f.unit, f.target]
                h.append("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in cells) + "</tr>")
                md.append("| " + " | ".join(cells) + " |")
            h.append("</table>")
            md.append("")
        for name, p in st.links:
            h.append(f"<p><a href='{html.escape(rel(p))}'>{html.escape(name)}</a></p>")
            md += [f"[{name}]({rel(p)})", ""]
        for img in st.images:
            src, alt = html.escape(rel(img)), html.escape(img.stem)
            h.append(f"<div><img src='{src}' alt='{alt}'></div>")
            md += [f"![{img.stem}]({rel(img)})", ""]
    h.append("</body></html>")
    index, report = out_dir / "index.html", out_dir / "report.md"
    write_text_atomic(index, "\n".join(h))
    write_text_atomic(report, "\n".join(md))
    return index, report
