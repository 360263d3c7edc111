"""Vision in the loop: the rendered cameras and perception as the servo's sensor, with faults.

One short rendered run (quarter resolution, catenary plant, one period of latency) carries
every fault in its own window, so the default suite checks each in a few seconds:

- [0.0, 0.2) s: cam01's images arrive 0.15 s late (deadline 0.1 s): dropped;
- [0.0, 1.0) s: cam02's every other image 0.15 s late: dropped, the others out of order;
- [0.2, 0.4) s: pose camera cam00 lost;
- [0.4, 0.6) s: the platform target half occluded in every pose camera (at this resolution
  the target gives 6-8 corners per camera, too few after the occlusion: the pose is lost and
  the smoother predicts through it);
- [0.6, 0.8) s: stereo camera cam04 lost (its corner's cables 1 and 2 have no tangent);
- [0.8, 1.0) s: every stereo camera lost;
- from 1.0 s: every pose camera lost: the smoother predicts through ``max_lost_measurements``
  = 3 readings, then the winches stop at 1.4 s (the image of 1.3 s is used at 1.4 s), with the
  history up to there.

(about 11 s of CPU: 6 s of renderer set-up, 0.5 s per period.)
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from cdpr_datasets.rendered_sensor import (
    CameraFault,
    FrameSync,
    RenderedSensorConfig,
    exposure_states,
    faults_of,
    parse_fault,
    site_rendered_sensor,
)
from cdpr_datasets.scene import FrameState
from cdpr_servo.closed_loop import SimConfig, SimResult, run
from cdpr_servo.pbvs import PBVSOptions
from cdpr_servo.plant_catenary import CatenaryPlant
from cdpr_servo.robot import RobotModel, load_robot
from cdpr_servo.sensor import TrueState
from cdpr_servo.statics import tension_distribution

FAULTS = ("late:cam01:0:0.2:0.15", "reorder:cam02:0:1.0:0.15", "lost:cam00:0.2:0.2",
          "occluded:pose:0.4:0.2", "lost:cam04:0.6:0.2", "lost:stereo:0.8:0.2",
          "lost:pose:1.0:inf")
CFG = SimConfig(duration_s=3.0, plant="catenary", latency_periods=1, pbvs=PBVSOptions(gain=0.5),
                estimator="smoother", max_lost_measurements=3)


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return load_robot("cogiro")


@pytest.fixture(scope="module")
def fault_run(robot: RobotModel) -> SimResult:
    cfg = RenderedSensorConfig(resolution_scale=0.25, deadline_s=0.1, faults=faults_of(FAULTS))
    sensor = site_rendered_sensor(robot, "cogiro", cfg)
    try:
        return run(CFG, robot, sensor)
    finally:
        sensor.close()


def _window(res: SimResult, t0: float, t1: float) -> np.ndarray:
    """Steps whose reading was captured in [t0, t1)."""
    tc = res.history["t_capture_s"]
    return np.flatnonzero((tc >= t0 - 1e-9) & (tc < t1 - 1e-9))


def _events(res: SimResult, text: str) -> list[dict[str, object]]:
    return [e for e in res.summary["events"] if text in str(e["event"])]


def test_parse_fault() -> None:
    f = parse_fault("lost:cam00:5:5")
    assert f == CameraFault("lost", "cam00", 5.0, 5.0, 0.0)
    assert f.active(5.0) and f.active(9.9) and not f.active(10.0) and not f.active(4.9)
    assert parse_fault("lost:pose:10:inf").duration_s == math.inf
    assert parse_fault("late:cam02:0:inf:0.25").delay_s == 0.25
    for bad in ("lost:cam00:5", "blink:cam00:0:1", "late:cam00:0:1", "lost:cam00:x:1",
                "lost:cam00:-1:1", "lost::0:1"):
        with pytest.raises(ValueError, match="fault"):
            parse_fault(bad)


def test_motion_blur_sub_exposures_follow_the_twist(robot: RobotModel) -> None:
    T = robot.home_T_base_platform
    plant = CatenaryPlant(robot, T, tension_distribution(robot, T))
    twist = np.array([0.2, -0.1, 0.0, 0.0, 0.0, 0.05])
    truth = TrueState(0.0, plant.T, plant.state, twist, plant.cable_polylines)
    one = exposure_states(truth, 0.006, 1, 0.02)
    assert isinstance(one, FrameState) and one.T_base_platform is not None
    assert np.array_equal(one.T_base_platform, plant.T)
    subs = exposure_states(truth, 0.006, 4, 0.02)
    assert isinstance(subs, list) and len(subs) == 4
    p = np.array([np.asarray(s.T_base_platform)[:3, 3] for s in subs])
    assert np.allclose(p[-1] - p[0], twist[:3] * 0.02)  # the platform moved 4.5 mm
    assert np.allclose(p.mean(axis=0), plant.T[:3, 3])  # centred on the capture
    assert all(len(s.cables) == robot.n_cables for s in subs)


def test_frame_sync_drops_late_images_and_reports_out_of_order() -> None:
    sync = FrameSync()
    ok, ev = sync.deliver("cam00", 0, 0.15, 0.1)
    assert not ok and "late" in ev[0]
    ok, ev = sync.deliver("cam00", 100_000_000, 0.1, 0.2)  # arrives before the 0.15 one
    assert ok and "out of order" in ev[0]
    ok, ev = sync.deliver("cam00", 200_000_000, 0.2, 0.3)
    assert ok and ev == []


def test_rendered_loop_measures_from_images_not_truth(fault_run: SimResult) -> None:
    """Before any fault reaches the pose: a pose from the images (error small but not zero),
    eight tangents, and a covariance consistent with the error."""
    h = fault_run.history
    ok = _window(fault_run, 0.0, 0.2)
    assert ok.size == 2
    err = h["sensor_pose_err_mm"][ok]
    assert np.all((err > 1e-4) & (err < 5.0))
    assert np.all(h["sensor_tangents_measured"][ok] == 8)
    assert np.all(h["sensor_tangent_err_deg_mean"][ok] < 0.2)
    assert np.all(h["sensor_pose_nees"][ok] < 30)
    # the controller uses the delayed measurement carried to now
    assert np.allclose(h["t_s"] - h["t_capture_s"], 0.1)
    for key in ("sensor_cpu_render_s", "sensor_cpu_detection_s", "sensor_cpu_fusion_s",
                "sensor_cpu_tangents_s", "cpu_smoother_s", "cpu_D_a_s", "cpu_plant_s"):
        assert np.all(np.isfinite(h[key])) and np.all(h[key] >= 0), key


def test_faults_never_give_nan_or_tensions_out_of_limits(fault_run: SimResult,
                                                        robot: RobotModel) -> None:
    s = fault_run.summary
    lo, hi = robot.tension_limits_N
    assert lo <= s["tension_min_N"] and s["tension_max_N"] <= hi
    for key in ("p_true_m", "p_ctrl_m", "qdot_rad_per_s", "twist_f", "tension_A_N"):
        assert np.all(np.isfinite(fault_run.history[key])), key


def test_late_and_out_of_order_images_are_dropped_never_reused(fault_run: SimResult) -> None:
    assert _events(fault_run, "cam01: image late")
    assert _events(fault_run, "cam02: image late")
    assert _events(fault_run, "cam02: images arrive out of order")
    late = _window(fault_run, 0.0, 0.2)
    # cam01 dropped, cam02 dropped on even frames: the pose still comes from the others
    assert np.all(np.isfinite(fault_run.history["sensor_pose_err_mm"][late]))
    assert np.all(fault_run.history["sensor_pose_cameras_with_corners"][late] <= 3)


def test_one_pose_camera_lost_and_half_occluded_target_keep_the_loop_going(
        fault_run: SimResult) -> None:
    h = fault_run.history
    for t0, t1, text in ((0.2, 0.4, "camera cam00 lost"),
                         (0.4, 0.6, "every pose camera platform target half occluded")):
        w = _window(fault_run, t0, t1)
        assert w.size == 2
        err = h["sensor_pose_err_mm"][w]
        if text.startswith("camera"):
            assert np.all(np.isfinite(err)), text
        assert np.all(err[np.isfinite(err)] < 10.0), text
        # the controller's pose stays close to the truth (measured, or predicted)
        ctrl = np.linalg.norm(h["p_ctrl_m"][w] - h["p_true_m"][w], axis=1)
        assert np.all(ctrl < 0.01), text
        (ev,) = _events(fault_run, text)
        assert ev["t_start_s"] == pytest.approx(t0 + 0.1)  # logged when the reading is used
        assert ev["periods"] == 2


def test_stereo_camera_lost_falls_back_on_the_model_tangent(fault_run: SimResult) -> None:
    h = fault_run.history
    one = _window(fault_run, 0.6, 0.8)
    # cam04's pair sees cables 1 and 2 (all eight from the model while the pose is being
    # re-acquired after the occlusion: no pose, no cable ROI)
    posed = one[np.isfinite(h["sensor_pose_err_mm"][one])]
    assert posed.size >= 1
    assert np.all(h["n_tangents_model"][posed] == 2)
    every = _window(fault_run, 0.8, 1.0)
    assert np.all(h["n_tangents_model"][every] == 8)
    before = _window(fault_run, 0.0, 0.6)
    before = before[np.isfinite(h["sensor_pose_err_mm"][before])]
    assert np.all(h["n_tangents_model"][before] == 0)
    (ev,) = _events(fault_run, "tangent from the model for cable 1 (cam04: no image), 2")
    assert ev["periods"] == posed.size


def test_every_pose_camera_lost_stops_the_winches(fault_run: SimResult) -> None:
    s = fault_run.summary
    assert s["status"] == "measurement_invalid"
    assert "every pose camera lost" in s["message"]
    assert "cable " not in s["message"]
    assert s["time_s"] == pytest.approx(1.4)  # 1.0, 1.1, 1.2 predicted; 1.3 stops at 1.4
    assert fault_run.history["t_s"][-1] == pytest.approx(1.3)
    assert _events(fault_run, "no pose: the smoother predicts")
    assert _events(fault_run, "run stopped (measurement_invalid)")


def test_a_run_away_from_home_starts_from_its_parked_pose(robot: RobotModel) -> None:
    """Perception's first tracking prior is the start pose: at quarter resolution the home
    pose is too far from this start for the first frame (the run never got a pose)."""
    from dataclasses import replace

    from cdpr_perception.frame_processor import ProcessorConfig
    from cdpr_servo.closed_loop import task_poses

    cfg = replace(CFG, duration_s=0.2, initial_position_task_m=(1.8, 0.9, 0.9),
                  initial_euler_xyz_deg=(0.0, 9.0, 18.0), max_lost_measurements=0)
    T_start = task_poses(robot, cfg)[0]
    rcfg = RenderedSensorConfig(resolution_scale=0.25)
    for prior, ok in ((T_start, True), (None, False)):
        sensor = site_rendered_sensor(robot, "cogiro", rcfg,
                                      processor=ProcessorConfig(initial_pose=prior))
        try:
            res = run(cfg, robot, sensor)
        finally:
            sensor.close()
        assert (res.summary["status"] == "completed") == ok, res.summary["message"]
        if ok:
            assert np.all(res.history["sensor_pose_err_mm"] < 5.0)


def test_roi_rendering_draws_what_perception_reads(robot: RobotModel) -> None:
    """ROI mode (noise-free sensor): every written pixel equals the full frame's, the stereo
    cameras draw only the cables' first metres, and perception measures the same from both."""
    from cdpr_datasets.make_sets import cable_polylines, cable_truth
    from cdpr_perception.frame_processor import FrameProcessor

    rcfg = RenderedSensorConfig(resolution_scale=0.25, noise="clean", roi_margin_px=24.0,
                                roi_supersample="full")
    sensor = site_rendered_sensor(robot, "cogiro", rcfg)
    T = robot.home_T_base_platform
    st = cable_truth(robot, T)
    polys = cable_polylines(st)
    truth = TrueState(0.0, T, st, np.zeros(6), lambda: polys)
    p = sensor.processor
    other = FrameProcessor(p.pose_cams + p.stereo_cams, sensor.targets, p.cable_prior, p.cfg)
    try:
        full = {k: v.copy() for k, v in sensor.render(truth, None).items()}
        roi = sensor.render(truth, 24.0)
        written = {n: c[1] for n, c in sensor._canvas.items()}
        area = 0
        for name, img in roi.items():
            cam = sensor.render_rig[name]
            mask = np.zeros(img.shape, dtype=bool)
            for x0, y0, x1, y1 in written[name]:
                mask[y0:y1, x0:x1] = True
            np.testing.assert_array_equal(img[mask], full[name][mask], err_msg=name)
            area += mask.sum() / mask.size
            if cam.role == "stereo":  # no pixel of the far cable ends (B: at the platform)
                uv = cam.project(np.array([q[-1] for q in polys]))
                ins = cam.in_image(uv, 0) & cam.points_in_front(np.array([q[-1] for q in polys]))
                for x, y in uv[ins]:
                    assert not mask[int(y), int(x)], name
        assert area / len(roi) < 0.3
        m_full, _ = other.process(full, 0)
        m_roi, _ = p.process(roi, 0)
        # the adaptive supersampling of the platform box: the same pixels but for rare misses
        sensor.cfg = replace(rcfg, roi_supersample="adaptive")
        adaptive = sensor.render(truth, 24.0)
        differ, n_px = 0, 0
        for name, img in adaptive.items():
            for x0, y0, x1, y1 in sensor._canvas[name][1]:
                differ += int(np.count_nonzero(img[y0:y1, x0:x1] != full[name][y0:y1, x0:x1]))
                n_px += (x1 - x0) * (y1 - y0)
        assert differ <= 1e-3 * n_px, (differ, n_px)
        m_ad, _ = p.process(adaptive, 0)
    finally:
        sensor.close()
        other.close()
    assert m_full.pose_valid and m_roi.pose_valid
    assert m_full.T_base_platform is not None and m_roi.T_base_platform is not None
    d = m_full.T_base_platform - m_roi.T_base_platform
    assert np.abs(d[:3, 3]).max() < 1e-5 and np.abs(d[:3, :3]).max() < 1e-5
    assert m_ad.T_base_platform is not None
    d = m_full.T_base_platform - m_ad.T_base_platform
    assert np.abs(d[:3, 3]).max() < 2e-5 and np.abs(d[:3, :3]).max() < 2e-5
    n = 0
    for a, b in zip(m_full.cables, m_roi.cables, strict=True):
        assert (a.u_A_base is None) == (b.u_A_base is None)
        if a.u_A_base is not None and b.u_A_base is not None:
            n += 1
            assert np.degrees(np.arccos(min(1.0, float(a.u_A_base @ b.u_A_base)))) < 1e-3
    assert n >= 4


def test_cable_band_pieces_follow_the_projected_polyline(robot: RobotModel) -> None:
    """The stereo cameras' ROI pieces (compiled) against the plain greedy split: from each
    piece's first point to the next point >= piece_px away along u or v, the piece's box with
    the margin, clipped, kept when a point of it is in the image."""
    from cdpr_datasets.make_sets import cable_polylines, cable_truth
    from cdpr_datasets.rendered_sensor import _clip_roi, rois_of_polyline
    from cdpr_datasets.site_presets import load_site_preset

    def plain(cam, poly, margin, piece_px):  # type: ignore[no-untyped-def]
        front = cam.points_in_front(poly)
        uv = cam.project(poly[front])
        ins = cam.in_image(uv, -margin)
        if not np.any(front) or not np.any(ins):
            return []
        out, start = [], 0
        while start < len(uv) - 1:
            stop = start + 1
            while stop < len(uv) - 1 and np.max(np.abs(uv[stop] - uv[start])) < piece_px:
                stop += 1
            if np.any(ins[start:stop + 1]):
                out += _clip_roi(cam, uv[start:stop + 1], margin)
            start = stop
        return out

    rig, _, _ = load_site_preset("cogiro-12")
    rig = rig.scaled(0.25)
    n = 0
    for dz in (0.0, -0.6):
        T = robot.home_T_base_platform.copy()
        T[:3, 3] += [0.4, -0.3, dz]
        for poly in cable_polylines(cable_truth(robot, T)):
            for cam in rig.cameras:
                for piece in (8.0, 32.0):
                    want = plain(cam, poly, 6.0, piece)
                    assert rois_of_polyline(cam, poly, 6.0, piece) == want
                    n += len(want)
    assert n > 100
