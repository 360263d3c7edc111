"""Sagging against massless D_a in closed loop for the paper's four sizes.

For each preset ``paper-*``, the paper's task (initial (0, 0, 0), desired (2, 1, 1) m and
(0°, 10°, 20°) in the preset's task frame) is run noise-free on the parabolic plant with the
sagging D_a of the paper and with the massless D_a of its ref. [11]. The PBVS uses the
``straight`` feature, so the ideal path of E is the straight line and the path deviation
measures the model's error alone (with a short period, 0.02 s by default, so the zero-order
hold adds little); the internal-force loop is off by default (pure laws, ``--tension-gain``).
Reported per run: the final error at ``--duration``, the largest distance of E from the
straight line, the tension range and the tension excursion: the largest
|tension_A − reference| along the run, the reference being the centroid tension
distribution at the true pose (sampled every 1 s).

Prints one JSON object; writes ``sagging_vs_massless.png`` and ``.json`` into ``--out``.

Usage: .venv/bin/python scripts/sagging_vs_massless.py --out out/svm
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from cdpr_servo.cable_parabolic import cable_state
from cdpr_servo.closed_loop import SimConfig, run
from cdpr_servo.measurement_noise import NoiseModel
from cdpr_servo.pbvs import PBVSOptions
from cdpr_servo.robot import load_robot, pose_matrix
from cdpr_servo.statics import InfeasiblePoseError, tension_distribution

PRESETS = ["paper-10.8x14x5.5", "paper-16.2x22.2x8.3", "paper-27x37x13.9", "paper-75x98x38.9"]


def _excursion(robot: Any, hist: dict[str, np.ndarray], every: int) -> float:
    worst = 0.0
    for j in range(0, hist["t_s"].size, every):
        T = pose_matrix(hist["p_true_m"][j], hist["rotvec_true"][j])
        try:
            H = tension_distribution(robot, T, method="centroid")
        except InfeasiblePoseError:
            continue
        ref = cable_state(robot, T, H).tension_A_N
        worst = max(worst, float(np.max(np.abs(hist["tension_A_N"][j] - ref))))
    return worst


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--gain", type=float, default=0.22)
    ap.add_argument("--period", type=float, default=0.02, help="control period, s")
    ap.add_argument("--tension-gain", type=float, default=0.0, help="internal-force loop, 1/s")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    rows: list[dict[str, Any]] = []
    for name in PRESETS:
        robot = load_robot(name)
        for law in ("sagging", "massless"):
            cfg = SimConfig(
                robot=name,
                control_law=law,  # type: ignore[arg-type]
                noise=NoiseModel.none(),
                duration_s=args.duration,
                period_s=args.period,
                pbvs=PBVSOptions(gain=args.gain, feature="straight"),
                tension_gain_per_s=args.tension_gain,
            )
            res = run(cfg, robot)
            s = res.summary
            every = max(int(round(1.0 / cfg.period_s)), 1)
            rows.append(
                {
                    "robot": name,
                    "control_law": law,
                    "status": s["status"],
                    "message": s["message"],
                    "final_translation_error_mm": s["final_translation_error_mm"],
                    "final_rotation_error_deg": s["final_rotation_error_deg"],
                    "path_deviation_mm": 1e3 * s["path_deviation_m"],
                    "tension_min_N": s["tension_min_N"],
                    "tension_max_N": s["tension_max_N"],
                    "tension_excursion_N": _excursion(robot, res.history, every),
                }
            )
            print(json.dumps(rows[-1]), file=sys.stderr)
    names = [r.removeprefix("paper-") for r in PRESETS]

    def series(key: str, law: str) -> list[float]:
        return [max(r[key], 1e-6) for r in rows if r["control_law"] == law]

    args.out.mkdir(parents=True, exist_ok=True)
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(14, 4))
    x = np.arange(len(names))
    for a, key, label in zip(
        ax,
        ("path_deviation_mm", "tension_excursion_N", "final_translation_error_mm"),
        (
            "path deviation from the line (mm)",
            "tension excursion (N)",
            f"translation error at {args.duration:.0f} s (mm)",
        ),
        strict=True,
    ):
        for j, law in enumerate(("sagging", "massless")):
            a.bar(x + (j - 0.5) * 0.4, series(key, law), 0.4, label=f"{law} D_a")
        a.set_xticks(x, names, fontsize=7)
        a.set_yscale("log")
        a.set_ylabel(label)
        a.legend(fontsize=8)
    fig.suptitle("noise-free closed loop on the parabolic plant, straight-line PBVS", fontsize=9)
    fig.tight_layout()
    fig.savefig(args.out / "sagging_vs_massless.png", dpi=110)
    plt.close(fig)
    out = {
        "duration_s": args.duration,
        "gain": args.gain,
        "period_s": args.period,
        "tension_gain_per_s": args.tension_gain,
        "rows": rows,
    }
    (args.out / "sagging_vs_massless.json").write_text(json.dumps(out, indent=2))
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
