"""The calibration view plan (no rendering): every camera gets wand views that pin its
intrinsics (whole board in the image, tilted, spread over the image grid), stereo pairs share
theirs, the platform moves through the workspace, and the plan is deterministic from the seed."""

from __future__ import annotations

import numpy as np

from cdpr_calib.targets import corner_points_board
from cdpr_datasets.make_sets import (
    DEFAULT_CALIBRATION_FRAMES,
    PLATFORM_SHARE,
    WAND_DIST_M,
    WAND_GRID,
    WAND_TILT_DEG,
    calibration_plan,
)
from cdpr_datasets.site_presets import CARRIED_BOARD, load_site_preset
from cdpr_servo.robot import load_robot


def _plan(seed: int, frames: int = DEFAULT_CALIBRATION_FRAMES, scale: float = 0.5):
    rig, targets, site = load_site_preset()
    rig = rig.scaled(scale)
    return rig, targets, site, calibration_plan(load_robot("cogiro"), rig, targets, site,
                                                frames, seed)  # fmt: skip


def test_every_camera_gets_spread_tilted_wand_views() -> None:
    rig, targets, site, plans = _plan(0)
    assert len(plans) == DEFAULT_CALIBRATION_FRAMES >= 200
    n_plat = sum(p.note == "platform" for p in plans)
    assert n_plat == round(PLATFORM_SHARE * len(plans))
    wand = targets.board(CARRIED_BOARD)
    pts = corner_points_board(wand)
    for cam in rig.cameras:
        views = [dict(p.boards)[CARRIED_BOARD] for p in plans if cam.name in p.note]
        assert len(views) >= 12, cam.name
        cells, tilts, dists = set(), [], []
        w, h = cam.resolution
        for T in views:
            p = pts @ T[:3, :3].T + T[:3, 3]
            assert np.all(cam.points_in_front(p)) and np.all(cam.in_image(cam.project(p)))
            c = T[:3, :3] @ np.r_[0.5 * np.asarray(wand.size_m), 0.0] + T[:3, 3]
            assert site.hall_min[2] + 0.4 < c[2] < site.hall_max[2]
            to_cam = cam.center_base - c
            dists.append(np.linalg.norm(to_cam))
            tilts.append(np.degrees(np.arccos(-T[:3, 2] @ to_cam / dists[-1])))
            u, v = cam.project(c[None])[0]
            cells.add((min(int((u / w - 0.14) / 0.72 * WAND_GRID), WAND_GRID - 1),
                       min(int((v / h - 0.14) / 0.72 * WAND_GRID), WAND_GRID - 1)))  # fmt: skip
        assert len(cells) >= WAND_GRID * WAND_GRID - 2, (cam.name, cells)
        # tilt about the board centre's ray plus the off-ray angle of the centre
        assert np.median(tilts) >= WAND_TILT_DEG[0], cam.name
        dmin, dmax = WAND_DIST_M[cam.role]
        assert dmin - 0.7 <= np.median(dists) <= dmax + 0.7, cam.name
    for left, right in rig.stereo_pairs().values():
        shared = [p for p in plans if f"{left.name}+{right.name}" in p.note]
        assert len(shared) >= 12
        bridges = [p for p in plans if p.note.startswith(f"wand@{left.name}+{right.name}+")]
        assert len(bridges) >= 6
        for p in bridges:  # wholly in the pair's and the pose camera's images
            third = rig[p.note.split("+")[2]]
            assert third.role == "pose"
            T = dict(p.boards)[CARRIED_BOARD]
            q = pts @ T[:3, :3].T + T[:3, 3]
            for cam in (left, right, third):
                assert np.all(cam.points_in_front(q)) and np.all(cam.in_image(cam.project(q)))


def test_plan_is_deterministic_from_the_seed() -> None:
    a = _plan(3, 40)[3]
    b = _plan(3, 40)[3]
    c = _plan(4, 40)[3]
    assert [p.note for p in a] == [p.note for p in b]
    for pa, pb in zip(a, b, strict=True):
        np.testing.assert_array_equal(pa.T_base_platform, pb.T_base_platform)
        for (na, Ta), (nb, Tb) in zip(pa.boards, pb.boards, strict=True):
            assert na == nb
            np.testing.assert_array_equal(Ta, Tb)
    assert any(not np.allclose(dict(pa.boards)[CARRIED_BOARD], dict(pc.boards)[CARRIED_BOARD])
               for pa, pc in zip(a, c, strict=True) if pa.boards)  # fmt: skip
