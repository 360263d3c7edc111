"""The loop's sensor protocol: latency, tangents from the model, safe stops, the event log."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from cdpr_perception.measurement import CableObservation
from cdpr_servo.cable_parabolic import cable_state, tangents_from_tensions
from cdpr_servo.closed_loop import EventLog, SimConfig, predict_across_delay, run
from cdpr_servo.estimator import integrate_twist
from cdpr_servo.measurement_noise import NoiseModel, NoisySensor
from cdpr_servo.pbvs import PBVSOptions
from cdpr_servo.plant import ModelPlant
from cdpr_servo.plant_catenary import CatenaryPlant
from cdpr_servo.robot import RobotModel
from cdpr_servo.sensor import SensorReading, TrueState
from cdpr_servo.statics import tension_distribution

FAST = SimConfig(duration_s=20.0, pbvs=PBVSOptions(gain=0.5), noise=NoiseModel.none())


class DropTangents:
    """The noise-free sensor with some cables' tangents missing over a window."""

    def __init__(self, cables: list[int], t0: float, t1: float) -> None:
        self.inner = NoisySensor(NoiseModel.none(), 0)
        self.cables, self.t0, self.t1 = cables, t0, t1

    def read(self, truth: TrueState) -> SensorReading:
        r = self.inner.read(truth)
        if self.t0 <= truth.t_s < self.t1:
            for i in self.cables:
                r.measurement.cables[i] = CableObservation(None, None, "camera lost")
        return r


class LosePose:
    """The noise-free sensor whose pose is missing from ``t0`` on."""

    def __init__(self, t0: float) -> None:
        self.inner = NoisySensor(NoiseModel.none(), 0)
        self.t0 = t0

    def read(self, truth: TrueState) -> SensorReading:
        r = self.inner.read(truth)
        if truth.t_s >= self.t0 - 1e-9:
            r.measurement.T_base_platform = r.measurement.cov_pose = None
            r.events.append("every pose camera lost")
        return r


def test_tangents_from_tensions_recover_the_model_tangent(cogiro: RobotModel) -> None:
    T = cogiro.task_pose([2.0, 1.0, 1.0], np.radians([0.0, 10.0, 20.0]))
    st = cable_state(cogiro, T, tension_distribution(cogiro, T))
    u = tangents_from_tensions(cogiro, T, st.tension_A_N)
    ang = np.degrees(np.arccos(np.clip(np.sum(u * st.u_A_base, axis=1), -1, 1)))
    assert np.max(ang) < 1e-4
    with pytest.raises(Exception, match="positive finite"):
        tangents_from_tensions(cogiro, T, np.full(cogiro.n_cables, np.nan))


def test_plants_draw_their_own_cables_from_A_to_B(cogiro: RobotModel) -> None:
    T = cogiro.home_T_base_platform
    H = tension_distribution(cogiro, T)
    for plant in (ModelPlant(cogiro, T, H), CatenaryPlant(cogiro, T, H)):
        polys = plant.cable_polylines(200)
        assert len(polys) == cogiro.n_cables
        for i, p in enumerate(polys):
            assert np.linalg.norm(p[0] - cogiro.A_base[i]) < 1e-9
            assert np.linalg.norm(p[-1] - plant.state.B_base[i]) < 1e-9
            d = (p[1] - p[0]) / np.linalg.norm(p[1] - p[0])  # leaves A along -u_A
            assert float(d @ plant.state.u_A_base[i]) == pytest.approx(-1.0, abs=1e-6)
    cat = CatenaryPlant(cogiro, T, H)
    par = ModelPlant(cogiro, T, H)
    mid = [np.linalg.norm(a[100] - b[100]) for a, b in
           zip(cat.cable_polylines(200), par.cable_polylines(200), strict=True)]
    assert max(mid) > 1e-4  # the elastic catenary is not the parabola


def test_predict_across_delay_applies_the_twists_sent() -> None:
    T = np.eye(4)
    tw = [np.array([0.1, 0, 0, 0, 0, 0.05]), np.array([0, 0.2, 0, 0.01, 0, 0])]
    out = predict_across_delay(T, tw, 0.1)
    ref = integrate_twist(integrate_twist(T, tw[0], 0.1), tw[1], 0.1)
    assert np.allclose(out, ref)
    assert np.allclose(predict_across_delay(T, [], 0.1), T)


def test_default_sensor_is_the_noise_model_and_latency_still_converges(
        cogiro: RobotModel) -> None:
    a = run(replace(FAST, duration_s=5.0, noise=NoiseModel()), cogiro)
    b = run(replace(FAST, duration_s=5.0, noise=NoiseModel()), cogiro,
            NoisySensor(NoiseModel(), 0))
    assert np.array_equal(a.history["p_true_m"], b.history["p_true_m"])
    lat = run(replace(FAST, latency_periods=2), cogiro)
    s = lat.summary
    assert s["status"] == "completed"
    assert s["final_translation_error_mm"] < 0.5  # 0.2 s later start than FAST's 0.1 mm
    # the first two periods wait for the first image, and the log says so
    assert lat.history["t_s"][0] == pytest.approx(0.2)
    assert np.allclose(lat.history["t_s"] - lat.history["t_capture_s"], 0.2)
    assert s["events"][0]["event"].startswith("waiting for the first measurement")
    assert s["events"][0]["periods"] == 2


def test_latency_without_prediction_would_be_worse(cogiro: RobotModel) -> None:
    """The controller's pose is the delayed measurement carried to now: with the prediction
    the path and the error match the no-latency run closely."""
    ref = run(FAST, cogiro)
    lat = run(replace(FAST, latency_periods=3), cogiro)
    dev_ref = ref.summary["path_deviation_m"]
    dev_lat = lat.summary["path_deviation_m"]
    assert abs(dev_lat - dev_ref) < 0.2 * dev_ref + 1e-3
    # the controller's pose at step j equals the true one (noise-free, model plant)
    err = np.linalg.norm(lat.history["p_ctrl_m"] - lat.history["p_true_m"], axis=1)
    assert np.max(err[5:]) < 5e-3


def test_missing_tangents_come_from_the_model_and_are_logged(cogiro: RobotModel) -> None:
    res = run(replace(FAST, duration_s=6.0), cogiro, DropTangents([2, 5], 1.0, 3.0))
    s = res.summary
    assert s["status"] == "completed"
    n = res.history["n_tangents_model"]
    t = res.history["t_s"]
    assert np.all(n[(t >= 1.0) & (t < 3.0)] == 2)
    assert np.all(n[(t < 1.0) | (t >= 3.0)] == 0)
    ev = [e for e in s["events"] if "tangent from the model" in e["event"]]
    assert len(ev) == 1
    assert "3 (camera lost)" in ev[0]["event"] and "6 (camera lost)" in ev[0]["event"]
    assert ev[0]["t_start_s"] == pytest.approx(1.0)
    assert ev[0]["t_end_s"] == pytest.approx(3.0)
    assert ev[0]["periods"] == 20
    assert np.all(np.isfinite(res.history["qdot_rad_per_s"]))


@pytest.mark.parametrize("estimator,max_lost", [("none", 0), ("smoother", 3)])
def test_pose_lost_stops_the_winches_within_one_period(
        cogiro: RobotModel, estimator: str, max_lost: int) -> None:
    cfg = replace(FAST, duration_s=5.0, latency_periods=1, estimator=estimator,  # type: ignore[arg-type]
                  max_lost_measurements=max_lost)
    res = run(cfg, cogiro, LosePose(2.0))
    s = res.summary
    assert s["status"] == "measurement_invalid"
    assert "every pose camera lost" in s["message"]
    # captured at 2.0 s, known at 2.1 s (latency): the winches stop at that step, or after
    # max_lost predicted periods with the smoother
    assert res.history["t_s"][-1] == pytest.approx(2.0 + 0.1 * max_lost, abs=1e-9)
    assert s["time_s"] == pytest.approx(2.1 + 0.1 * max_lost, abs=1e-9)
    lo, hi = cogiro.tension_limits_N
    assert lo <= s["tension_min_N"] and s["tension_max_N"] <= hi
    for key in ("p_true_m", "p_ctrl_m", "qdot_rad_per_s"):
        assert np.all(np.isfinite(res.history[key]))
    assert any(e["event"].startswith("run stopped") for e in s["events"])


def test_event_log_merges_consecutive_readings() -> None:
    log = EventLog()
    log.update(0.0, ["a"])
    log.update(0.1, ["a", "b"])
    log.update(0.2, ["b"])
    log.update(0.3, [])
    log.update(0.4, ["a"])
    log.close(0.5)
    assert [(e["event"], e["t_start_s"], e["t_end_s"], e["periods"]) for e in log.events] == [
        ("a", 0.0, 0.2, 2), ("b", 0.1, 0.3, 2), ("a", 0.4, 0.5, 1)]
