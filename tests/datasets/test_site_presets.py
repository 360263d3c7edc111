"""The cogiro-12 preset: shipped files match the generator; cameras see what they must."""

from __future__ import annotations

import numpy as np

from cdpr_calib.rig_io import rig_to_dict
from cdpr_calib.targets import targets_to_dict
from cdpr_datasets.site_presets import (
    cogiro_site,
    corner_groups,
    load_site_preset,
    site_to_dict,
)
from cdpr_servo.cable_parabolic import cable_profile_base, cable_state
from cdpr_servo.robot import load_robot
from cdpr_servo.statics import tension_distribution
from tests.tree_close import assert_tree_close


def test_shipped_preset_matches_generator() -> None:
    """The shipped files were written by the generator on another machine: its poses agree
    with a recomputation here to rounding only (the last bits of trigonometric functions and
    BLAS products differ between CPUs and builds), so floats are compared to 1e-12 relative
    (1e-12 m / 1e-12 absolute near zero); names, sizes and integers exactly."""
    rig, targets, site = load_site_preset()
    rig2, targets2, site2 = cogiro_site()
    assert_tree_close(rig_to_dict(rig), rig_to_dict(rig2), rtol=1e-12, atol=1e-12)
    assert_tree_close(targets_to_dict(targets), targets_to_dict(targets2), rtol=1e-12, atol=1e-12)
    assert_tree_close(site_to_dict(site), site_to_dict(site2), rtol=1e-12, atol=1e-12)
    assert rig.names == [f"cam{i:02d}" for i in range(12)]
    assert [c.role for c in rig.cameras] == ["pose"] * 4 + ["stereo"] * 8
    assert set(rig.stereo_pairs()) == {0, 1, 2, 3}


def test_pose_cameras_see_task_and_markers_are_big_enough() -> None:
    robot = load_robot("cogiro")
    rig, targets, site = load_site_preset()
    lo, hi = site.platform_box_min, site.platform_box_max
    box = np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
    spec = targets.board(targets.platform[0].board)
    bit_m = spec.marker_m / spec.marker_bits
    for T in (robot.task_pose([0, 0, 0], [0, 0, 0]), robot.task_pose([2, 1, 1], [0, 0.17, 0.35])):
        p = box @ T[:3, :3].T + T[:3, 3]
        for cam in rig.by_role("pose"):
            assert np.all(cam.in_image(cam.project(p)) & cam.points_in_front(p)), cam.name
            d = np.linalg.norm(T[:3, 3] - cam.center_base)
            assert bit_m * cam.K[0, 0] / d >= 5.0, (cam.name, d)


def test_stereo_pairs_see_their_cables_off_the_epipolar_plane() -> None:
    robot = load_robot("cogiro")
    rig, _, _ = load_site_preset()
    T = robot.task_pose([1, 0.5, 0.5], [0, 0, 0])
    st = cable_state(robot, T, tension_distribution(robot, T))
    for group, (left, right) in zip(corner_groups(robot), rig.stereo_pairs().values(), strict=True):
        for i in group:
            p = cable_profile_base(st, i, np.linspace(0, 1, 3000))
            d = np.linalg.norm(p - st.A_base[i], axis=1)
            q = p[(d > 0.2) & (d < 1.8)]
            for cam in (left, right):
                assert np.all(cam.in_image(cam.project(q)) & cam.points_in_front(q)), cam.name
            a, b = q[0], q[-1]
            n1 = np.cross(a - left.center_base, b - left.center_base)
            n2 = np.cross(a - right.center_base, b - right.center_base)
            cos = abs(n1 @ n2) / np.linalg.norm(n1) / np.linalg.norm(n2)
            assert np.degrees(np.arccos(cos)) > 5.0
