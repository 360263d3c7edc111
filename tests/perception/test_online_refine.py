"""Online refinement in the background: swapped in, better than its prior, never blocking."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from cdpr_datasets import refine_bench as B
from cdpr_perception import synthetic as S
from cdpr_perception.online_refine import OnlineRefiner
from cdpr_perception.target_detection import PlatformTarget


def test_online_refiner_swaps_in_a_better_rig_from_the_calibration_prior() -> None:
    rig_true, targets, T_c = B.preset_site()
    rng = np.random.default_rng(4)
    names = [c.name for c in rig_true.by_role("pose")]
    prior = B.draw_rig(rig_true, B.calibration_cov(0.016, 0.5), rng)
    tgt = S.target_from_platform(PlatformTarget.from_targets(targets))
    poses = B.sequence_poses(120, T_c, rng)
    frames = B.project_frames(rig_true.by_role("pose"), tgt, poses, 0.08, rng)
    est = B.estimate_poses([prior.camera(n) for n in names], frames, 0.08)
    with ThreadPoolExecutor(max_workers=1) as ex:
        online = OnlineRefiner(prior, names, every_n=50, window=40, stride=1, executor=ex)
        rigs = []
        for f, (obs, e) in enumerate(zip(frames, est, strict=True)):
            online.add(f, None if e is None else e[0], obs)
            rigs.append(online.rig)
            if f == 80:  # let the first refinement finish (the loop itself never waits)
                online.wait()
        online.wait()
    assert online.version >= 2 and not online.errors
    assert rigs[0] is prior  # until the first refinement is done, the prior is used
    before = B.rig_errors(prior, rig_true, names)["rot_deg_median"]
    after = B.rig_errors(online.rig, rig_true, names)["rot_deg_median"]
    assert after < before / 2
    # every refinement has the calibration as its prior, not the previous refinement
    s = online.summaries[-1]["cameras"]["cam00"]
    assert s["prior_sigma_deg"] == B.calibration_cov(0.016, 0.5)[0, 0] ** 0.5 * 180 / np.pi
    assert online.summaries[-1]["frames"] == 40


def test_online_refiner_uses_the_fixed_boards_handed_to_it() -> None:
    """Fixed-board detections handed to the refiner (the what-if floor board) enter every
    refinement: the base frame is observed, and a common motion of the prior rig (which
    platform views cannot see) is removed from the pose."""
    from dataclasses import replace

    from scipy.spatial.transform import Rotation

    from cdpr_calib.rig_io import Rig

    rig_true, targets, T_c = B.preset_site()
    targets = B.with_floor_board(targets)
    rng = np.random.default_rng(4)
    names = [c.name for c in rig_true.by_role("pose")]
    drawn = B.draw_rig(rig_true, B.calibration_cov(0.016, 0.5), rng)
    M = np.eye(4)  # 0.004 deg per axis about the workspace centre, then 0.5 mm per axis
    M[:3, :3] = Rotation.from_rotvec(np.radians([0.004, -0.004, 0.004])).as_matrix()
    M[:3, 3] = T_c[:3, 3] - M[:3, :3] @ T_c[:3, 3] + 1e-3 * np.array([0.5, -0.5, 0.5])
    prior = Rig([replace(c, T_base_cam=M @ c.T_base_cam) for c in drawn.cameras], {})
    tgt = S.target_from_platform(PlatformTarget.from_targets(targets))
    poses = B.sequence_poses(40, T_c, rng)
    frames = B.project_frames(rig_true.by_role("pose"), tgt, poses, 0.08, rng)
    vis = B.visible_fixed(rig_true.by_role("pose"), targets)
    fixed = B.fixed_frames(rig_true.by_role("pose"), targets, poses, 0.08, 0.04, rng, vis,
                           B.platform_box())
    est = B.estimate_poses([prior.camera(n) for n in names], frames, 0.08)
    results = {}
    for key, pts in (("alone", None), ("fixed", B.fixed_points_base(targets))):
        with ThreadPoolExecutor(max_workers=1) as ex:
            online = OnlineRefiner(prior, names, every_n=40, window=40, stride=1, executor=ex,
                                   fixed_points_base=pts)
            for f, (obs, e) in enumerate(zip(frames, est, strict=True)):
                online.add_fixed([d for d in fixed if d.frame_id == f])
                online.add(f, None if e is None else e[0], obs)
            online.wait()
        assert online.version == 1 and not online.errors
        results[key] = online
    s = results["fixed"].summaries[-1]
    assert set(s["fixed_boards"]) == set(names)
    assert results["alone"].summaries[-1]["fixed_boards"] == {}
    test_poses = B.sequence_poses(10, T_c, rng)
    test = B.project_frames(rig_true.by_role("pose"), tgt, test_poses, 0.08, rng)
    err = {}
    for key, online in results.items():
        e = B.estimate_poses([online.rig.camera(n) for n in names], test, 0.08)
        err[key] = np.mean([np.linalg.norm(x[0][:3, 3] - T[:3, 3])
                            for x, T in zip(e, test_poses, strict=True) if x is not None])
    assert err["fixed"] < 0.7 * err["alone"], err
