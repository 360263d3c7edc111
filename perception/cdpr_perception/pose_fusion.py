"""Multi-camera fusion of raw target corners in a GTSAM factor graph, with covariance and CRB.

Formulation
-----------
GTSAM's ``GenericProjectionFactorCal3DS2(measured, noise, poseKey, pointKey, K, body_P_sensor)``
projects a *world* landmark through the camera at ``pose * body_P_sensor``. Here the landmarks
(target corners) are known in the **platform** frame, so the platform frame plays GTSAM's world
and the pose variable is the **base** seen from the platform, ``Y = T_platform_base``; with
``body_P_sensor = T_base_cam`` the factor's camera is ``Y @ T_base_cam = T_platform_cam``, exactly
the camera that images ``p_platform``. Each corner is a landmark variable pinned by a tight prior
(it is a constant; the prior only makes it a variable GTSAM can eliminate). One factor per
corner observation, Huber-robust, isotropic pixel noise.

Covariance conversion
---------------------
GTSAM perturbs on the right: ``Y_true = Y @ Exp(eta)``, ``eta = (omega, v)`` in the frame of Y's
body = the base frame. Then ``T_base_platform_true = Y_true^-1 = Exp(-eta) @ T_est``: a left
(base-frame) perturbation. To first order ``R_true = Exp(-omega) R_est`` and
``t_true = t_est - v - omega x t_est``, so the measurement's ``xi = (dtheta_base, dt_base)``
(see :mod:`cdpr_perception.measurement`) is ``xi = -M eta`` with
``M = [[I, 0], [-[t]x, I]]`` and ``cov_xi = M cov_eta M^T``.

Distortion: ``Cal3DS2`` has ``k1 k2 p1 p2`` only. When a camera's ``k3`` is not zero, or its
lens is not radtan (rational, equidistant), its corners are first undistorted to ideal pinhole
pixels (``cv2.undistortPoints`` with ``P = K``, or the lens model's undistortion)
and fused through ``Cal3DS2`` with zero distortion, the noise mapped through the 2x2 Jacobian
of the undistortion.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cv2
import gtsam
import numpy as np

from cdpr_calib.lens import RADTAN, RATIONAL
from cdpr_calib.rig_covariance import RigCovariance
from cdpr_core.geometry import cov_base_from_body as cov_base_from_gtsam_right  # noqa: F401
from cdpr_core.geometry import cov_base_from_inverse_body as cov_base_from_gtsam_inverse
from cdpr_core.geometry import cov_body_from_base as cov_gtsam_right_from_base  # noqa: F401
from cdpr_core.geometry import pose_error_base as pose_error_base
from cdpr_core.types import FloatArray
from cdpr_perception.cameras import (
    PerceptionCamera,
    cam_dist,
    cam_K,
    cam_T_base_cam,
    ideal_pixels,
)
from cdpr_perception.observations import CameraCorners
from cdpr_perception.rig_uncertainty import independent_layout, pose_calibration_covariance

_X = gtsam.symbol("y", 0)


def _L(i: int) -> int:
    return int(gtsam.symbol("l", int(i)))


class _Cam:
    """Per-camera GTSAM calibration and the undistortion mapping when needed."""

    def __init__(self, cam: PerceptionCamera) -> None:
        self.cam = cam
        self.K = cam_K(cam)
        self.pinhole = cam.lens is RADTAN or cam.lens is RATIONAL
        self.d = cam_dist(cam) if self.pinhole else np.zeros(5)
        self.T_base_cam = cam_T_base_cam(cam)
        self.pose_sensor = gtsam.Pose3(self.T_base_cam)
        cov = getattr(cam, "cov_T_base_cam", None)
        self.cov_T_base_cam = None if cov is None else np.asarray(cov, float).reshape(6, 6)
        self.needs_undistort = not self.pinhole or bool(np.any(np.abs(self.d[4:]) > 0))
        k = self.K
        dd = np.zeros(4) if self.needs_undistort else self.d[:4]
        self.cal = gtsam.Cal3DS2(k[0, 0], k[1, 1], k[0, 1], k[0, 2], k[1, 2], *dd)

    def measurements(self, uv: FloatArray) -> tuple[FloatArray, FloatArray | None]:
        """Measurements in the model's pixel space (n, 2) and the per-point 2x2 Jacobians of
        the mapping from raw pixels (n, 2, 2) or None when it is the identity."""
        if not self.needs_undistort:
            return uv, None

        def f(p: FloatArray) -> FloatArray:
            if not self.pinhole:
                return ideal_pixels(self.cam, p)
            out = cv2.undistortPoints(
                p.reshape(-1, 1, 2), self.K, self.d, P=self.K,
                criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12),
            )
            return np.asarray(out, float).reshape(-1, 2)

        m = f(uv)
        h = 0.5
        J = np.empty((len(uv), 2, 2))
        for a in range(2):
            e = np.zeros(2)
            e[a] = h
            J[:, :, a] = (f(uv + e) - f(uv - e)) / (2 * h)
        return m, J


@dataclass
class FusionResult:
    """Fused pose.

    Attributes
    ----------
    T_base_platform : (4, 4).
    cov_pose : (6, 6) measurement convention (module :mod:`cdpr_perception.measurement`).
    sigma_px : pixel noise used for the covariance (given, or estimated a posteriori).
    chi2 : sum of squared whitened residuals of the kept corners at the solution.
    n_obs : number of corner observations kept.
    rms_px_per_camera : RMS residual per cam_index present, px.
    iterations : optimiser iterations.
    inliers : the corners kept in the final graph.
    cov_rig : (6, 6) the part of ``cov_pose`` that the rig's calibration errors cause (a
        bias, the same in every frame at a pose), or None when the fusion has no rig term.
    """

    T_base_platform: FloatArray
    cov_pose: FloatArray
    sigma_px: float
    chi2: float
    n_obs: int
    rms_px_per_camera: dict[int, float]
    iterations: int
    inliers: list[CameraCorners]
    cov_rig: FloatArray | None = None


class PoseFusion:
    """GTSAM fusion of the corners of all pose cameras (see module docstring).

    Parameters
    ----------
    cams : pose cameras; ``CameraCorners.cam_index`` indexes this list.
    sigma_px : prior corner noise (1 sigma, px).
    huber_k : Huber threshold in sigmas.
    estimate_sigma : ``'never'``: the prior sigma is used as is; ``'inflate'``: robust
        re-weighting pass with ``max(sigma_px, robust sigma)``; ``'always'``: with
        ``max(sigma_floor_px, robust sigma)`` (see :meth:`fuse`).
    sigma_floor_px : lower bound of the a-posteriori sigma in ``'always'`` mode: corner errors
        that the residuals cannot show (a bias common to a board's corners moves the pose, not
        the residuals).
    min_residuals_always : fewest residual components (2 per corner) for which ``'always'``
        trusts the a-posteriori sigma below the prior.
    reject_k : corners with a residual beyond ``reject_k`` robust sigmas are dropped in the
        re-weighting pass.
    rig_covariance : the joint covariance of the rig's cameras (a calibrated rig's
        :attr:`~cdpr_calib.rig_io.Rig.joint_covariance`), or None (the true rig).
    rig_uncertainty : add the pose covariance that the rig's calibration errors cause
        (:meth:`rig_covariance_of`, :mod:`cdpr_perception.rig_uncertainty`). None (default):
        on when ``rig_covariance`` is given; True: also without it, from the cameras' own
        ``cov_T_base_cam`` taken as independent (which overstates it: calibration errors are
        strongly correlated across cameras and largely cancel in the platform pose; on a
        calibrated half-resolution set camera errors of 0.1-0.15 deg gave a 0.07 deg pose
        error); False: off.
    """

    def __init__(self, cams: Sequence[PerceptionCamera], sigma_px: float = 0.05,
                 huber_k: float = 3.0, estimate_sigma: str = "never",
                 max_iterations: int = 20, reject_k: float = 4.0,
                 rig_uncertainty: bool | None = None, sigma_floor_px: float = 0.02,
                 min_residuals_always: int = 40,
                 rig_covariance: RigCovariance | None = None) -> None:
        self.reject_k = float(reject_k)
        self.min_residuals_always = int(min_residuals_always)
        self.sigma_floor_px = float(sigma_floor_px)
        self.cams = [_Cam(c) for c in cams]
        self.rig_layout: list[tuple[str, int]] = []
        self.rig_cov = np.zeros((0, 0))
        if rig_uncertainty is None:
            rig_uncertainty = rig_covariance is not None
        if rig_uncertainty:
            if rig_covariance is not None:
                names = [c.name for c in cams if c.name in rig_covariance.cameras]
                sub = rig_covariance.subset(names)
                self.rig_layout = list(zip(sub.cameras, sub.n_intrinsics, strict=True))
                self.rig_cov = sub.cov
            else:
                self.rig_layout, self.rig_cov = independent_layout(cams)
        self.rig_uncertainty = bool(self.rig_layout)
        self.sigma_px = float(sigma_px)
        self.huber_k = float(huber_k)
        if estimate_sigma not in ("never", "inflate", "always"):
            raise ValueError(f"estimate_sigma must be never|inflate|always, got {estimate_sigma}")
        self.estimate_sigma = estimate_sigma
        self.max_iterations = max_iterations
        self._pin = gtsam.noiseModel.Isotropic.Sigma(3, 1e-7)

    def _noise(self, J: FloatArray | None, robust: bool) -> gtsam.noiseModel.Base:
        if J is None:
            base: gtsam.noiseModel.Base = gtsam.noiseModel.Isotropic.Sigma(2, self.sigma_px)
        else:
            base = gtsam.noiseModel.Gaussian.Covariance(self.sigma_px**2 * (J @ J.T))
        if not robust:
            return base
        return gtsam.noiseModel.Robust.Create(
            gtsam.noiseModel.mEstimator.Huber.Create(self.huber_k), base)

    def build_graph(self, obs: list[CameraCorners], robust: bool = True
                    ) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values, int]:
        """Graph with one projection factor per corner observation; values hold the landmarks
        (the pose value is added by the caller). Returns (graph, values, n_obs)."""
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        n_obs = 0
        iso = self._noise(None, robust)  # one model for every distortion-free corner
        for o in obs:
            c = self.cams[o.cam_index]
            meas, J = c.measurements(o.uv)
            for k in range(o.n):
                noise = self._noise(J[k], robust) if J is not None else iso
                key = _L(int(o.corner_id[k]))
                if not values.exists(key):
                    p = o.p_platform[k]
                    values.insert(key, p)
                    graph.add(gtsam.PriorFactorPoint3(key, p, self._pin))
                graph.add(gtsam.GenericProjectionFactorCal3DS2(
                    meas[k], noise, _X, key, c.cal, c.pose_sensor))
                n_obs += 1
        return graph, values, n_obs

    def _solve(self, obs: list[CameraCorners], T_init: FloatArray, sigma: float
               ) -> tuple[FloatArray, Callable[[], FloatArray], int]:
        """Optimise the pose; returns it, a function giving its marginal covariance (gtsam's
        chart; computed on demand: a first pass that is re-solved never needs it) and the
        iterations."""
        old = self.sigma_px
        self.sigma_px = sigma
        try:
            graph, values, n_obs = self.build_graph(obs, robust=True)
        finally:
            self.sigma_px = old
        if n_obs < 3:
            raise ValueError(f"pose fusion needs >= 3 corners, got {n_obs}")
        values.insert(_X, gtsam.Pose3(np.linalg.inv(T_init)))
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(self.max_iterations)
        params.setRelativeErrorTol(1e-10)
        params.setAbsoluteErrorTol(1e-12)
        opt = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
        result = opt.optimize()
        T = np.asarray(np.linalg.inv(result.atPose3(_X).matrix()), dtype=np.float64)

        def marginal() -> FloatArray:
            return np.asarray(gtsam.Marginals(graph, result).marginalCovariance(_X))

        return T, marginal, int(opt.iterations())

    def fuse(self, obs: list[CameraCorners], T_init: FloatArray) -> FusionResult:
        """Optimise the pose from ``T_init`` (4, 4) and return it with its marginal covariance.

        With ``estimate_sigma`` other than ``'never'``, a second pass re-weights: the pixel
        noise is estimated robustly from the first pass's residuals, ``1.4826 median |r|`` over
        the ``2 n`` residual components, times ``sqrt(2 n / (2 n - 6))`` for the six degrees
        of freedom the fit took; corners beyond ``reject_k`` of it are dropped, and the graph
        is solved again with that sigma (``'inflate'``: never below the prior ``sigma_px``;
        ``'always'``: never below ``sigma_floor_px``, and as ``'inflate'`` with fewer than
        ``min_residuals_always`` residual components, where the median of so few residuals
        scatters by 1.17 / sqrt(2 n)); the covariance is the new graph's
        marginal. When no corner is dropped and the sigma is the prior's, the first solve is
        that graph already and is kept.

        Raises ValueError when fewer than 3 corners are given.
        """
        T, marginal, iters = self._solve(obs, T_init, self.sigma_px)
        sigma = self.sigma_px
        kept = obs
        if self.estimate_sigma != "never":
            res = [self._residuals_px(self.cams[o.cam_index], T, o) for o in obs]
            r_all = np.concatenate(res)
            n_res = r_all.size
            dof = np.sqrt(n_res / max(n_res - 6.0, 0.5 * n_res))
            s_rob = float(1.4826 * np.median(np.abs(r_all)) * dof)
            if self.estimate_sigma == "always" and n_res >= self.min_residuals_always:
                sigma = max(self.sigma_floor_px, s_rob)
            else:
                sigma = max(self.sigma_px, s_rob)
            thr = self.reject_k * sigma
            kept = []
            for o, r in zip(obs, res, strict=True):
                m = np.linalg.norm(r, axis=1) <= thr
                if m.any():
                    kept.append(o.subset(m))
            if sum(o.n for o in kept) < 4:
                kept = obs
            if sigma != self.sigma_px or sum(o.n for o in kept) != sum(o.n for o in obs):
                T, marginal, it2 = self._solve(kept, T, sigma)
                iters += it2
        chi2 = 0.0
        n_obs = 0
        rms: dict[int, float] = {}
        for o in kept:
            r = self._residuals_px(self.cams[o.cam_index], T, o)
            rms[o.cam_index] = float(np.sqrt(np.mean(r**2)))
            chi2 += float(np.sum(r**2)) / sigma**2
            n_obs += o.n
        cov = cov_base_from_gtsam_inverse(T, marginal())
        cov_rig = None
        if self.rig_uncertainty:
            cov_rig = self.rig_covariance_of(kept, T, sigma)
            cov = cov + cov_rig
        return FusionResult(T, cov, sigma, chi2, n_obs, rms, iters, kept, cov_rig)

    @staticmethod
    def _residuals_px(c: _Cam, T_base_platform: FloatArray, o: CameraCorners) -> FloatArray:
        T_cam_platform = np.linalg.inv(c.T_base_cam) @ T_base_platform
        if not c.pinhole:
            p_cam = o.p_platform @ T_cam_platform[:3, :3].T + T_cam_platform[:3, 3]
            return c.cam.project_cam(p_cam) - o.uv
        rvec = cv2.Rodrigues(T_cam_platform[:3, :3])[0]
        uv, _ = cv2.projectPoints(o.p_platform.reshape(-1, 1, 3), rvec, T_cam_platform[:3, 3],
                                  c.K, c.d)
        return uv.reshape(-1, 2) - o.uv

    def rig_covariance_of(self, obs: list[CameraCorners], T: FloatArray, sigma_px: float
                          ) -> FloatArray:
        """Pose covariance (6, 6, measurement convention) that the rig's calibration errors
        cause at the fitted pose ``T`` with the corners ``obs`` and noise ``sigma_px``:
        ``A C A^T`` of :func:`~cdpr_perception.rig_uncertainty.pose_calibration_covariance`
        (``C`` the rig's joint covariance over the pose cameras; a camera outside it
        contributes no error). Zero without a rig covariance or for a singular geometry."""
        if not self.rig_layout:
            return np.zeros((6, 6))
        cams = [c.cam for c in self.cams]
        out = pose_calibration_covariance(cams, obs, T, sigma_px, self.rig_layout,
                                          self.rig_cov, base_chart=True, strict=False)
        return out if np.all(np.isfinite(out)) else np.zeros((6, 6))

    def crb(self, obs: list[CameraCorners], T_true: FloatArray, sigma_px: float | None = None
            ) -> FloatArray:
        """Cramér–Rao bound (6, 6), measurement convention, of the pose from these corners
        (their ids, cameras and points; the pixel values are not used) at the true pose: the
        inverse Fisher information of the same (non-robust) graph linearised at ``T_true``."""
        s = self.sigma_px if sigma_px is None else float(sigma_px)
        old = self.sigma_px
        self.sigma_px = s
        try:
            graph, values, _ = self.build_graph(obs, robust=False)
        finally:
            self.sigma_px = old
        values.insert(_X, gtsam.Pose3(np.linalg.inv(T_true)))
        cov_eta = gtsam.Marginals(graph, values).marginalCovariance(_X)
        return cov_base_from_gtsam_inverse(T_true, cov_eta)
