"""The BA with a lens model per camera: a small rig of radtan, rational and equidistant
cameras calibrated from synthetic corners with known truth (the measurement function's
Jacobians for each lens: ``test_calib_projection.py``)."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from cdpr_calib.ba_problem import BAProblem, BundleAdjustmentError, bundle_adjust, pose_error
from cdpr_calib.camera_graph import build_groups
from cdpr_calib.intrinsics_init import calibrate_intrinsics
from cdpr_calib.lens import EQUIDISTANT, RADTAN, RATIONAL

from .calib_synth import make_scene

INTR = {
    "radtan": np.array([800, 810, 320, 240, -0.2, 0.1, 1e-3, -2e-3, -0.02]),
    "rational": np.array([800, 810, 320, 240, 0.3, -0.05, 1e-3, -2e-3, 0.01, 0.45, -0.03,
                          0.01]),
    "equidistant": np.array([300, 303, 320, 240, -0.02, 0.005, -0.002, 0.0004]),
}


def test_mixed_lens_rig_recovers_truth() -> None:
    """Four cameras (radtan, rational, two equidistant) started from the truth perturbed (1 %
    focal length, 5 px principal point, 1 deg / 2 cm on the poses): the BA's extrinsics NEES
    is in [0.4, 2] and every intrinsic is within 4 of its own sigma of the truth.

    The boards of this small scene stay within ~35 deg of the axis of the equidistant
    cameras, where ``k3 theta^7`` and ``k4 theta^9`` hardly differ from the lower terms, and
    the rational lens's numerator and denominator trade off (``k1`` against ``k4``...): left
    free, those directions are not determined (GTSAM reports the system indeterminate). A
    prior of sigma 0.02 on them (around the truth; a site would use the lens's data sheet or
    a lab calibration) keeps them determined; the wide-angle cogiro test needs none.
    """
    lens = {"cam00": RADTAN, "cam01": RATIONAL, "cam02": EQUIDISTANT, "cam03": EQUIDISTANT}
    s = make_scene(n_cams=4, n_frames=30, sigma_px=0.1, seed=3,
                   intrinsics={1: INTR["rational"], 2: INTR["equidistant"],
                               3: INTR["equidistant"] * [1.01, 1.01, 1, 1, 1, 1, 1, 1]})
    free = 1e6
    prior = {"cam01": np.r_[np.full(8, free), np.full(4, 0.02)],
             "cam02": np.r_[np.full(6, free), 0.02, 0.02],
             "cam03": np.r_[np.full(6, free), 0.02, 0.02]}
    rng = np.random.default_rng(0)
    intr = {}
    for c in s.cameras:
        v = s.intrinsics[c].copy()
        v[:2] *= 1.01
        v[2:4] += 5.0
        intr[c] = v
    T_c = {}
    for c in s.cameras:
        d = np.r_[rng.normal(0, np.radians(1.0), 3), rng.normal(0, 0.02, 3)]
        T_c[c] = gtsam.Pose3(s.T_base_cam[c]).retract(d).matrix()
    groups = build_groups(s.detections, s.layout)
    prior_mean = {c: intr[c].copy() for c in s.cameras}
    for c in prior:
        prior_mean[c][4:] = s.intrinsics[c][4:]
    res = bundle_adjust(BAProblem(s.cameras, prior_mean, T_c, dict(s.body_poses), groups,
                                  intrinsics_prior_sigma=prior, lens=dict(lens)))
    nees = []
    for c in s.cameras:
        xi = pose_error(res.T_base_cam[c], s.T_base_cam[c])
        nees.append(float(xi @ np.linalg.solve(res.cov_T_base_cam[c], xi)) / 6.0)
        assert res.cov_intrinsics[c].shape == (lens[c].n_intrinsics,) * 2
        e = res.intrinsics[c] - s.intrinsics[c]
        z = e / np.sqrt(np.diag(res.cov_intrinsics[c]))
        assert np.abs(z).max() < 4.0, (c, z)
    assert 0.4 <= np.mean(nees) <= 2.0, nees
    assert abs(res.sigma_px / 0.1 - 1) < 0.1


def test_intrinsics_of_the_wrong_lens_are_an_error() -> None:
    s = make_scene(n_cams=2, n_frames=10, seed=0)
    groups = build_groups(s.detections, s.layout)
    intr = {c: INTR["radtan"] for c in s.cameras}
    T = {c: np.eye(4) for c in s.cameras}
    prob = BAProblem(s.cameras, intr, T, s.body_poses, groups, lens={"cam01": "fisheye"})
    with pytest.raises(BundleAdjustmentError, match=r"cam01: the equidistant lens has 8 "
                                                   r"intrinsics .* the initial values have 9"):
        bundle_adjust(prob)


def test_rational_intrinsics_initialisation_fits_the_views() -> None:
    """``cv2.calibrateCamera`` with ``CALIB_RATIONAL_MODEL``: 12 intrinsics that fit the views
    to the corner noise (0.1 px per axis), focal length within 1 % (the coefficients
    themselves trade off against each other in so narrow a scene; the BA refines them with
    the other cameras)."""
    s = make_scene(n_cams=2, n_frames=30, sigma_px=0.1, seed=3, intrinsics={1: INTR["rational"]})
    dets = [d for d in s.detections if d.camera == "cam01"]
    intr, rms = calibrate_intrinsics("cam01", dets, s.layout, s.resolution, lens=RATIONAL)
    assert intr.shape == (12,) and rms < 0.16, rms  # 2D RMS of 0.1 px per axis: 0.14
    assert abs(intr[0] / INTR["rational"][0] - 1) < 0.01, intr
