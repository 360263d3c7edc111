"""Predicted pose sigma of ``cdpr plan`` against the errors measured on rendered images.

    PYTHONPATH=... python scripts/plan_vs_rendered.py [--site cogiro|hall|SITE.yaml]
        [--scale 1.0] [--seeds 24] [--grid 3 3 3] [--poses 0 1 2] [--no-cables]
        [--jitter-mm 10] [--jitter-deg 0.5]
        [--cache DIR] [--out RESULT.json] [--merge A.json B.json ...] [--md TABLE.md]

At the corners and the centre of the site's workspace (a 3 x 3 x 3 grid of the plan), the
site's pose cameras (true rig, ``nominal`` sensor noise) render the platform box's tiles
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
             "ratio t [95 %] | ratio r [95 %] | bias / spread mm | corner px all / repeated |",
             "|---|---|---|---|---|---|---|---|"]
    for r in res["poses"]:
        if "ratio_translation" not in r:
            lines.append(f"| {r['grid_index']} | lost | | | | | | |")
            continue
        npl = sum(r["predicted_corners"].values())
        nfu = sum(r["fused_corners_mean"].values())
        ct, cr = r["ratio_translation_ci95"], r["ratio_rotation_ci95"]
        lines.append(
            f"| {tuple(r['grid_index'])} | {npl} / {nfu:.0f} | "
            f"{r['predicted_translation_mm']:.3f} / {r['predicted_rotation_deg']:.4f} | "
            f"{r['measured_translation_mm']:.3f} / {r['measured_rotation_deg']:.4f} | "
            f"{r['ratio_translation']:.2f} [{ct[0]:.2f}, {ct[1]:.2f}] | "
            f"{r['ratio_rotation']:.2f} [{cr[0]:.2f}, {cr[1]:.2f}] | "
            f"{r['bias_translation_mm']:.3f} / {r['spread_translation_mm']:.3f} | "
            f"{r['corner_rms_px']:.3f} / {r['corner_repeated_rms_px']:.3f} |")
    p = res["pooled"]
    if "ratio_translation" in p:
        lines += ["", f"pooled ratio: translation {p['ratio_translation']:.2f} "
                  f"[{p['ratio_translation_ci95'][0]:.2f}, {p['ratio_translation_ci95'][1]:.2f}]"
                  f", rotation {p['ratio_rotation']:.2f} [{p['ratio_rotation_ci95'][0]:.2f}, "
                  f"{p['ratio_rotation_ci95'][1]:.2f}]"]
    return "\n".join(lines) + "\n"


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
    p.add_argument("--check", choices=("pose", "tangent"), default="pose",
                   help="pose (pose cameras) or tangent (stereo cameras, per cable) "
                        "(default: pose)")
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
    p.add_argument("--merge", type=Path, nargs="*", default=None,
                   help="join these pieces' JSON (same site and settings) instead of running")
    p.add_argument("--quiet", action="store_true", help="no progress bar (default: shown)")
    a = p.parse_args(argv)
    cfg = RenderedCheckConfig(resolution_scale=a.scale, seeds=a.seeds, cables=not a.no_cables,
                              jitter_m=1e-3 * a.jitter_mm,
                              jitter_rad=float(np.radians(a.jitter_deg)), seed=a.seed)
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
    return 0


def replace_seed(cfg: RenderedCheckConfig, part: dict[str, Any]) -> RenderedCheckConfig:
    """The config of a piece (its seeds count) for the pooled figures."""
    from dataclasses import replace

    return replace(cfg, seeds=int(part["seeds"]))


if __name__ == "__main__":
    sys.exit(main())
