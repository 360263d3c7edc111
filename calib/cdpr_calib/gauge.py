"""The gauge of the calibration: which frame the cameras come out in, and what holds it.

Three ways, from what a site has:

- exact surveyed boards (``fixed`` in ``targets.yaml`` without a sigma): the base body is a
  constant of the bundle adjustment and the cameras come out in the robot's base frame;
- boards surveyed with an uncertainty (``survey_sigma_mm``: the 1-sigma of each surveyed
  corner): each board's pose is a variable of the bundle adjustment with the Gaussian prior of
  its survey (:func:`survey_pose_cov`), so the cameras come out in the base frame and their
  covariance includes the survey's uncertainty (the survey is weighed with the images, not
  fitted rigidly afterwards);
- relative mode (no surveyed board, or ``reference`` given): a reference camera is the origin,
  held by a tight prior; the scale comes from the boards' known geometry. Fixed boards of the
  targets file then become unknown static bodies.

:func:`setup_gauge` builds the initial values and the priors for :class:`BAProblem` in each
case.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from .camera_graph import PnPEdge, bodies_from_cameras, initialise_extrinsics
from .observations import SURVEYED, BodyKey, FloatArray, TargetLayout

REFERENCE_SIGMA = 1e-7
"""1-sigma [rad, m] of the prior that holds the reference camera at the origin (relative
mode): far below any calibration's uncertainty, far above the solver's round-off."""


class GaugeError(ValueError):
    """The gauge cannot be set as asked (unknown reference camera...)."""


@dataclass
class Gauge:
    """Initial values and priors that fix the calibration's frame.

    Attributes
    ----------
    mode : str
        ``fixed`` (exact surveyed boards), ``surveyed`` (boards with a survey uncertainty,
        possibly with exact ones too) or ``relative`` (reference camera at the origin).
    frame : str
        What the output frame is, in words (rig.yaml metadata, report, summary).
    reference_camera : str or None
    T_base_cam : dict[str, (4, 4)]
        Initial extrinsics in that frame.
    body_poses : dict[body, (4, 4)]
        Initial poses of the moving bodies (the surveyed boards included).
    extrinsics_prior_cov : dict[str, (6, 6)]
        The reference camera's tight prior (relative mode).
    body_prior : dict[body, ((4, 4), (6, 6))]
        Survey priors of the boards surveyed with an uncertainty.
    survey_sigma_m : dict[str, float]
        Per board, the survey's 1-sigma per corner [m].
    """

    mode: str
    frame: str
    reference_camera: str | None
    T_base_cam: dict[str, FloatArray]
    body_poses: dict[BodyKey, FloatArray]
    extrinsics_prior_cov: dict[str, FloatArray] = field(default_factory=dict)
    body_prior: dict[BodyKey, tuple[FloatArray, FloatArray]] = field(default_factory=dict)
    survey_sigma_m: dict[str, float] = field(default_factory=dict)

    def metadata(self) -> dict[str, Any]:
        """Plain-data description for rig.yaml and the summary."""
        return {
            "mode": self.mode,
            "frame": self.frame,
            "reference_camera": self.reference_camera,
            "survey_sigma_mm": {b: 1e3 * s for b, s in self.survey_sigma_m.items()},
        }


def survey_pose_cov(p_board: FloatArray, sigma_m: float) -> FloatArray:
    """Covariance (6, 6) of a board pose ``T_base_board`` fitted to its corners surveyed
    with independent isotropic noise ``sigma_m`` [m], in GTSAM's right chart ``(omega, v)``.

    A corner ``p`` (board frame) of ``T Exp(xi)`` is at ``T p + R [-[p]x, I] xi`` to first
    order, so the least-squares fit has the covariance ``sigma^2 (sum_k A_k^T A_k)^-1`` with
    ``A_k = [-[p_k]x, I]`` (``R`` cancels).

    Parameters
    ----------
    p_board : (n, 3)
        Surveyed corners in the board frame [m], n >= 3 not collinear.
    sigma_m : float
        Survey 1-sigma per corner and axis [m].
    """
    p = np.asarray(p_board, dtype=float)
    info = np.zeros((6, 6))
    for pk in p:
        skew = np.array([[0.0, -pk[2], pk[1]], [pk[2], 0.0, -pk[0]], [-pk[1], pk[0], 0.0]])
        A = np.hstack([-skew, np.eye(3)])
        info += A.T @ A
    if np.linalg.cond(info) > 1e12:
        raise GaugeError("surveyed points are collinear or fewer than 3: the pose is undetermined")
    return np.asarray(float(sigma_m) ** 2 * np.linalg.inv(info), dtype=float)


def fit_board_pose(p_board: FloatArray, p_base: FloatArray) -> FloatArray:
    """``T_base_board`` (4, 4) that best maps a board's corners ``p_board`` (n, 3) [m] onto
    their surveyed positions ``p_base`` (n, 3) [m] (least squares: Kabsch through
    ``Rotation.align_vectors``): what to write in ``targets.yaml`` for a board whose corners
    were surveyed, with ``survey_sigma_mm`` the survey's 1-sigma per corner."""
    a, b = np.asarray(p_board, float), np.asarray(p_base, float)
    ma, mb = a.mean(axis=0), b.mean(axis=0)
    rot, _ = Rotation.align_vectors(b - mb, a - ma)
    T = np.eye(4)
    T[:3, :3] = rot.as_matrix()
    T[:3, 3] = mb - T[:3, :3] @ ma
    return T


def _surveyed_points(layout: TargetLayout, board: str) -> FloatArray:
    """The surveyed corners of ``board`` in its frame (n, 3) [m]: ``survey_corners`` or all."""
    ids = layout.survey_corners.get(board)
    pts = layout.board_points[board]
    return pts if ids is None else pts[ids]


def best_connected_camera(cameras: list[str], edges: list[PnPEdge]) -> str:
    """The camera that shares the most bodies with other cameras (sum over the bodies it sees
    of the number of other cameras seeing them); ties go to the first in ``cameras``."""
    seen_by: dict[BodyKey, set[str]] = defaultdict(set)
    for e in edges:
        seen_by[e.body].add(e.camera)
    score = dict.fromkeys(cameras, 0)
    for cams in seen_by.values():
        for c in cams:
            if c in score:
                score[c] += len(cams) - 1
    return max(cameras, key=lambda c: (score[c], -cameras.index(c)))


def relative_layout(layout: TargetLayout) -> TargetLayout:
    """``layout`` for relative mode: every fixed board an unknown static body."""
    return TargetLayout(layout.board_points, dict(layout.fixed), dict(layout.platform),
                        dict.fromkeys(layout.fixed), dict(layout.survey_corners))  # fmt: skip


def survey_priors(layout: TargetLayout) -> dict[BodyKey, tuple[FloatArray, FloatArray]]:
    """The prior of each fixed board surveyed with an uncertainty (``layout.survey_sigma``
    not ``None``): its body ``(SURVEYED, board)`` -> (surveyed ``T_base_board`` (4, 4), 6 x 6
    covariance of :func:`survey_pose_cov`). Empty when every survey is exact."""
    return {(SURVEYED, b): (layout.fixed[b], survey_pose_cov(_surveyed_points(layout, b), s))
            for b, s in layout.survey_sigma.items() if s is not None}


def setup_gauge(
    cameras: list[str],
    edges: list[PnPEdge],
    layout: TargetLayout,
    *,
    reference: str | None = None,
    relative: bool = False,
    T_init: dict[str, FloatArray] | None = None,
) -> Gauge:
    """Initial values and priors that fix the frame (see the module docstring).

    Parameters
    ----------
    cameras : list[str]
    edges : list[PnPEdge]
        PnP poses of the groups built with ``layout`` (:func:`cdpr_calib.camera_graph.pnp_edges`).
    layout : TargetLayout
        With ``survey_sigma`` set for the boards surveyed with an uncertainty (``None`` values:
        relative mode, :func:`relative_layout`).
    reference : str, optional
        Reference camera of relative mode (default: :func:`best_connected_camera`).
    relative : bool
        Relative mode (also when ``reference`` is given).
    T_init : dict[str, (4, 4)], optional
        Initial extrinsics from an initial guess (any common frame); re-expressed in the
        reference camera's frame in relative mode.

    Raises
    ------
    GaugeError
        Unknown reference camera.
    cdpr_calib.camera_graph.CameraGraphError
        Cameras not connected to the base (or the reference camera); names them.
    """
    relative = relative or reference is not None
    if relative:
        ref = reference if reference is not None else best_connected_camera(cameras, edges)
        if ref not in cameras:
            raise GaugeError(f"--reference-camera {ref} is not a camera of the recording "
                             f"(cameras: {', '.join(cameras)})")
        if T_init is not None:
            T_ref_base = np.linalg.inv(T_init[ref])
            T_c = {c: T_ref_base @ T_init[c] for c in cameras}
            bodies = bodies_from_cameras(T_c, edges)
        else:
            T_c, bodies, _ = initialise_extrinsics(cameras, edges, reference=ref)
        return Gauge("relative", f"camera {ref} (relative mode: reference camera at the origin, "
                     "scale from the boards)", ref, T_c, bodies,
                     {ref: np.eye(6) * REFERENCE_SIGMA**2})  # fmt: skip
    surveyed = {b: s for b, s in layout.survey_sigma.items() if s is not None}
    seeds: dict[BodyKey, FloatArray] = {(SURVEYED, b): layout.fixed[b] for b in surveyed}
    if T_init is not None:
        T_c = {c: np.asarray(T_init[c], float).copy() for c in cameras}
        bodies = {**bodies_from_cameras(T_c, edges), **seeds}
    else:
        T_c, bodies, _ = initialise_extrinsics(cameras, edges, seeds=seeds)
    priors = survey_priors(layout)
    if surveyed:
        names = ", ".join(f"{b} ({1e3 * s:g} mm)" for b, s in surveyed.items())
        return Gauge("surveyed", f"base (surveyed boards with their uncertainty: {names})", None,
                     T_c, bodies, {}, priors, surveyed)  # fmt: skip
    return Gauge("fixed", "base (exact surveyed boards)", None, T_c, bodies)
