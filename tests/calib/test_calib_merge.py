"""Merging repeated identical views: fixed boards and a platform that did not move."""

from __future__ import annotations

import numpy as np

from cdpr_calib.observations import BoardDetection, TargetLayout, merge_still_platform


def test_still_platform_frames_become_one_body() -> None:
    rng = np.random.default_rng(0)
    pts = np.zeros((4, 3))
    layout = TargetLayout({"p": pts, "w": pts}, {}, {"p": np.eye(4)})
    base = {c: rng.uniform(100, 500, (4, 2)) for c in ("a", "b")}
    dets = []
    for f in range(7):
        moved = 0.0 if f < 5 else 10.0 * f  # still in frames 0-4, then moves
        for c in ("a", "b"):
            px = base[c] + moved + rng.normal(0, 0.02, (4, 2))
            dets.append(BoardDetection(c, f, "p", np.arange(4), px))
        dets.append(BoardDetection("a", f, "w", np.arange(4), rng.uniform(0, 9, (4, 2))))
    out = merge_still_platform(dets, layout)
    plat = [d for d in out if d.board == "p"]
    assert sorted({d.frame_id for d in plat}) == [0, 5, 6]
    assert len(plat) == 6  # one detection per camera and platform pose
    merged = next(d for d in plat if d.frame_id == 0 and d.camera == "a")
    assert np.abs(merged.pixels - base["a"]).max() < 0.05  # the median of the still frames
    assert merged.n_views == 5  # it stands for the 5 still frames
    assert {d.n_views for d in plat if d.frame_id != 0} == {1}
    assert len([d for d in out if d.board == "w"]) == 7  # other boards untouched
    # a platform seen moved by one camera only is not merged
    dets2 = dets[:2] + [
        BoardDetection("a", 1, "p", np.arange(4), dets[0].pixels + 0.01),
        BoardDetection("b", 1, "p", np.arange(4), dets[1].pixels + 1.0),
    ]
    assert sorted({d.frame_id for d in merge_still_platform(dets2, layout)}) == [0, 1]
