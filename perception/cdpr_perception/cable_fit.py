"""The 3D fit of a sagging cable to the ridge points of several cameras, with its covariance.

The curve :class:`~cdpr_perception.cable_curve.CableCurve` ``(gamma, a, c)`` is fitted by
least squares to the normal distances of the ridge points of every camera from the projected
curve (:func:`curve_residuals`, analytic :func:`curve_jacobian`). Three fits:
:func:`fit_cable_curve` (dense ridge points, spans from the nearest projected sample, Huber
loss), :func:`fit_cable_curve_sparse` (points with known spans, Levenberg-Marquardt with one
outlier pass) and :func:`fit_cables_sparse` (several cables in one solve). The covariance is
``sigma^2 (J^T J)^-1`` (sigma from the residuals, inflated by the correlation length of the
smoothed ridge), mapped to ``tangent_basis(u_A)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares
from scipy.spatial import cKDTree

from cdpr_core.types import FloatArray
from cdpr_perception.cable_curve import CableCurve, u_A_jacobian
from cdpr_perception.cable_ridge import RidgePoints
from cdpr_perception.cameras import (
    PerceptionCamera,
    cam_T_base_cam,
    project_base,
)
from cdpr_perception.measurement import tangent_basis

# --------------------------------------------------------------------------- 3D fit


@dataclass
class CableFit:
    """Result of fitting one cable."""

    curve: CableCurve
    cov_params: FloatArray
    u_A_base: FloatArray
    cov_tangent: FloatArray
    rms_px: float
    n_points: int
    n_cameras: int


def _assign_x(cam: PerceptionCamera, curve: CableCurve, uv: FloatArray, x_lo: float,
              x_hi: float, n: int = 300) -> tuple[FloatArray, FloatArray]:
    """Span x (k,) of each ridge point's nearest sample of the projected curve, and the pixel
    distance (k,) to that sample."""
    xs = np.linspace(x_lo, x_hi, n)
    proj, _ = project_base(cam, curve.points(xs))
    dist, j = cKDTree(proj).query(uv)
    j = np.asarray(j)
    # refine x by projecting onto the local segment
    j0 = np.clip(j, 0, n - 2)
    seg = proj[j0 + 1] - proj[j0]
    lam = np.einsum("ij,ij->i", uv - proj[j0], seg) / np.maximum(np.sum(seg**2, 1), 1e-12)
    lam = np.clip(lam, -1.0, 2.0)
    x = xs[j0] + lam * (xs[1] - xs[0])
    return x, np.asarray(dist, float)


CurveData = list[tuple[PerceptionCamera, FloatArray, FloatArray, FloatArray]]
"""Per camera: (camera, ridge pixels (n, 2), unit normals (n, 2), spans x (n,) m)."""


def _curve_params(p: FloatArray, c_fixed: float | None) -> tuple[float, float, float]:
    return float(p[0]), float(p[1]), float(p[2]) if c_fixed is None else float(c_fixed)


def curve_residuals(p: FloatArray, data: CurveData, A_base: FloatArray,
                    c_fixed: float | None = None) -> FloatArray:
    """Normal distances (m,) px of the ridge points from the projected curve
    ``(gamma, a, c) = p`` (or ``(gamma, a)`` with ``c = c_fixed``)."""
    cur = CableCurve(A_base, *_curve_params(p, c_fixed))
    out = []
    for cam, uv, nrm, x in data:
        proj, _ = project_base(cam, cur.points(x))
        out.append(np.einsum("ij,ij->i", uv - proj, nrm))
    return np.concatenate(out)


def curve_jacobian(p: FloatArray, data: CurveData, A_base: FloatArray,
                   c_fixed: float | None = None) -> FloatArray:
    """Analytic Jacobian (m, len(p)) of :func:`curve_residuals`: ``-n^T J_proj R dP/dp`` with
    ``J_proj`` the derivative of the projection wrt the camera-frame point (OpenCV's
    ``projectPoints`` Jacobian wrt the translation, at zero pose)."""
    g, a, c = _curve_params(p, c_fixed)
    cur = CableCurve(A_base, g, a, c)
    rows = []
    for cam, _uv, nrm, x in data:
        T_cb = np.linalg.inv(cam_T_base_cam(cam))
        P = cur.points(x)
        p_cam = P @ T_cb[:3, :3].T + T_cb[:3, 3]
        Jt = cam.project_cam_with_jacobians(p_cam)[1]  # d uv / d p_cam (n, 2, 3)
        dP = np.zeros((len(x), 3, 3))
        dP[:, 0, 0] = -np.sin(g) * x
        dP[:, 1, 0] = np.cos(g) * x
        dP[:, 2, 1] = x
        dP[:, 2, 2] = x**2
        nJ = np.einsum("ni,nij->nj", nrm, Jt) @ T_cb[:3, :3]  # (n, 3): n^T J_proj R
        rows.append(-np.einsum("nj,njl->nl", nJ, dP))
    J = np.concatenate(rows)
    return J[:, : len(p)]


def fit_cable_curve(
    cams: Sequence[PerceptionCamera],
    ridges: Sequence[RidgePoints],
    prior: CableCurve,
    x_range_m: tuple[float, float],
    gate_px: float = 6.0,
    fit_curvature: bool = True,
    corr_px: float = 1.0,
    max_points_per_camera: int = 400,
) -> CableFit | None:
    """Fit ``(gamma, a, c)`` (or ``(gamma, a)``) to the ridge points of several cameras.

    Parameters
    ----------
    cams, ridges : one ridge point set per camera.
    prior : initial curve (from the robot model and the last pose).
    x_range_m : span interval (m) of the cable used.
    gate_px : ridge points further than this from the prior's projection are ignored.
    corr_px : correlation length of neighbouring ridge points (px); the covariance is inflated
        by it (the points are not independent after Gaussian smoothing).
    max_points_per_camera : ridge points are thinned uniformly along the cable beyond this
        (the covariance accounts for the points actually used).

    Returns None when fewer than 10 points are usable.
    """
    A = prior.A_base
    data = []
    strides = []
    for cam, rp in zip(cams, ridges, strict=True):
        if rp.n == 0:
            continue
        x, d = _assign_x(cam, prior, rp.uv, *x_range_m)
        m = (d < gate_px) & (x >= x_range_m[0]) & (x <= x_range_m[1])
        idx = np.flatnonzero(m)
        stride = 1
        if len(idx) > max_points_per_camera:  # uniform thinning along the ridge
            stride = int(np.ceil(len(idx) / max_points_per_camera))
            idx = idx[np.argsort(x[idx])][::stride]
        strides.append(stride)
        if len(idx) >= 5:
            data.append((cam, rp.uv[idx], rp.normal[idx], x[idx]))
    n_pts = sum(len(d[1]) for d in data)
    if n_pts < 10:
        return None

    c_fixed = None if fit_curvature else prior.c

    def curve_of(p: FloatArray) -> CableCurve:
        return CableCurve(A, float(p[0]), float(p[1]), float(p[2]) if fit_curvature else prior.c)

    p0 = np.array([prior.gamma, prior.a, prior.c] if fit_curvature else [prior.gamma, prior.a])
    opts: dict[str, Any] = dict(method="trf", loss="huber", f_scale=0.5,
                                x_scale=np.array([1e-3, 1e-3, 1e-4])[: len(p0)])
    sol = least_squares(curve_residuals, p0, jac=curve_jacobian, args=(data, A, c_fixed),
                        ftol=1e-6, xtol=1e-6, max_nfev=20, **opts)
    # re-assign spans on the fitted curve and refit once (the points slide along the curve)
    cur = curve_of(sol.x)
    data = [(cam, uv, nrm, _assign_x(cam, cur, uv, *x_range_m)[0]) for cam, uv, nrm, _ in data]
    sol = least_squares(curve_residuals, sol.x, jac=curve_jacobian, args=(data, A, c_fixed),
                        max_nfev=10, **opts)
    return _fit_result(sol.x, data, prior, fit_curvature,
                       max(1.0, corr_px / max(min(strides), 1)))


def _fit_result(p: FloatArray, data: CurveData, prior: CableCurve, fit_curvature: bool,
                corr_factor: float, prob: _CurveProblem | _CablePart | None = None
                ) -> CableFit | None:
    """Covariance and tangent of the solved parameters ``p``: ``s^2 (J^T J)^-1`` over the
    inliers (|r| < 3 robust sigma), ``s^2`` from their residuals times ``corr_factor``
    (``prob``: the problem of ``data``, to reuse its last evaluation)."""
    A = prior.A_base
    c_fixed = None if fit_curvature else prior.c
    if prob is None:
        r = curve_residuals(p, data, A, c_fixed)
        J = curve_jacobian(p, data, A, c_fixed)
    else:
        r, J = prob.fun(p), prob.jac(p)
    inl = np.abs(r) < max(3 * 1.4826 * np.median(np.abs(r)), 1e-6)
    dof = max(int(inl.sum()) - len(p), 1)
    s2 = float(np.sum(r[inl] ** 2) / dof) * corr_factor
    J = J[inl]
    try:
        cov_p = s2 * np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        return None
    cur = CableCurve(A, float(p[0]), float(p[1]), float(p[2]) if fit_curvature else prior.c)
    u = cur.u_A()
    # Jacobian of u_A wrt (gamma, a) (c does not move it), into the tangent basis
    E = tangent_basis(u)
    Ju = u_A_jacobian(float(p[0]), float(p[1]))
    cov_t = E @ Ju @ cov_p[:2, :2] @ Ju.T @ E.T
    rms = float(np.sqrt(np.mean(r[inl] ** 2)))
    cov_full = np.zeros((3, 3))
    cov_full[: len(p), : len(p)] = cov_p
    return CableFit(cur, cov_full, u, cov_t, rms, int(inl.sum()), len(data))


def _curve_rows(R: NDArray[np.floating[Any]], t: NDArray[np.floating[Any]],
                cam: PerceptionCamera, A: FloatArray, cg: Any, sg: Any, a: Any, c: Any,
                uv: FloatArray, nrm: FloatArray, x: FloatArray
                ) -> tuple[FloatArray, FloatArray]:
    """Residuals (n,) px and Jacobian (n, 3) wrt ``(gamma, a, c)`` of n ridge points in one
    camera (``p_cam = R p_base + t``, the camera's lens model): one projection call
    (``cv2.projectPoints`` or ``cv2.fisheye.projectPoints``). ``A`` (3,) or (n, 3),
    ``cg = cos(gamma)``, ``sg``, ``a``, ``c``: scalars or (n,)
    (one value per point: several cables at once)."""
    P = A + np.column_stack([cg * x, sg * x, a * x + c * x**2])
    p_cam = P @ R.T + t
    proj, J_p, _ = cam.project_cam_with_jacobians(p_cam)
    r = np.einsum("ij,ij->i", uv - proj, nrm)
    nJ = np.einsum("ni,nij->nj", nrm, J_p) @ R
    J = np.column_stack([nJ[:, 0] * sg * x - nJ[:, 1] * cg * x, -nJ[:, 2] * x,
                         -nJ[:, 2] * x**2])
    return r, J


class _CachedProblem:
    """Residuals and Jacobian computed together (:meth:`_evaluate`) and kept for the last
    parameters: scipy asks for ``jac`` at the point whose ``fun`` it has just evaluated."""

    def __init__(self) -> None:
        self._key: bytes | None = None
        self._r = np.zeros(0)
        self._J = np.zeros((0, 0))

    def _evaluate(self, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        raise NotImplementedError

    def _eval(self, p: FloatArray) -> None:
        key = np.asarray(p, float).tobytes()
        if key != self._key:
            self._r, self._J = self._evaluate(p)
            self._key = key

    def fun(self, p: FloatArray) -> FloatArray:
        """Residuals (m,) px."""
        self._eval(p)
        return self._r

    def jac(self, p: FloatArray) -> FloatArray:
        """Jacobian (m, len(p))."""
        self._eval(p)
        return self._J


class _CurveProblem(_CachedProblem):
    """Residuals and Jacobian of :func:`curve_residuals` / :func:`curve_jacobian` from one
    ``cv2.projectPoints`` call per camera and evaluation (:func:`_curve_rows`)."""

    def __init__(self, data: CurveData, A_base: FloatArray, c_fixed: float | None) -> None:
        super().__init__()
        self.A, self.c_fixed = A_base, c_fixed
        self.cams = []
        for cam, uv, nrm, x in data:
            T_cb = np.linalg.inv(cam_T_base_cam(cam))
            self.cams.append((T_cb[:3, :3].copy(), T_cb[:3, 3].copy(), cam, uv, nrm, x))

    def _evaluate(self, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        g, a, c = _curve_params(p, self.c_fixed)
        cg, sg = np.cos(g), np.sin(g)
        rs, Js = [], []
        for R, t, cam, uv, nrm, x in self.cams:
            r, J = _curve_rows(R, t, cam, self.A, cg, sg, a, c, uv, nrm, x)
            rs.append(r)
            Js.append(J[:, : len(p)])
        return np.concatenate(rs), np.concatenate(Js)


def _split(r: FloatArray, data: CurveData) -> list[FloatArray]:
    """Stacked residuals (m,) split per camera of ``data``."""
    return np.split(r, np.cumsum([len(d[3]) for d in data])[:-1])


def _drop_outliers(r: FloatArray, data: CurveData) -> CurveData | None:
    """``data`` without its outliers (another edge, a partly hidden cable): the points whose
    residual (``r`` (m,) px, stacked as in ``data``) is beyond ``max(4 robust sigma, 0.25 px)``,
    then the cameras left with fewer than 5 points. None when no point is an outlier."""
    thr = max(4 * 1.4826 * float(np.median(np.abs(r))), 0.25)
    keep = [np.abs(rc) < thr for rc in _split(r, data)]
    if all(k.all() for k in keep):
        return None
    return [(c, uv[k], nrm[k], x[k]) for (c, uv, nrm, x), k in zip(data, keep, strict=True)
            if k.sum() >= 5]


def _slide_spans(data: CurveData, cur: CableCurve) -> CurveData:
    """Move each point's span x to its foot on the projected curve ``cur`` (one Newton step
    along the projected tangent)."""
    out = []
    dx = 1e-3
    for cam, uv, nrm, x in data:
        n = len(x)
        pr, _ = project_base(cam, cur.points(np.concatenate([x, x - dx, x + dx])))
        du = (pr[2 * n :] - pr[n : 2 * n]) / (2 * dx)  # d uv / dx (n, 2)
        step = np.einsum("ij,ij->i", uv - pr[:n], du) / np.maximum(np.sum(du**2, 1), 1e-12)
        out.append((cam, uv, nrm, x + step))
    return out


def fit_cable_curve_sparse(
    cams: Sequence[PerceptionCamera],
    ridges: Sequence[RidgePoints],
    spans: Sequence[FloatArray],
    prior: CableCurve,
    fit_curvature: bool = True,
    corr_px: float = 1.0,
    max_nfev: int = 8,
    ftol: float = 1e-6,
    slide: bool = False,
    robust_loss: bool = False,
) -> CableFit | None:
    """Fit ``(gamma, a, c)`` to ridge points whose spans are known (:func:`sparse_ridge`
    stations): no nearest-point search, same model and covariance as :func:`fit_cable_curve`.

    The points are already gated (within the profile search window of the prior). Default:
    Levenberg-Marquardt from the prior (``max_nfev``, ``ftol``), points beyond
    ``max(4 robust sigma, 0.25 px)`` dropped and the fit repeated once; ``robust_loss``: a
    Huber loss (trf) instead, ~2x slower, no better on rendered sets. ``slide``: move the
    spans to the fitted curve's foot points (:func:`_slide_spans`) and re-solve (no
    measurable gain: the residual is taken along the normal). ``corr_px`` is the correlation
    length of neighbouring points (stations far apart: 1, independent). Returns None when
    fewer than 10 points are usable.
    """
    A = prior.A_base
    c_fixed = None if fit_curvature else prior.c
    data: CurveData = []
    for cam, rp, x in zip(cams, ridges, spans, strict=True):
        # the sparse points' offsets from the prior are bounded by the profile search
        # window (their distance along the normal from the prior's projection at x)
        if rp.n >= 5:
            data.append((cam, rp.uv, rp.normal, x))
    if sum(len(d[1]) for d in data) < 10:
        return None
    p0 = np.array([prior.gamma, prior.a, prior.c] if fit_curvature else [prior.gamma, prior.a])
    x_scale = np.array([1e-3, 1e-3, 1e-4])[: len(p0)]
    prob = _CurveProblem(data, A, c_fixed)
    if robust_loss:
        sol = least_squares(prob.fun, p0, jac=prob.jac, max_nfev=max_nfev, ftol=ftol,
                            method="trf", loss="huber", f_scale=0.5, x_scale=x_scale)
    else:
        sol = least_squares(prob.fun, p0, jac=prob.jac, max_nfev=max_nfev, ftol=ftol,
                            method="lm", x_scale=x_scale)
        # outliers (another edge, a partly hidden cable): drop beyond max(4 robust sigma,
        # 0.25 px), re-solve
        kept = _drop_outliers(sol.fun, data)
        if kept is not None:
            data = kept
            if sum(len(d[1]) for d in data) < 10:
                return None
            prob = _CurveProblem(data, A, c_fixed)
            sol = least_squares(prob.fun, sol.x, jac=prob.jac, max_nfev=max_nfev, ftol=ftol,
                                method="lm", x_scale=x_scale)
    if slide:
        data = _slide_spans(data, CableCurve(A, *_curve_params(sol.x, c_fixed)))
        prob = _CurveProblem(data, A, c_fixed)
        sol = least_squares(prob.fun, sol.x, jac=prob.jac, max_nfev=max(2, max_nfev // 2),
                            ftol=ftol, method="trf", x_scale=x_scale)
    return _fit_result(sol.x, data, prior, fit_curvature, max(1.0, corr_px), prob)


class _JointProblem(_CachedProblem):
    """Several cables' curve problems stacked: residuals (cable-major order, each cable's
    cameras in order) and a block-diagonal Jacobian (each cable's 3 parameters see only its
    own points), evaluated with one ``cv2.projectPoints`` call per camera for all the cables
    it sees; the arithmetic of :func:`_curve_rows` runs once on all the points (the cameras'
    rotations stacked per point), not once per camera."""

    def __init__(self, datas: Sequence[CurveData], A_bases: Sequence[FloatArray]) -> None:
        super().__init__()
        groups: dict[int, list[tuple[Any, ...]]] = {}
        row = 0
        self.rows = [0]
        for j, (data, A) in enumerate(zip(datas, A_bases, strict=True)):
            for cam, uv, nrm, x in data:
                n = len(x)
                groups.setdefault(id(cam), []).append(
                    (cam, j, np.arange(row, row + n), uv, nrm, x, np.broadcast_to(A, (n, 3))))
                row += n
            self.rows.append(row)
        self.m, self.k = row, len(datas)
        self.groups = []
        for items in groups.values():
            T_cb = np.linalg.inv(cam_T_base_cam(items[0][0]))
            self.groups.append((
                T_cb[:3, :3].copy(), T_cb[:3, 3].copy(), items[0][0],
                np.concatenate([np.full(len(it[5]), it[1]) for it in items]),
                np.concatenate([it[2] for it in items]),
                np.concatenate([it[3] for it in items]), np.concatenate([it[4] for it in items]),
                np.concatenate([it[5] for it in items]), np.concatenate([it[6] for it in items])))
        # every point in group order: its cable, row, measurement, span, drawing point and
        # its camera's T_cam_base rotation and translation
        empty: dict[int, NDArray[Any]] = {3: np.zeros(0, np.intp), 4: np.zeros(0, np.intp),
                                          5: np.zeros((0, 2)), 6: np.zeros((0, 2)),
                                          7: np.zeros(0), 8: np.zeros((0, 3))}

        def cat(k: int) -> NDArray[Any]:
            return np.concatenate([gr[k] for gr in self.groups]) if self.groups else empty[k]

        self._cj, self._rows = cat(3), cat(4)
        self._uv, self._nrm, self._x, self._A = cat(5), cat(6), cat(7), cat(8)
        sizes = [len(gr[7]) for gr in self.groups]
        self._R = np.repeat(np.array([gr[0] for gr in self.groups]).reshape(-1, 3, 3), sizes,
                            axis=0)
        self._t = np.repeat(np.array([gr[1] for gr in self.groups]).reshape(-1, 3), sizes,
                            axis=0)
        ends = np.cumsum(sizes)
        self._slices = [slice(int(e - n), int(e)) for e, n in zip(ends, sizes, strict=True)]
        self._cols = 3 * self._cj[:, None] + np.arange(3)

    def _evaluate(self, p: FloatArray) -> tuple[FloatArray, FloatArray]:
        P3 = np.asarray(p, float).reshape(-1, 3)
        g, a, c = P3[self._cj, 0], P3[self._cj, 1], P3[self._cj, 2]
        cg, sg, x = np.cos(g), np.sin(g), self._x
        P = self._A + np.column_stack([cg * x, sg * x, a * x + c * x**2])
        p_cam = np.einsum("nij,nj->ni", self._R, P) + self._t
        proj = np.empty((len(x), 2))
        J_p = np.empty((len(x), 2, 3))
        for gr, sl in zip(self.groups, self._slices, strict=True):
            proj[sl], J_p[sl], _ = gr[2].project_cam_with_jacobians(p_cam[sl])
        r_pts = np.einsum("ij,ij->i", self._uv - proj, self._nrm)
        nJ = np.einsum("nj,njk->nk", np.einsum("ni,nij->nj", self._nrm, J_p), self._R)
        r = np.zeros(self.m)
        J = np.zeros((self.m, 3 * self.k))
        r[self._rows] = r_pts
        J[self._rows[:, None], self._cols] = np.column_stack(
            [nJ[:, 0] * sg * x - nJ[:, 1] * cg * x, -nJ[:, 2] * x, -nJ[:, 2] * x**2])
        return r, J

    def part(self, j: int) -> _CablePart:
        """Cable j's residuals and Jacobian at the last evaluated parameters."""
        rows = slice(self.rows[j], self.rows[j + 1])
        return _CablePart(self._r[rows], self._J[rows, 3 * j : 3 * j + 3])


@dataclass
class _CablePart:
    """Residuals (n,) and Jacobian (n, 3) of one cable, as a problem for :func:`_fit_result`
    (evaluated already: the parameters passed are ignored)."""

    r: FloatArray
    J: FloatArray

    def fun(self, p: FloatArray) -> FloatArray:
        """Residuals (n,) px."""
        return self.r

    def jac(self, p: FloatArray) -> FloatArray:
        """Jacobian (n, 3)."""
        return self.J


def fit_cables_sparse(
    items: Sequence[tuple[Sequence[PerceptionCamera], Sequence[RidgePoints],
                          Sequence[FloatArray], CableCurve]],
    max_nfev: int = 8,
    ftol: float = 1e-6,
) -> list[CableFit | None]:
    """:func:`fit_cable_curve_sparse` (default options) of several cables in ONE
    Levenberg-Marquardt solve over the stacked parameters ``(gamma_i, a_i, c_i)`` (the
    problems are independent: block-diagonal Jacobian; one solver call instead of one per
    cable). ``items``: per cable (cameras, ridge points, spans, prior). Outliers are removed
    per cable as in :func:`fit_cable_curve_sparse` and the cables that had some solved again
    from their first solution (jointly; the others keep theirs: the problems are independent).
    """
    out: list[CableFit | None] = [None] * len(items)
    datas: dict[int, CurveData] = {}
    for i, (cams, ridges, spans, _prior) in enumerate(items):
        data = [(c, rp.uv, rp.normal, x) for c, rp, x in zip(cams, ridges, spans, strict=True)
                if rp.n >= 5]
        if sum(len(d[1]) for d in data) >= 10:
            datas[i] = data
    if not datas:
        return out
    idx = sorted(datas)
    x_scale = np.tile([1e-3, 1e-3, 1e-4], len(idx))

    def solve(p0: FloatArray) -> tuple[FloatArray, _JointProblem, FloatArray]:
        joint = _JointProblem([datas[i] for i in idx], [items[i][3].A_base for i in idx])
        sol = least_squares(joint.fun, p0, jac=joint.jac, method="lm", x_scale=x_scale,
                            max_nfev=max_nfev * len(idx), ftol=ftol)
        joint.fun(sol.x)  # the parts below are read at the solution
        return np.asarray(sol.x), joint, np.asarray(sol.fun)

    p0 = np.concatenate([[items[i][3].gamma, items[i][3].a, items[i][3].c] for i in idx])
    p, joint, r = solve(p0)
    rows = np.concatenate([[0], np.cumsum([sum(len(d[3]) for d in datas[i]) for i in idx])])
    changed = []
    for j, i in enumerate(idx):
        kept = _drop_outliers(r[rows[j] : rows[j + 1]], datas[i])
        if kept is not None:
            datas[i] = kept
            if sum(len(d[1]) for d in kept) >= 10:
                changed.append(j)
        else:
            out[i] = _fit_result(p[3 * j : 3 * j + 3], datas[i], items[i][3], True, 1.0,
                                 joint.part(j))
    if changed:
        sub = [idx[j] for j in changed]
        x_scale = np.tile([1e-3, 1e-3, 1e-4], len(sub))
        idx = sub
        p, joint, r = solve(np.concatenate([p[3 * j : 3 * j + 3] for j in changed]))
        for j, i in enumerate(idx):
            out[i] = _fit_result(p[3 * j : 3 * j + 3], datas[i], items[i][3], True, 1.0,
                                 joint.part(j))
    return out
