"""What the cable measurement needs from a robot model, injected by the caller.

The tangent measurement (:mod:`cdpr_perception.cable_tangent`) starts from each sagging
cable's predicted shape at the platform pose: it places the ROI in the images and is the
initial curve of the fit. Predicting it takes the robot's geometry and statics (tension
distribution, parabolic cable model), which live in ``cdpr_servo``, above this package
(``cdpr_calib`` <- ``cdpr_perception`` <- ``cdpr_servo``). So perception asks for
a :class:`CablePrior`, and whoever owns the robot builds one: the servo's adapter is
``cdpr_servo.perception_cable_prior.RobotCablePrior``, and
``cdpr_servo.perception_cable_prior.priors_of_set`` builds the :class:`PerceptionPriors` of a
set from its ``robot.yaml``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from cdpr_core.types import FloatArray

if TYPE_CHECKING:
    from cdpr_perception.cable_tangent import CableCurve


class CablePrior(Protocol):
    """The predicted cables of a robot at a platform pose.

    A :class:`~cdpr_perception.frame_processor.FrameProcessor` works on its own deep copy of
    the prior (a prior may keep per-sequence caches; ``perceive_set`` with several jobs also
    sends it to worker processes: it must be picklable) and calls :meth:`curves` from one
    thread at a time.
    """

    @property
    def n_cables(self) -> int:
        """Number of cables k (the measurement reports k cable observations, in this order)."""
        ...

    @property
    def diameter_m(self) -> float:
        """Cable diameter, m (the expected ridge width in the images)."""
        ...

    def curves(self, T_base_platform: FloatArray) -> list[CableCurve]:
        """Predicted shape of every cable near its drawing point at a pose.

        Parameters
        ----------
        T_base_platform : (4, 4) platform pose in the base frame (m).

        Returns
        -------
        list of k :class:`~cdpr_perception.cable_tangent.CableCurve`, base frame, in cable
        order.

        Raises
        ------
        Exception
            Any exception when the cables cannot be predicted at this pose (infeasible pose,
            slack cable): the processor reports every cable as not measured with its message.
        """
        ...


@dataclass(frozen=True)
class PerceptionPriors:
    """What perception of a set knows in advance from the set's robot.

    Attributes
    ----------
    cables : the cable prior; None disables the cable tangents.
    home_T_base_platform : (4, 4) the robot's parked home pose in the base frame (m), the
        first frame's prior for marker-free tracking when the configuration sets none; None:
        none.
    warnings : why a part is missing (e.g. the set has no ``robot.yaml``), reported after the
        set's own warnings.
    """

    cables: CablePrior | None = None
    home_T_base_platform: FloatArray | None = None
    warnings: tuple[str, ...] = ()
