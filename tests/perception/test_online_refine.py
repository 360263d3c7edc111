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
