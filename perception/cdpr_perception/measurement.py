"""The measurement that perception hands to the servo.

One :class:`Measurement` per frame set: the platform pose ``T_base_platform`` with its 6x6
covariance (or ``None`` when the target was lost), and per cable the unit direction ``u_A_base``
of the cable force at its drawing point A_i with a 2x2 covariance in the tangent plane (or
``None`` with a reason when the cable was not observed). Tensions come from force sensors, not
from perception, and travel beside it.

Covariance conventions
----------------------
- Pose: 6x6 over the base-frame perturbation ``xi = (dtheta_base (3, rad), dt_base (3, m))``
  with ``R_true = Exp(dtheta_base) @ R_est`` and ``t_true = t_est + dt_base``: rotation first,
  then translation, as in GTSAM's Pose3 tangent ordering, but expressed in the base frame.
- Tangent: 2x2 over the small-angle perturbation of ``u_A_base`` in the basis
  ``tangent_basis(u)`` (two unit vectors orthogonal to ``u``), radians².
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cdpr_core.types import FloatArray


def tangent_basis(u: FloatArray) -> FloatArray:
    """Two unit vectors orthogonal to unit ``u`` (3,), as the rows of a (2, 3) array.

    The basis is deterministic: ``e1`` is the normalised component of the base axis least
    aligned with ``u`` orthogonal to ``u``, ``e2 = u x e1``.
    """
    u = np.asarray(u, dtype=float)
    axis = np.zeros(3)
    axis[int(np.argmin(np.abs(u)))] = 1.0
    e1 = axis - u * float(u @ axis)
    e1 /= np.linalg.norm(e1)
    # u x e1 written out (np.cross costs ~15 us on 3-vectors; this is on every tangent)
    e2 = np.array([u[1] * e1[2] - u[2] * e1[1], u[2] * e1[0] - u[0] * e1[2],
                   u[0] * e1[1] - u[1] * e1[0]])
    return np.stack([e1, e2])


@dataclass
class CameraDiagnostics:
    """What one camera contributed to a measurement."""

    camera: str
    n_corners: int = 0
    rms_px: float = float("nan")
    time_s: float = 0.0
    message: str = ""


@dataclass
class CableObservation:
    """Measured tangent of one cable at its drawing point.

    Attributes
    ----------
    u_A_base : (3,) unit vector, base frame, or None when not observed.
    cov_tangent : (2, 2) rad² in ``tangent_basis(u_A_base)``, or None.
    reason : why the cable is missing (empty when observed).
    """

    u_A_base: FloatArray | None
    cov_tangent: FloatArray | None = None
    reason: str = ""


@dataclass
class Measurement:
    """Perception output for one frame set.

    Attributes
    ----------
    timestamp_ns : capture time, ns.
    T_base_platform : (4, 4) or None when the target is lost.
    cov_pose : (6, 6) over (dtheta_base rad, dt_base m), see module docstring, or None.
    cables : one :class:`CableObservation` per cable, in cable order.
    cameras : per-camera diagnostics.
    degraded_cameras : pose cameras the camera health monitor has excluded (moved against the
        rig, being re-estimated; ``cdpr_calib.camera_health``): the pose comes from fewer
        cameras than usual. Empty when the rig is healthy.
    """

    timestamp_ns: int
    T_base_platform: FloatArray | None
    cov_pose: FloatArray | None
    cables: list[CableObservation] = field(default_factory=list)
    cameras: list[CameraDiagnostics] = field(default_factory=list)
    degraded_cameras: list[str] = field(default_factory=list)

    @property
    def degraded(self) -> bool:
        """True when the health monitor has excluded a camera from the pose."""
        return bool(self.degraded_cameras)

    @property
    def pose_valid(self) -> bool:
        """True when a finite pose is present."""
        return self.T_base_platform is not None and bool(np.all(np.isfinite(self.T_base_platform)))

    def u_A_base_array(self) -> FloatArray:
        """Tangents as a (k, 3) array with NaN rows for unobserved cables."""
        out = np.full((len(self.cables), 3), np.nan)
        for i, c in enumerate(self.cables):
            if c.u_A_base is not None:
                out[i] = c.u_A_base
        return out
