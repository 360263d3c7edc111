"""``measure: render`` in a sweep: one run of the servo with vision in the loop.

The run is what ``cdpr servo sim --measure render`` does for one seed: the site's 12 cameras
rendered at the plant's true state every control period
(:class:`~cdpr_datasets.rendered_sensor.RenderedSensor`), the project's perception on the
images (true rig), its pose and tangents fed to the control law one period late (latency 1
by default). The render parameters of a sweep (:data:`RENDER_PARAMETERS`) are the
``--measure render`` options of ``servo sim``.

A run's summary is the servo's (``status``, final errors ...) plus perception's figures over
the run's readings (:func:`perception_summary`): ``perception_pose_err_mm``,
``perception_pose_err_deg``, ``perception_tangent_err_deg`` (means over the readings with a
pose / tangent; None when there was none), ``perception_pose_rate`` (readings with a pose /
control periods) and ``cpu_render_s_per_period`` (thread CPU of the rendering; a timing, so
it changes from run to run: list it in ``figures`` only when the table need not be
byte-identical across machines).

The cameras' ray maps and static layers are memoised per worker process
(:mod:`cdpr_datasets.render`), so only the first run of a resolution in a worker pays their
set-up (~6 s of CPU at quarter resolution); the following runs build their sensor in ~0.2 s.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

RENDER_PARAMETERS: dict[str, type] = {
    "resolution_scale": float,
    "render_noise": str,
    "latency_periods": int,
    "roi_margin_px": float,
    "max_lost": int,
}
"""Sweep parameters of ``measure: render``: cameras at ``resolution_scale`` of the site's
resolution (default 0.5), the renderer's noise preset (``render_noise``: clean | ideal |
nominal | harsh; default ideal, as the loop's), ``latency_periods`` between capture and use
(default 1), ROI rendering with ``roi_margin_px`` (default: full frames), readings without a
pose the smoother predicts through (``max_lost``, default 5 with the smoother, else 0)."""

RENDER_DEFAULTS: dict[str, Any] = {"resolution_scale": 0.5, "render_noise": "ideal",
                                   "latency_periods": 1, "roi_margin_px": None}  # fmt: skip


def _mean(h: dict[str, Any], key: str) -> float | None:
    v = np.asarray(h.get(key, np.zeros(0)), dtype=float)
    v = v[np.isfinite(v)]
    return float(np.mean(v)) if v.size else None


def perception_summary(history: dict[str, Any]) -> dict[str, Any]:
    """Perception's figures over one run's readings (module docstring)."""
    n = int(np.asarray(history["t_s"]).size)
    pose = np.asarray(history.get("sensor_pose_err_mm", np.zeros(0)), dtype=float)
    return {"perception_pose_err_mm": _mean(history, "sensor_pose_err_mm"),
            "perception_pose_err_deg": _mean(history, "sensor_pose_err_deg"),
            "perception_tangent_err_deg": _mean(history, "sensor_tangent_err_deg_mean"),
            "perception_pose_rate": int(np.count_nonzero(np.isfinite(pose))) / n if n else None,
            "cpu_render_s_per_period": _mean(history, "sensor_cpu_render_s")}  # fmt: skip


def render_run(params: dict[str, Any], seed: int) -> dict[str, Any]:
    """One run of the servo with rendered cameras and perception; its summary.

    ``params``: the run's sweep parameters (servo ones as in
    :func:`cdpr_datasets.sweep.sim_config`, render ones :data:`RENDER_PARAMETERS`).

    Raises
    ------
    ValueError
        A robot without a rendered site, a resolution outside [0.02, 1], an unknown noise
        preset (the sweep records the run as failed with the message).
    """
    from cdpr_datasets.rendered_sensor import RenderedSensorConfig, site_rendered_sensor
    from cdpr_datasets.sweep import sim_config
    from cdpr_perception.frame_processor import ProcessorConfig
    from cdpr_servo.closed_loop import run, task_poses
    from cdpr_servo.sim_tasks import worker_robot

    p = {**RENDER_DEFAULTS, **params}
    cfg = sim_config(params, "render", seed)
    latency = int(p["latency_periods"])
    if latency < 0:
        raise ValueError(f"latency_periods must be >= 0, got {latency}")
    max_lost = int(p.get("max_lost", 5 if cfg.estimator == "smoother" else 0))
    cfg = replace(cfg, latency_periods=latency, max_lost_measurements=max_lost)
    robot = worker_robot(cfg.robot)
    margin = p["roi_margin_px"]
    scfg = RenderedSensorConfig(resolution_scale=float(p["resolution_scale"]),
                                noise=str(p["render_noise"]), deadline_s=latency * cfg.period_s,
                                roi_margin_px=None if margin is None else float(margin),
                                seed=int(seed))  # fmt: skip
    parked = np.asarray(task_poses(robot, cfg)[0], dtype=float)
    sensor = site_rendered_sensor(robot, cfg.robot, scfg, None,
                                  ProcessorConfig(initial_pose=parked))  # fmt: skip
    try:
        res = run(cfg, robot, sensor)
    finally:
        sensor.close()
    out = dict(res.summary)
    out.update(perception_summary(res.history))
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
            for k, v in out.items()}  # fmt: skip
