"""cdpr_perception: measure the platform pose and the cable tangents from the rig's images.

What it offers
--------------
- The perception -> servo contract: ``Measurement`` (``T_base_platform`` with its 6x6
  base-frame covariance, one ``CableObservation`` per cable: unit tangent at the drawing point
  and its 2x2 covariance), ``tangent_basis``.
- Per-frame processing: ``FrameProcessor`` (pose cameras: detection, multi-camera PnP and GTSAM
  fusion; stereo cameras: cable ridges and 3D tangents) configured by ``ProcessorConfig``;
  ``PoseFusion`` and the fixed-lag ``PoseSmoother``.
- Whole sequences: ``perceive_set`` (writes ``measurements.csv``), ``iter_measurements``,
  ``read_measurements_csv``.
- The cable prediction it needs is injected (``CablePrior`` protocol, ``PerceptionPriors``): the
  servo package implements it from the robot model, so perception never imports the servo.
- ``PerceptionError`` for bad input.

Names are imported on first use, so ``import cdpr_perception`` stays light.

Example
-------
``scripts/examples/perceive_sequence.py``: render a tiny sequence, perceive it with the true rig,
compare the poses with the truth.
"""

from typing import TYPE_CHECKING

from cdpr_core.exports import lazy_exports

_EXPORTS = {
    "CableObservation": "cdpr_perception.measurement",
    "Measurement": "cdpr_perception.measurement",
    "tangent_basis": "cdpr_perception.measurement",
    "FrameProcessor": "cdpr_perception.frame_processor",
    "ProcessorConfig": "cdpr_perception.frame_processor",
    "PoseFusion": "cdpr_perception.pose_fusion",
    "PoseSmoother": "cdpr_perception.pose_smoother",
    "CablePrior": "cdpr_perception.cable_prior",
    "PerceptionPriors": "cdpr_perception.cable_prior",
    "PerceptionError": "cdpr_perception.perceive",
    "iter_measurements": "cdpr_perception.perceive",
    "perceive_set": "cdpr_perception.perceive",
    "read_measurements_csv": "cdpr_perception.perceive",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from cdpr_perception.cable_prior import CablePrior as CablePrior
    from cdpr_perception.cable_prior import PerceptionPriors as PerceptionPriors
    from cdpr_perception.frame_processor import FrameProcessor as FrameProcessor
    from cdpr_perception.frame_processor import ProcessorConfig as ProcessorConfig
    from cdpr_perception.measurement import CableObservation as CableObservation
    from cdpr_perception.measurement import Measurement as Measurement
    from cdpr_perception.measurement import tangent_basis as tangent_basis
    from cdpr_perception.perceive import PerceptionError as PerceptionError
    from cdpr_perception.perceive import iter_measurements as iter_measurements
    from cdpr_perception.perceive import perceive_set as perceive_set
    from cdpr_perception.perceive import read_measurements_csv as read_measurements_csv
    from cdpr_perception.pose_fusion import PoseFusion as PoseFusion
    from cdpr_perception.pose_smoother import PoseSmoother as PoseSmoother
