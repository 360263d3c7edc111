"""A second site, unlike ``cogiro-12``, for the planning tests: written as site files.

The larger robot of the paper's scaling study (``paper-16.2x22.2x8.3``: 22 x 16 x 8 m), six
pose cameras (2048 x 1536 px, f = 2100 px; two on the posts of the stereo pairs' corners,
four on the long walls, high and low, aimed at the workspace), two stereo pairs only (cables
of two corners, 1469 x 1229 px), a platform target of 4 x 4 squares of 0.25 m on the four
sides and the top, two large floor boards and a plate by each pair, and an 8 x 6 wand of
0.12 m squares.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from cdpr_calib.camera_model import CameraModel
from cdpr_calib.rig_io import Rig, rig_to_dict, write_yaml_atomic
from cdpr_calib.targets import BoardSpec, FixedBoard, Targets, targets_to_dict
from cdpr_datasets.site_presets import (
    BoardLayout,
    SiteGeometry,
    _board_pose_facing,
    _stereo_pair,
    corner_groups,
    look_at,
    platform_boards,
    site_to_dict,
)
from cdpr_servo.robot import load_robot

ROBOT = "paper-16.2x22.2x8.3"


def hall_site(folder: Path, grid: tuple[int, int, int] = (4, 4, 2), frames: int = 60) -> Path:
    """Write ``rig.yaml``, ``targets.yaml``, ``site.yaml`` and ``plan.yaml`` into ``folder``;
    returns the site file."""
    robot = load_robot(ROBOT)
    rng = np.random.default_rng(5)
    T_task = robot.T_base_task_matrix
    centre = T_task[:3, 3]
    A = robot.A_base
    half = np.max(np.abs(A[:, :2]), axis=0)
    cams: list[CameraModel] = []
    res = (2048, 1536)
    groups = corner_groups(robot)
    posts = [A[g, :2].mean(axis=0) * 1.0 for g in groups[:2]]
    posts = [m + 0.45 * np.sign(m) for m in posts]
    z_corner = float(A[:, 2].mean()) + 1.0
    for k, (fx, sy, z) in enumerate(((-1.0, 1, z_corner), (0.0, 1, 4.0), (0.6, 1, 7.0),
                                     (-1.0, -1, z_corner), (0.0, -1, 7.0), (0.6, -1, 4.0))):
        c = np.array([fx * half[0], sy * (half[1] + 0.5), z])
        if fx == -1.0:  # on the post of a stereo pair's corner (as cogiro-12's pose cameras)
            post = posts[1] if sy > 0 else posts[0]
            c = np.array([post[0] - 0.15 * np.sign(post[0]), post[1] - 0.15 * np.sign(post[1]),
                          z])
        target = centre + np.array([0.3 * fx * half[0], 0.0, -0.5])
        T = look_at(c, target, x_hint=np.cross(target - c, [0.0, 0.0, 1.0]))
        K = np.array([[2100.0, 0, (res[0] - 1) / 2 + rng.normal(0, 4)],
                      [0, 2100.0, (res[1] - 1) / 2 + rng.normal(0, 4)], [0, 0, 1.0]])
        cams.append(CameraModel(f"wall{k}", "pose", None, "opencv", res, K,
                                np.array([-0.08, 0.01, 0.0, 0.0, 0.0]), T))
    for j, (g, post) in enumerate(zip(groups[:2], posts, strict=True)):
        pair = _stereo_pair(robot, (f"st{2 * j}", f"st{2 * j + 1}"), j, g, post, rng)
        cams.extend(c.scaled(0.6) for c in pair)
    rig = Rig(cams, {"description": "planning test site (tests/datasets/plan_sites.py)"})
    pspecs, placed = platform_boards(np.array([-0.5, -0.5, 0.0]), np.array([0.5, 0.5, 1.0]),
                                     BoardLayout((4, 4), 0.25, 0.19, "DICT_4X4_1000"))
    boards = list(pspecs)
    fixed: list[FixedBoard] = []
    next_id = 0
    for k, (dx, dy) in enumerate(((-2.0, -1.0), (2.5, 1.5))):
        spec = BoardSpec(f"floor{k}", "charuco", (6, 4), 0.4, 0.3, "DICT_5X5_1000", False,
                         next_id)
        next_id += spec.n_markers
        boards.append(spec)
        fixed.append(FixedBoard(spec.name, _board_pose_facing(
            np.array([centre[0] + dx, centre[1] + dy, 0.003]), np.array([0.0, 0.0, 1.0]),
            np.array([1.0, 0.3, 0.0]), spec.size_m)))
    for j, (left, right) in rig.stereo_pairs().items():
        spec = BoardSpec(f"plate{j}", "charuco", (5, 4), 0.12, 0.09, "DICT_5X5_1000", False,
                         next_id)
        next_id += spec.n_markers
        boards.append(spec)
        M = 0.5 * (left.center_base + right.center_base)
        v = left.T_base_cam[:3, 2] + right.T_base_cam[:3, 2]
        v /= np.linalg.norm(v)
        fixed.append(FixedBoard(spec.name, _board_pose_facing(
            M + 3.0 * v + 0.6 * left.T_base_cam[:3, 1], -v, left.T_base_cam[:3, 0],
            spec.size_m)))
    first = max(b.first_marker_id + b.n_markers for b in pspecs)
    boards.append(BoardSpec("wand", "charuco", (8, 6), 0.12, 0.09, "DICT_4X4_1000", False,
                            first))
    targets = Targets(boards, placed, fixed)
    geo = SiteGeometry(hall_min=np.array([-16.0, -13.0, 0.0]),
                       hall_max=np.array([16.0, 13.0, 13.0]))
    folder.mkdir(parents=True, exist_ok=True)
    write_yaml_atomic(rig_to_dict(rig), folder / "rig.yaml")
    write_yaml_atomic(targets_to_dict(targets), folder / "targets.yaml")
    write_yaml_atomic(site_to_dict(geo), folder / "site.yaml")
    plan = {
        "name": "hall-8",
        "robot": ROBOT,
        "rig": "rig.yaml",
        "targets": "targets.yaml",
        "site": "site.yaml",
        "noise": {"pose_px": 0.05, "stereo_px": 0.04, "fixed_bias_px": 0.03, "ridge_px": 0.05},
        "calibration": {"frames": frames, "seed": 1, "min_square_px": 30},
        "workspace": {"min": [-2.0, -2.0, -0.5], "max": [2.0, 2.0, 1.0], "grid": list(grid),
                      "rotvec_deg": [0.0, 5.0, 10.0]},
        "what_if": [
            {"name": "drop wall1", "drop_cameras": ["wall1"]},
            {"name": "wall cameras at 0.5 resolution",
             "cameras": ["wall0", "wall2"], "resolution_scale": 0.5},
        ],
    }
    path = folder / "plan.yaml"
    path.write_text(yaml.safe_dump(plan, sort_keys=False))
    return path
