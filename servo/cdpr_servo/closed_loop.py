"""Closed-loop simulation of the 3D-pose visual servo on the parabolic plant (paper §V).

One control period ``T`` (zero-order hold):

1. the sensor (:class:`cdpr_servo.sensor.Sensor`) reads the true state: by default the
   paper's noise model (pose noise, tangents ``u_A`` rotated by up to 0.2°, tensions with 1 %
   noise, :mod:`cdpr_servo.measurement_noise`); with ``cdpr servo sim --measure render`` the
   rendered cameras and the project's perception (``cdpr_datasets.rendered_sensor``). The
   reading captured ``latency_periods`` ago is the one used; missing tangents come from the
   model (:func:`complete_tangents`);
2. the estimator (``"none"``: the raw measured pose; ``"smoother"``: the GTSAM fixed-lag
   smoother of :mod:`cdpr_servo.estimator`) gives the pose the controller uses;
3. ``D̂_a`` from that pose and the *measured* tangents and tensions (``"sagging"``, eqs. 8–34)
   or from the pose only (``"massless"``, ref. [11]);
4. the PBVS law (eqs. 35–37) gives the twist and ``q̇ = (1/r_c) D̂_a D_t τ``;
5. the plant (:class:`cdpr_servo.plant.ModelPlant`) holds ``q̇`` for ``T`` seconds.

A non-finite measurement, a model that cannot be formed (slack, vertical cable) or a cable
leaving its tension limits stops the run safely: the winches stop, the status and message say
why, and the history up to that step is kept.

Final error
-----------
The **true** pose error at the end of the run (``t = duration_s``), after the platform has
held at the goal for ``holding_time_s`` = duration minus the time the noise-free servo needs
to come within 1 mm of the goal: ``|t_true − t*|`` (m) and the angle of ``R_true^T R*`` (rad).
It is neither a mean over the last steps nor the measured error.
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections import deque
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np
from scipy.spatial.transform import Rotation

from cdpr_core.atomic_io import atomic_path, write_text_atomic
from cdpr_core.geometry import move_by_twist, rotation_translation_error
from cdpr_core.progress import progress_bar
from cdpr_core.types import FloatArray
from cdpr_perception.measurement import Measurement
from cdpr_servo.cable_parabolic import CableModelError, tangents_from_tensions
from cdpr_servo.estimator import PoseSmoother, SmootherOptions
from cdpr_servo.kinematics import (
    KinematicBlocks,
    KinematicsError,
    kinematic_blocks,
    massless_jacobian,
    pinv_ds_solver,
)
from cdpr_servo.measurement_noise import NoiseModel, NoisySensor
from cdpr_servo.pbvs import PBVSOptions, ServoInputError, servo_twist, winch_rates
from cdpr_servo.plant import ModelPlant, PlantLimitError
from cdpr_servo.plant_catenary import CatenaryPlant
from cdpr_servo.robot import RobotModel, euler_xyz_deg_to_rotvec, load_robot
from cdpr_servo.sensor import Sensor, SensorReading, TrueState
from cdpr_servo.statics import InfeasiblePoseError, tension_distribution

TABLE3_GAIN = 0.22
"""λ of the Table III settings, 1/s (see docs/servo.md: sets the noise floor with T)."""

TABLE3_PERIOD_S = 0.1
"""Control period of the Table III settings, s (10 Hz camera rate)."""

TABLE3_DURATION_S = 400.0
"""Run length of the Table III settings, s: ~30 s to converge, then holding at the goal."""

TABLE3_TENSION_GAIN = 1.0
"""Gain of the internal-force loop in the Table III settings, 1/s (0 = the paper's law alone,
whose tensions drift to slack under the paper's noise: see docs/servo.md)."""


@dataclass(frozen=True)
class SimConfig:
    """A closed-loop run (SI; task-frame poses as in the paper; Table III defaults).

    Attributes
    ----------
    robot : preset name or robot.yaml path.
    initial_position_task_m, initial_euler_xyz_deg : start pose in the paper's task frame.
    desired_position_task_m, desired_euler_xyz_deg : goal pose in the task frame.
    period_s, duration_s : control period and run length.
    control_law : ``"sagging"`` (D_a of the paper) or ``"massless"`` (ref. [11]).
    estimator : ``"none"`` (raw measured pose) or ``"smoother"`` (GTSAM fixed-lag smoother).
    noise : the sensor noise; ``NoiseModel.none()`` for a noise-free run.
    seed : seed of the noise generator.
    tension_method : initial tension distribution (``statics.tension_distribution``).
    plant : ``"model"`` (parabolic inextensible, :class:`~cdpr_servo.plant.ModelPlant`) or
        ``"catenary"`` (elastic catenary cables, :class:`~cdpr_servo.plant_catenary.CatenaryPlant`:
        the controller's model is then only an approximation of the plant).
    moving_weight : D̂_a with the turning weight moment (kinematics docstring).
    integrator : plant predictor (``"euler"`` | ``"rk4"``).
    pbvs : control-law options (gain, feature, saturations, ...).
    smoother : estimator options.
    max_lost_measurements : consecutive invalid measurements tolerated with the smoother
        (it predicts through them); 0 stops at the first one (always with ``estimator="none"``).
    tension_gain_per_s : gain k_f of the internal-force loop (0 = off, the paper's law alone):
        ``l̇ += N4 ∘ k_f P (ϑ_ref − ϑ̂)`` with P the projector onto the null space of D_ϑ, so it
        changes the tensions without moving the platform (to first order); ``ϑ̂`` from the
        measured tangents and tensions (eq. 39), ``ϑ_ref`` the ``tension_method`` distribution
        at the controller's pose, refreshed every ``tension_ref_period_s``.
    latency_periods : periods between a frame's capture and the command that uses it (0: the
        reading of the current state, the paper's simulation; 1: the image taken at ``t`` is
        processed and used at ``t + T``, as on a real site).
    """

    robot: str = "cogiro"
    initial_position_task_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    initial_euler_xyz_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    desired_position_task_m: tuple[float, float, float] = (2.0, 1.0, 1.0)
    desired_euler_xyz_deg: tuple[float, float, float] = (0.0, 10.0, 20.0)
    period_s: float = TABLE3_PERIOD_S
    duration_s: float = TABLE3_DURATION_S
    control_law: Literal["sagging", "massless"] = "sagging"
    estimator: Literal["none", "smoother"] = "none"
    noise: NoiseModel = field(default_factory=NoiseModel)
    seed: int = 0
    tension_method: Literal["min_norm", "centroid"] = "centroid"
    moving_weight: bool = True
    integrator: Literal["euler", "rk4"] = "euler"
    pbvs: PBVSOptions = field(default_factory=lambda: PBVSOptions(gain=TABLE3_GAIN))
    smoother: SmootherOptions = field(default_factory=SmootherOptions)
    max_lost_measurements: int = 0
    tension_gain_per_s: float = TABLE3_TENSION_GAIN
    tension_ref_period_s: float = 1.0
    plant: Literal["model", "catenary"] = "model"
    latency_periods: int = 0


@dataclass
class SimResult:
    """History (arrays over n steps) and summary of one closed-loop run.

    History arrays: ``t_s`` (n,), ``s`` (n, 6), ``twist_f`` (n, 6) sent, ``twist_true`` (n, 6),
    ``qdot_rad_per_s`` (n, k), ``tension_A_N`` (n, k) true, ``tension_B_N`` (n, k) true,
    ``cond_D_a`` (n,), ``p_true_m`` / ``p_meas_m`` / ``p_ctrl_m`` (n, 3) positions of E,
    ``rotvec_true`` / ``rotvec_meas`` / ``rotvec_ctrl`` (n, 3), ``err_t_true_m`` (n,),
    ``err_r_true_rad`` (n,), all base frame, SI. Row j is the state when command j is computed.
    """

    config: SimConfig
    history: dict[str, FloatArray]
    summary: dict[str, Any]


def _pose_errors(T: FloatArray, T_goal: FloatArray) -> tuple[float, float]:
    rot_rad, trans_m = rotation_translation_error(T, T_goal)
    return trans_m, rot_rad


def path_deviation_m(p: FloatArray, start: FloatArray, goal: FloatArray) -> float:
    """Largest distance (m) of the points ``p`` (n, 3) from the segment start→goal."""
    d = goal - start
    if float(d @ d) < 1e-18:
        return float(np.max(np.linalg.norm(p - start, axis=1)))
    s = np.clip((p - start) @ d / float(d @ d), 0.0, 1.0)
    return float(np.max(np.linalg.norm(p - start - np.outer(s, d), axis=1)))


def task_poses(robot: RobotModel, cfg: SimConfig) -> tuple[FloatArray, FloatArray]:
    """Initial and desired ``T_base_platform`` of the configured task."""
    T0 = robot.task_pose(
        cfg.initial_position_task_m, euler_xyz_deg_to_rotvec(cfg.initial_euler_xyz_deg)
    )
    T1 = robot.task_pose(
        cfg.desired_position_task_m, euler_xyz_deg_to_rotvec(cfg.desired_euler_xyz_deg)
    )
    return T0, T1


def run(cfg: SimConfig, robot: RobotModel | None = None, sensor: Sensor | None = None
        ) -> SimResult:
    """Simulate one closed-loop run.

    ``sensor``: what the controller reads the plant through (:class:`~cdpr_servo.sensor.Sensor`;
    default the paper's noise model ``NoisySensor(cfg.noise, cfg.seed)``). The reading of the
    frame captured at step ``c`` is used at step ``c + cfg.latency_periods``; the pose it
    gives (raw or smoothed at the capture time) is carried to the present with the twists sent
    since (:func:`predict_across_delay`). A cable without a measured tangent gets the model's
    tangent at the controller's pose and the measured tension (``tangents_from_tensions``);
    the history counts them (``n_tangents_model``) and the run's ``events`` say so.

    A run that has to stop (invalid measurement, model error, tension limit) returns with its
    ``summary["status"]`` and ``["message"]`` saying why; only an invalid start raises.

    Raises
    ------
    InfeasiblePoseError
        No tension distribution holds the platform at the initial pose.
    PlantLimitError
        The initial tensions are already outside the limits.
    """
    robot = robot or load_robot(cfg.robot)
    if cfg.latency_periods < 0:
        raise ValueError("latency_periods must be >= 0")
    T0, T_goal = task_poses(robot, cfg)
    T_e_m = robot.T_platform_target_matrix
    T_f_mstar = T_goal @ T_e_m
    H0 = tension_distribution(robot, T0, method=cfg.tension_method)
    plant: ModelPlant | CatenaryPlant
    if cfg.plant == "catenary":
        plant = CatenaryPlant(robot, T0, H0)
    else:
        plant = ModelPlant(robot, T0, H0, integrator=cfg.integrator)
    sensor = sensor if sensor is not None else NoisySensor(cfg.noise, cfg.seed)
    smoother = PoseSmoother(cfg.smoother) if cfg.estimator == "smoother" else None
    n_steps = min(int(round(cfg.duration_s / cfg.period_s)), cfg.pbvs.max_iterations)
    keys6 = ("s", "twist_f", "twist_true")
    keys3 = ("p_true_m", "p_meas_m", "p_ctrl_m", "rotvec_true", "rotvec_meas", "rotvec_ctrl")
    hist: dict[str, list[Any]] = {
        key: []
        for key in (
            "t_s",
            *keys6,
            "qdot_rad_per_s",
            "tension_A_N",
            "tension_B_N",
            "cond_D_a",
            *keys3,
            "err_t_true_m",
            "err_r_true_rad",
            "t_capture_s",
            "n_tangents_model",
            *(f"cpu_{k}_s" for k in LOOP_STAGES),
        )
    }
    sensor_rows: list[dict[str, float]] = []
    log = EventLog()
    status, message = "completed", ""
    sent: list[FloatArray] = []  # twist sent at each step (zeros while holding)
    pending: deque[tuple[int, SensorReading]] = deque()
    twist_true = np.zeros(6)
    lost = 0
    T_est: FloatArray | None = None
    converged_step: int | None = None
    H_ref: FloatArray | None = None
    t_ref = 0.0
    wall0 = time.perf_counter()
    T = cfg.period_s
    j = 0

    def hold(t: float) -> bool:
        """Winches at rest for one period; False when the plant stops the run."""
        nonlocal status, message
        sent.append(np.zeros(6))
        try:
            plant.step(np.zeros(robot.n_cables), T)
        except PlantLimitError as exc:
            status, message = "tension_limit", str(exc)
            return False
        return True

    for j in range(n_steps):
        t = j * T
        st = plant.state
        T_true = plant.T.copy()
        c0 = time.thread_time()
        truth = TrueState(t, T_true, st, twist_true.copy(), plant.cable_polylines)
        pending.append((j, sensor.read(truth)))
        cpu_sensor = time.thread_time() - c0
        if pending[0][0] > j - cfg.latency_periods:  # the first image is still in processing
            log.update(t, ["waiting for the first measurement (latency)"])
            if not hold(t):
                break
            continue
        c, reading = pending.popleft()
        tc = c * T
        meas = reading.measurement
        events = list(reading.events)
        c0 = time.thread_time()
        tw_c = sent[c - 1] if c >= 1 else np.zeros(6)
        if not meas.pose_valid or not np.all(np.isfinite(reading.tension_A_N)):
            lost += 1
            if smoother is None or lost > cfg.max_lost_measurements:
                log.update(t, events)
                status = "measurement_invalid"
                message = (f"invalid (non-finite or missing) measurement at t = {t:.2f} s "
                           f"(captured at {tc:.2f} s): winches stopped"
                           + (f"; {invalid_reason(reading)}" if invalid_reason(reading) else ""))
                break
            if T_est is None:  # no estimate yet: winches hold until a pose arrives
                log.update(t, [*events, "no pose yet: winches hold"])
                if not hold(t):
                    break
                continue
            events.append("no pose: the smoother predicts")
            T_est = smoother.update(tc, None, tw_c, T)
            u_meas = meas.u_A_base_array() if meas.cables else None
        else:
            lost = 0
            assert meas.T_base_platform is not None
            if smoother is not None:
                T_est = smoother.update(tc, meas, tw_c, T)
            else:
                T_est = meas.T_base_platform
            u_meas = meas.u_A_base_array()
        T_ctrl = predict_across_delay(T_est, sent[c:j], T)
        cpu_smoother = time.thread_time() - c0
        c0 = time.thread_time()
        n_model = 0
        try:
            blocks = None
            if cfg.control_law == "sagging" or cfg.tension_gain_per_s > 0:
                u_use, n_model, note = complete_tangents(robot, T_ctrl, u_meas, meas,
                                                         reading.tension_A_N)
                if note:
                    events.append(note)
                blocks = kinematic_blocks(
                    robot, T_ctrl, u_use, reading.tension_A_N, moving_weight=cfg.moving_weight
                )
            if cfg.control_law == "massless":
                D_a = massless_jacobian(robot, T_ctrl)
            else:
                assert blocks is not None
                D_s = pinv_ds_solver(blocks.W_theta, blocks.W_tau)
                D_a = blocks.J_l_tau + blocks.N4[:, None] * D_s  # = sagging_jacobian
            ldot_extra = None
            if cfg.tension_gain_per_s > 0:
                assert blocks is not None
                if H_ref is None or t >= t_ref + cfg.tension_ref_period_s - 1e-9:
                    try:
                        H_ref = tension_distribution(robot, T_ctrl, method=cfg.tension_method)
                        t_ref = t
                    except InfeasiblePoseError:
                        H_ref = H_ref if H_ref is not None else blocks.theta_bx_N
                ldot_extra = internal_force_rates(blocks, H_ref, cfg.tension_gain_per_s)
            cmd = servo_twist(T_ctrl @ T_e_m, T_f_mstar, T_e_m, cfg.pbvs)
            cmd = winch_rates(cmd, D_a, robot.drum_radius_m, cfg.pbvs, ldot_extra)
        except (KinematicsError, CableModelError, ServoInputError) as exc:
            log.update(t, events)
            status, message = "model_error", f"servo stopped at t = {t:.2f} s: {exc}"
            break
        log.update(t, events)
        cpu_da = time.thread_time() - c0
        if cmd.converged and converged_step is None:
            converged_step = j
        e_t, e_r = _pose_errors(plant.T, T_goal)
        hist["t_s"].append(t)
        hist["t_capture_s"].append(tc)
        hist["n_tangents_model"].append(n_model)
        hist["s"].append(cmd.s)
        hist["twist_f"].append(cmd.twist_f)
        hist["qdot_rad_per_s"].append(cmd.qdot_rad_per_s)
        hist["tension_A_N"].append(st.tension_A_N)
        hist["tension_B_N"].append(st.tension_B_N)
        hist["cond_D_a"].append(float(np.linalg.cond(D_a)))
        for name, Tn in (("true", plant.T), ("meas", meas.T_base_platform), ("ctrl", T_ctrl)):
            Tn = np.full((4, 4), np.nan) if Tn is None else Tn
            hist[f"p_{name}_m"].append(Tn[:3, 3].copy())
            hist[f"rotvec_{name}"].append(
                Rotation.from_matrix(Tn[:3, :3]).as_rotvec()
                if np.all(np.isfinite(Tn))
                else np.full(3, np.nan)
            )
        hist["err_t_true_m"].append(e_t)
        hist["err_r_true_rad"].append(e_r)
        sensor_rows.append(dict(reading.figures))
        c0 = time.thread_time()
        try:
            info = plant.step(cmd.qdot_rad_per_s, cfg.period_s)
        except PlantLimitError as exc:
            hist["twist_true"].append(np.full(6, np.nan))
            for k, v in zip(LOOP_STAGES, (cpu_sensor, cpu_smoother, cpu_da,
                                          time.thread_time() - c0), strict=True):
                hist[f"cpu_{k}_s"].append(v)
            status, message = "tension_limit", str(exc)
            break
        for k, v in zip(LOOP_STAGES, (cpu_sensor, cpu_smoother, cpu_da,
                                      time.thread_time() - c0), strict=True):
            hist[f"cpu_{k}_s"].append(v)
        hist["twist_true"].append(info.twist_true)
        twist_true = info.twist_true
        sent.append(np.asarray(cmd.twist_f, dtype=float))
    wall = time.perf_counter() - wall0
    log.close(n_steps * T if status == "completed" else j * T)
    if status != "completed":
        log.add(j * T, f"run stopped ({status}): {message}")
    history = {key: np.asarray(v, dtype=float) for key, v in hist.items()}
    if history["t_s"].size == 0:
        for key in hist:
            history[key] = np.zeros((0,))
    for key in sorted({k for row in sensor_rows for k in row}):
        history[f"sensor_{key}"] = np.array([row.get(key, np.nan) for row in sensor_rows],
                                            dtype=float)
    e_t, e_r = _pose_errors(plant.T, T_goal)
    tens = np.concatenate([plant.state.tension_A_N, plant.state.tension_B_N])
    steps = int(history["t_s"].size)
    summary: dict[str, Any] = {
        "status": status,
        "message": message,
        "steps": steps,
        "time_s": plant.time_s,
        "final_translation_error_m": e_t,
        "final_rotation_error_rad": e_r,
        "final_translation_error_mm": 1e3 * e_t,
        "final_rotation_error_deg": math.degrees(e_r),
        "converged": bool(status == "completed" and _within_noise(e_t, e_r, cfg)),
        "feature_converged_step": converged_step,
        "tension_min_N": plant.tension_min_N,
        "tension_max_N": plant.tension_max_N,
        "final_tension_min_N": float(np.min(tens)),
        "final_tension_max_N": float(np.max(tens)),
        "path_deviation_m": path_deviation_m(
            np.vstack([history["p_true_m"].reshape(-1, 3), plant.T[:3, 3]]),
            T0[:3, 3],
            T_goal[:3, 3],
        ),
        "gain": cfg.pbvs.gain,
        "period_s": cfg.period_s,
        "duration_s": cfg.duration_s,
        "seed": cfg.seed,
        "estimator": cfg.estimator,
        "control_law": cfg.control_law,
        "latency_periods": cfg.latency_periods,
        "tangents_from_model_steps": int(np.count_nonzero(history["n_tangents_model"])),
        "events": log.events,
        "wall_time_s": wall,
        "wall_time_per_step_ms": 1e3 * wall / max(steps, 1),
    }
    return SimResult(cfg, history, summary)


LOOP_STAGES = ("sensor", "smoother", "D_a", "plant")
"""The loop's own stages timed per period (thread CPU, ``cpu_<stage>_s`` in the history);
a sensor may report its own stages in its figures (``sensor_cpu_<stage>_s``)."""


def predict_across_delay(T_est: FloatArray, twists: list[FloatArray], period_s: float
                         ) -> FloatArray:
    """Carry the pose estimated at a frame's capture time to now: the twists (6,) sent over
    each period since (base frame, as the smoother's motion model) applied in turn."""
    out = np.asarray(T_est, dtype=float)
    for tw in twists:
        out = move_by_twist(out, tw, period_s)
    return out


def complete_tangents(robot: RobotModel, T_ctrl: FloatArray, u_meas: FloatArray | None,
                      meas: Measurement, tension_A_N: FloatArray
                      ) -> tuple[FloatArray, int, str]:
    """The measured tangents (k, 3), with the model's tangent (parabolic model at the
    controller's pose and the measured tension, ``tangents_from_tensions``) for every cable
    perception did not measure; returns them, how many came from the model, and the note to
    log ('' when none).

    Raises
    ------
    CableModelError
        The model cannot give a missing tangent (non-finite tension, vertical cable).
    """
    k = robot.n_cables
    u = np.full((k, 3), np.nan) if u_meas is None else np.array(u_meas, dtype=float)
    missing = np.flatnonzero(~np.all(np.isfinite(u), axis=1))
    if missing.size == 0:
        return u, 0, ""
    u_model = tangents_from_tensions(robot, T_ctrl, tension_A_N)
    u[missing] = u_model[missing]
    why = []
    for i in missing:
        reason = meas.cables[i].reason if i < len(meas.cables) else "not measured"
        why.append(f"{i + 1} ({reason or 'not measured'})")
    return u, int(missing.size), "tangent from the model for cable " + ", ".join(why)


def invalid_reason(reading: SensorReading) -> str:
    """Why a reading has no pose: its events (those about the pose, not the cables) or else
    the cameras' messages, '' if unknown."""
    parts = [e for e in dict.fromkeys(reading.events) if not e.startswith("cable ")]
    if not parts:
        parts = [f"{d.camera}: {d.message}" for d in reading.measurement.cameras if d.message]
    if not np.all(np.isfinite(reading.tension_A_N)):
        parts.append("non-finite tension reading")
    return "; ".join(parts)


class EventLog:
    """What happened during a run, as intervals: an event text present in consecutive
    readings is one entry ``{"t_start_s", "t_end_s", "periods", "event"}``; ``t_end_s`` is
    None while it lasts (closed at the end of the run)."""

    def __init__(self) -> None:
        self.events: list[dict[str, Any]] = []
        self._open: dict[str, dict[str, Any]] = {}

    def add(self, t_s: float, text: str) -> None:
        """A one-off event."""
        self.events.append({"t_start_s": t_s, "t_end_s": t_s, "periods": 1, "event": text})

    def update(self, t_s: float, texts: list[str]) -> None:
        """The events present at ``t_s``: new ones open, absent ones close."""
        now = set(texts)
        for text in list(self._open):
            if text not in now:
                self._open.pop(text)["t_end_s"] = t_s
        for text in dict.fromkeys(texts):
            if text in self._open:
                self._open[text]["periods"] += 1
            else:
                ev = {"t_start_s": t_s, "t_end_s": None, "periods": 1, "event": text}
                self._open[text] = ev
                self.events.append(ev)

    def close(self, t_s: float) -> None:
        """Close every open event at ``t_s``."""
        for ev in self._open.values():
            ev["t_end_s"] = t_s
        self._open = {}


def internal_force_rates(blocks: KinematicBlocks, H_ref: FloatArray, gain: float) -> FloatArray:
    """Length rates (k,) m/s of the internal-force loop: ``N4 ∘ gain P (H_ref − Ĥ)``.

    ``P`` projects onto the null space of ``D_ϑ`` (``blocks.W_theta``, 6 × k): tension changes
    in it keep the wrench balance, so the platform does not move to first order.
    """
    _, sv, Vt = np.linalg.svd(blocks.W_theta)
    rank = int(np.sum(sv > sv[0] * 1e-10))
    N = Vt[rank:].T
    dH = N @ (N.T @ (np.asarray(H_ref, dtype=float) - blocks.theta_bx_N))
    return np.asarray(blocks.N4 * gain * dH)


def nominal_convergence_time_s(
    cfg: SimConfig, tol_m: float = 1e-3, max_duration_s: float = 150.0
) -> float:
    """Time (s) the noise-free run of ``cfg`` needs to stay within ``tol_m`` of the goal.

    The noise-free run lasts ``min(cfg.duration_s, max_duration_s)``; ``inf`` when it does
    not get there.
    """
    dur = min(cfg.duration_s, max_duration_s)
    res = run(replace(cfg, noise=NoiseModel.none(), estimator="none", duration_s=dur))
    e = res.history["err_t_true_m"]
    outside = np.flatnonzero(e >= tol_m)
    if outside.size == 0:
        return 0.0
    if outside[-1] + 1 >= e.size:
        return float("inf")
    return float(res.history["t_s"][outside[-1] + 1])


def _within_noise(e_t: float, e_r: float, cfg: SimConfig) -> bool:
    """Converged: the true final error is within the sensor noise amplitude (or 1 mm/0.01°)."""
    tol_t = max(cfg.noise.translation_max_m, 1e-3)
    tol_r = max(cfg.noise.rotation_max_rad, math.radians(0.01))
    return e_t < tol_t and e_r < tol_r


def run_seeds(cfg: SimConfig, seeds: list[int], progress: bool = False) -> dict[str, Any]:
    """Run ``cfg`` for each seed; return Table III statistics and per-run summaries."""
    robot = load_robot(cfg.robot)
    runs = []
    for s in progress_bar(seeds, desc=f"servo sim ({cfg.estimator})", enabled=progress):
        runs.append(run(replace(cfg, seed=int(s)), robot).summary)
    return table3_statistics(cfg, runs)


def table3_statistics(cfg: SimConfig, runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean/std (over runs) of the final errors, with the settings: the CLI's JSON object."""
    et = np.array([r["final_translation_error_mm"] for r in runs])
    er = np.array([r["final_rotation_error_deg"] for r in runs])
    return {
        "final_translation_error_mm_mean": float(np.mean(et)),
        "final_translation_error_mm_std": float(np.std(et, ddof=1)) if et.size > 1 else 0.0,
        "final_rotation_error_deg_mean": float(np.mean(er)),
        "final_rotation_error_deg_std": float(np.std(er, ddof=1)) if er.size > 1 else 0.0,
        "converged_runs": int(sum(r["converged"] for r in runs)),
        "runs": len(runs),
        "steps": int(max(r["steps"] for r in runs)),
        "gain": cfg.pbvs.gain,
        "period_s": cfg.period_s,
        "duration_s": cfg.duration_s,
        "tension_min_N": float(min(r["tension_min_N"] for r in runs)),
        "tension_max_N": float(max(r["tension_max_N"] for r in runs)),
        "estimator": cfg.estimator,
        "control_law": cfg.control_law,
        "robot": cfg.robot,
        "seeds": [int(r["seed"]) for r in runs],
        "statuses": [r["status"] for r in runs],
        "path_deviation_mm_mean": float(1e3 * np.mean([r["path_deviation_m"] for r in runs])),
        "wall_time_per_step_ms": float(np.mean([r["wall_time_per_step_ms"] for r in runs])),
    }


def save_result(result: SimResult, out_dir: Path, stem: str = "run") -> list[Path]:
    """Write ``<stem>_history.npz``, ``<stem>_history.csv`` and ``<stem>_summary.json``."""
    out_dir = Path(out_dir)
    h = result.history
    npz = out_dir / f"{stem}_history.npz"

    def write_npz(p: Path) -> None:
        with open(p, "wb") as fh:
            np.savez_compressed(fh, **h)  # type: ignore[arg-type]

    with atomic_path(npz) as tmp:
        write_npz(tmp)
    cols: list[tuple[str, FloatArray]] = []
    for key, arr in h.items():
        a = arr.reshape(arr.shape[0], -1) if arr.ndim > 1 else arr[:, None]
        if a.shape[0] != h["t_s"].shape[0]:
            continue
        for c in range(a.shape[1]):
            cols.append((key if a.shape[1] == 1 else f"{key}_{c}", a[:, c]))

    def write_csv(p: Path) -> None:
        with open(p, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow([c[0] for c in cols])
            for row in zip(*(c[1] for c in cols), strict=True):
                w.writerow([f"{v:.9g}" for v in row])

    csv_path = out_dir / f"{stem}_history.csv"
    with atomic_path(csv_path) as tmp:
        write_csv(tmp)
    js = out_dir / f"{stem}_summary.json"
    payload = {"summary": result.summary, "config": _config_dict(result.config)}
    write_text_atomic(js, json.dumps(payload, indent=2))
    return [npz, csv_path, js]


def _config_dict(cfg: SimConfig) -> dict[str, Any]:
    d = asdict(cfg)
    return json.loads(json.dumps(d, default=str))


def run_demo(
    out_dir: Path, seeds: int = 3, duration_s: float = TABLE3_DURATION_S
) -> dict[str, Any]:
    """The embedded default for ``cdpr demo``: CoGiRo Table III task, both estimators.

    Runs the paper's law with the raw noisy pose and with the smoother for ``seeds`` seeds,
    writes the plots of seed 0 of each, the histories, and ``summary.json`` into ``out_dir``;
    returns the summary dict.
    """
    from cdpr_servo import plots

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    robot = load_robot("cogiro")
    summary: dict[str, Any] = {}
    for est in ("none", "smoother"):
        cfg = SimConfig(estimator=est, duration_s=duration_s)  # type: ignore[arg-type]
        runs = []
        for s in range(seeds):
            res = run(replace(cfg, seed=s), robot)
            runs.append(res.summary)
            if s == 0:
                save_result(res, out_dir, f"{est}_seed0")
                plots.plot_run(res, out_dir, f"{est}_seed0")
        summary[est] = table3_statistics(cfg, runs)
    path = out_dir / "summary.json"
    write_text_atomic(path, json.dumps(summary, indent=2))
    return summary
