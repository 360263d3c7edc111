"""Vision-in-the-loop figures on a short task (prints one JSON object; see docs/vision_loop.md).

The short task: the paper's goal pose (task frame (2, 1, 1) m, (0, 10, 20) deg) from a start
0.2 / 0.1 / 0.1 m and (0, 1, 2) deg away, gain 1 /s, 10 Hz, one period of latency, the GTSAM
smoother, the elastic catenary plant. One case per call, so cases can run in parallel:

    python scripts/vision_loop_figures.py render --law sagging --resolution-scale 0.5
    python scripts/vision_loop_figures.py render --law massless --resolution-scale 0.5
    python scripts/vision_loop_figures.py noise --from render_sagging.json   # same noise level
    python scripts/vision_loop_figures.py noise                              # the paper's noise

``render`` runs the rendered cameras and perception; ``noise`` the paper's uniform noise
model, with ``--from`` at the second moments perception reported in a render run's JSON
(``equivalent_noise_model``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

TASK = {"initial_position_task_m": (1.8, 0.9, 0.9), "initial_euler_xyz_deg": (0.0, 9.0, 18.0)}


def main(argv: list[str] | None = None) -> int:
    """Run one case; print its JSON object."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case", choices=["render", "noise"])
    ap.add_argument("--law", choices=["sagging", "massless"], default="sagging")
    ap.add_argument("--plant", choices=["model", "catenary"], default="catenary")
    ap.add_argument("--estimator", choices=["none", "smoother"], default="smoother")
    ap.add_argument("--duration", type=float, default=8.0)
    ap.add_argument("--gain", type=float, default=1.0)
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--resolution-scale", type=float, default=0.5)
    ap.add_argument("--rig", type=Path, default=None)
    ap.add_argument("--from", dest="from_json", type=Path, default=None,
                    help="render run JSON whose equivalent_noise_model sets the noise")
    ap.add_argument("--out", type=Path, default=None, help="history and plots of seed 0")
    args = ap.parse_args(argv)

    from cdpr_cli import loop_cmds
    from cdpr_servo import plots
    from cdpr_servo.closed_loop import (
        SimConfig,
        run,
        save_result,
        table3_statistics,
        task_poses,
    )
    from cdpr_servo.measurement_noise import NoiseModel
    from cdpr_servo.pbvs import PBVSOptions
    from cdpr_servo.robot import load_robot

    robot = load_robot("cogiro")
    cfg = SimConfig(duration_s=args.duration, plant=args.plant, estimator=args.estimator,
                    control_law=args.law, pbvs=PBVSOptions(gain=args.gain), latency_periods=1,
                    max_lost_measurements=5, noise=NoiseModel.none(), **TASK)  # type: ignore[arg-type]
    results = []
    out: dict[str, Any] = {"case": args.case, "task": TASK, "plant": args.plant,
                           "control_law": args.law, "gain": args.gain}
    for seed in range(args.seeds):
        sensor = None
        if args.case == "render":
            sensor = loop_cmds.rendered_sensor(
                loop_cmds.render_options(args.resolution_scale, args.rig), robot, seed,
                cfg.period_s, task_poses(robot, cfg)[0])
            out["resolution_scale"] = args.resolution_scale
            out["rig"] = "true" if args.rig is None else str(args.rig)
        else:
            noise = NoiseModel()
            if args.from_json is not None:
                eq = json.loads(args.from_json.read_text())["equivalent_noise_model"]
                noise = NoiseModel(translation_max_m=1e-3 * eq["translation_max_mm"],
                                   rotation_max_rad=math.radians(eq["rotation_max_deg"]),
                                   tangent_max_rad=math.radians(eq["tangent_max_deg"]))
                out["noise_from"] = str(args.from_json)
            cfg = replace(cfg, noise=noise)
            out["noise"] = {"translation_max_mm": 1e3 * noise.translation_max_m,
                            "rotation_max_deg": math.degrees(noise.rotation_max_rad),
                            "tangent_max_deg": math.degrees(noise.tangent_max_rad)}
        res = run(replace(cfg, seed=seed), robot, sensor)
        if sensor is not None:
            sensor.close()
        results.append(res)
        if args.out is not None and seed == 0:
            args.out.mkdir(parents=True, exist_ok=True)
            save_result(res, args.out, "seed0")
            plots.plot_run(res, args.out, "seed0")
            plots.plot_sensor(res, args.out, "seed0")
        sm = res.summary
        print(f"seed {seed}: {sm['status']} {sm['final_translation_error_mm']:.4f} mm "
              f"{sm['final_rotation_error_deg']:.5f} deg", file=sys.stderr)
    out.update(table3_statistics(cfg, [r.summary for r in results]))
    if args.case == "render":
        out.update(loop_cmds.perception_figures(results))
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
