"""``cdpr plan``: predicted calibration, pose and tangent accuracy of a site, and what-ifs.

:func:`run_plan` evaluates the site (:mod:`cdpr_datasets.plan_calib`,
:mod:`cdpr_datasets.plan_pose`), then every what-if variant
(:mod:`cdpr_datasets.plan_whatif`) on a coarser grid, and ranks the variants by effect
against the site evaluated on that same grid. :func:`summary_dict` is the JSON summary.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from cdpr_calib.projection import INTRINSIC_NAMES
from cdpr_core.progress import progress_bar
from cdpr_datasets.plan_calib import CalibrationBound, calibration_bound, calibration_scene
from cdpr_datasets.plan_pose import WorkspaceMaps, workspace_maps
from cdpr_datasets.plan_whatif import METRICS, apply_variant, effect
from cdpr_datasets.site_plan import SitePlan

WHAT_IF_GRID = (5, 5, 3)
"""Grid of the what-if comparisons (the site itself is compared on the same grid)."""


@dataclass
class PlanEvaluation:
    """One site (or variant) evaluated: calibration bound, workspace maps, summary figures."""

    name: str
    plan: SitePlan
    calibration: CalibrationBound
    maps: WorkspaceMaps
    metrics: dict[str, float]
    runtime_s: float


@dataclass
class WhatIfResult:
    """A variant: its evaluation and its effect against the site on the same grid."""

    name: str
    evaluation: PlanEvaluation
    effect: float
    effect_metric: str


@dataclass
class PlanResult:
    """The site on its own grid, the site on the what-if grid, and the ranked variants."""

    site: PlanEvaluation
    what_if_base: PlanEvaluation | None = None
    what_ifs: list[WhatIfResult] = field(default_factory=list)
    runtime_s: float = 0.0


def plan_metrics(cal: CalibrationBound, maps: WorkspaceMaps) -> dict[str, float]:
    """Summary figures (:data:`cdpr_datasets.plan_whatif.METRICS`) of an evaluation."""
    ok = [c for c in cal.cov_T_base_cam if c not in cal.singular]
    rot = [np.degrees(cal.rotation_sigma_rad(c)) for c in ok]
    tra = [1e3 * cal.translation_sigma_m(c) for c in ok]
    f = maps.feasible
    nf = max(int(f.sum()), 1)
    pt = maps.pose_sigma_t_m[f]
    qt = maps.pose_total_sigma_t_m[f]
    qr = maps.pose_total_sigma_r_rad[f]
    pr = maps.pose_sigma_r_rad[f]
    tg = maps.tangent_sigma_rad[f]

    def p90(a: Any, scale: float) -> float:
        a = np.asarray(a)[np.isfinite(a)]
        return float(scale * np.percentile(a, 90)) if a.size else float("nan")

    return {
        "calib_rotation_median_deg": float(np.median(rot)) if rot else float("nan"),
        "calib_translation_median_mm": float(np.median(tra)) if tra else float("nan"),
        "calib_rotation_max_deg": float(np.max(rot)) if rot else float("nan"),
        "calib_translation_max_mm": float(np.max(tra)) if tra else float("nan"),
        "pose_translation_median_mm": float(1e3 * np.nanmedian(pt)) if np.isfinite(pt).any()
        else float("nan"),
        "pose_rotation_median_deg": float(np.degrees(np.nanmedian(pr))) if np.isfinite(pr).any()
        else float("nan"),
        "pose_translation_p90_mm": p90(pt, 1e3),
        "pose_rotation_p90_deg": p90(pr, float(np.degrees(1.0))),
        "pose_total_translation_p90_mm": p90(qt, 1e3),
        "pose_total_rotation_p90_deg": p90(qr, float(np.degrees(1.0))),
        "tangent_median_deg": float(np.degrees(np.nanmedian(tg))) if np.isfinite(tg).any()
        else float("nan"),
        "tangent_p90_deg": p90(tg, float(np.degrees(1.0))),
        "pose_coverage": float(np.sum(maps.n_cameras[f] >= 2) / nf),
        "tangent_coverage": float(np.isfinite(tg).sum() / max(tg.size, 1)),
        "feasible_poses": float(f.sum()),
        "grid_poses": float(f.size),
    }


def evaluate(plan: SitePlan, name: str, progress: bool = False) -> PlanEvaluation:
    """Calibration bound and workspace maps of one site."""
    t0 = time.perf_counter()
    cal = calibration_bound(calibration_scene(plan))
    n = int(np.prod(plan.workspace.grid))
    with progress_bar(total=n, desc=f"plan {name}", unit="pose", enabled=progress) as bar:
        maps = workspace_maps(plan, progress=bar.update, calibration=cal)
    return PlanEvaluation(name, plan, cal, maps, plan_metrics(cal, maps),
                          time.perf_counter() - t0)


def _with_grid(plan: SitePlan, grid: tuple[int, int, int]) -> SitePlan:
    out = replace(plan)
    out.workspace = replace(plan.workspace, grid=grid)
    return out


def run_plan(plan: SitePlan, what_if: bool = True,
             what_if_grid: tuple[int, int, int] = WHAT_IF_GRID,
             progress: bool = False) -> PlanResult:
    """Evaluate the site and its what-if variants (module docstring); variants are ranked by
    ``|effect|``, largest first."""
    t0 = time.perf_counter()
    specs = plan.what_if if what_if else []
    variants = [apply_variant(plan, s, f"{plan.source}: what_if[{i}]")
                for i, s in enumerate(specs)]  # all validated before any work
    result = PlanResult(evaluate(plan, plan.name, progress))
    if variants:
        base = evaluate(_with_grid(plan, what_if_grid), f"{plan.name} (what-if grid)", progress)
        result.what_if_base = base
        for s, v in zip(specs, variants, strict=True):
            name = str(s.get("name") or f"variant {len(result.what_ifs)}")
            ev = evaluate(_with_grid(v, what_if_grid), name, progress)
            e, which = effect(base.metrics, ev.metrics)
            result.what_ifs.append(WhatIfResult(name, ev, e, which))
        result.what_ifs.sort(key=lambda w: -abs(w.effect))
    result.runtime_s = time.perf_counter() - t0
    return result


def _finite(v: float) -> float | None:
    return float(v) if np.isfinite(v) else None


def calibration_table(ev: PlanEvaluation) -> list[dict[str, Any]]:
    """Per camera: role, views, corners, predicted 1-sigma rotation (deg), camera-centre
    translation (mm), focal length (% and px) and principal point (px)."""
    cal = ev.calibration
    rows = []
    for cam in ev.plan.rig.cameras:
        c = cam.name
        ci = cal.cov_intrinsics[c]
        sd = np.sqrt(np.diag(ci)) if np.all(np.isfinite(ci)) else np.full(len(INTRINSIC_NAMES),
                                                                           np.inf)
        rows.append({
            "camera": c, "role": cam.role, "views": cal.views.get(c, 0),
            "corners": cal.corners.get(c, 0),
            "rotation_deg": _finite(np.degrees(cal.rotation_sigma_rad(c))),
            "translation_mm": _finite(1e3 * cal.translation_sigma_m(c)),
            "focal_px": _finite(float(sd[0])),
            "focal_pct": _finite(100.0 * float(sd[0]) / float(cam.K[0, 0])),
            "principal_point_px": _finite(float(np.hypot(sd[2], sd[3]))),
        })
    return rows


def cable_table(ev: PlanEvaluation) -> list[dict[str, Any]]:
    """Per cable over the feasible poses: median and 90th percentile of the predicted tangent
    sigma (deg, with the model floor), the share of poses with a measurement and the median
    number of stereo cameras used."""
    m = ev.maps
    f = m.feasible
    rows = []
    for i in range(m.cables):
        t = m.tangent_sigma_rad[..., i][f]
        fin = t[np.isfinite(t)]
        rows.append({
            "cable": i + 1,
            "median_deg": _finite(float(np.degrees(np.median(fin)))) if fin.size else None,
            "p90_deg": _finite(float(np.degrees(np.percentile(fin, 90)))) if fin.size else None,
            "coverage": float(fin.size / max(t.size, 1)),
            "cameras_median": float(np.median(m.tangent_cameras[..., i][f])) if f.any() else 0.0,
        })
    return rows


def summary_dict(result: PlanResult) -> dict[str, Any]:
    """The JSON summary: site, grid, noise, per-camera calibration, workspace figures, and
    the ranked what-ifs with their figures (SI or the unit in the key)."""
    ev = result.site
    p = ev.plan
    out: dict[str, Any] = {
        "site": p.name,
        "source": p.source,
        "cameras": len(p.rig),
        "pose_cameras": len(p.rig.by_role("pose")),
        "stereo_cameras": len(p.rig.by_role("stereo")),
        "calibration_frames": p.calibration.frames,
        "grid": list(p.workspace.grid),
        "workspace_min_task_m": p.workspace.lo_task_m.tolist(),
        "workspace_max_task_m": p.workspace.hi_task_m.tolist(),
        "noise_px": {"pose": p.noise.pose_px, "stereo": p.noise.stereo_px,
                     "fixed_bias": p.noise.fixed_bias_px, "ridge": p.noise.ridge_px},
        "cable_diameter_m": p.diameter_m,
        "calibration": calibration_table(ev),
        "undetermined_cameras": list(ev.calibration.singular),
        "cables": cable_table(ev),
        "figures": {k: _finite(v) for k, v in ev.metrics.items()},
        "runtime_site_s": ev.runtime_s,
        "runtime_s": result.runtime_s,
    }
    if result.what_if_base is not None:
        out["what_if_grid"] = list(result.what_if_base.plan.workspace.grid)
        out["what_if_base"] = {k: _finite(v) for k, v in result.what_if_base.metrics.items()}
        out["what_if"] = [
            {"name": w.name, "effect": _finite(w.effect) if np.isfinite(w.effect) else "inf",
             "effect_metric": w.effect_metric,
             "figures": {k: _finite(w.evaluation.metrics[k]) for k, _ in METRICS}}
            for w in result.what_ifs
        ]
    return out
