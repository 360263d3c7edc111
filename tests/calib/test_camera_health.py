"""Bumped camera detection on projection-only frames (exact projection + corner noise)."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr_calib.camera_health import CameraHealthMonitor, HealthOptions, frame_information
from cdpr_calib.camera_health import _view as health_view
from cdpr_datasets import refine_bench as B


@pytest.fixture(scope="module")
def preset():
    return B.preset_site()


def _axis(rig, cam: str, k: int) -> np.ndarray:
    return rig.camera(cam).T_base_cam[:3, :3][:, k]


def test_unmoved_rig_no_false_alarm_over_1000_frames(preset) -> None:
    rig, targets, T_c = preset
    r = B.health_case(rig, targets, T_c, n_frames=1000, seed=3)
    assert r["false_alarms"] == 0, r["events"]
    assert r["degraded_frames"] == 0


@pytest.mark.parametrize("kind", ["rot_x", "rot_y", "trans_x", "trans_y"])
def test_bumped_camera_detected_within_30_frames_then_readmitted(preset, kind: str) -> None:
    """0.05 deg about a camera axis across the view, or 1 mm sideways, at frame 60."""
    rig, targets, T_c = preset
    a = _axis(rig, "cam02", 0 if kind.endswith("x") else 1)
    xi = np.r_[np.radians(0.05) * a, 0, 0, 0] if kind.startswith("rot") else np.r_[0, 0, 0,
                                                                                  1e-3 * a]
    r = B.health_case(rig, targets, T_c, n_frames=110, bump_frame=60, bump_camera="cam02",
                      bump_xi_base=xi, seed=11)
    assert r["detection_delay_frames"] is not None and r["detection_delay_frames"] <= 30, r
    assert r["false_alarms"] == 0, r["events"]
    kinds = [e["kind"] for e in r["events"] if e["camera"] == "cam02"]
    assert kinds[:2] == ["flagged", "readmitted"]
    flag, back = r["events"][:2]
    # re-estimated from the flagged frame's views and the next ones: reestimate_frames in all
    assert back["frame_id"] - flag["frame_id"] + 1 == HealthOptions().reestimate_frames
    # the re-estimated move reproduces the bump's image shift (0.05 deg: ~1.5 px; 1 mm: ~0.17)
    expected = 1739 * (np.radians(0.05) if kind.startswith("rot") else 1e-3 / 10.0)
    assert 0.6 * expected < back["shift_px"] < 1.6 * expected, back
    assert r["degraded_frames"] == HealthOptions().reestimate_frames - 1  # re-admitted at the last


def test_frame_information_matches_a_direct_leave_one_out_solve() -> None:
    """Woodbury S^-1 against the dense inverse of S = W^-1 + Jp H^-1 Jp^T."""
    rng = np.random.default_rng(0)
    from cdpr_calib.camera_health import _View

    n = 10
    v = _View(rng.normal(size=2 * n), rng.normal(size=(2 * n, 6)), rng.normal(size=(2 * n, 6)),
              rng.uniform(50, 200, 2 * n))
    A = rng.normal(size=(6, 6))
    H = A @ A.T + np.eye(6)
    g = rng.normal(size=6)
    L, b = frame_information(v, H, g)
    S = np.diag(1 / v.w) + v.Jp @ np.linalg.solve(H, v.Jp.T)
    r = v.r - v.Jp @ np.linalg.solve(H, g)
    np.testing.assert_allclose(L, v.Jc.T @ np.linalg.solve(S, v.Jc), rtol=1e-9)
    np.testing.assert_allclose(b, v.Jc.T @ np.linalg.solve(S, r), rtol=1e-9)


def test_monitor_needs_a_pose_and_ignores_unknown_cameras(preset) -> None:
    rig = preset[0]
    from cdpr_calib.projection import K_dist_to_intrinsics

    cams = {c.name: {"T_base_cam": c.T_base_cam, "intrinsics": K_dist_to_intrinsics(c.K, c.dist),
                     "sigma_px": 0.08} for c in rig.by_role("pose")}
    mon = CameraHealthMonitor(cams)
    st = mon.update(0, 0.0, None, {"cam00": (np.zeros((8, 3)), np.zeros((8, 2)))})
    assert st.admitted == list(cams) and not st.degraded and st.T_base_platform is None
    st = mon.update(1, 0.1, np.eye(4), {"nope": (np.zeros((8, 3)), np.zeros((8, 2)))})
    assert not st.events


def test_view_huber_weights_downweight_an_outlier_corner() -> None:
    T_cam = np.eye(4)
    T_plat = np.eye(4)
    T_plat[2, 3] = 5.0
    p = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0]])
    intr = np.array([1000.0, 1000.0, 500.0, 400.0, 0, 0, 0, 0, 0])
    from cdpr_calib.projection import observation_jacobians

    uv = observation_jacobians(T_cam, T_plat, p, intr)[0].copy()
    uv[1] += 5.0
    v = health_view(T_cam, intr, T_plat, p, uv, 0.1, 3.0)
    assert v.w[0] == pytest.approx(100.0) and v.w[2] < 10.0


def test_drifting_camera_is_caught_early_and_the_others_stay_admitted(preset) -> None:
    """0.05 deg over 300 frames about the camera's x axis from frame 40: flagged when it has
    drifted a fraction of that, flagged again as it goes on, no other camera flagged."""
    rig, targets, T_c = preset
    xi = np.r_[np.radians(0.05) * _axis(rig, "cam02", 0), 0, 0, 0]
    r = B.health_case(rig, targets, T_c, n_frames=340, bump_frame=40, bump_camera="cam02",
                      bump_xi_base=xi, drift_frames=300, seed=9)
    assert r["detection_delay_frames"] is not None and r["detection_delay_frames"] <= 60, r
    assert r["flags_of_the_moved_camera"] >= 2
    assert r["false_alarms"] == 0, r["events"]
