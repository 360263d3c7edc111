"""The sensor of the closed loop: what the controller is allowed to see of the plant.

The loop (:func:`cdpr_servo.closed_loop.run`) hands a sensor the plant's **true** state at the
capture time of each control period (:class:`TrueState`) and gets back a
:class:`SensorReading`: perception's :class:`~cdpr_perception.measurement.Measurement` (pose
and its covariance, one tangent per cable), the force sensors' tensions at the drawing points,
and what happened (``events``) with per-reading figures for the run's history (``figures``).

Two implementations:

- :class:`cdpr_servo.measurement_noise.NoisySensor`: the paper's noise model drawn around the
  truth;
- ``cdpr_datasets.rendered_sensor.RenderedSensor``: the site renderer draws the 12 cameras at
  the true state and the project's frame processor turns the images into the measurement
  (``cdpr servo sim --measure render``). It lives above this package (it needs the renderer),
  so this package only knows the protocol.

A sensor must never raise for a bad frame: a lost camera or target comes back as a missing
pose or tangent with the reason in the measurement and in ``events``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from cdpr_core.types import FloatArray
from cdpr_perception.measurement import Measurement
from cdpr_servo.cable_parabolic import CableState


@dataclass(frozen=True)
class TrueState:
    """The plant at the capture time of one reading (base frame, SI).

    Attributes
    ----------
    t_s : capture time, s.
    T_base_platform : (4, 4) true platform pose.
    cables : the plant's cable state (tangents at A, tensions at both ends, ...).
    twist_true : (6,) the platform's mean twist over the last period (v of the platform
        origin, ω), base frame; zeros at the start (motion blur).
    polylines : returns the plant's own cable centrelines, one (n_i, 3) array per cable from
        A to B (the catenary shapes on the catenary plant); called only by sensors that draw
        the cables.
    """

    t_s: float
    T_base_platform: FloatArray
    cables: CableState
    twist_true: FloatArray
    polylines: Callable[[], list[FloatArray]]


@dataclass
class SensorReading:
    """One reading of the sensor: perception's measurement and the force sensors.

    Attributes
    ----------
    measurement : pose (or None), tangents (each possibly missing with a reason).
    tension_A_N : (k,) measured tensions at the drawing points, N.
    events : what happened to this reading (a camera lost, an image late, ...); the loop
        logs each with its time.
    figures : per-reading numbers for the run's history (``sensor_<key>`` columns), e.g. the
        rendered sensor's pose error against the truth and the CPU of each stage.
    """

    measurement: Measurement
    tension_A_N: FloatArray
    events: list[str] = field(default_factory=list)
    figures: dict[str, float] = field(default_factory=dict)


class Sensor(Protocol):
    """What the closed loop reads the plant through (module docstring)."""

    def read(self, truth: TrueState) -> SensorReading:
        """The reading of the frame captured at ``truth.t_s``."""
        ...


def force_sensors(rng: np.random.Generator, tension_A_N: FloatArray, rel_sigma: float
                  ) -> FloatArray:
    """Force-sensor readings of the tensions at A (k,): ``tension · (1 + ε)``,
    ε ~ N(0, rel_sigma²) per cable (cameras cannot measure tension)."""
    t = np.asarray(tension_A_N, dtype=float)
    return np.asarray(t * (1.0 + rel_sigma * rng.normal(size=t.shape)))
