"""cdpr_servo: the robot model, sagging-cable kinematics and the 3D-pose visual servo.

What it offers
--------------
- The robot file (``RobotModel``, ``load_robot``, ``preset_names``; ``RobotFileError``).
- Cable models and statics: ``cable_state`` (parabolic hefty cable), ``tension_distribution``.
- The kinematic model with the cables' weight: ``sagging_jacobian`` (D_a) and, for comparison,
  ``massless_jacobian``.
- The control law: ``servo_twist`` (PBVS, ``PBVSOptions``) and ``winch_rates``.
- Closed-loop simulation: ``SimConfig``, ``run`` (one run, ``SimResult``), ``run_seeds`` (the
  paper's Table III statistics), the sensor noise ``NoiseModel``.
- ``priors_of_set`` / ``priors_of_robot``: the robot's cable prior for perception.

Names are imported on first use, so ``import cdpr_servo`` stays light.

Example
-------
``scripts/examples/run_servo.py``: a short closed-loop run of the CoGiRo task under the
paper's noise.
"""

from typing import TYPE_CHECKING

from cdpr_core.exports import lazy_exports

_EXPORTS = {
    "RobotFileError": "cdpr_servo.robot",
    "RobotModel": "cdpr_servo.robot",
    "load_robot": "cdpr_servo.robot",
    "preset_names": "cdpr_servo.robot",
    "cable_state": "cdpr_servo.cable_parabolic",
    "InfeasiblePoseError": "cdpr_servo.statics",
    "tension_distribution": "cdpr_servo.statics",
    "massless_jacobian": "cdpr_servo.kinematics",
    "sagging_jacobian": "cdpr_servo.kinematics",
    "PBVSOptions": "cdpr_servo.pbvs",
    "servo_twist": "cdpr_servo.pbvs",
    "winch_rates": "cdpr_servo.pbvs",
    "SimConfig": "cdpr_servo.closed_loop",
    "SimResult": "cdpr_servo.closed_loop",
    "run": "cdpr_servo.closed_loop",
    "run_seeds": "cdpr_servo.closed_loop",
    "NoiseModel": "cdpr_servo.measurement_noise",
    "priors_of_robot": "cdpr_servo.perception_cable_prior",
    "priors_of_set": "cdpr_servo.perception_cable_prior",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from cdpr_servo.cable_parabolic import cable_state as cable_state
    from cdpr_servo.closed_loop import SimConfig as SimConfig
    from cdpr_servo.closed_loop import SimResult as SimResult
    from cdpr_servo.closed_loop import run as run
    from cdpr_servo.closed_loop import run_seeds as run_seeds
    from cdpr_servo.kinematics import massless_jacobian as massless_jacobian
    from cdpr_servo.kinematics import sagging_jacobian as sagging_jacobian
    from cdpr_servo.measurement_noise import NoiseModel as NoiseModel
    from cdpr_servo.pbvs import PBVSOptions as PBVSOptions
    from cdpr_servo.pbvs import servo_twist as servo_twist
    from cdpr_servo.pbvs import winch_rates as winch_rates
    from cdpr_servo.perception_cable_prior import priors_of_robot as priors_of_robot
    from cdpr_servo.perception_cable_prior import priors_of_set as priors_of_set
    from cdpr_servo.robot import RobotFileError as RobotFileError
    from cdpr_servo.robot import RobotModel as RobotModel
    from cdpr_servo.robot import load_robot as load_robot
    from cdpr_servo.robot import preset_names as preset_names
    from cdpr_servo.statics import InfeasiblePoseError as InfeasiblePoseError
    from cdpr_servo.statics import tension_distribution as tension_distribution
