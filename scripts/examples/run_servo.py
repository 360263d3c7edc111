"""Run the 3D-pose visual servo of the CoGiRo task in simulation, from Python.

The paper's control law (PBVS with the sagging-cable D_a) drives the parabolic-cable plant
from the task's start pose to its goal, with the measured pose corrupted by the paper's noise;
the run's final errors and the error history are printed as JSON.

    python scripts/examples/run_servo.py [--duration 20] [--seed 0] [--estimator none|smoother]
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from cdpr_servo import NoiseModel, SimConfig, load_robot, run


def main(argv: list[str] | None = None) -> dict[str, object]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--duration", type=float, default=20.0, help="simulated time [s]")
    ap.add_argument("--seed", type=int, default=0, help="seed of the sensor noise")
    ap.add_argument("--estimator", choices=["none", "smoother"], default="none",
                    help="raw measured pose, or the GTSAM fixed-lag smoother")
    args = ap.parse_args(argv)

    robot = load_robot("cogiro")  # a packaged preset; a robot.yaml path works too
    cfg = SimConfig(robot="cogiro", duration_s=args.duration, seed=args.seed,
                    estimator=args.estimator, noise=NoiseModel())
    result = run(cfg, robot)
    err_mm = 1e3 * result.history["err_t_true_m"]
    out = {
        "status": result.summary["status"],
        "steps": int(len(result.history["t_s"])),
        "initial_translation_error_mm": float(err_mm[0]),
        "final_translation_error_mm": result.summary["final_translation_error_mm"],
        "final_rotation_error_deg": result.summary["final_rotation_error_deg"],
        "error_halved_after_s": float(
            result.history["t_s"][int(np.argmax(err_mm <= err_mm[0] / 2))]
        ),
    }
    print(json.dumps(out, indent=1))
    return out


if __name__ == "__main__":
    main()
