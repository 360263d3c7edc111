"""Table III: the paper's law against the GTSAM smoother, same seeds and settings.

Runs the default Table III configuration (``cdpr_servo.closed_loop.SimConfig``) for both
estimators over the seeds and prints one JSON object with the statistics of each. Because a
run is causal and deterministic in its seed, the true pose error at time t of a run equals
the final error of the same run stopped at t: the final-error-against-holding-time curve is
read from the histories (holding time = t minus the noise-free convergence time).

Writes ``final_error_vs_holding.png``, ``table3.json`` and the plots of seed 0 into ``--out``.

Usage: .venv/bin/python scripts/table3_sweep.py --seeds 10 --out out/table3 [--jobs 2
[--executor ray]]  (the seeds run in parallel on the execution layer; same results)
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from cdpr_core.executor import ExecutorError, make_executor
from cdpr_servo import plots
from cdpr_servo.closed_loop import (
    SimConfig,
    nominal_convergence_time_s,
    save_result,
    table3_statistics,
)
from cdpr_servo.sim_tasks import run_seed


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--duration", type=float, default=None, help="run length, s")
    ap.add_argument("--tension-gain", type=float, default=None, help="internal-force loop gain")
    ap.add_argument("--gain", type=float, default=None, help="λ, 1/s")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--translation-sampling", choices=["ball", "cube"], default=None)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--jobs", type=int, default=1, help="seeds in parallel")
    ap.add_argument("--executor", choices=["local", "ray"], default="local")
    ap.add_argument("--ray-address", default=None, help="auto or HOST:PORT (with --executor ray)")
    args = ap.parse_args(argv)
    try:
        ex = make_executor(args.executor, args.jobs, args.ray_address)
    except ExecutorError as exc:
        ap.error(str(exc))
    base = SimConfig()
    if args.duration is not None:
        base = replace(base, duration_s=args.duration)
    if args.tension_gain is not None:
        base = replace(base, tension_gain_per_s=args.tension_gain)
    if args.gain is not None:
        base = replace(base, pbvs=replace(base.pbvs, gain=args.gain))
    if args.translation_sampling is not None:
        base = replace(
            base, noise=replace(base.noise, translation_sampling=args.translation_sampling)
        )
    t_conv = nominal_convergence_time_s(base)
    out: dict[str, object] = {"nominal_convergence_time_s": t_conv}
    holding = np.array(
        [h for h in (10, 20, 40, 80, 160, 320, 640) if h + t_conv <= base.duration_s]
    )
    curves: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for est in ("none", "smoother"):
        cfg = replace(base, estimator=est)  # type: ignore[arg-type]
        runs, et, er = [], [], []
        seeds = list(range(args.first_seed, args.first_seed + args.seeds))
        for task in tqdm(ex.map(run_seed, seeds, shared=(cfg, True)), total=len(seeds),
                         desc=f"table3 {est}", file=sys.stderr):  # fmt: skip
            seed = seeds[task.index]
            if not task.ok:
                raise SystemExit(f"table3_sweep: seed {seed} failed: {task.error}")
            res = task.value
            runs.append(res.summary)
            if seed == args.first_seed:
                save_result(res, args.out, f"{est}_seed0")
                plots.plot_run(res, args.out, f"{est}_seed0")
            idx = [
                min(int(round((t_conv + h) / cfg.period_s)), res.history["t_s"].size - 1)
                for h in holding
            ]
            et.append(1e3 * res.history["err_t_true_m"][idx])
            er.append(np.degrees(res.history["err_r_true_rad"][idx]))
        stats = table3_statistics(cfg, runs)
        stats["holding_time_s"] = base.duration_s - t_conv
        out[est] = stats
        curves["paper's law (raw pose)" if est == "none" else "GTSAM fixed-lag smoother"] = (
            np.mean(et, axis=0),
            np.mean(er, axis=0),
        )
        out[f"{est}_vs_holding"] = {
            "holding_s": holding.tolist(),
            "translation_mm_mean": np.mean(et, axis=0).tolist(),
            "rotation_deg_mean": np.mean(er, axis=0).tolist(),
        }
    none, sm = out["none"], out["smoother"]
    assert isinstance(none, dict) and isinstance(sm, dict)
    out["improvement_translation"] = (
        none["final_translation_error_mm_mean"] / sm["final_translation_error_mm_mean"]
    )
    out["improvement_rotation"] = (
        none["final_rotation_error_deg_mean"] / sm["final_rotation_error_deg_mean"]
    )
    out["paper_ratio_translation"] = none["final_translation_error_mm_mean"] / 8.2
    out["paper_ratio_rotation"] = none["final_rotation_error_deg_mean"] / 0.051
    plots.plot_final_error_vs_holding(
        holding,
        curves,
        args.out / "final_error_vs_holding.png",
        title=f"CoGiRo, gain {base.pbvs.gain}/s, period {base.period_s} s, {args.seeds} seeds",
    )
    (args.out / "table3.json").write_text(json.dumps(out, indent=2))
    ex.close()
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
