"""The cogiro-12 platform boards: inside their faces, and found by a full search of a
full-resolution pose image when seen at the farthest task range (markers ~31 px)."""

from __future__ import annotations

import cv2
import numpy as np

from cdpr_calib.targets import cv_board
from cdpr_datasets.site_presets import load_site_preset
from cdpr_perception.target_detection import PlatformTarget, PlatformTargetDetector


def test_platform_boards_lie_on_their_faces() -> None:
    _, targets, site = load_site_preset()
    lo, hi = site.platform_box_min, site.platform_box_max
    for pb in targets.platform:
        spec = targets.board(pb.board)
        w, h = spec.size_m
        q = np.array([[0, 0, 0], [w, 0, 0], [0, h, 0], [w, h, 0]], float)
        T = np.asarray(pb.T_platform_board)
        p = q @ T[:3, :3].T + T[:3, 3]
        assert np.all(p >= lo - 1e-9) and np.all(p <= hi + 1e-9), pb.board
        on_face = np.isclose(p, lo).all(axis=0) | np.isclose(p, hi).all(axis=0)
        assert on_face.sum() == 1, pb.board  # one coordinate constant = a face plane


def _far_view(spec_px_per_m: float, board: cv2.aruco.CharucoBoard, size_m: tuple[float, float],
              cos_tilt: float) -> np.ndarray:  # fmt: skip
    """A 4096 x 3000 grey image with the board at ``spec_px_per_m``, foreshortened by
    ``cos_tilt`` vertically (seen tilted about its x axis, orthographic)."""
    wpx = int(round(size_m[0] * spec_px_per_m))
    hpx = int(round(size_m[1] * spec_px_per_m * cos_tilt))
    tex = board.generateImage((wpx * 8, hpx * 8), marginSize=0, borderBits=1)
    tex = cv2.resize(tex, (wpx, hpx), interpolation=cv2.INTER_AREA).astype(np.float32)
    img = np.full((3000, 4096), 80.0, np.float32)
    y0, x0 = 1400, 2000
    img[y0 : y0 + hpx, x0 : x0 + wpx] = 10.0 + tex * (215.0 / 255.0)
    blurred = np.asarray(cv2.GaussianBlur(img, (0, 0), 0.8), float)
    noisy = blurred + np.random.default_rng(0).normal(0.0, 1.5, blurred.shape)
    return np.clip(np.round(noisy), 0, 255).astype(np.uint8)


def test_full_search_finds_the_boards_at_the_farthest_range() -> None:
    rig, targets, _ = load_site_preset()
    target = PlatformTarget.from_targets(targets)
    det = PlatformTargetDetector(target)
    f = float(rig.by_role("pose")[0].K[0, 0])
    spec = target.specs[4]  # plat_top, seen by every pose camera
    px_per_m = f / 12.3  # farthest pose camera on the paper's task
    assert spec.marker_m / spec.marker_bits * px_per_m >= 5.0
    # seen 50 deg off its normal (the top board from a post-top camera is seen 60-70 deg off):
    # the marker perimeter is ~121 px, under OpenCV's default minimum (3 % of 4096 px)
    img = _far_view(px_per_m, cv_board(spec), spec.size_m, np.cos(np.radians(50.0)))
    res = det.detect(img, 0)
    assert res.corners is not None, res.message
    assert set(res.corners.board.tolist()) == {4}
    assert res.corners.n == spec.n_corners


def test_refine_saddles_finds_oblique_saddles_to_a_few_hundredths_px() -> None:
    """A checkerboard seen obliquely (affine, lines at ~60 deg), supersampled, blurred (PSF
    0.8 px) and noisy: the point-symmetry refinement recovers the known saddles."""
    from cdpr_calib.saddle_refine import refine_saddles

    ss = 8  # supersampling
    sq = 24.0  # px per square along the first axis
    A = np.array([[1.0, 0.5], [0.1, 0.8]]) * sq  # board units -> px (oblique)
    t = np.array([40.3, 37.7])  # px, sub-pixel offset
    h = w = 160
    ys, xs = np.mgrid[0 : h * ss, 0 : w * ss]
    px = np.stack([(xs + 0.5) / ss - 0.5, (ys + 0.5) / ss - 0.5], axis=-1)  # OpenCV centres
    uvb = (px - t) @ np.linalg.inv(A).T
    hi = np.where((np.floor(uvb[..., 0]) + np.floor(uvb[..., 1])) % 2 == 0, 200.0, 30.0)
    img = cv2.resize(hi, (w, h), interpolation=cv2.INTER_AREA)
    img = cv2.GaussianBlur(img, (0, 0), 0.8) + np.random.default_rng(1).normal(0, 1.0, (h, w))
    gray = np.clip(np.round(img), 0, 255).astype(np.uint8)
    truth = np.array([[i, j] for i in range(1, 4) for j in range(1, 4)], float) @ A.T + t
    start = truth + np.random.default_rng(2).uniform(-0.7, 0.7, truth.shape)
    ref = refine_saddles(gray, start, 6)
    err = np.linalg.norm(ref - truth, axis=1)
    assert np.max(err) < 0.05 and np.sqrt(np.mean(err**2)) < 0.03, err
