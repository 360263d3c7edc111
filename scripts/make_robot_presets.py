"""Write the shipped robot presets (servo/cdpr_servo/presets/*.yaml).

``cogiro``: the CoGiRo geometry of the CASPR model files, platform 91.058 kg,
tension limits 100-5000 N, and *assumed* cable data (CoGiRo's are not public): a 6 mm
steel-cored rope, ρ0 = 0.10 kg/m, EA = 1.0e6 N, drum radius 0.10 m.

``paper-WxLxH``: the paper's four size cases (Table II). Case 1 (10.8 x 14 x 5.5 m) is
CoGiRo itself, as the paper says. The others scale CoGiRo's drawing points A_i
anisotropically about the base origin: x by L/14, y by W/10.8, z by H/5.5 (width along y,
length along x). The platform (B_i, mass) and the cable are unchanged, and the task frame's
height above the floor scales with H.

The paper's task frame (initial pose (0,0,0), desired (2,1,1) m): at the workspace centre
in x, y and at ``TASK_HEIGHT_M`` above CoGiRo's floor origin (base z = 0).

Run: ``python scripts/make_robot_presets.py`` (idempotent).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

A_BASE = [
    (-7.1775, -5.4361, 5.3911),
    (-7.4594, -5.1504, 5.3999),
    (-7.3911, 5.1940, 5.3976),
    (-7.1026, 5.4753, 5.4094),
    (7.2398, 5.3759, 5.4093),
    (7.5208, 5.0851, 5.4200),
    (7.4461, -5.2539, 5.3874),
    (7.1608, -5.5342, 5.3973),
]
B_PLATFORM = [
    (0.5032, -0.4928, 0.0000),
    (-0.5097, 0.3508, 0.9976),
    (-0.5032, -0.2700, 0.0000),
    (0.4960, 0.3561, 0.9996),
    (-0.5032, 0.4928, 0.0000),
    (0.4998, -0.3404, 0.9991),
    (0.5021, 0.2750, -0.0007),
    (-0.5045, -0.3463, 0.9976),
]
TASK_HEIGHT_M = 1.5
COGIRO_WLH = (10.8, 14.0, 5.5)
CASES = [(10.8, 14.0, 5.5), (16.2, 22.2, 8.3), (27.0, 37.0, 13.9), (75.0, 98.0, 38.9)]


def _fmt(x: float) -> float:
    return float(round(x, 6))


def make(name: str, scale_xyz: tuple[float, float, float], description: str) -> dict:
    sx, sy, sz = scale_xyz
    T_base_task = np.eye(4)
    T_base_task[2, 3] = TASK_HEIGHT_M * sz
    return {
        "name": name,
        "description": description,
        "cables": [
            {"A_base": [_fmt(a[0] * sx), _fmt(a[1] * sy), _fmt(a[2] * sz)], "B_platform": list(b)}
            for a, b in zip(A_BASE, B_PLATFORM, strict=True)
        ],
        "platform": {
            "mass_kg": 91.058,
            "com_platform": [-0.034, -0.013, 0.264],
            "inertia": [[12.0, 0.0, 0.0], [0.0, 12.0, 0.0], [0.0, 0.0, 14.0]],
        },
        "cable": {"rho0_kg_per_m": 0.10, "EA_N": 1.0e6, "diameter_m": 0.006},
        "drum_radius_m": 0.10,
        "tension_limits_N": [100.0, 5000.0],
        "T_platform_target": np.eye(4).tolist(),
        "home_pose": {"position_m": [0.0, 0.0, _fmt(TASK_HEIGHT_M * sz)], "rotvec_rad": [0, 0, 0]},
        "T_base_task": T_base_task.tolist(),
    }


def main() -> None:
    out = Path(__file__).resolve().parents[1] / "servo" / "cdpr_servo" / "presets"
    out.mkdir(parents=True, exist_ok=True)
    presets = {
        "cogiro": make(
            "cogiro",
            (1.0, 1.0, 1.0),
            "LIRMM/Tecnalia CoGiRo (CASPR geometry). Cable data and inertia are assumptions.",
        )
    }
    W0, L0, H0 = COGIRO_WLH
    for W, L, H in CASES:
        name = f"paper-{W:g}x{L:g}x{H:g}"
        presets[name] = make(
            name,
            (L / L0, W / W0, H / H0),
            f"Paper size case {W:g} x {L:g} x {H:g} m (W x L x H): CoGiRo's A_i scaled "
            f"x{L / L0:.4f} (x), x{W / W0:.4f} (y), x{H / H0:.4f} (z).",
        )
    for name, data in presets.items():
        (out / f"{name}.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
        print("wrote", out / f"{name}.yaml")


if __name__ == "__main__":
    main()
