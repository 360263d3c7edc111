"""Predicted pose sigma of ``cdpr plan`` against the errors measured on rendered images.

    PYTHONPATH=... python scripts/plan_vs_rendered.py [--site cogiro|hall|SITE.yaml]
        [--scale 1.0] [--seeds 24] [--grid 3 3 3] [--poses 0 1 2] [--no-cables]
        [--jitter-mm 10] [--jitter-deg 0.5]
        [--check pose|tangent|calibration [--calibrated RIG --set SET]] [--cache DIR]
        [--out RESULT.json] [--md TABLE.md] [--png P.png]
        [--merge A.json B.json ...] [--plot A.json B.json --png P.png]

At the corners and the centre of the site's workspace (a 3 x 3 x 3 grid of the plan), the
site's pose cameras (true rig, the ``ideal`` sensor preset: the camera's own image noise)
render the platform box's tiles
``--seeds`` times, each at the pose moved by a small random jitter, ``cdpr perceive``'s
frame processor measures the pose from each frame set,
and the RMS error is compared with the plan's bound at that pose
(:mod:`cdpr_datasets.plan_rendered`). ``hall`` is the planning tests' second site
(``tests/datasets/plan_sites.py``), planned with the default corner noise like ``cogiro``.
``--poses`` runs some of the poses (split a long run; ``--merge`` joins the pieces' JSON).
Prints one JSON object (``--out`` also writes it).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cdpr_core.atomic_io import write_text_atomic  # noqa: E402
from cdpr_core.progress import progress_bar  # noqa: E402
from cdpr_datasets.plan_rendered import (  # noqa: E402
    RenderedCheckConfig,
    calibration_vs_rig,
    check_poses,
    pooled,
    rendered_pose_check,
    rendered_tangent_check,
    scaled_plan,
    tangent_summary,
)
from cdpr_datasets.site_plan import PlanNoise, SitePlan, load_site_plan, preset_site_plan  # noqa: E402


def site_of(name: str, work: Path) -> SitePlan:
    """``cogiro`` (the preset), ``hall`` (the tests' second site, written into ``work``) or a
    site file; the corner noise is the plan's default (the documented rendered figure)."""
    if name == "cogiro":
        return preset_site_plan("cogiro")
    if name == "hall":
        from tests.datasets.plan_sites import hall_site

        plan = load_site_plan(hall_site(work / "hall"))
        plan.noise = PlanNoise()  # the site file's own noise is a projection-only test value
        return plan
    return load_site_plan(name)


def table_md(res: dict[str, Any]) -> str:
    """The per-pose table in markdown."""
    lines = [f"**{res['site']}** (scale {res['resolution_scale']:g}, {res['seeds']} seeds, "
             f"σ = {res['pose_px']} px)", "",
             "| pose (grid) | corners plan / fused | predicted mm / deg | measured mm / deg | "
             "ratio t [95 %] | ratio r [95 %] | ratio t / r, fused corners | bias / spread mm "
             "| corner px all / repeated |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in res["poses"]:
        if "ratio_translation" not in r:
            lines.append(f"| {r['grid_index']} | lost | | | | | | | |")
            continue
        npl = sum(r["predicted_corners"].values())
        nfu = sum(r["fused_corners_mean"].values())
        ct, cr = r["ratio_translation_ci95"], r["ratio_rotation_ci95"]
        dt = r["measured_translation_mm"] / r["predicted_with_detected_corners_translation_mm"]
        dr = r["measured_rotation_deg"] / r["predicted_with_detected_corners_rotation_deg"]
        lines.append(
            f"| {tuple(r['grid_index'])} | {npl} / {nfu:.0f} | "
            f"{r['predicted_translation_mm']:.3f} / {r['predicted_rotation_deg']:.4f} | "
            f"{r['measured_translation_mm']:.3f} / {r['measured_rotation_deg']:.4f} | "
            f"{r['ratio_translation']:.2f} [{ct[0]:.2f}, {ct[1]:.2f}] | "
            f"{r['ratio_rotation']:.2f} [{cr[0]:.2f}, {cr[1]:.2f}] | "
            f"{dt:.2f} / {dr:.2f} | "
            f"{r['bias_translation_mm']:.3f} / {r['spread_translation_mm']:.3f} | "
            f"{r['corner_rms_px']:.3f} / {r['corner_repeated_rms_px']:.3f} |")
    p = res["pooled"]
    if "ratio_translation" in p:
        lines += ["", f"pooled ratio: translation {p['ratio_translation']:.2f} "
                  f"[{p['ratio_translation_ci95'][0]:.2f}, {p['ratio_translation_ci95'][1]:.2f}]"
                  f", rotation {p['ratio_rotation']:.2f} [{p['ratio_rotation_ci95'][0]:.2f}, "
                  f"{p['ratio_rotation_ci95'][1]:.2f}]; against the bound on the fused corners: "
                  f"{p['ratio_detected_translation']:.2f} / {p['ratio_detected_rotation']:.2f}"]
    return "\n".join(lines) + "\n"


def plot_png(results: list[dict[str, Any]], path: Path) -> None:
    """Measured against predicted per pose (translation, rotation; tangents when given), with
    the 95 % intervals, the line of equality and the 1.3 band; one colour per result."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    panels = [("translation", "mm"), ("rotation", "deg")]
    if any("cables" in r and "poses" not in r for r in results):
        panels.append(("tangent", "deg"))
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4.4))
    for ax, (key, unit) in zip(np.atleast_1d(axes), panels, strict=True):
        hi = 0.0
        for k, res in enumerate(results):
            if key == "tangent":
                rows = [r for r in res.get("cables", []) if "ratio" in r] \
                    if "poses" not in res else []
                x = np.array([r["predicted_deg"] for r in rows])
                y = np.array([r["measured_deg"] for r in rows])
                ci = np.array([r["ratio_ci95"] for r in rows]).reshape(-1, 2)
            else:
                rows = [r for r in res.get("poses", []) if f"ratio_{key}" in r]
                x = np.array([r[f"predicted_{key}_{unit}"] for r in rows])
                y = np.array([r[f"measured_{key}_{unit}"] for r in rows])
                ci = np.array([r[f"ratio_{key}_ci95"] for r in rows]).reshape(-1, 2)
            if not len(rows):
                continue
            err = np.abs(np.stack([ci[:, 0] * x, ci[:, 1] * x]) - y)
            ax.errorbar(x, y, yerr=err, fmt="o", ms=4, capsize=2, color=f"C{k}",
                        label=f"{res['site']} (scale {res['resolution_scale']:g})")
            hi = max(hi, float(np.max(x)), float(np.max(ci[:, 1] * x)))
        if key == "tangent":  # heavy-tailed: log axes
            t = np.geomspace(1e-3, 0.2, 50)
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlim(2e-3, 2e-2)
            ax.set_ylim(1e-3, 0.2)
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        else:
            t = np.array([0.0, 1.1 * hi])
            ax.set_xlim(0, t[1])
            ax.set_ylim(0, t[1] * 1.3)
        ax.plot(t, t, "k-", lw=0.8)
        ax.fill_between(t, t / 1.3, t * 1.3, color="0.85", zorder=0, label="within 1.3")
        ax.set_xlabel(f"predicted σ ({unit})")
        ax.set_ylabel(f"measured RMS ({unit})")
        ax.set_title(key)
        ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)


def tangent_md(res: dict[str, Any]) -> str:
    """The per pose-cable table of a tangent check in markdown."""
    lines = [f"**{res['site']}** tangents (scale {res['resolution_scale']:g}, {res['seeds']} "
             f"seeds, ridge σ = {res['ridge_px']} px)", "",
             "| pose (grid) | cable | predicted ° (fit alone) | measured ° | ratio [95 %] | "
             "ratio to the fit alone |", "|---|---|---|---|---|---|"]
    for r in res["cables"]:
        if "ratio" not in r:
            what = "not planned" if "predicted_deg" not in r else "not measured"
            lines.append(f"| {tuple(r['grid_index'])} | {r['cable']} | {what} | | | |")
            continue
        ci = r["ratio_ci95"]
        lines.append(f"| {tuple(r['grid_index'])} | {r['cable']} | {r['predicted_deg']:.4f} "
                     f"({r['predicted_fit_deg']:.4f}) | {r['measured_deg']:.4f} | "
                     f"{r['ratio']:.2f} [{ci[0]:.2f}, {ci[1]:.2f}] | {r['ratio_fit']:.2f} |")
    sm = res["summary"]
    if "ratio_pooled" in sm:
        lines += ["", f"pooled ratio {sm['ratio_pooled']:.2f} (to the fit alone "
                  f"{sm['ratio_fit_pooled']:.2f}); min / median / max "
                  + " / ".join(f"{v:.2f}" for v in sm["ratio_min_median_max"])]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Run the check (or merge pieces); prints the JSON."""
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--site", default="cogiro",
                   help="cogiro, hall or a site file (default: cogiro)")
    p.add_argument("--check", choices=("pose", "tangent", "calibration"), default="pose",
                   help="pose (pose cameras), tangent (stereo cameras, per cable) or "
                        "calibration (a calibrated rig of a rendered set against the set's "
                        "rig: --calibrated, --set) (default: pose)")
    p.add_argument("--calibrated", type=Path, default=None,
                   help="calibration check: the calibrated rig.yaml (default: none)")
    p.add_argument("--set", type=Path, default=None,
                   help="calibration check: the rendered calibration set (its rig.yaml and "
                        "manifest.yaml: frames, seed, resolution scale) (default: none)")
    p.add_argument("--scale", type=float, default=1.0,
                   help="resolution scale of the pose cameras, rendered and planned (default: 1)")
    p.add_argument("--seeds", type=int, default=24, help="image-noise draws per pose (default: 24)")
    p.add_argument("--grid", type=int, nargs=3, default=[3, 3, 3],
                   help="grid whose corners and centre are checked (default: 3 3 3)")
    p.add_argument("--poses", type=int, nargs="*", default=None,
                   help="indices of the checked poses to run (default: all)")
    p.add_argument("--no-cables", action="store_true",
                   help="do not draw the cables (default: drawn)")
    p.add_argument("--jitter-mm", type=float, default=10.0,
                   help="1-sigma translation jitter of each seed's pose, mm (default: 10)")
    p.add_argument("--jitter-deg", type=float, default=0.5,
                   help="1-sigma rotation jitter of each seed's pose, deg (default: 0.5)")
    p.add_argument("--seed", type=int, default=0, help="seed (default: 0)")
    p.add_argument("--cache", type=Path, default=None,
                   help="keep the cameras' ray maps in this folder (default: none)")
    p.add_argument("--out", type=Path, default=None,
                   help="also write the JSON here (default: no)")
    p.add_argument("--md", type=Path, default=None,
                   help="write the markdown table here (default: no)")
    p.add_argument("--png", type=Path, default=None,
                   help="plot measured against predicted here (default: no)")
    p.add_argument("--plot", type=Path, nargs="*", default=None,
                   help="with --png: plot these results' JSON together, nothing else "
                        "(default: the run's)")
    p.add_argument("--merge", type=Path, nargs="*", default=None,
                   help="join these pieces' JSON (same site and settings) instead of running")
    p.add_argument("--quiet", action="store_true", help="no progress bar (default: shown)")
    a = p.parse_args(argv)
    cfg = RenderedCheckConfig(resolution_scale=a.scale, seeds=a.seeds, cables=not a.no_cables,
                              jitter_m=1e-3 * a.jitter_mm,
                              jitter_rad=float(np.radians(a.jitter_deg)), seed=a.seed)
    if a.plot:
        if a.png is None:
            p.error("--plot needs --png")
        plot_png([json.loads(f.read_text()) for f in a.plot], a.png)
        return 0
    if a.check == "calibration":
        if a.calibrated is None or a.set is None:
            p.error("--check calibration needs --calibrated and --set")
        res = calibration_check_of_set(a)
        text = json.dumps(res, indent=1)
        print(text)
        if a.out is not None:
            write_text_atomic(a.out, text + "\n")
        return 0
    if a.merge:
        parts = [json.loads(f.read_text()) for f in a.merge]
        res = dict(parts[0])
        if "poses" not in res:  # a tangent check
            res["cables"] = sorted((r for q in parts for r in q["cables"]),
                                   key=lambda r: (r["grid_index"], r["cable"]))
            res["summary"] = tangent_summary(res["cables"])
        else:
            res["poses"] = sorted((r for q in parts for r in q["poses"]),
                                  key=lambda r: r["grid_index"])
            res["pooled"] = pooled(res["poses"], replace_seed(cfg, parts[0]))
    else:
        with tempfile.TemporaryDirectory() as tmp:
            plan = site_of(a.site, Path(tmp))
            grid = (a.grid[0], a.grid[1], a.grid[2])
            n = len(a.poses) if a.poses is not None else len(check_poses(
                scaled_plan(plan, a.scale), grid))
            check = rendered_pose_check if a.check == "pose" else rendered_tangent_check
            with progress_bar(total=n * a.seeds, desc=f"{plan.name} rendered frames",
                              unit="frame", enabled=not a.quiet) as bar:
                res = check(plan, cfg, grid, a.poses, bar.update, a.cache)
    text = json.dumps(res, indent=1)
    print(text)
    if a.out is not None:
        write_text_atomic(a.out, text + "\n")
    if a.md is not None:
        write_text_atomic(a.md, table_md(res) if "poses" in res else tangent_md(res))
    if a.png is not None:
        plot_png([res], a.png)
    return 0


def calibration_check_of_set(a: argparse.Namespace) -> dict[str, Any]:
    """:func:`calibration_vs_rig` of ``--calibrated`` on the set ``--set``."""
    import yaml

    from cdpr_calib.rig_io import load_rig

    gen = yaml.safe_load((a.set / "manifest.yaml").read_text())["generator"]
    with tempfile.TemporaryDirectory() as tmp:
        plan = site_of(a.site, Path(tmp))
        return calibration_vs_rig(plan, load_rig(a.calibrated), load_rig(a.set / "rig.yaml"),
                                  int(gen["frames"]), int(gen["seed"]),
                                  float(gen.get("resolution_scale", 1.0)))


def replace_seed(cfg: RenderedCheckConfig, part: dict[str, Any]) -> RenderedCheckConfig:
    """The config of a piece (its seeds count) for the pooled figures."""
    from dataclasses import replace

    return replace(cfg, seeds=int(part["seeds"]))


if __name__ == "__main__":
    sys.exit(main())
