"""Parameter sweeps of the closed-loop servo (``cdpr sweep SPEC.yaml --out DIR``).

A spec (YAML) names the swept parameters, the design and the seeds::

    description: Table III over the paper's four sizes and three noise levels
    design: grid            # grid (every combination) | random (``samples`` draws)
    measure: noise          # noise (the paper's noise model) | none | render (rendered
                            # cameras and perception in the loop, cdpr_datasets.sweep_render)
    seeds: 10               # seeds 0..9 per point; or {first: 10, count: 10}
    base: {estimator: none} # fixed settings, same keys as the parameters
    parameters:
      robot: [paper-10.8x14x5.5, paper-16.2x22.2x8.3]
      noise_scale: [0.5, 1.0, 2.0]
      gain: {low: 0.1, high: 0.3}      # random design only: uniform (log: true: log-uniform)
    figures: [final_translation_error_mm, final_rotation_error_deg]

Parameters (:data:`PARAMETERS`) map onto :class:`cdpr_servo.closed_loop.SimConfig`; with
``measure: render`` the render ones (``resolution_scale``, ``render_noise``,
``latency_periods``, ``roi_margin_px``, ``max_lost``:
:data:`cdpr_datasets.sweep_render.RENDER_PARAMETERS`) set the rendered cameras. Each
(point, seed) is one run, one task of the execution layer (:mod:`cdpr_core.executor`).

Output folder:

- ``runs.jsonl``: one line per finished run (its parameters, seed, key, status, figures, or
  the error of a run that failed), appended and flushed as runs finish. A rerun of the same
  command skips every run whose key is already there (``retry_failed`` reruns the failed
  ones): an interrupted sweep resumes where it stopped.
- ``results.csv`` / ``results.json``: the table of the spec's runs (one row per run, sorted
  by point and seed; no wall times, so the bytes do not depend on where the runs ran).
- ``summary.json``: per point, the mean and standard deviation over seeds of each figure.
- ``<figure>_vs_<parameter>.png``: each figure against each swept parameter, mean ± std over
  seeds, one line per combination of the other swept parameters
  (:mod:`cdpr_datasets.sweep_plots`).
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import math
import os
import sys
from collections.abc import Callable, Generator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from cdpr_calib.atomic_io import write_text_atomic
from cdpr_core.executor import Executor, executor_scope
from cdpr_core.progress import progress_bar
from cdpr_datasets.sweep_render import RENDER_PARAMETERS, render_run

SWEEP_VERSION = 1
"""Part of every run key: bump when a run's meaning changes, so old results are not reused."""

PARAMETERS: dict[str, type] = {
    "robot": str,
    "plant": str,
    "estimator": str,
    "control_law": str,
    "feature": str,
    "translation_sampling": str,
    "gain": float,
    "period_s": float,
    "duration_s": float,
    "tension_gain": float,
    "noise_scale": float,
    "translation_max_mm": float,
    "rotation_max_deg": float,
    "tangent_max_deg": float,
    "lost_probability": float,
    **RENDER_PARAMETERS,
}
"""Sweepable parameters and their types (the render ones only with ``measure: render``).
``noise_scale`` multiplies every amplitude of the paper's noise model (translation, rotation,
tangent, tension); ``gain`` is λ (1/s); ``tension_gain`` the internal-force loop gain (1/s)."""

CHOICES = {
    "plant": ("model", "catenary"),
    "estimator": ("none", "smoother"),
    "control_law": ("sagging", "massless"),
    "feature": ("paper", "straight"),
    "translation_sampling": ("ball", "cube"),
    "render_noise": ("clean", "ideal", "nominal", "harsh"),
}
MEASURES = ("noise", "none", "render")
DEFAULT_FIGURES = ("final_translation_error_mm", "final_rotation_error_deg")
RECORD_KEYS = ("status", "message", "steps", "converged", "final_translation_error_mm",
               "final_rotation_error_deg", "path_deviation_m", "tension_min_N",
               "tension_max_N")  # fmt: skip
"""What a run records of the servo's summary (besides the figures asked for)."""


class SweepError(ValueError):
    """A spec that cannot be run; the message names the file and the field."""


@dataclass
class SweepSpec:
    """A parsed spec (see the module docstring)."""

    path: str
    parameters: dict[str, Any]
    design: str = "grid"
    samples: int = 0
    design_seed: int = 0
    measure: str = "noise"
    seeds: list[int] = field(default_factory=lambda: [0])
    base: dict[str, Any] = field(default_factory=dict)
    figures: list[str] = field(default_factory=lambda: list(DEFAULT_FIGURES))
    description: str = ""

    @property
    def swept(self) -> list[str]:
        """Names of the swept parameters, in spec order."""
        return list(self.parameters)


@dataclass(frozen=True)
class SweepRun:
    """One run: a point of the design and a seed."""

    point: int
    params: dict[str, Any]
    seed: int
    measure: str

    @property
    def key(self) -> str:
        """Stable identity of the run (parameters, seed, measure, sweep version)."""
        blob = json.dumps({"v": SWEEP_VERSION, "p": self.params, "s": self.seed,
                           "m": self.measure}, sort_keys=True)  # fmt: skip
        return hashlib.sha1(blob.encode()).hexdigest()[:16]


# ---- spec ----------------------------------------------------------------------------------
def _check_value(path: str, name: str, value: Any) -> Any:
    kind = PARAMETERS[name]
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise SweepError(f"{path}: expected an integer, got {value!r}")
        return int(value)
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise SweepError(f"{path}: expected a number, got {value!r}")
        if not math.isfinite(float(value)):
            raise SweepError(f"{path}: {value!r} is not finite")
        return float(value)
    if not isinstance(value, str):
        raise SweepError(f"{path}: expected a string, got {value!r}")
    if name in CHOICES and value not in CHOICES[name]:
        raise SweepError(f"{path}: '{value}' is not one of {list(CHOICES[name])}")
    return value


def _check_name(path: str, where: str, name: Any) -> str:
    if name not in PARAMETERS:
        raise SweepError(f"{path}: {where}: unknown parameter '{name}'; known: "
                         f"{sorted(PARAMETERS)}")  # fmt: skip
    return str(name)


def parse_spec(data: Any, path: str = "<spec>") -> SweepSpec:
    """Validate a spec mapping (the YAML's content); raise :class:`SweepError` naming the field."""
    if not isinstance(data, dict):
        raise SweepError(f"{path}: a sweep spec must be a mapping")
    known = {"description", "design", "samples", "design_seed", "measure", "seeds", "base",
             "parameters", "figures"}  # fmt: skip
    extra = sorted(set(data) - known)
    if extra:
        raise SweepError(f"{path}: unknown field(s) {extra}; known: {sorted(known)}")
    design = data.get("design", "grid")
    if design not in ("grid", "random"):
        raise SweepError(f"{path}: design: '{design}' is not grid or random")
    params_in = data.get("parameters")
    if not isinstance(params_in, dict) or not params_in:
        raise SweepError(f"{path}: parameters: a mapping of at least one parameter is needed")
    params: dict[str, Any] = {}
    for name, vals in params_in.items():
        name = _check_name(path, "parameters", name)
        where = f"{path}: parameters.{name}"
        if isinstance(vals, dict):
            if design != "random":
                raise SweepError(f"{where}: a range {{low, high}} needs design: random")
            if PARAMETERS[name] is not float or set(vals) - {"low", "high", "log"} or not (
                    {"low", "high"} <= set(vals)):
                raise SweepError(f"{where}: a range is {{low: X, high: Y[, log: true]}} of a "
                                 f"numeric parameter")  # fmt: skip
            lo, hi = _check_value(where, name, vals["low"]), _check_value(where, name, vals["high"])
            if not lo < hi or (vals.get("log") and lo <= 0):
                raise SweepError(f"{where}: need 0 < low < high for log, low < high otherwise")
            params[name] = {"low": lo, "high": hi, "log": bool(vals.get("log", False))}
        else:
            vals = vals if isinstance(vals, list) else [vals]
            if not vals:
                raise SweepError(f"{where}: no values")
            params[name] = [_check_value(where, name, v) for v in vals]
    base = data.get("base") or {}
    if not isinstance(base, dict):
        raise SweepError(f"{path}: base: must be a mapping of parameters")
    base = {_check_name(path, "base", k): _check_value(f"{path}: base.{k}", k, v)
            for k, v in base.items()}  # fmt: skip
    seeds_in = data.get("seeds", 1)
    if isinstance(seeds_in, int) and not isinstance(seeds_in, bool) and seeds_in >= 1:
        seeds = list(range(seeds_in))
    elif isinstance(seeds_in, dict) and set(seeds_in) == {"first", "count"}:
        first, count = seeds_in["first"], seeds_in["count"]
        if not (isinstance(first, int) and isinstance(count, int) and first >= 0 and count >= 1):
            raise SweepError(f"{path}: seeds: first >= 0 and count >= 1 (integers)")
        seeds = list(range(first, first + count))
    else:
        raise SweepError(f"{path}: seeds: a count >= 1 or {{first: N, count: M}}")
    measure = data.get("measure", "noise")
    if measure not in MEASURES:
        raise SweepError(f"{path}: measure: '{measure}' is not one of {list(MEASURES)}")
    samples = data.get("samples", 0)
    check_measure(path, measure, [*params, *base])
    if design == "random" and not (isinstance(samples, int) and samples >= 1):
        raise SweepError(f"{path}: samples: design random needs samples >= 1")
    figures = data.get("figures", list(DEFAULT_FIGURES))
    if not isinstance(figures, list) or not all(isinstance(f, str) for f in figures):
        raise SweepError(f"{path}: figures: a list of summary keys")
    return SweepSpec(path, params, design, int(samples or 0), int(data.get("design_seed", 0)),
                     measure, seeds, base, list(figures), str(data.get("description", "")))


def check_measure(path: str, measure: str, names: list[str]) -> None:
    """Render parameters are only meaningful with ``measure: render``: raise
    :class:`SweepError` naming the first one used with another measure."""
    if measure == "render":
        return
    for n in names:
        if n in RENDER_PARAMETERS:
            raise SweepError(f"{path}: {n}: a parameter of the rendered cameras, needs "
                             f"measure: render (measure is {measure})")  # fmt: skip


def load_spec(path: str | Path) -> SweepSpec:
    """Read and validate a spec file."""
    try:
        data = yaml.safe_load(Path(path).read_text())
    except OSError as exc:
        raise SweepError(f"cannot read sweep spec {path}: {exc}") from None
    except yaml.YAMLError as exc:
        raise SweepError(f"{path}: not valid YAML: {exc}") from None
    return parse_spec(data, str(path))


def design_points(spec: SweepSpec) -> list[dict[str, Any]]:
    """The design's points (parameter -> value), ``base`` values included."""
    names = spec.swept
    if spec.design == "grid":
        combos = itertools.product(*(spec.parameters[n] for n in names))
        return [{**spec.base, **dict(zip(names, c, strict=True))} for c in combos]
    rng = np.random.default_rng([spec.design_seed, 17])
    points = []
    for _ in range(spec.samples):
        p: dict[str, Any] = dict(spec.base)
        for n in names:
            v = spec.parameters[n]
            if isinstance(v, dict):
                lo, hi = v["low"], v["high"]
                p[n] = float(math.exp(rng.uniform(math.log(lo), math.log(hi))) if v["log"]
                             else rng.uniform(lo, hi))  # fmt: skip
            else:
                p[n] = v[int(rng.integers(len(v)))]
        points.append(p)
    return points


def sweep_runs(spec: SweepSpec) -> list[SweepRun]:
    """Every run of the spec: points in design order, seeds within a point."""
    return [SweepRun(i, p, s, spec.measure) for i, p in enumerate(design_points(spec))
            for s in spec.seeds]  # fmt: skip


# ---- one run ---------------------------------------------------------------------------------
def sim_config(params: dict[str, Any], measure: str, seed: int) -> Any:
    """The :class:`~cdpr_servo.closed_loop.SimConfig` of a run (Table III defaults elsewhere)."""
    from cdpr_servo.closed_loop import SimConfig
    from cdpr_servo.measurement_noise import NoiseModel

    cfg = SimConfig(seed=int(seed))
    direct = {"robot": "robot", "plant": "plant", "estimator": "estimator",
              "control_law": "control_law", "period_s": "period_s", "duration_s": "duration_s",
              "tension_gain": "tension_gain_per_s"}  # fmt: skip
    cfg = replace(cfg, **{direct[k]: v for k, v in params.items() if k in direct})
    pbvs = cfg.pbvs
    if "gain" in params:
        pbvs = replace(pbvs, gain=params["gain"])
    if "feature" in params:
        pbvs = replace(pbvs, feature=params["feature"])
    noise = NoiseModel() if measure == "noise" else NoiseModel.none()
    if measure == "noise":
        k = params.get("noise_scale", 1.0)
        noise = replace(noise, translation_max_m=k * noise.translation_max_m,
                        rotation_max_rad=k * noise.rotation_max_rad,
                        tangent_max_rad=k * noise.tangent_max_rad,
                        tension_rel_sigma=k * noise.tension_rel_sigma)  # fmt: skip
        if "translation_max_mm" in params:
            noise = replace(noise, translation_max_m=1e-3 * params["translation_max_mm"])
        if "rotation_max_deg" in params:
            noise = replace(noise, rotation_max_rad=math.radians(params["rotation_max_deg"]))
        if "tangent_max_deg" in params:
            noise = replace(noise, tangent_max_rad=math.radians(params["tangent_max_deg"]))
        if "translation_sampling" in params:
            noise = replace(noise, translation_sampling=params["translation_sampling"])
        if "lost_probability" in params:
            noise = replace(noise, lost_probability=params["lost_probability"])
    return replace(cfg, pbvs=pbvs, noise=noise)


def _servo_run(run: SweepRun) -> dict[str, Any]:
    from cdpr_servo.sim_tasks import run_seed

    cfg = sim_config(run.params, run.measure, run.seed)
    summary = run_seed((cfg, False), run.seed)
    assert isinstance(summary, dict)
    return summary


def _render_run(run: SweepRun) -> dict[str, Any]:
    return render_run(run.params, run.seed)


RUNNERS: dict[str, Callable[[SweepRun], dict[str, Any]]] = {
    "noise": _servo_run,
    "none": _servo_run,
    "render": _render_run,
}
"""``measure`` -> the function running one run and returning its summary (the servo's keys:
``status``, ``final_translation_error_mm`` ...; with ``render`` also perception's figures,
:func:`cdpr_datasets.sweep_render.perception_summary`). A spec whose measure has no runner
is refused before any run."""


def run_task(shared: None, run: SweepRun) -> dict[str, Any]:
    """Task function: one run -> its summary (JSON-safe values only)."""
    summary = RUNNERS[run.measure](run)
    return json.loads(json.dumps(summary, default=float))


# ---- records, resume, table ------------------------------------------------------------------
def _record(run: SweepRun, summary: dict[str, Any] | None, error: str | None,
            figures: list[str], wall_s: float, worker: str) -> dict[str, Any]:  # fmt: skip
    rec: dict[str, Any] = {"key": run.key, "point": run.point, "seed": run.seed,
                           "measure": run.measure, "params": run.params}  # fmt: skip
    if error is not None:
        rec.update({"status": "failed", "error": error})
    else:
        assert summary is not None
        for k in dict.fromkeys([*RECORD_KEYS, *figures]):
            rec[k] = summary.get(k)
        rec["error"] = None
    rec["wall_time_s"] = wall_s
    rec["worker"] = worker
    return rec


def read_records(path: Path) -> dict[str, dict[str, Any]]:
    """Finished runs of ``runs.jsonl`` by key (a torn last line, from a kill, is skipped)."""
    out: dict[str, dict[str, Any]] = {}
    if not path.is_file():
        return out
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
            out[str(rec["key"])] = rec
        except (ValueError, KeyError, TypeError):
            continue
    return out


def _append(fh: Any, rec: dict[str, Any]) -> None:
    fh.write(json.dumps(rec) + "\n")
    fh.flush()
    os.fsync(fh.fileno())


def table_rows(spec: SweepSpec, records: list[dict[str, Any]]) -> tuple[list[str], list[list[Any]]]:
    """Header and rows of ``results.csv``: parameters, seed, status, figures, error."""
    pcols = list(dict.fromkeys([*spec.base, *spec.swept]))
    fcols = list(dict.fromkeys([*spec.figures, *(k for k in RECORD_KEYS if k != "message")]))
    header = ["point", "seed", *pcols, *fcols, "error"]
    rows = []
    for r in sorted(records, key=lambda r: (r["point"], r["seed"])):
        rows.append([r["point"], r["seed"], *(r["params"].get(c) for c in pcols),
                     *(r.get(c) for c in fcols), r.get("error") or ""])  # fmt: skip
    return header, rows


def point_statistics(spec: SweepSpec, records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per point: parameters, runs, failed, statuses and mean / std (ddof 1) of each figure
    over the runs that did not fail."""
    by_point: dict[int, list[dict[str, Any]]] = {}
    for r in records:
        by_point.setdefault(int(r["point"]), []).append(r)
    out = []
    for pt in sorted(by_point):
        rs = by_point[pt]
        ok = [r for r in rs if r["status"] != "failed"]
        row: dict[str, Any] = {"point": pt, "params": rs[0]["params"], "runs": len(rs),
                               "failed": len(rs) - len(ok),
                               "statuses": sorted({r["status"] for r in rs})}  # fmt: skip
        for f in spec.figures:
            vals = np.array([r[f] for r in ok if isinstance(r.get(f), int | float)], float)
            row[f"{f}_mean"] = float(np.mean(vals)) if vals.size else None
            row[f"{f}_std"] = float(np.std(vals, ddof=1)) if vals.size > 1 else (
                0.0 if vals.size else None)
            row[f"{f}_n"] = int(vals.size)
        out.append(row)
    return out


def write_tables(spec: SweepSpec, out: Path, records: list[dict[str, Any]]) -> dict[str, Any]:
    """``results.csv``, ``results.json`` and ``summary.json`` of the spec's finished runs."""
    header, rows = table_rows(spec, records)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    w.writerows([["" if v is None else (repr(v) if isinstance(v, float) else v) for v in row]
                 for row in rows])  # fmt: skip
    write_text_atomic(out / "results.csv", buf.getvalue())
    write_text_atomic(out / "results.json", json.dumps(
        [dict(zip(header, row, strict=True)) for row in rows], indent=1))
    stats = point_statistics(spec, records)
    summary = {"spec": spec.path, "description": spec.description, "design": spec.design,
               "measure": spec.measure, "swept": spec.swept, "seeds": spec.seeds,
               "runs": len(records), "failed": sum(r["status"] == "failed" for r in records),
               "points": stats}  # fmt: skip
    write_text_atomic(out / "summary.json", json.dumps(summary, indent=1))
    return summary


# ---- the sweep -------------------------------------------------------------------------------
@dataclass
class SweepOutcome:
    """What :func:`run_sweep` did."""

    total: int
    skipped: int
    ran: int
    failed: int
    summary: dict[str, Any]
    plots: list[Path]


def iter_sweep(spec: SweepSpec, out: str | Path, *, jobs: int = 1,
               executor: Executor | None = None, retry_failed: bool = False
               ) -> Generator[dict[str, Any], None, None]:  # fmt: skip
    """Run the spec's unfinished runs, appending each to ``out/runs.jsonl`` as it finishes,
    and yield its record (``status`` ``"failed"`` with ``error`` for a run that raised)."""
    if spec.measure not in RUNNERS:
        raise SweepError(f"{spec.path}: measure: '{spec.measure}' is not available in this "
                         f"build (runners: {sorted(RUNNERS)})")  # fmt: skip
    check_measure(spec.path, spec.measure, [*spec.parameters, *spec.base])
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    done = read_records(out / "runs.jsonl")
    todo = [r for r in sweep_runs(spec) if r.key not in done
            or (retry_failed and done[r.key]["status"] == "failed")]  # fmt: skip
    if not todo:
        return
    with open(out / "runs.jsonl", "a") as fh, executor_scope(jobs, executor) as ex:
        for res in ex.map(run_task, todo, ordered=False):
            run = todo[res.index]
            rec = _record(run, res.value, res.error, spec.figures, res.exec_s, res.worker)
            _append(fh, rec)
            yield rec


def run_sweep(spec: SweepSpec, out: str | Path, *, jobs: int = 1,
              executor: Executor | None = None, retry_failed: bool = False,
              progress: bool = False, plots: bool = True) -> SweepOutcome:  # fmt: skip
    """Run (or resume) a sweep; write the tables and plots; see the module docstring."""

    out = Path(out)
    runs = sweep_runs(spec)
    keys = {r.key for r in runs}
    before = {k: v for k, v in read_records(out / "runs.jsonl").items() if k in keys}
    n_skip = sum(1 for v in before.values() if not (retry_failed and v["status"] == "failed"))
    bar = progress_bar(total=len(runs), initial=n_skip, desc="sweep", unit="run",
                       enabled=progress)
    ran = failed = 0
    try:
        for rec in iter_sweep(spec, out, jobs=jobs, executor=executor,
                              retry_failed=retry_failed):  # fmt: skip
            ran += 1
            failed += rec["status"] == "failed"
            bar.update(1)
            if rec["status"] == "failed":
                bar.write(f"run {rec['key']} (point {rec['point']}, seed {rec['seed']}) "
                          f"failed: {rec['error']}", file=sys.stderr)  # fmt: skip
    finally:
        bar.close()
        records = [v for k, v in read_records(out / "runs.jsonl").items() if k in keys]
        summary = write_tables(spec, out, records)
    paths: list[Path] = []
    if plots:
        from cdpr_datasets.sweep_plots import plot_sweep

        paths = plot_sweep(spec, summary["points"], out)
    return SweepOutcome(len(runs), n_skip, ran, failed, summary, paths)
