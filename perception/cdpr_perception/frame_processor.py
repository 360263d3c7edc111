"""One frame set (all cameras) -> :class:`~cdpr_perception.measurement.Measurement`.

Per frame: check every image (missing, wrong size), detect the platform target in each pose
camera (tracking ROI from the previous pose, full-image fallback), estimate the pose
(generalized PnP with RANSAC over all corners, IPPE candidates disambiguated across cameras as
fallback), fuse the inlier corners in the GTSAM graph (pose + covariance), then measure every
cable's tangent at its drawing point in the stereo cameras that see its predicted ROI. The
pose is ``None`` when no camera sees the target: never the previous value passed as new.

Optionally the two pose baselines (best single-camera PnP, generalized PnP alone) and the
straight-line tangent baseline are computed on the same detections for the benchmark.
"""

from __future__ import annotations

import copy
import dataclasses
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from cdpr_calib.rig_covariance import RigCovariance
from cdpr_calib.saddle_refine import min_spacing_px
from cdpr_calib.targets import Targets
from cdpr_core.types import FloatArray
from cdpr_perception.cable_prior import CablePrior
from cdpr_perception.cable_tangent import (
    CableCurve,
    TangentConfig,
    measure_cable,
    measure_cables_sparse,
    prior_samples,
    project_stations,
    projected_lengths_px,
    roi_polyline,
    station_lengths_px,
    station_points,
)
from cdpr_perception.cameras import PerceptionCamera, cam_resolution
from cdpr_perception.measurement import CableObservation, CameraDiagnostics, Measurement
from cdpr_perception.observations import CameraCorners
from cdpr_perception.pose_fusion import PoseFusion
from cdpr_perception.pose_init import (
    GeneralizedPnP,
    disambiguate,
    ippe_candidates,
    single_camera_pnp,
    split_mask,
)
from cdpr_perception.target_detection import (
    DetectionResult,
    PlatformTarget,
    PlatformTargetDetector,
)

_R = TypeVar("_R")


@dataclass
class ProcessorConfig:
    """Tuning of the frame processor.

    Attributes
    ----------
    sigma_px : corner noise (1 sigma, px) assumed by the graph.
    estimate_sigma : a-posteriori covariance scaling, see :class:`PoseFusion`.
    tracking : use the previous pose to crop the detection ROI.
    baselines : also compute the benchmark baselines.
    cables : measure cable tangents.
    tangent : cable tangent tuning.
    marker_free_tracking : when no marker is decoded in a camera but a pose is predicted,
        refine the predicted corners directly (:meth:`PlatformTargetDetector.predicted_corners`).
    marker_retry_every : a camera in marker-free fallback mode still tries marker detection
        first every this many frames (a wrong lock would otherwise persist).
    predicted_primary : once the velocity is known (two consecutive poses), every pose camera
        uses the predicted corners (no marker decoding) and ONE pose camera per frame, in
        turn, also decodes its markers in the ROI to verify the lock
        (:meth:`FrameProcessor._lock_conflicts`); a conflict (a predicted corner on another
        id's saddle, or away from its own decoded one by more than ``verify_tol_px``) drops
        the lock: that frame is detected again from the markers in every camera.
    verify_tol_px, verify_tol_frac : the lock check's tolerance, ``max(verify_tol_px,
        verify_tol_frac * the smallest corner spacing in the image)``: the decoded corners are
        not refined (OpenCV's ChArUco corners: 1.1-1.7 px off the refined ones in median on
        half-resolution images, where a 1 px tolerance raised 10 false conflicts in 28
        frames), a slipped lock is a whole spacing off.
    predicted_min_cos : boards seen this far off their normal at most (cosine) are tracked
        by ``predicted_primary`` (on the rendered full-resolution sequence the predicted
        corners of boards at cosines 0.15-0.3 are as accurate as the others, 0.033 px RMS
        against 0.042 px for the marker path's inliers).
    threads : worker threads (OpenCV, numpy and the numba kernels release the GIL): the pose
        cameras' detection runs in parallel (in tracking mode: the lock verification beside
        the predicted corners), and with ``concurrent_cables`` the cables are measured
        concurrently with the pose, their ROI and prior from the predicted pose (the fit
        estimates the curve; the pose only places the cross-sections); 1 (default): everything
        in the calling thread. Measured on the shared 2-core machine (load 2.7-6.5, full-res
        sequence): 2 threads with concurrent cables cost 48-55 ms of CPU per frame set
        against 34-38 ms in one thread (the Python parts of the two threads contend for the
        GIL) and were not faster in wall time; 2 threads without them, the same as one.
    concurrent_cables : with ``threads > 1``, measure the cables in tracking mode
        concurrently with the pose (at the predicted pose); False: after the pose, at the
        estimated pose (the worker threads then serve the detection only).
    cable_repredict_m : the cables measured at the predicted pose are measured again at the
        estimated pose when the two differ by more than this (m, or a tenth of it in rad).
    densify : after a first fusion, add the target corners whose markers were not decoded
        (predicted at the fused pose, refined) and fuse again, in cameras with fewer than
        ``densify_below`` detected corners.
    initial_pose : prior ``T_base_platform`` for the first frame's marker-free tracking
        (e.g. the robot's parked home pose); None: none.
    rig_uncertainty : add to the pose covariance the part the rig's calibration errors cause
        (:class:`PoseFusion`'s ``rig_uncertainty``): None (default) when the processor is
        given the rig's joint covariance (a calibrated rig), False never.
    cable_threads : measure the cables in this many threads (OpenCV and numpy release the GIL
        in the filters and projections).
    monitor_cameras : run the camera health monitor on the pose cameras every frame
        (:mod:`cdpr_perception.camera_health_loop`): a camera whose residuals with the others
        jump or drift is left out of the pose until re-estimated and re-admitted, and
        ``Measurement.degraded_cameras`` names it; off by default.
    health : the monitor's settings (:class:`cdpr_calib.camera_health.HealthOptions`; None:
        its defaults). Its corner noise is ``sigma_px`` (a refined rig's per-camera estimate
        when the rig carries one).
    online_refine_every : refine the rig from the platform views every this many frames in a
        background process (:class:`cdpr_perception.online_refine.OnlineRefiner`; the given
        cameras and joint covariance are the prior of every refinement, so they need
        ``cov_T_base_cam``) and use each refined rig for the pose from the frame it is done
        (the health monitor, if on, restarts with it); 0 (default): off.
    online_refine_window, online_refine_stride : frames kept per refinement, keeping every
        ``stride``-th frame.
    """

    sigma_px: float = 0.05
    estimate_sigma: str = "always"
    tracking: bool = True
    baselines: bool = False
    cables: bool = True
    tangent: TangentConfig = field(default_factory=TangentConfig)
    cable_threads: int = 1
    marker_free_tracking: bool = True
    marker_retry_every: int = 10
    predicted_primary: bool = True
    verify_tol_px: float = 1.0
    verify_tol_frac: float = 0.25
    predicted_min_cos: float = 0.15
    threads: int = 1
    concurrent_cables: bool = True
    cable_repredict_m: float = 0.01
    densify: bool = True
    densify_below: int = 8
    initial_pose: FloatArray | None = None
    rig_uncertainty: bool | None = None
    monitor_cameras: bool = False
    health: Any = None
    online_refine_every: int = 0
    online_refine_window: int = 150
    online_refine_stride: int = 4


@dataclass
class FrameExtras:
    """What the benchmark needs besides the measurement.

    ``timing_s``: wall time per stage (``detection``, ``pnp``, ``graph``, ``cables``,
    ``total``; with ``threads > 1`` the cables overlap the others); ``cpu_s``: CPU time per
    stage (``time.thread_time`` summed over the threads that ran it); ``lock_check``: the
    camera whose lock was verified this frame and the outcome (``'cam02: ok'``,
    ``'cam02: conflict ...'``, ``'cam02: no markers'``), empty when none was; ``health``:
    the camera health monitor's status of the frame (``ProcessorConfig.monitor_cameras``);
    ``detected_corners``: every pose camera's detected corners, before the pose's outlier
    rejection (``fused_corners``: those the pose was fused from).
    """

    single_camera: dict[str, FloatArray] = field(default_factory=dict)
    generalized_pnp: FloatArray | None = None
    baseline_u_A: list[FloatArray | None] = field(default_factory=list)
    timing_s: dict[str, float] = field(default_factory=dict)
    cpu_s: dict[str, float] = field(default_factory=dict)
    lock_check: str = ""
    detection_modes: dict[str, str] = field(default_factory=dict)
    fused_corners: list[CameraCorners] = field(default_factory=list)
    sigma_px: float = float("nan")
    cov_rig: FloatArray | None = None
    health: Any = None
    detected_corners: list[CameraCorners] = field(default_factory=list)


class FrameProcessor:
    """Stateful per-sequence processor (the previous pose drives tracking and cable ROIs).

    Parameters
    ----------
    cameras : all cameras of the rig (roles ``pose`` and ``stereo``).
    targets : the set's targets (its ``platform`` list is the platform target).
    cable_prior : the predicted cables at a pose (e.g.
        ``cdpr_servo.perception_cable_prior.RobotCablePrior`` of the robot); the processor
        works on its own deep copy (its caches are per sequence). None disables cable
        measurement.
    config : tuning; default :class:`ProcessorConfig`.
    rig_covariance : the joint covariance of the rig's cameras (a calibrated rig's
        :attr:`~cdpr_calib.rig_io.Rig.joint_covariance`); None: the rig is taken as exact.
    """

    def __init__(self, cameras: Sequence[PerceptionCamera], targets: Targets,
                 cable_prior: CablePrior | None, config: ProcessorConfig | None = None,
                 rig_covariance: RigCovariance | None = None) -> None:
        self.cfg = config or ProcessorConfig()
        self.pose_cams = [c for c in cameras if c.role == "pose"]
        self.stereo_cams = [c for c in cameras if c.role == "stereo"]
        if not self.pose_cams:
            raise ValueError("the rig has no camera with role 'pose'")
        self.target = PlatformTarget.from_targets(targets)
        self.detector = PlatformTargetDetector(self.target)
        self.rig_covariance = rig_covariance
        self.monitor: Any = None
        self._build_pose(self.pose_cams, rig_covariance)
        self.online: Any = None
        self._rig_version = 0
        if self.cfg.online_refine_every > 0:
            from cdpr_calib.rig_io import Rig
            from cdpr_perception.online_refine import OnlineRefiner

            missing = [c.name for c in self.pose_cams if c.cov_T_base_cam is None]
            if missing:
                raise ValueError(f"online refinement needs the rig's covariances: camera(s) "
                                 f"{missing} have no cov_T_base_cam")
            self.online = OnlineRefiner(
                Rig(list(cameras), {}, rig_covariance), [c.name for c in self.pose_cams],
                every_n=self.cfg.online_refine_every, window=self.cfg.online_refine_window,
                stride=self.cfg.online_refine_stride)
        self.cable_prior: CablePrior | None = copy.deepcopy(cable_prior)
        self.last_pose: FloatArray | None = None
        self.prev_pose: FloatArray | None = None
        self._mode: dict[str, str] = {}
        self._n_frames = 0
        self._verify_turn = 0
        self._pool: ThreadPoolExecutor | None = None
        from cdpr_calib.saddle_kernel import warm_up as warm_up_saddles

        warm_up_saddles()  # the compiled saddle refinement, from numba's cache
        if cable_prior is not None and self.cfg.cables:
            from cdpr_perception.ridge_kernel import warm_up

            warm_up()  # the compiled ridge kernels, from numba's cache

    def _start_monitor(self) -> None:
        """(Re)start the camera health monitor on the current pose cameras."""
        if self.cfg.monitor_cameras:
            from cdpr_perception.camera_health_loop import monitor_for

            self.monitor = monitor_for(self.pose_cams, [c.name for c in self.pose_cams],
                                       self.cfg.sigma_px, self.cfg.health)

    def _build_pose(self, pose_cams: list[Any], rig_covariance: RigCovariance | None) -> None:
        """The pose's estimators around ``pose_cams``: the generalized PnP, the fusion (with
        ``rig_covariance``) and the health monitor."""
        self.pose_cams = pose_cams
        self.gpnp = GeneralizedPnP(pose_cams)
        self.fusion = PoseFusion(pose_cams, sigma_px=self.cfg.sigma_px,
                                 estimate_sigma=self.cfg.estimate_sigma,
                                 rig_covariance=rig_covariance,
                                 rig_uncertainty=self.cfg.rig_uncertainty)
        self._start_monitor()

    def _use_rig(self, rig: Any) -> None:
        """Use the refined ``rig``'s pose cameras (same names and order) for the pose from
        now on, with the rig's joint covariance (else the one given at construction)."""
        cov = rig.joint_covariance
        self._build_pose([rig.camera(c.name) for c in self.pose_cams],
                         cov if cov is not None else self.rig_covariance)

    def reset(self) -> None:
        """Forget the previous pose (next frame is a cold start)."""
        self.last_pose = None
        self.prev_pose = None
        self._mode = {}
        self._verify_turn = 0

    def _predicted_pose(self) -> FloatArray | None:
        """Constant-velocity prediction from the last two poses, else the last pose, else the
        configured initial guess (used only for marker-free tracking)."""
        if self.last_pose is None:
            return self.cfg.initial_pose
        if self.prev_pose is None:
            return self.last_pose
        return np.asarray(self.last_pose @ np.linalg.inv(self.prev_pose) @ self.last_pose,
                          dtype=np.float64)

    # ------------------------------------------------------------------ helpers
    @staticmethod
    def _check_image(cam: PerceptionCamera, img: Any) -> tuple[NDArray[np.uint8] | None, str]:
        if img is None:
            return None, "no image"
        arr = np.asarray(img)
        if arr.ndim == 3:
            arr = arr.mean(axis=2).astype(np.uint8)
        if arr.ndim != 2 or arr.size == 0:
            return None, f"unusable image of shape {arr.shape}"
        w, h = cam_resolution(cam)
        if arr.shape != (h, w):
            return None, (f"image is {arr.shape[1]}x{arr.shape[0]} px, the rig says {w}x{h}: "
                          "skipped")
        if arr.dtype != np.uint8:
            arr = np.clip(arr, 0, 255).astype(np.uint8)
        return arr, ""

    # ------------------------------------------------------------------ detection
    def _detect_camera(self, j: int, img: NDArray[np.uint8], T_pred: FloatArray | None,
                       n_frame: int) -> tuple[DetectionResult, float, float]:
        """Marker detection in pose camera ``j`` (ROI from the predicted pose, full-image
        fallback) with the predicted corners as fallback: (result, wall s, CPU s of this
        thread)."""
        t0, c0 = time.perf_counter(), time.thread_time()
        cam = self.pose_cams[j]
        det = self.detector
        roi = None
        if self.cfg.tracking and T_pred is not None and self.last_pose is not None:
            roi = det.predict_roi(cam, T_pred)
        res = DetectionResult(None, "none")
        marker_free = self.cfg.marker_free_tracking and T_pred is not None
        retry = n_frame % self.cfg.marker_retry_every == 0
        if marker_free and self._mode.get(cam.name) == "predicted-corners" and not retry:
            assert T_pred is not None
            pc = det.predicted_corners(img, cam, j, T_pred)
            if pc is not None and pc.n >= 4:
                res = DetectionResult(pc, "predicted-corners")
        if res.corners is None:
            res = det.detect(img, j, roi)
        if res.corners is None and marker_free and \
                self._mode.get(cam.name) != "predicted-corners":
            assert T_pred is not None
            pc = det.predicted_corners(img, cam, j, T_pred)
            if pc is not None and pc.n >= 4:
                res = DetectionResult(pc, "predicted-corners")
        return res, time.perf_counter() - t0, time.thread_time() - c0

    def _lock_conflicts(self, pred: CameraCorners, markers: CameraCorners) -> str:
        """Why the predicted corners ``pred`` disagree with the marker-decoded ``markers`` of
        the same image ('' when they agree): the corner ids found by both more than
        ``max(verify_tol_px, verify_tol_frac * corner spacing)`` apart (median), or a
        predicted corner within that distance of a decoded corner of another id (the lock
        slipped onto a neighbouring saddle: a whole spacing)."""
        tol = max(self.cfg.verify_tol_px,
                  self.cfg.verify_tol_frac * min(min_spacing_px(pred.uv),
                                                 min_spacing_px(markers.uv)))
        common, ip, im = np.intersect1d(pred.corner_id, markers.corner_id,
                                        return_indices=True)
        if len(common):
            # the median: a single decoded corner off its saddle (ChArUco interpolation, seen
            # 3.6 px off on a full-resolution frame) is not a slipped lock
            d = np.linalg.norm(pred.uv[ip] - markers.uv[im], axis=1)
            if np.median(d) > tol:
                return (f"conflict: the {len(common)} corners found both ways are "
                        f"{np.median(d):.1f} px apart (median)")
        dd = np.linalg.norm(pred.uv[:, None, :] - markers.uv[None, :, :], axis=2)
        near = (dd <= tol) & (pred.corner_id[:, None] != markers.corner_id[None, :])
        if near.any():
            a, b = np.argwhere(near)[0]
            return (f"conflict: predicted corner {int(pred.corner_id[a])} lies on decoded "
                    f"corner {int(markers.corner_id[b])}")
        return ""

    def _map(self, fn: Callable[[int], _R], items: Sequence[int]) -> list[_R]:
        """``fn`` over ``items``, in the worker threads when there are any."""
        pool = self._executor()
        if pool is None or len(items) < 2:
            return [fn(i) for i in items]
        return list(pool.map(fn, items))

    def _detect_all(self, checked: dict[int, NDArray[np.uint8]], T_pred: FloatArray | None,
                    primary: bool, extras: FrameExtras
                    ) -> tuple[dict[int, tuple[DetectionResult, float]], float]:
        """Detection in every pose camera with an image: camera index -> (result, wall s),
        and the CPU s summed over the threads.

        ``primary`` (tracking with a known velocity): the predicted corners of all cameras
        (one refinement over all, :meth:`PlatformTargetDetector.predicted_corners_multi`)
        while one camera, in turn, decodes its markers in the ROI in a worker thread to
        verify the lock; a camera without enough predicted corners falls back to its
        markers; a conflict detects every camera from its markers. Otherwise each camera's
        markers (in parallel with ``threads > 1``).
        """
        n_frame = self._n_frames
        idx = sorted(checked)
        if not primary or T_pred is None or not idx:
            outs = self._map(lambda j: self._detect_camera(j, checked[j], T_pred, n_frame), idx)
            return ({j: (o[0], o[1]) for j, o in zip(idx, outs, strict=True)},
                    sum(o[2] for o in outs))
        det = self.detector
        vj = idx[self._verify_turn % len(idx)]
        self._verify_turn += 1
        v_cam = self.pose_cams[vj]
        roi = det.predict_roi(v_cam, T_pred)

        def verify() -> tuple[DetectionResult | None, float]:
            c = time.thread_time()
            if roi is None:
                return None, 0.0
            r = det.verify_markers(checked[vj], vj, roi)
            return r, time.thread_time() - c

        pool = self._executor()
        job = pool.submit(verify) if pool is not None else None
        t0, c0 = time.perf_counter(), time.thread_time()
        pcs = det.predicted_corners_multi([(checked[j], self.pose_cams[j], j) for j in idx],
                                          T_pred, min_cos=self.cfg.predicted_min_cos)
        wall = (time.perf_counter() - t0) / len(idx)
        cpu = time.thread_time() - c0
        mk, cpu_v = job.result() if job is not None else verify()
        cpu += cpu_v
        pc_v = pcs[idx.index(vj)]
        if mk is None or mk.corners is None or pc_v is None:
            extras.lock_check = f"{v_cam.name}: not verified (no markers decoded in the ROI)"
        else:
            bad = self._lock_conflicts(pc_v, mk.corners)
            extras.lock_check = f"{v_cam.name}: " + (bad or "ok")
            if bad:  # the lock slipped: every camera from its markers this frame
                self._mode = {}
                outs = self._map(lambda j: self._detect_camera(j, checked[j], T_pred, n_frame),
                                 idx)
                return ({j: (o[0], o[1]) for j, o in zip(idx, outs, strict=True)},
                        cpu + sum(o[2] for o in outs))
        found: dict[int, tuple[DetectionResult, float]] = {}
        for j, pc in zip(idx, pcs, strict=True):
            if pc is not None and pc.n >= 4:
                found[j] = (DetectionResult(pc, "predicted-corners"), wall)
            else:  # too few predicted corners in this camera: its markers
                res, w, c = self._detect_camera(j, checked[j], T_pred, n_frame)
                found[j] = (res, wall + w)
                cpu += c
        return found, cpu

    def _executor(self) -> ThreadPoolExecutor | None:
        """The processor's worker threads (``threads > 1``), created on first use."""
        if self.cfg.threads <= 1:
            return None
        if self._pool is None:
            self._pool = ThreadPoolExecutor(self.cfg.threads,
                                            thread_name_prefix="cdpr-perception")
        return self._pool

    def close(self) -> None:
        """Stop the worker threads and the online refinement's worker process (a later
        :meth:`process` starts them again)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None
        if self.online is not None:
            self.online.close()

    def __enter__(self) -> FrameProcessor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ main
    def process(self, images: Mapping[str, Any], timestamp_ns: int = 0
                ) -> tuple[Measurement, FrameExtras]:
        """Measure one frame set; ``images`` maps camera name -> grey image (h, w) or None."""
        extras = FrameExtras()
        t_all = time.perf_counter()
        diags: list[CameraDiagnostics] = []
        T_pred = self._predicted_pose()
        tracking = self.cfg.tracking and self.last_pose is not None
        velocity = tracking and self.prev_pose is not None
        primary = velocity and self.cfg.predicted_primary and self.cfg.marker_free_tracking
        # ---- cables at the predicted pose, concurrently with the pose
        pool = self._executor()
        cable_job: Future[tuple[list[CableObservation], list[CameraDiagnostics],
                                FrameExtras, float, float]] | None = None
        cables_on = self.cfg.cables and self.cable_prior is not None
        if cables_on and pool is not None and tracking and T_pred is not None and \
                self.cfg.concurrent_cables:
            cable_job = pool.submit(self._cables_timed, images, T_pred)
        # ---- detection
        t0 = time.perf_counter()
        obs: list[CameraCorners] = []
        checked: dict[int, NDArray[np.uint8]] = {}
        for j, cam in enumerate(self.pose_cams):
            img, msg = self._check_image(cam, images.get(cam.name))
            d = CameraDiagnostics(cam.name, message=msg)
            if img is not None:
                checked[j] = img
            diags.append(d)
        found, extras.cpu_s["detection"] = self._detect_all(checked, T_pred, primary, extras)
        for j, (res, dt) in found.items():
            d, cam = diags[j], self.pose_cams[j]
            self._mode[cam.name] = res.mode
            extras.detection_modes[cam.name] = res.mode
            if res.corners is not None:
                obs.append(res.corners)
                d.n_corners = res.corners.n
            else:
                d.message = res.message
            d.time_s = dt
        extras.timing_s["detection"] = time.perf_counter() - t0
        extras.detected_corners = list(obs)
        self._n_frames += 1
        # ---- pose
        t0, c0 = time.perf_counter(), time.thread_time()
        T_est: FloatArray | None = None
        cov: FloatArray | None = None
        init = self.gpnp.estimate(obs) if obs else None
        T0: FloatArray | None
        if init is not None:
            extras.generalized_pnp = init.T_base_platform
            inliers = split_mask(obs, init.inlier_mask)
            T0 = init.T_base_platform
        else:
            inliers = obs
            cands = [c for o in obs for c in ippe_candidates(self.pose_cams[o.cam_index], o)]
            best = disambiguate(self.pose_cams, obs, cands)
            T0 = None if best is None else best.T_base_platform
        if self.cfg.baselines:
            for o in obs:
                sc = single_camera_pnp(self.pose_cams[o.cam_index], o)
                if sc is not None:
                    extras.single_camera[self.pose_cams[o.cam_index].name] = sc.T_base_platform
        extras.timing_s["pnp"] = time.perf_counter() - t0
        extras.cpu_s["pnp"] = time.thread_time() - c0
        t0, c0 = time.perf_counter(), time.thread_time()
        if T0 is not None and sum(o.n for o in inliers) >= 4:
            try:
                fr = self.fusion.fuse(inliers, T0)
                if self.cfg.densify:
                    dense = self._densify(checked, fr.inliers, fr.T_base_platform)
                    if sum(o.n for o in dense) > sum(o.n for o in fr.inliers):
                        fr = self.fusion.fuse(dense, fr.T_base_platform)
                T_est, cov = fr.T_base_platform, fr.cov_pose
                extras.fused_corners, extras.sigma_px = fr.inliers, fr.sigma_px
                extras.cov_rig = fr.cov_rig
                for d, j in ((d, j) for j, d in enumerate(diags)):
                    if j in fr.rms_px_per_camera:
                        d.rms_px = fr.rms_px_per_camera[j]
            except (ValueError, RuntimeError) as exc:
                for d in diags:
                    d.message = (d.message + "; " if d.message else "") + f"fusion failed: {exc}"
        extras.timing_s["graph"] = time.perf_counter() - t0
        extras.cpu_s["graph"] = time.thread_time() - c0
        excluded: list[str] = []
        if self.monitor is not None:
            T_est, cov, excluded = self.monitor_frame(T_est, cov, extras, timestamp_ns)
        if self.online is not None:
            c0 = time.thread_time()
            self.online.add(self._n_frames - 1, T_est, extras.fused_corners)
            if self.online.version != self._rig_version:  # a refinement was swapped in
                self._rig_version = self.online.version
                self._use_rig(self.online.rig)
            extras.cpu_s["online_refine"] = time.thread_time() - c0
        self.prev_pose = self.last_pose if T_est is not None else None
        self.last_pose = T_est
        # ---- cables
        cables: list[CableObservation] = []
        if cable_job is not None:
            cables, cdiags, cex, wall, cpu = cable_job.result()
            if T_est is not None and self._far(T_est, T_pred):
                # the prediction was off: measure again around the estimated pose
                cables, cdiags, cex, w2, c2 = self._cables_timed(images, T_est)
                wall, cpu = wall + w2, cpu + c2
            elif T_est is None:
                cables = [CableObservation(None, None, "no platform pose: cable ROI unknown")
                          ] * len(cables)
            diags += cdiags
            extras.baseline_u_A = cex.baseline_u_A
            extras.timing_s["cables"], extras.cpu_s["cables"] = wall, cpu
        elif cables_on:
            cables, cdiags, cex, wall, cpu = self._cables_timed(images, T_est)
            diags += cdiags
            extras.baseline_u_A = cex.baseline_u_A
            extras.timing_s["cables"], extras.cpu_s["cables"] = wall, cpu
        else:
            extras.timing_s["cables"] = extras.cpu_s["cables"] = 0.0
        extras.timing_s["total"] = time.perf_counter() - t_all
        extras.cpu_s["total"] = sum(extras.cpu_s.values())
        m = Measurement(int(timestamp_ns), T_est, cov, cables, diags)
        if excluded:
            from cdpr_perception.camera_health_loop import mark_degraded

            mark_degraded(m, excluded)
        return m, extras

    def monitor_frame(self, T_est: FloatArray | None, cov: FloatArray | None,
                      extras: FrameExtras, timestamp_ns: int
                      ) -> tuple[FloatArray | None, FloatArray | None, list[str]]:  # fmt: skip
        """The health monitor's update with the frame's fused pose ``T_est`` (4, 4), its
        covariance (6, 6) and every detected corner (``extras.detected_corners``, else
        ``extras.fused_corners``); a camera the monitor excludes is left out of the pose
        (fused again from ``extras.fused_corners`` without it) and of
        ``extras.fused_corners``. :meth:`process` calls it with ``monitor_cameras``. Returns
        the pose, its covariance and the excluded cameras."""
        from cdpr_perception.camera_health_loop import apply_health

        t0, c0 = time.perf_counter(), time.thread_time()
        m = Measurement(int(timestamp_ns), T_est, cov)
        names = [c.name for c in self.pose_cams]
        st = apply_health(self.monitor, names, self.fusion, m, extras.fused_corners,
                          1e-9 * timestamp_ns, self._n_frames - 1,
                          extras.detected_corners or None)
        extras.health = st
        if st.excluded:
            extras.fused_corners = [o for o in extras.fused_corners
                                    if names[o.cam_index] not in st.excluded]
        extras.timing_s["health"] = time.perf_counter() - t0
        extras.cpu_s["health"] = time.thread_time() - c0
        return m.T_base_platform, m.cov_pose, list(st.excluded)

    def _far(self, T_a: FloatArray, T_b: FloatArray | None) -> bool:
        """Whether two poses differ by more than ``cable_repredict_m`` (or a tenth of it in
        rotation-matrix entries)."""
        if T_b is None:
            return True
        tol = self.cfg.cable_repredict_m
        return bool(np.linalg.norm(T_a[:3, 3] - T_b[:3, 3]) > tol
                    or np.abs(T_a[:3, :3] - T_b[:3, :3]).max() > tol / 10)

    def _cables_timed(self, images: Mapping[str, Any], T: FloatArray | None
                      ) -> tuple[list[CableObservation], list[CameraDiagnostics], FrameExtras,
                                 float, float]:
        """:meth:`_cables` with its own diagnostics and extras, wall and thread CPU s."""
        t0, c0 = time.perf_counter(), time.thread_time()
        ex = FrameExtras()
        diags: list[CameraDiagnostics] = []
        cables = self._cables(images, T, ex, diags)
        return cables, diags, ex, time.perf_counter() - t0, time.thread_time() - c0

    def _densify(self, images: dict[int, NDArray[np.uint8]], obs: list[CameraCorners],
                 T: FloatArray) -> list[CameraCorners]:
        """Add the corners the marker detection missed: every corner predicted at the fused
        pose ``T`` and refined (:meth:`PlatformTargetDetector.predicted_corners`, shift limit
        15 % of the spacing), for ids not already observed by that camera, in the cameras
        whose marker detection gave fewer than ``densify_below`` corners (cornerSubPix corners
        are less accurate than ChArUco's: on full-resolution sets densifying every camera made
        the covariance optimistic, NEES 1.5)."""
        by_cam = {o.cam_index: o for o in obs}
        out = []
        for j, img in images.items():
            old = by_cam.get(j)
            if old is not None and old.n >= self.cfg.densify_below:
                out.append(old)
                continue
            pc = self.detector.predicted_corners(img, self.pose_cams[j], j, T,
                                                 max_shift_frac=0.15)
            if pc is None:
                if old is not None:
                    out.append(old)
                continue
            if old is None:
                out.append(pc)
                continue
            new = ~np.isin(pc.corner_id, old.corner_id)
            add = pc.subset(new)
            out.append(CameraCorners(j, np.concatenate([old.board, add.board]),
                                     np.concatenate([old.corner_id, add.corner_id]),
                                     np.concatenate([old.uv, add.uv]),
                                     np.concatenate([old.p_platform, add.p_platform])))
        return out

    def _cameras_for(self, prior: CableCurve) -> list[PerceptionCamera]:
        """Stereo cameras where the predicted cable is long enough in the image (>= 100 px and
        >= 30 % of the best camera's projected length)."""
        tc = self.cfg.tangent
        lengths = []
        for c in self.stereo_cams:
            roi = roi_polyline(c, prior, tc.x_start_m, tc.x_start_m + tc.fit_length_m)
            lengths.append(0.0 if roi is None else
                           float(np.sum(np.linalg.norm(np.diff(roi, axis=0), axis=1))))
        best = max(lengths, default=0.0)
        return [c for c, n in zip(self.stereo_cams, lengths, strict=True)
                if n >= max(100.0, 0.3 * best)]

    def _cameras_for_all(self, priors: Sequence[CableCurve]) -> list[list[PerceptionCamera]]:
        """:meth:`_cameras_for` of every prior, one projection per camera."""
        tc = self.cfg.tangent
        x_lo, x_hi = tc.x_start_m, tc.x_start_m + tc.fit_length_m
        pts = prior_samples(priors, x_lo, x_hi)
        L = np.array([projected_lengths_px(c, priors, x_lo, x_hi, samples_base=pts)
                      for c in self.stereo_cams]).reshape(len(self.stereo_cams), len(priors))
        return self._select_cameras(L)

    def _select_cameras(self, L: FloatArray) -> list[list[PerceptionCamera]]:
        """Per cable, the stereo cameras whose projected length ``L[camera, cable]`` (px) is
        >= 100 px and >= 30 % of the best camera's (:meth:`_cameras_for`)."""
        best = L.max(axis=0, initial=0.0)
        return [[c for j, c in enumerate(self.stereo_cams) if L[j, i] >= max(100.0, 0.3 * best[i])]
                for i in range(L.shape[1])]

    def _stations_all(self, priors: Sequence[CableCurve]
                      ) -> tuple[list[list[PerceptionCamera]],
                                 dict[tuple[int, int], tuple[FloatArray, FloatArray]]]:
        """The sparse path's stations of every prior projected in every stereo camera (one
        projection per camera, :func:`project_stations`) and the cameras of each cable chosen
        from them (:meth:`_select_cameras` on the stations' projected lengths, instead of
        :meth:`_cameras_for_all`'s separate projection)."""
        tc = self.cfg.tangent
        x_lo, x_hi = tc.x_start_m, tc.x_start_m + tc.fit_length_m
        L = np.zeros((len(self.stereo_cams), len(priors)))
        stations: dict[tuple[int, int], tuple[FloatArray, FloatArray]] = {}
        pts = station_points(priors, x_lo, x_hi, tc.n_stations)
        for j, c in enumerate(self.stereo_cams):
            uv, depth = project_stations(c, priors, x_lo, x_hi, tc.n_stations, pts)
            L[j] = station_lengths_px(c, uv, depth, tc.n_stations)
            for i, p in enumerate(priors):
                stations[(id(c), id(p))] = (uv[i], depth[i])
        return self._select_cameras(L), stations

    def measure_cables(self, images: Mapping[str, Any], T_base_platform: FloatArray | None
                       ) -> tuple[list[CableObservation], list[CameraDiagnostics]]:
        """Cable tangents of one frame set at a given platform pose (e.g. one measured in an
        earlier sequential pass); returns the observations and the stereo cameras' diagnostics.
        """
        diags: list[CameraDiagnostics] = []
        if self.cable_prior is None:
            return [], diags
        return self._cables(images, T_base_platform, FrameExtras(), diags), diags

    def _cables(self, images: Mapping[str, Any], T: FloatArray | None, extras: FrameExtras,
                diags: list[CameraDiagnostics]) -> list[CableObservation]:
        assert self.cable_prior is not None
        k = int(self.cable_prior.n_cables)
        extras.baseline_u_A = [None] * k
        if T is None:
            return [CableObservation(None, None, "no platform pose: cable ROI unknown")] * k
        try:
            priors = self.cable_prior.curves(T)
        except Exception as exc:  # infeasible pose, slack cable: report, do not crash
            return [CableObservation(None, None, f"cable model failed at this pose: {exc}")] * k
        if len(priors) != k:
            raise ValueError(f"the cable prior gave {len(priors)} curves for {k} cables")
        imgs: dict[str, NDArray[np.uint8] | None] = {}
        for cam in self.stereo_cams:
            img, msg = self._check_image(cam, images.get(cam.name))
            imgs[cam.name] = img
            diags.append(CameraDiagnostics(cam.name, message=msg))
        tc = self.cfg.tangent
        diameter = float(self.cable_prior.diameter_m)
        sparse: dict[int, tuple[CableObservation, FloatArray | None]] = {}
        full_cfg = tc
        if tc.method == "sparse":
            # all cables on the sparse path in one fit; the full path for those it misses
            cams_of, stations = self._stations_all(priors)
            seen = [i for i in range(k) if cams_of[i]]
            res_sp = measure_cables_sparse(
                [(cams_of[i], [imgs[c.name] for c in cams_of[i]], priors[i]) for i in seen],
                tc, baseline=self.cfg.baselines, diameter_m=diameter, stations=stations)
            sparse = {i: (r.observation, r.baseline_u_A_base)
                      for i, r in zip(seen, res_sp, strict=True)
                      if r.observation.u_A_base is not None}
            full_cfg = dataclasses.replace(tc, method="full")
        else:
            cams_of = self._cameras_for_all(priors)

        def one(i: int) -> tuple[CableObservation, FloatArray | None]:
            if i in sparse:
                return sparse[i]
            prior, cams = priors[i], cams_of[i]
            if not cams:
                return CableObservation(None, None, "no stereo camera sees the predicted "
                                                    "cable"), None
            res = measure_cable(cams, [imgs[c.name] for c in cams], prior, full_cfg,
                                baseline=self.cfg.baselines, diameter_m=diameter)
            return res.observation, res.baseline_u_A_base

        if self.cfg.cable_threads > 1:
            with ThreadPoolExecutor(self.cfg.cable_threads) as pool:
                results = list(pool.map(one, range(k)))
        else:
            results = [one(i) for i in range(k)]
        for i, (_, b) in enumerate(results):
            extras.baseline_u_A[i] = b
        return [r[0] for r in results]
