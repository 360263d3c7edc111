"""Shared fixtures for the servo tests: presets, random feasible poses, twist motion."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_servo.robot import RobotModel, load_robot, preset_names
from cdpr_servo.statics import InfeasiblePoseError, tension_distribution

PAPER_PRESETS = [n for n in preset_names() if n.startswith("paper-")]


def random_feasible_poses(
    robot: RobotModel, n: int, seed: int
) -> list[tuple[np.ndarray, np.ndarray]]:
    """``n`` random poses in the central workspace with their tension distribution.

    Positions uniform in the task frame within ±(2, 1.5, 1) m scaled with the preset's
    size; rotation vectors with angle up to 15°.
    """
    rng = np.random.default_rng(seed)
    scale = np.abs(robot.A_base).max(axis=0) / np.array([7.5208, 5.5342, 5.42])
    out: list[tuple[np.ndarray, np.ndarray]] = []
    tries = 0
    while len(out) < n:
        tries += 1
        assert tries < 20 * n, "too few feasible poses found"
        p = rng.uniform(-1, 1, 3) * np.array([2.0, 1.5, 1.0]) * scale
        axis = rng.normal(size=3)
        rv = axis / np.linalg.norm(axis) * np.radians(rng.uniform(0, 15))
        T = robot.task_pose(p, rv)
        try:
            H = tension_distribution(robot, T)
        except InfeasiblePoseError:
            continue
        out.append((T, H))
    return out


@pytest.fixture(scope="session")
def cogiro() -> RobotModel:
    return load_robot("cogiro")
