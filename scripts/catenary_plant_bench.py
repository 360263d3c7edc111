"""The catenary plant's equilibrium solve: the Newton solver against the reference one.

Both plants start from the same pose and tension distribution and receive the same winch
rates: those of the sagging D_a for a random base-frame twist per period (seeded), so the
platform wanders around the workspace centre as in a servo run. Reported side by side: CPU
per control period (``time.process_time``, the plant step alone), their ratio, and the largest
differences of pose, tensions and stretched lengths between the two along the run.

Prints one JSON object.

Usage: .venv/bin/python scripts/catenary_plant_bench.py --periods 100
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np

from cdpr_core.geometry import rotation_translation_error
from cdpr_servo.kinematics import sagging_jacobian
from cdpr_servo.plant_catenary import CatenaryPlant
from cdpr_servo.robot import load_robot
from cdpr_servo.statics import tension_distribution


def bench(robot_name: str, periods: int, period_s: float, seed: int) -> dict[str, Any]:
    """Run both solvers on the same winch rates; figures (module docstring)."""
    robot = load_robot(robot_name)
    T = robot.task_pose([0.5, 0.3, 0.2], [0.0, 0.05, 0.1])
    H = tension_distribution(robot, T)
    plants = {name: CatenaryPlant(robot, T, H, equilibrium=name, check_limits=False)
              for name in ("newton", "reference")}
    cpu = dict.fromkeys(plants, 0.0)
    rng = np.random.default_rng(seed)
    worst = {"pose_mm": 0.0, "pose_deg": 0.0, "tension_N": 0.0, "length_m": 0.0}
    for _ in range(periods):
        fast = plants["newton"]
        st = fast.state
        D_a, _ = sagging_jacobian(robot, fast.T, st.u_A_base, st.tension_A_N)
        tau = rng.normal(size=6) * np.array([0.05, 0.05, 0.05, 0.02, 0.02, 0.02])
        tau -= 0.2 * np.concatenate([fast.T[:3, 3] - T[:3, 3], np.zeros(3)])  # stay near
        qdot = D_a @ tau / robot.drum_radius_m
        for name, plant in plants.items():
            c0 = time.process_time()
            plant.step(qdot, period_s)
            cpu[name] += time.process_time() - c0
        ref = plants["reference"]
        rot, tr = rotation_translation_error(fast.T, ref.T)
        worst["pose_mm"] = max(worst["pose_mm"], 1e3 * tr)
        worst["pose_deg"] = max(worst["pose_deg"], float(np.degrees(rot)))
        worst["tension_N"] = max(worst["tension_N"], float(np.max(np.abs(
            fast.state.tension_A_N - ref.state.tension_A_N))))
        worst["length_m"] = max(worst["length_m"], float(np.max(np.abs(
            fast.state.length_m - ref.state.length_m))))
    per = {name: cpu[name] / periods for name in plants}
    return {
        "robot": robot_name,
        "periods": periods,
        "period_s": period_s,
        "cpu_per_period_s_newton": per["newton"],
        "cpu_per_period_s_reference": per["reference"],
        "speedup_reference_over_newton": per["reference"] / per["newton"],
        "max_diff_pose_mm": worst["pose_mm"],
        "max_diff_pose_deg": worst["pose_deg"],
        "max_diff_tension_N": worst["tension_N"],
        "max_diff_length_m": worst["length_m"],
        "moved_m": float(np.linalg.norm(plants["newton"].T[:3, 3] - T[:3, 3])),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    d = " (default: %(default)s)"
    ap.add_argument("--robot", default="cogiro", help="preset name or robot.yaml" + d)
    ap.add_argument("--periods", type=int, default=100, help="control periods" + d)
    ap.add_argument("--period", type=float, default=0.1, help="control period, s" + d)
    ap.add_argument("--seed", type=int, default=0, help="seed of the random twists" + d)
    args = ap.parse_args()
    print(json.dumps(bench(args.robot, args.periods, args.period, args.seed)))


if __name__ == "__main__":
    main()
