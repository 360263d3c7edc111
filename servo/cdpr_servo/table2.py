"""Table II of the paper: dβ_i = β_i − β0_i at the desired pose for the four size cases.

For each preset ``paper-<w>x<l>x<h>`` the desired pose of the paper's task ((2, 1, 1) m and
(0°, 10°, 20°) in the preset's task frame) is evaluated with the parabolic model (eqs. 2–4):
``β0`` is the chord slope at B and ``β`` the profile's slope there, so ``dβ = atan(tanβ0 + r/2) −
β0`` with ``r = ρ0 g L / ϑ_Bx``. The tensions come from ``statics.tension_distribution``
(method given), the density from the preset.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np

from cdpr_servo.cable_parabolic import cable_state
from cdpr_servo.robot import euler_xyz_deg_to_rotvec, load_robot
from cdpr_servo.statics import tension_distribution

PAPER_TABLE2_DEG: dict[str, list[float]] = {
    "paper-10.8x14x5.5": [0.7, 0.6, 1.8, 1.0, 0.4, 1.2, 1.0, 1.5],
    "paper-16.2x22.2x8.3": [1.3, 1.3, 3.2, 1.5, 0.8, 3.15, 1.8, 2.2],
    "paper-27x37x13.9": [2.5, 2.5, 5.3, 2.6, 1.6, 6.2, 3.3, 3.4],
    "paper-75x98x38.9": [5.7, 5.4, 8.3, 5.5, 4.2, 9.4, 6.3, 6.9],
}
"""The paper's Table II, degrees, cables 1..8."""

DESIRED_POSITION_TASK_M = (2.0, 1.0, 1.0)
DESIRED_EULER_XYZ_DEG = (0.0, 10.0, 20.0)


def table2(method: Literal["min_norm", "centroid"] = "centroid") -> dict[str, Any]:
    """dβ (deg) per case and cable, with the tensions and density used, and the paper's values."""
    cases: list[dict[str, Any]] = []
    means: list[float] = []
    for name, paper in PAPER_TABLE2_DEG.items():
        robot = load_robot(name)
        T = robot.task_pose(DESIRED_POSITION_TASK_M, euler_xyz_deg_to_rotvec(DESIRED_EULER_XYZ_DEG))
        H = tension_distribution(robot, T, method=method)
        st = cable_state(robot, T, H)
        d = np.degrees(st.dbeta_rad)
        means.append(float(np.mean(d)))
        cases.append(
            {
                "robot": name,
                "dbeta_deg": [float(v) for v in d],
                "dbeta_deg_mean": float(np.mean(d)),
                "paper_dbeta_deg": paper,
                "paper_dbeta_deg_mean": float(np.mean(paper)),
                "ratio_to_paper_mean": float(np.mean(d) / np.mean(paper)),
                "rho0_kg_per_m": robot.cable.rho0_kg_per_m,
                "platform_mass_kg": robot.platform.mass_kg,
                "tension_A_N": [float(v) for v in st.tension_A_N],
                "theta_bx_N": [float(v) for v in st.theta_bx_N],
                "chord_m": [float(v) for v in st.L_m],
            }
        )
    return {
        "tension_method": method,
        "cases": cases,
        "grows_with_size": bool(all(b > a for a, b in zip(means, means[1:], strict=False))),
        "desired_pose_task": {
            "position_m": list(DESIRED_POSITION_TASK_M),
            "euler_xyz_deg": list(DESIRED_EULER_XYZ_DEG),
        },
    }
