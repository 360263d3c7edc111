"""Initial platform pose: per-camera planar PnP (IPPE, both solutions kept) and multi-camera
generalized PnP with RANSAC (pycolmap).

Everything returns ``T_base_platform`` (4, 4): the platform frame in the base frame. Camera
extrinsics are the calibrated ``T_base_cam``. pycolmap's convention is used only inside
:func:`generalized_pnp`: its "rig" is the base frame (the fixed cameras), its "world" is the
platform frame, so ``rig_from_world = T_base_platform`` and ``cams_from_rig[j] = T_cam_base``;
its pixel origin is +0.5 px from OpenCV's.

Lenses: OpenCV's PnP takes the radtan and rational cameras' distortion as it is; the corners
of an equidistant (fisheye) camera are first undistorted to the pixels of the distortion-free
pinhole camera with the same ``K`` (:func:`cdpr_perception.cameras.ideal_pixels`). pycolmap
gets each camera in its own model (``OPENCV``... ``FULL_OPENCV``, ``OPENCV_FISHEYE``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import pycolmap
from numpy.typing import NDArray

from cdpr_calib.lens import EQUIDISTANT, RADTAN, RATIONAL
from cdpr_core.types import FloatArray
from cdpr_perception.cameras import (
    PerceptionCamera,
    cam_dist,
    cam_K,
    cam_resolution,
    cam_T_base_cam,
    ideal_pixels,
)
from cdpr_perception.observations import CameraCorners, stack

COLMAP_PIXEL_OFFSET = 0.5
"""COLMAP pixel coordinates = OpenCV pixel coordinates + 0.5."""


@dataclass
class PoseCandidate:
    """A pose hypothesis with its provenance and reprojection figures."""

    T_base_platform: FloatArray
    source: str
    rms_px: float = float("nan")
    n_inliers: int = 0


def _T_from_rt(rvec: FloatArray, tvec: FloatArray) -> FloatArray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, float).reshape(3, 1))[0]
    T[:3, 3] = np.asarray(tvec, float).ravel()
    return T


def _rt_from_T(T: FloatArray) -> tuple[FloatArray, FloatArray]:
    rvec = np.asarray(cv2.Rodrigues(T[:3, :3])[0], dtype=np.float64).reshape(3)
    return rvec, np.asarray(T[:3, 3], dtype=np.float64).copy()


def reprojection_residuals(
    cam: PerceptionCamera, T_base_platform: FloatArray, obs: CameraCorners
) -> FloatArray:
    """Pixel residuals (n, 2) = projection of ``obs.p_platform`` at the pose minus ``obs.uv``.

    Points behind the camera get a residual of 1e6 px.
    """
    T_cam_platform = np.linalg.inv(cam_T_base_cam(cam)) @ T_base_platform
    if cam.lens in (RADTAN, RATIONAL):
        rvec, tvec = _rt_from_T(T_cam_platform)
        uv, _ = cv2.projectPoints(obs.p_platform.reshape(-1, 1, 3), rvec, tvec, cam_K(cam),
                                  cam_dist(cam))
    else:
        uv = cam.project_cam(obs.p_platform @ T_cam_platform[:3, :3].T + T_cam_platform[:3, 3])
    r = uv.reshape(-1, 2) - obs.uv
    depth = obs.p_platform @ T_cam_platform[2, :3] + T_cam_platform[2, 3]
    r[depth <= 0] = 1e6
    return r


def pnp_inputs(cam: PerceptionCamera, uv: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Pixels (n, 2), ``K`` (3, 3) and distortion for OpenCV's PnP functions: the camera's own
    for the radtan and rational lenses, the undistorted pinhole pixels with zero distortion
    for the others (the RMS PnP reports is then in those pixels)."""
    if cam.lens in (RADTAN, RATIONAL):
        return np.asarray(uv, float), cam_K(cam), cam_dist(cam)
    return ideal_pixels(cam, uv), cam_K(cam), np.zeros(5)


def ippe_candidates(cam: PerceptionCamera, obs: CameraCorners) -> list[PoseCandidate]:
    """Both IPPE solutions of every board seen by the camera (>= 4 corners), as platform poses.

    Returns up to 2 candidates per board, with their RMS on that board's corners.
    """
    uv_pnp, K, d = pnp_inputs(cam, obs.uv)
    T_base_cam = cam_T_base_cam(cam)
    out: list[PoseCandidate] = []
    for b in np.unique(obs.board):
        m = obs.board == b
        if m.sum() < 4:
            continue
        try:
            n, rvecs, tvecs, errs = cv2.solvePnPGeneric(
                obs.p_platform[m].reshape(-1, 1, 3), uv_pnp[m].reshape(-1, 1, 2), K, d,
                flags=cv2.SOLVEPNP_IPPE,
            )
        except cv2.error:
            continue
        errs = np.asarray(errs, float).ravel() if errs is not None else np.full(n, np.nan)
        for k in range(n):
            T = T_base_cam @ _T_from_rt(np.asarray(rvecs[k], np.float64),
                                        np.asarray(tvecs[k], np.float64))
            out.append(PoseCandidate(T, f"ippe:cam{obs.cam_index}:board{int(b)}:sol{k}",
                                     float(errs[k]), int(m.sum())))
    return out


def robust_score(
    cams: Sequence[PerceptionCamera], obs: list[CameraCorners], T_base_platform: FloatArray,
    scale_px: float = 3.0,
) -> float:
    """Cauchy reprojection cost ``sum log(1 + r^2 / scale^2)`` of a pose over all observations
    (lower is better): bounded influence of outliers, but still ordered for poor hypotheses."""
    total = 0.0
    for o in obs:
        r2 = np.sum(reprojection_residuals(cams[o.cam_index], T_base_platform, o) ** 2, axis=1)
        total += float(np.sum(np.log1p(np.minimum(r2, 1e12) / scale_px**2)))
    return total


def refine_single_camera(
    cam: PerceptionCamera, obs: CameraCorners, T_init: FloatArray
) -> FloatArray:
    """Levenberg-Marquardt PnP refinement (OpenCV) over all of one camera's corners."""
    T_base_cam = cam_T_base_cam(cam)
    rvec, tvec = _rt_from_T(np.linalg.inv(T_base_cam) @ T_init)
    uv_pnp, K, d = pnp_inputs(cam, obs.uv)
    rvec_r, tvec_r = cv2.solvePnPRefineLM(
        obs.p_platform.reshape(-1, 1, 3), uv_pnp.reshape(-1, 1, 2), K, d,
        rvec.reshape(3, 1).copy(), tvec.reshape(3, 1).copy(),
    )
    return T_base_cam @ _T_from_rt(np.asarray(rvec_r, np.float64), np.asarray(tvec_r, np.float64))


def single_camera_pnp(
    cam: PerceptionCamera, obs: CameraCorners
) -> PoseCandidate | None:
    """The best pose from one camera alone: all IPPE candidates of its boards scored on all its
    corners, the best refined by LM. None with fewer than 4 corners on one board."""
    cands = ippe_candidates(cam, obs)
    if not cands:
        return None
    best = min(cands, key=lambda c: robust_score([cam] * (obs.cam_index + 1), [obs],
                                                  c.T_base_platform))
    T = refine_single_camera(cam, obs, best.T_base_platform)
    r = reprojection_residuals(cam, T, obs)
    return PoseCandidate(T, f"pnp:cam{obs.cam_index}", float(np.sqrt(np.mean(r**2))), obs.n)


def disambiguate(
    cams: Sequence[PerceptionCamera], obs: list[CameraCorners],
    candidates: list[PoseCandidate],
) -> PoseCandidate | None:
    """The candidate that best explains every camera's corners (truncated reprojection cost):
    resolves each board's IPPE two-fold ambiguity with the other boards and cameras."""
    if not candidates:
        return None
    scores = [robust_score(cams, obs, c.T_base_platform) for c in candidates]
    return candidates[int(np.argmin(scores))]


def colmap_camera(cam: PerceptionCamera) -> pycolmap.Camera:
    """pycolmap camera of a calibrated camera (principal point +0.5 px): ``FULL_OPENCV`` for
    the radtan and rational lenses (radtan: ``k4 = k5 = k6 = 0``), ``OPENCV_FISHEYE`` for the
    equidistant one."""
    K = cam_K(cam)
    w, h = cam_resolution(cam)
    head = [K[0, 0], K[1, 1], K[0, 2] + COLMAP_PIXEL_OFFSET, K[1, 2] + COLMAP_PIXEL_OFFSET]
    if cam.lens is EQUIDISTANT:
        return pycolmap.Camera(model="OPENCV_FISHEYE", width=w, height=h,
                               params=head + [float(v) for v in cam.dist])
    d = np.zeros(8)
    d[:5] = cam_dist(cam)[:5]
    if cam.lens is RATIONAL:
        d[5:] = cam.dist[5:8]
    return pycolmap.Camera(model="FULL_OPENCV", width=w, height=h,
                           params=head + [float(v) for v in d])


def _rigid3d(T: NDArray[np.floating]) -> pycolmap.Rigid3d:
    return pycolmap.Rigid3d(np.asarray(T, float)[:3, :4])


@dataclass
class GeneralizedPnPResult:
    """Multi-camera pose and its inlier mask over the stacked observations."""

    T_base_platform: FloatArray
    inlier_mask: NDArray[np.bool_]
    rms_px: float


class GeneralizedPnP:
    """pycolmap generalized absolute pose (LO-RANSAC + refinement) for fixed pose cameras.

    Parameters
    ----------
    cams : the pose cameras (their order defines ``CameraCorners.cam_index``).
    max_error_px : RANSAC inlier threshold.
    min_trials : minimum RANSAC iterations (pycolmap's default 1000 is slow and unneeded).
    """

    def __init__(self, cams: Sequence[PerceptionCamera], max_error_px: float = 3.0,
                 min_trials: int = 30, seed: int = 0) -> None:
        self.cams = list(cams)
        self.colmap_cams = [colmap_camera(c) for c in self.cams]
        self.cams_from_rig = [_rigid3d(np.linalg.inv(cam_T_base_cam(c))) for c in self.cams]
        self.ransac = pycolmap.RANSACOptions(
            max_error=max_error_px, min_num_trials=min_trials, max_num_trials=2000,
            confidence=0.9999, random_seed=seed,
        )
        self.refine = pycolmap.AbsolutePoseRefinementOptions()

    def estimate(self, obs: list[CameraCorners]) -> GeneralizedPnPResult | None:
        """Pose from all observations, or None when fewer than 6 corners or no model found."""
        cam_idx, _, uv, p = stack(obs)
        if len(uv) < 6:
            return None
        ret = pycolmap.estimate_and_refine_generalized_absolute_pose(
            uv + COLMAP_PIXEL_OFFSET, p, [int(c) for c in cam_idx], self.cams_from_rig,
            self.colmap_cams, self.ransac, self.refine,
        )
        if ret is None:
            return None
        rig_from_world = ret["rig_from_world"]
        T = np.eye(4)
        T[:3, :4] = rig_from_world.matrix()
        mask = np.asarray(ret["inlier_mask"], dtype=bool)
        res = []
        for o in obs:
            res.append(reprojection_residuals(self.cams[o.cam_index], T, o))
        r = np.concatenate(res)
        rms = float(np.sqrt(np.mean(np.sum(r[mask] ** 2, axis=1)))) if mask.any() else np.nan
        return GeneralizedPnPResult(T, mask, rms)


def split_mask(obs: list[CameraCorners], mask: NDArray[np.bool_]) -> list[CameraCorners]:
    """Apply a mask over the stacked observations back to per-camera observations."""
    out, k = [], 0
    for o in obs:
        sub = o.subset(mask[k : k + o.n])
        k += o.n
        if sub.n:
            out.append(sub)
    return out
