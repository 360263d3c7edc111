"""Plots of a sweep: each figure against each swept parameter, mean ± std over seeds.

One PNG per (figure, parameter with more than one value): the parameter on the x axis (its
values in spec order for strings, sorted for numbers), one line per combination of the other
swept parameters (up to :data:`MAX_LINES`; beyond, the points are pooled over the others),
error bars = standard deviation over the seeds of a point.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cdpr_calib.atomic_io import atomic_path

MAX_LINES = 8


def _values(points: list[dict[str, Any]], name: str) -> list[Any]:
    vals = list(dict.fromkeys(p["params"].get(name) for p in points))
    if all(isinstance(v, int | float) for v in vals):
        return sorted(vals)
    return vals


def plot_sweep(spec: Any, points: list[dict[str, Any]], out: Path) -> list[Path]:
    """Write ``<figure>_vs_<parameter>.png`` into ``out``; return the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths: list[Path] = []
    swept = [n for n in spec.swept if len(_values(points, n)) > 1]
    for fig_name in spec.figures:
        for name in swept:
            xs = _values(points, name)
            numeric = all(isinstance(v, int | float) for v in xs)
            others = [n for n in swept if n != name]
            groups: dict[tuple[Any, ...], list[dict[str, Any]]] = {}
            for p in points:
                groups.setdefault(tuple(p["params"].get(o) for o in others), []).append(p)
            pooled = len(groups) > MAX_LINES
            if pooled:
                groups = {("all",): points}
            fig, ax = plt.subplots(figsize=(6.4, 4.2))
            for gi, (gkey, pts) in enumerate(groups.items()):
                xv, mv, sv = [], [], []
                for k, x in enumerate(xs):
                    sel = [p for p in pts if p["params"].get(name) == x
                           and p.get(f"{fig_name}_mean") is not None]  # fmt: skip
                    if not sel:
                        continue
                    means = np.array([p[f"{fig_name}_mean"] for p in sel], float)
                    stds = np.array([p[f"{fig_name}_std"] or 0.0 for p in sel], float)
                    xv.append(float(x) if numeric else float(k))
                    mv.append(float(np.mean(means)))
                    # pooled: spread of the seeds and of the pooled points
                    sv.append(float(np.sqrt(np.mean(stds**2) + (np.var(means) if pooled
                                                                 else 0.0))))  # fmt: skip
                if not xv:
                    continue
                label = "pooled over " + ", ".join(others) if pooled else ", ".join(
                    f"{o}={v}" for o, v in zip(others, gkey, strict=True)) or None
                off = 0.0 if numeric else 0.06 * (gi - (len(groups) - 1) / 2)
                ax.errorbar(np.array(xv) + off, mv, yerr=sv, marker="o", capsize=3,
                            label=label)  # fmt: skip
            if not numeric:
                ax.set_xticks(range(len(xs)))
                ax.set_xticklabels([str(x) for x in xs], rotation=15, fontsize=8)
            ax.set_xlabel(name)
            ax.set_ylabel(fig_name)
            n_seeds = len(spec.seeds)
            ax.set_title(f"{fig_name} vs {name} (mean ± std over {n_seeds} seeds)", fontsize=9)
            ax.grid(alpha=0.3)
            if ax.get_legend_handles_labels()[1]:
                ax.legend(fontsize=7)
            fig.tight_layout()
            path = Path(out) / f"{fig_name}_vs_{name}.png"
            with atomic_path(path) as tmp:
                fig.savefig(tmp, dpi=110, format="png")
            plt.close(fig)
            paths.append(path)
    return paths
