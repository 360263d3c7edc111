"""A joint Gaussian prior over several cameras' extrinsics: one GTSAM factor.

A calibration's cameras share the boards and the gauge, so their errors are correlated
(:mod:`cdpr_calib.rig_covariance`). Used as independent per-camera priors
(``PriorFactorPose3`` each), a refinement would count the shared part once per camera and could
not use the correlations to carry what the data say about one camera to the others. Here the
prior is one ``gtsam.CustomFactor`` over all ``k`` camera keys: its error is the stacked
``T0_i.localCoordinates(T_i)`` (6 k,), exactly the error of ``PriorFactorPose3`` per block, and
its noise model is the joint covariance (6 k, 6 k) in GTSAM's right chart ``(omega, v)`` of
each camera. With a block-diagonal covariance it is the same as the per-camera priors.

The rig's joint covariance is in the base-frame convention of ``cov_T_base_cam``
(``R' = Exp(dtheta) R``, ``t' = t + dt``); :func:`joint_cov_right_from_base` moves it to the
right chart (per camera ``blockdiag(R^T, R^T)``, the map of
:func:`cdpr_core.geometry.cov_body_from_base`) and :func:`joint_cov_base_from_right` back.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np

from cdpr_core.types import FloatArray


@dataclass(frozen=True)
class JointExtrinsicsPrior:
    """A joint prior on the extrinsics of ``cameras``.

    Attributes
    ----------
    cameras : camera names, the block order.
    cov_right : (6 k, 6 k) covariance in GTSAM's right chart ``(omega, v)`` of each camera's
        ``T_base_cam`` (rad, m) around the problem's initial ``T_base_cam``.
    """

    cameras: tuple[str, ...]
    cov_right: FloatArray

    def __post_init__(self) -> None:
        n = 6 * len(self.cameras)
        if np.shape(self.cov_right) != (n, n):
            raise ValueError(f"joint extrinsics prior: covariance of shape "
                             f"{np.shape(self.cov_right)} for {len(self.cameras)} cameras "
                             f"(needs {n}x{n})")
        if len(set(self.cameras)) != len(self.cameras):
            raise ValueError(f"joint extrinsics prior: duplicate cameras {self.cameras}")


def _chart_map(T_base_cam: Sequence[FloatArray], to_right: bool) -> FloatArray:
    """``blockdiag(R_i^T, R_i^T)`` over the cameras (``to_right``), else its transpose."""
    A = np.zeros((6 * len(T_base_cam), 6 * len(T_base_cam)))
    for i, T in enumerate(T_base_cam):
        R = np.asarray(T, float)[:3, :3]
        Ri = R.T if to_right else R
        A[6 * i: 6 * i + 3, 6 * i: 6 * i + 3] = Ri
        A[6 * i + 3: 6 * i + 6, 6 * i + 3: 6 * i + 6] = Ri
    return A


def joint_cov_right_from_base(T_base_cam: Sequence[FloatArray], cov_base: FloatArray
                              ) -> FloatArray:  # fmt: skip
    """Joint covariance (6 k, 6 k), base-frame convention of ``cov_T_base_cam`` per camera
    -> GTSAM right chart of each ``T_base_cam`` (4, 4) (module docstring)."""
    A = _chart_map(T_base_cam, to_right=True)
    out = A @ np.asarray(cov_base, float) @ A.T
    return np.asarray(0.5 * (out + out.T))


def joint_cov_base_from_right(T_base_cam: Sequence[FloatArray], cov_right: FloatArray
                              ) -> FloatArray:  # fmt: skip
    """Inverse of :func:`joint_cov_right_from_base`."""
    A = _chart_map(T_base_cam, to_right=False)
    out = A @ np.asarray(cov_right, float) @ A.T
    return np.asarray(0.5 * (out + out.T))


def joint_prior_error(keys: Sequence[int], T_prior: Sequence[FloatArray]
                      ) -> Callable[[Any, gtsam.Values, Any], FloatArray]:  # fmt: skip
    """Error function (6 k,) of the joint prior factor: per camera
    ``Pose3(T_prior_i).localCoordinates(T_i)`` with its Jacobian from GTSAM."""
    priors = [gtsam.Pose3(np.asarray(T, float)) for T in T_prior]
    k = len(priors)

    def error(this: Any, values: gtsam.Values, jacobians: Any) -> FloatArray:
        e = np.zeros(6 * k)
        for i, (key, P) in enumerate(zip(keys, priors, strict=True)):
            H2 = np.zeros((6, 6), order="F")
            e[6 * i: 6 * i + 6] = P.localCoordinates(values.atPose3(key), None, H2)
            if jacobians is not None:
                J = np.zeros((6 * k, 6))
                J[6 * i: 6 * i + 6] = H2
                jacobians[i] = J
        return e

    return error


def joint_prior_factor(keys: Sequence[int], T_prior: Sequence[FloatArray],
                       cov_right: FloatArray) -> gtsam.CustomFactor:
    """One GTSAM factor: the joint Gaussian prior (``cov_right`` (6 k, 6 k), right chart) on
    the ``Pose3`` variables ``keys`` around ``T_prior`` (k of (4, 4))."""
    if len(keys) != len(T_prior) or np.shape(cov_right) != (6 * len(keys), 6 * len(keys)):
        raise ValueError(f"joint prior: {len(keys)} keys, {len(T_prior)} poses, covariance "
                         f"{np.shape(cov_right)}")
    noise = gtsam.noiseModel.Gaussian.Covariance(np.asarray(cov_right, float))
    return gtsam.CustomFactor(noise, gtsam.KeyVector(list(keys)),
                              joint_prior_error(list(keys), list(T_prior)))


__all__ = [
    "JointExtrinsicsPrior",
    "joint_cov_base_from_right",
    "joint_cov_right_from_base",
    "joint_prior_error",
    "joint_prior_factor",
]
