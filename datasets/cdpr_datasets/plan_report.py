"""Outputs of ``cdpr plan``: ``summary.json``, ``maps.json``, PNG slices and ``report.md``.

PNG slices: one figure per quantity, one panel per grid height (task-frame z), x right and y
up in the task frame; grey where the pose is infeasible or the quantity undetermined.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from cdpr_calib.atomic_io import save_figure_atomic, write_text_atomic  # noqa: E402
from cdpr_datasets.plan_pose import WorkspaceMaps  # noqa: E402
from cdpr_datasets.plan_run import PlanResult, calibration_table, summary_dict  # noqa: E402
from cdpr_datasets.plan_whatif import METRICS  # noqa: E402


def map_quantities(maps: WorkspaceMaps) -> dict[str, tuple[NDArray[np.float64], str]]:
    """File stem -> (array (nx, ny, nz), colour-bar label) of the mapped quantities."""
    tg = maps.tangent_sigma_rad
    worst = np.full(tg.shape[:3], np.nan)
    fin = np.isfinite(tg)
    has = fin.any(axis=3)
    worst[has] = np.degrees(np.nanmax(np.where(fin, tg, np.nan)[has], axis=1))
    return {
        "pose_translation": (1e3 * maps.pose_sigma_t_m, "pose translation 1-sigma (mm)"),
        "pose_rotation": (np.degrees(maps.pose_sigma_r_rad), "pose rotation 1-sigma (deg)"),
        "pose_total_translation": (1e3 * maps.pose_total_sigma_t_m,
                                   "pose translation with the calibration's error (mm)"),
        "pose_cameras": (maps.n_cameras, "pose cameras seeing the target"),
        "pose_corners": (maps.n_corners, "target corners detected"),
        "tangent_worst": (worst, "worst cable tangent 1-sigma (deg)"),
        "tangent_cameras_min": (np.min(np.where(np.isfinite(maps.tangent_cameras),
                                                maps.tangent_cameras, 0), axis=3)
                                .astype(float) * np.where(maps.feasible, 1.0, np.nan),
                                "fewest stereo cameras on a cable"),
    }


def _slices_png(a: NDArray[np.float64], label: str, maps: WorkspaceMaps, path: Path,
                title: str) -> None:
    x, y, z = maps.axes_task_m
    nz = len(z)
    fig, axes = plt.subplots(1, nz, figsize=(3.2 * nz + 1.0, 3.2), squeeze=False)
    fin = a[np.isfinite(a)]
    vmin, vmax = (float(fin.min()), float(fin.max())) if fin.size else (0.0, 1.0)
    if vmax <= vmin:
        vmax = vmin + 1e-12
    cmap = matplotlib.colormaps["viridis"].with_extremes(bad="0.8")
    im = None
    dx = (x[1] - x[0]) / 2 if len(x) > 1 else 0.5
    dy = (y[1] - y[0]) / 2 if len(y) > 1 else 0.5
    for k in range(nz):
        ax = axes[0, k]
        im = ax.imshow(np.ma.masked_invalid(a[:, :, k].T), origin="lower", cmap=cmap,
                       vmin=vmin, vmax=vmax, aspect="equal",
                       extent=(x[0] - dx, x[-1] + dx, y[0] - dy, y[-1] + dy))
        ax.set_title(f"z = {z[k]:.2f} m", fontsize=9)
        ax.set_xlabel("x task (m)", fontsize=8)
        if k == 0:
            ax.set_ylabel("y task (m)", fontsize=8)
        ax.tick_params(labelsize=7)
    assert im is not None
    fig.colorbar(im, ax=axes[0, :].tolist(), shrink=0.85, label=label)
    fig.suptitle(title, fontsize=10)
    save_figure_atomic(fig, path, dpi=80)
    plt.close(fig)


def _calibration_png(result: PlanResult, path: Path) -> None:
    rows = calibration_table(result.site)
    names = [r["camera"] for r in rows]
    rot = [r["rotation_deg"] or np.nan for r in rows]
    tra = [r["translation_mm"] or np.nan for r in rows]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.2))
    colours = ["tab:blue" if r["role"] == "pose" else "tab:orange" for r in rows]
    a1.bar(names, rot, color=colours)
    a1.set_ylabel("rotation 1-sigma (deg)")
    a2.bar(names, tra, color=colours)
    a2.set_ylabel("camera centre 1-sigma (mm)")
    for a in (a1, a2):
        a.tick_params(axis="x", rotation=60, labelsize=7)
    fig.suptitle("predicted calibration accuracy (blue: pose, orange: stereo cameras)",
                 fontsize=10)
    fig.tight_layout()
    save_figure_atomic(fig, path, dpi=80)
    plt.close(fig)


def _nan_to_none(a: NDArray[np.float64]) -> Any:
    return [None if not np.isfinite(v) else float(v) for v in a.ravel()]


def maps_dict(maps: WorkspaceMaps) -> dict[str, Any]:
    """Plain-data maps: axes and flattened (C order, x slowest) arrays, null where undefined."""
    return {
        "axes_task_m": [a.tolist() for a in maps.axes_task_m],
        "shape": list(maps.feasible.shape),
        "feasible": maps.feasible.ravel().tolist(),
        "pose_cameras": _nan_to_none(maps.n_cameras),
        "pose_corners": _nan_to_none(maps.n_corners),
        "pose_translation_sigma_m": _nan_to_none(maps.pose_sigma_t_m),
        "pose_rotation_sigma_rad": _nan_to_none(maps.pose_sigma_r_rad),
        "pose_total_translation_sigma_m": _nan_to_none(maps.pose_total_sigma_t_m),
        "pose_total_rotation_sigma_rad": _nan_to_none(maps.pose_total_sigma_r_rad),
        "tangent_sigma_rad": [_nan_to_none(maps.tangent_sigma_rad[..., i])
                              for i in range(maps.cables)],
        "tangent_fit_sigma_rad": [_nan_to_none(maps.tangent_fit_sigma_rad[..., i])
                                  for i in range(maps.cables)],
        "tangent_cameras": [_nan_to_none(maps.tangent_cameras[..., i])
                            for i in range(maps.cables)],
    }


def _fmt(v: Any, nd: int = 4) -> str:
    if v is None:
        return "—"
    if isinstance(v, str):
        return v
    return f"{v:.{nd}g}"


def write_plan_outputs(result: PlanResult, out: str | Path) -> dict[str, Any]:
    """Write every output into ``out`` (created); returns the summary."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = summary_dict(result)
    maps = result.site.maps
    write_text_atomic(out / "summary.json", json.dumps(summary, indent=1))
    write_text_atomic(out / "maps.json", json.dumps(maps_dict(maps)))
    _calibration_png(result, out / "calibration.png")
    pngs = ["calibration.png"]
    for stem, (a, label) in map_quantities(maps).items():
        _slices_png(a, label, maps, out / f"{stem}.png", f"{result.site.name}: {label}")
        pngs.append(f"{stem}.png")
    write_text_atomic(out / "report.md", report_markdown(summary, pngs))
    return summary


def report_markdown(s: dict[str, Any], pngs: list[str]) -> str:
    """The readable report of a summary (:func:`summary_dict`)."""
    f = s["figures"]
    md = [f"# Site plan: {s['site']}", "",
          f"Source `{s['source']}`: {s['cameras']} cameras ({s['pose_cameras']} pose, "
          f"{s['stereo_cameras']} stereo), calibration plan of {s['calibration_frames']} "
          f"frames, workspace grid {s['grid']} over task-frame "
          f"{s['workspace_min_task_m']} .. {s['workspace_max_task_m']} m. "
          f"Noise (px, 1 sigma per axis): {s['noise_px']}; cable diameter "
          f"{1e3 * s['cable_diameter_m']:.1f} mm. Predictions are Cramér–Rao bounds: what the "
          "project's estimators reach on this geometry and noise, with no bias and no "
          "outliers. Planning took "
          f"{s['runtime_s']:.1f} s.", "",
          "## Calibration (predicted 1 sigma per camera)", "",
          "| camera | role | views | corners | rotation (°) | centre (mm) | focal (%) | "
          "principal point (px) |", "|---|---|---|---|---|---|---|---|"]
    for r in s["calibration"]:
        md.append(f"| {r['camera']} | {r['role']} | {r['views']} | {r['corners']} | "
                  f"{_fmt(r['rotation_deg'])} | {_fmt(r['translation_mm'])} | "
                  f"{_fmt(r['focal_pct'])} | {_fmt(r['principal_point_px'])} |")
    if s["undetermined_cameras"]:
        md += ["", f"**Not determined by the view plan:** {s['undetermined_cameras']}"]
    md += ["", "![calibration](calibration.png)", "", "## Workspace", "",
           f"{int(f['feasible_poses'] or 0)} of {int(f['grid_poses'] or 0)} grid poses are "
           "feasible (tension distribution within the limits).", "",
           "| figure | value |", "|---|---|"]
    for key, label in METRICS:
        md.append(f"| {label} | {_fmt(f.get(key))} |")
    for key in ("pose_total_rotation_p90_deg", "pose_translation_median_mm",
                "pose_rotation_median_deg", "tangent_median_deg"):
        md.append(f"| {key.replace('_', ' ')} | {_fmt(f.get(key))} |")
    md += ["", "Cable tangents (predicted 1 sigma with the model floor, over the feasible "
           "poses):", "",
           "| cable | median (°) | p90 (°) | measured at | stereo cameras (median) |",
           "|---|---|---|---|---|"]
    for c in s["cables"]:
        md.append(f"| {c['cable']} | {_fmt(c['median_deg'])} | {_fmt(c['p90_deg'])} | "
                  f"{100 * c['coverage']:.0f} % of poses | {c['cameras_median']:g} |")
    md.append("")
    for p in pngs[1:]:
        md += [f"![{p}]({p})", ""]
    if "what_if" in s:
        md += ["## What if", "",
               f"Each variant is planned on the grid {s['what_if_grid']} and compared with the "
               "site on the same grid; effect = the largest relative change of a figure "
               "(positive: worse), ranked by size.", "",
               "| variant | effect | on | " + " | ".join(k for k, _ in METRICS) + " |",
               "|---|---|---|" + "---|" * len(METRICS)]
        b = s["what_if_base"]
        md.append("| **site** | | | " + " | ".join(_fmt(b.get(k)) for k, _ in METRICS) + " |")
        for w in s["what_if"]:
            e = w["effect"]
            es = e if isinstance(e, str) else f"{100 * e:+.0f} %"
            md.append(f"| {w['name']} | {es} | {w['effect_metric']} | "
                      + " | ".join(_fmt(w["figures"].get(k)) for k, _ in METRICS) + " |")
        md.append("")
    return "\n".join(md) + "\n"
