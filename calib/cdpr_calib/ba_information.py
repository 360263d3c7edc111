"""What the bundle adjustment's views tell about each camera, and covariances that do not
depend on GTSAM's sparse Cholesky.

Three jobs, each for a problem that is solvable but badly posed:

- :func:`uninformative_views`: views that carry no information on anything but their own
  board pose. A moving body (a carried board or the platform in one frame) seen by one
  camera alone, with that camera's intrinsics fixed and no time offset to estimate, adds a
  free pose ``T_base_body`` that only that camera sees: every factor of the body depends on
  ``T_base_cam^-1 T_base_body`` only, so (right perturbations) the camera's Jacobian is the
  body's times ``-Ad(T_cam_body^-1)``, and once the body pose is eliminated the view adds
  exactly zero information on the camera (nor on a board scale, which a free body pose
  absorbs as a change of its distance). Such a view only costs conditioning: its body pose
  is as uncertain as the camera and many orders better measured relative to it, and GTSAM's
  elimination has to cancel one against the other (a cancellation error of order
  ``eps * cond(H_body) * |H|`` on the camera's information, which for a weakly tied camera
  is as large as the information itself).
- :func:`camera_ties`, :func:`weak_ties`: the views that tie each camera to the others (views
  of a body another camera or a survey also holds), and the cameras whose ties hold few
  corners.
- :class:`DenseMarginals`: the covariances from the dense information matrix of the
  linearised final graph (GTSAM's ``GaussianFactorGraph.hessian``), Jacobi-scaled and
  inverted by eigen-decomposition; the fallback where ``gtsam.Marginals`` gives up on a
  problem that is badly conditioned but not singular. A numerically singular matrix raises
  :class:`SingularInformation` naming the variables of its null directions.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol

import gtsam
import numpy as np

from .ba_motion import is_carried
from .observations import BASE_BODY, BodyKey, FloatArray, body_label

if TYPE_CHECKING:
    from .ba_problem import BAProblem, ObservationGroup


class MarginalsLike(Protocol):
    """What the bundle adjustment asks of ``gtsam.Marginals`` (and of :class:`DenseMarginals`)."""

    def marginalCovariance(self, key: int) -> FloatArray:  # noqa: N802 (gtsam's name)
        """Marginal covariance of one variable, in its tangent chart."""

    def jointMarginalCovariance(self, keys: Any) -> Any:  # noqa: N802
        """Joint covariance of ``keys``; ``.at(ka, kb)`` gives one block."""


def uninformative_views(problem: BAProblem) -> list[int]:
    """Indices of the groups of ``problem`` that carry no information on any variable but their
    own body's pose (see the module docstring): their body is neither the base nor a body with
    a prior, every group of the body is seen by the same camera, that camera's intrinsics are
    fixed, and no time-offset model applies to the body (a carried board's twist and the
    camera's offset would make the view informative)."""
    cams: dict[BodyKey, set[str]] = defaultdict(set)
    for g in problem.groups:
        cams[g.body].add(g.camera)
    out = []
    for i, g in enumerate(problem.groups):
        if g.body == BASE_BODY or g.body in problem.body_prior or len(cams[g.body]) > 1:
            continue
        if g.camera not in problem.fixed_intrinsics:
            continue
        if problem.motion is not None and is_carried(g.body):
            continue
        out.append(i)
    return out


def tie_text(groups: list[ObservationGroup]) -> str:
    """``platform@14 (plat_py, plat_top: 8 corners)``-style list of the bodies of ``groups``
    (``none`` for no group)."""
    per: dict[BodyKey, list[ObservationGroup]] = defaultdict(list)
    for g in groups:
        per[g.body].append(g)
    parts = []
    for body, gs in per.items():
        boards = ", ".join(sorted({g.board for g in gs}))
        n = sum(len(g.corner_ids) for g in gs)
        rep = max(g.n_views for g in gs)
        parts.append(f"{body_label(body)} ({boards}: {n} corners"
                     + (f", {rep} identical views" if rep > 1 else "") + ")")
    return "; ".join(parts) or "none"


def dropped_views_warning(groups: list[ObservationGroup]) -> str:
    """The warning that names the views :func:`uninformative_views` left out, per camera."""
    per: dict[str, list[ObservationGroup]] = defaultdict(list)
    for g in groups:
        per[g.camera].append(g)
    text = "; ".join(f"{c}: {tie_text(gs)}" for c, gs in sorted(per.items()))
    return (f"{len(groups)} board views seen by one camera alone were left out of the bundle "
            "adjustment (with the camera's intrinsics fixed, each only adds a board pose that "
            f"no other camera sees, and no information on the rig): {text}")


def camera_ties(groups: list[ObservationGroup], body_prior: dict[BodyKey, Any]
                ) -> dict[str, list[ObservationGroup]]:  # fmt: skip
    """Per camera, its groups that tie it to the base or to another camera: views of the base,
    of a body with a prior (a surveyed board), or of a body another camera sees too."""
    cams: dict[BodyKey, set[str]] = defaultdict(set)
    for g in groups:
        cams[g.body].add(g.camera)
    out: dict[str, list[ObservationGroup]] = defaultdict(list)
    for g in groups:
        if g.body == BASE_BODY or g.body in body_prior or len(cams[g.body]) > 1:
            out[g.camera].append(g)
    return dict(out)


def tie_corners(ties: list[ObservationGroup]) -> int:
    """Distinct corners in a camera's tying views (a merged view of ``n`` identical images
    counts its corners once: repeating them adds no geometry)."""
    return sum(len(g.corner_ids) for g in ties)


def weak_ties(cameras: list[str], groups: list[ObservationGroup],
              body_prior: dict[BodyKey, Any], min_corners: int
              ) -> dict[str, list[ObservationGroup]]:  # fmt: skip
    """The cameras whose tying views (:func:`camera_ties`) hold fewer than ``min_corners``
    corners (:func:`tie_corners`), with those views."""
    ties = camera_ties(groups, body_prior)
    return {c: ties.get(c, []) for c in cameras if tie_corners(ties.get(c, [])) < min_corners}


def weak_tie_warning(camera: str, ties: list[ObservationGroup], sigma_mm: float | None,
                     median_mm: float | None) -> str:  # fmt: skip
    """The warning for one weakly tied camera: its tying views and, where known, its position
    1-sigma beside the median over the cameras."""
    sig = ""
    if sigma_mm is not None and median_mm is not None:
        sig = (f"; its position 1-sigma is {sigma_mm:.1f} mm (median of the cameras "
               f"{median_mm:.1f} mm)")
    views = tie_text(ties)
    return (f"{camera} is weakly tied to the others: only {tie_corners(ties)} corners in views "
            f"that another camera or a survey also holds ({views}){sig}; add views of a board "
            "it shares with another camera")


class SingularInformation(ValueError):
    """The information matrix is numerically singular; the message names the variables."""


@dataclass
class _Joint:
    """Blocks of a joint covariance, as ``gtsam.JointMarginal.at`` gives them."""

    owner: DenseMarginals

    def at(self, ka: int, kb: int) -> FloatArray:
        return self.owner.block(ka, kb)


class DenseMarginals:
    """Covariances of a linearised graph from its dense information matrix.

    ``H = J^T Sigma^-1 J`` (GTSAM's ``hessian`` of ``graph.linearize(values)``, variables in
    the order of ``values``) is scaled to unit diagonal (``S = D^-1/2 H D^-1/2``, which makes
    its spectrum independent of the units: radians, metres, pixels), eigen-decomposed
    ``S = U diag(w) U^T`` and inverted, ``H^-1 = D^-1/2 U diag(1/w) U^T D^-1/2``.

    Parameters
    ----------
    graph : gtsam.NonlinearFactorGraph
    values : gtsam.Values
        The linearisation point (the solution).
    labels : dict[int, str], optional
        Readable name of each key, for the error message.
    rcond : float
        A scaled eigenvalue below ``rcond * max(w)`` counts as zero: the problem is singular.
    max_dim : int
        Refuse larger problems (the eigen-decomposition is cubic in the dimension).

    Attributes
    ----------
    eigenvalues : (n,)
        Spectrum ``w`` of the scaled information matrix, ascending.
    condition : float
        ``max(w) / min(w)``.

    Raises
    ------
    SingularInformation
        A null direction (names the variables it moves most).
    ValueError
        More than ``max_dim`` scalar unknowns.
    """

    def __init__(self, graph: Any, values: Any, labels: dict[int, str] | None = None,
                 rcond: float = 1e-14, max_dim: int = 6000) -> None:  # fmt: skip
        keys = list(values.keys())
        zero = values.zeroVectors()
        dims = [int(zero.at(k).size) for k in keys]
        n = sum(dims)
        if n > max_dim:
            raise ValueError(f"{n} unknowns: too many for the dense covariance (max {max_dim})")
        ordering = gtsam.Ordering()
        for k in keys:
            ordering.push_back(k)
        H, _ = graph.linearize(values).hessian(ordering)
        H = 0.5 * (np.asarray(H, dtype=float) + np.asarray(H, dtype=float).T)
        offsets = np.concatenate([[0], np.cumsum(dims)]).astype(int)
        self._block = {k: (int(offsets[i]), dims[i]) for i, k in enumerate(keys)}
        name = labels or {}
        diag = np.diag(H).copy()
        if np.any(diag <= 0):
            bad = [name.get(k, gtsam.DefaultKeyFormatter(k)) for i, k in enumerate(keys)
                   if np.any(diag[offsets[i]:offsets[i + 1]] <= 0)]
            raise SingularInformation(f"no information at all on {', '.join(bad[:6])}")
        d = 1.0 / np.sqrt(diag)
        w, U = np.linalg.eigh(H * np.outer(d, d))
        self.eigenvalues = w
        self.condition = float(w[-1] / w[0]) if w[0] > 0 else float("inf")
        null = w <= rcond * w[-1]
        if np.any(null):
            weight = np.sum(U[:, null] ** 2, axis=1)
            per_key = [(float(weight[offsets[i]:offsets[i + 1]].sum()), k)
                       for i, k in enumerate(keys)]
            per_key.sort(reverse=True)
            worst = [name.get(k, gtsam.DefaultKeyFormatter(k)) for wt, k in per_key[:4]
                     if wt > 0.05]
            raise SingularInformation(
                f"{int(null.sum())} null direction(s) of the information matrix (scaled "
                f"eigenvalue {w[0]:.2e} of {w[-1]:.2e}), moving mostly {', '.join(worst)}")
        self._cov = (U / w) @ U.T * np.outer(d, d)

    def block(self, ka: int, kb: int) -> FloatArray:
        """Covariance block between the variables of keys ``ka`` and ``kb``."""
        oa, na = self._block[ka]
        ob, nb = self._block[kb]
        return np.array(self._cov[oa: oa + na, ob: ob + nb])

    def marginalCovariance(self, key: int) -> FloatArray:  # noqa: N802 (gtsam's name)
        """Marginal covariance of one variable."""
        return self.block(key, key)

    def jointMarginalCovariance(self, keys: Any) -> _Joint:  # noqa: N802
        """Joint covariance of ``keys`` (any of them: the whole inverse is at hand)."""
        return _Joint(self)


__all__ = [
    "DenseMarginals",
    "MarginalsLike",
    "SingularInformation",
    "camera_ties",
    "dropped_views_warning",
    "tie_corners",
    "tie_text",
    "uninformative_views",
    "weak_tie_warning",
    "weak_ties",
]
