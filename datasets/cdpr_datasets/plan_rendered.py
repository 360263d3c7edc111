"""Predicted pose sigma against the errors measured on rendered images.

:mod:`cdpr_datasets.plan_check` runs the estimators on exact projections plus the plan's
Gaussian corner noise; this module replaces those corners by the detector's on rendered
images, so everything the plan leaves out of its white-noise model (the renderer's
anti-aliasing, the image noise of the sensor preset, the detector's repeated errors, cables
across the target, corners the detectability proxy counts but the detector misses) shows in
the ratio.

At each checked pose of the plan's grid (the grid's corners and centre,
:func:`check_poses`), the pose cameras of the site's **true** rig render the platform with
the robot's cables, ``seeds`` times with new draws of the sensor preset's image noise, each
time at the pose moved by a small random jitter (``jitter_m``, ``jitter_rad``: the corner
errors of the renderer and the detector depend on each corner's sub-pixel phase and repeat
exactly at a fixed pose). Only the platform box's tiles are rendered
(:meth:`cdpr_datasets.render.CameraRenderer.render_into`, as the loop's ROI renderer does;
the rest of each image is black). Each frame set goes through
:class:`~cdpr_perception.frame_processor.FrameProcessor` (what ``cdpr perceive`` runs, per
frame, no smoother, no cables): marker detection in the tracking ROI of the previous pose
(here the true pose: it places the +40 px search box and seeds the marker-free corner
refinement in a camera whose markers are not decoded), point-symmetry corners,
generalized PnP, the GTSAM fusion and its densification. The error of each fused pose
against its truth (:func:`cdpr_core.geometry.pose_error_base`, rotation first) is compared
with :func:`cdpr_datasets.plan_pose.pose_bound` at the same poses (the RMS of the bound over
them), on the corners the plan's proxy counts and with the plan's ``noise.pose_px``.

Convention: like the plan's maps, norms: predicted ``sqrt(trace)`` of the translation
(rotation) block of the bound, measured ``sqrt(mean |e_t|^2)`` over the seeds; ratio =
measured / predicted, its 95 % interval by a bootstrap over the seeds. The measured error is
split into its mean over the seeds (``bias``: what does not average out around this pose)
and the seed-to-seed part (``spread``); the detected corners' error against the projected
truth is split the same way (per image axis, px).

:func:`rendered_tangent_check` does the same for the cables: the stereo cameras render the
bands of the cables' first metres (the loop's ROI bands) at the same jittered poses and the
frame processor measures every tangent at the true pose, against the plan's
:func:`~cdpr_datasets.plan_pose.tangent_bound`. :func:`calibration_vs_rig` compares the
plan's per-camera calibration bound, for the view plan of a rendered calibration set, with
the errors of that set's calibrated rig.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from cdpr_calib.rig_io import Rig
from cdpr_core.geometry import pose_error_base
from cdpr_core.types import FloatArray
from cdpr_datasets.make_sets import TENSION_METHOD, cable_polylines, cable_truth
from cdpr_datasets.plan_pose import (
    PlatformCorners,
    grid_poses,
    platform_observations,
    pose_bound,
    tangent_bound,
    tangent_cameras,
)
from cdpr_datasets.plan_whatif import apply_variant
from cdpr_datasets.render import NOISE_PRESETS, SiteRenderer
from cdpr_datasets.rendered_sensor import rois_of_points, rois_of_polyline
from cdpr_datasets.scene import FrameState, build_static_scene
from cdpr_datasets.site_plan import SitePlan
from cdpr_perception.frame_processor import FrameProcessor, ProcessorConfig
from cdpr_perception.observations import CameraCorners
from cdpr_servo.cable_parabolic import cable_state
from cdpr_servo.perception_cable_prior import RobotCablePrior, curve_of_state
from cdpr_servo.statics import InfeasiblePoseError, tension_distribution


@dataclass(frozen=True)
class RenderedCheckConfig:
    """Settings of :func:`rendered_pose_check` and :func:`rendered_tangent_check`.

    Attributes
    ----------
    resolution_scale : the cameras rendered, and planned, at this scale of their resolution
        (the plan's ``resolution_scale`` what-if on every checked camera: the detectability
        thresholds scale, the corner and ridge noise in px stay the plan's).
    seeds : image-noise draws per pose.
    noise : the renderer's sensor preset.
    roi_margin_px : margin of the rendered platform-box tiles at full resolution (scaled
        with the resolution, at least 48 px: the tracking search box is the target's corners
        + 40 px).
    cables : draw the robot's cables (they cross the target in some views).
    jitter_m, jitter_rad : each seed renders the platform at the pose moved by a Gaussian
        draw of these (1 sigma per axis of the translation and of the rotation vector): the
        renderer's and detector's corner errors depend on each corner's sub-pixel phase and
        repeat exactly at a fixed pose, so without it the seeds resample only the image
        noise (0: the fixed pose). The predicted sigma is evaluated at every drawn pose.
    seed : seed of the image noise, the jitter and the bootstrap.
    bootstrap : bootstrap resamples of the ratio's interval.
    """

    resolution_scale: float = 1.0
    seeds: int = 24
    noise: str = "ideal"
    roi_margin_px: float = 64.0
    cables: bool = True
    jitter_m: float = 0.01
    jitter_rad: float = float(np.radians(0.5))
    seed: int = 0
    bootstrap: int = 2000


def scaled_plan(plan: SitePlan, scale: float, role: str = "pose") -> SitePlan:
    """The plan with every camera of ``role`` (``"pose"``, ``"stereo"`` or ``"all"``) at
    ``scale`` of its resolution (the what-if ``resolution_scale``); the plan itself for 1."""
    if scale == 1.0:
        return plan
    names = [c.name for c in plan.rig.cameras if role in ("all", c.role)]
    return apply_variant(plan, {"name": f"{role} cameras at {scale:g} resolution",
                                "cameras": names, "resolution_scale": scale},
                         f"{plan.name}: resolution scale")


def check_poses(plan: SitePlan, grid: tuple[int, int, int] = (3, 3, 3)
                ) -> list[tuple[tuple[int, int, int], FloatArray]]:  # fmt: skip
    """The feasible poses among the corners and the centre of the plan's workspace on a
    ``grid`` (odd sizes put a node at the centre): (grid index, ``T_base_platform``)."""
    p = replace(plan, workspace=replace(plan.workspace, grid=grid))
    poses, index = grid_poses(p)
    centre = tuple(n // 2 for n in grid)
    out = []
    for T, idx in zip(poses, index, strict=True):
        corner = all(i in (0, n - 1) for i, n in zip(idx, grid, strict=True))
        if not (corner or idx == centre):
            continue
        try:
            tension_distribution(plan.robot, T, method=TENSION_METHOD)
        except (InfeasiblePoseError, ValueError):
            continue
        out.append((idx, T))
    return out


def jittered(T: FloatArray, sigma_m: float, sigma_rad: float, rng: np.random.Generator
             ) -> FloatArray:  # fmt: skip
    """``T`` (4, 4) moved by a Gaussian rotation vector (base frame, about the platform
    origin) and translation of these sigmas per axis; ``T`` itself for zero sigmas."""
    if sigma_m == 0.0 and sigma_rad == 0.0:
        return np.array(T, dtype=float)
    out = np.array(T, dtype=float)
    out[:3, :3] = Rotation.from_rotvec(rng.normal(0.0, sigma_rad, 3)).as_matrix() @ T[:3, :3]
    out[:3, 3] = T[:3, 3] + rng.normal(0.0, sigma_m, 3)
    return out


def _bootstrap_ratio(e2: FloatArray, sigma: float, n: int, rng: np.random.Generator
                     ) -> tuple[float, float]:  # fmt: skip
    """95 % percentile interval of ``sqrt(mean e2) / sigma`` resampling the seeds."""
    k = rng.integers(0, len(e2), size=(n, len(e2)))
    r = np.sqrt(e2[k].mean(axis=1)) / sigma
    lo, hi = np.percentile(r, [2.5, 97.5])
    return float(lo), float(hi)


def _corner_errors(cams: Sequence[Any], obs: Sequence[CameraCorners], T: FloatArray
                   ) -> dict[tuple[int, int], FloatArray]:  # fmt: skip
    """Detected minus projected true corner (px) per (camera index, corner id)."""
    out = {}
    R, t = T[:3, :3], T[:3, 3]
    for o in obs:
        uv = cams[o.cam_index].project(o.p_platform @ R.T + t)
        for cid, d in zip(o.corner_id, o.uv - uv, strict=True):
            out[(int(o.cam_index), int(cid))] = d
    return out


def _split_rms(samples: Sequence[FloatArray]) -> tuple[float, float, float]:
    """RMS per component of samples (n, d), of their mean, and of the deviations from it."""
    a = np.asarray(samples, float)
    m = a.mean(axis=0)
    dev = a - m
    dof = max(len(a) - 1, 1)
    return (float(np.sqrt(np.mean(a**2))), float(np.sqrt(np.mean(m**2))),
            float(np.sqrt(np.sum(dev**2) / (dof * a.shape[1]))))


class PoseRenderer:
    """The site's pose cameras (true rig) rendering the platform at a pose, and the frame
    processor of ``cdpr perceive`` on their images (module docstring); ``cache_dir`` keeps
    the cameras' ray maps between runs."""

    def __init__(self, plan: SitePlan, cfg: RenderedCheckConfig,
                 cache_dir: Path | None = None) -> None:
        if cfg.noise not in NOISE_PRESETS:
            raise ValueError(f"unknown noise preset '{cfg.noise}'; known: "
                             f"{sorted(NOISE_PRESETS)}")
        self.plan = plan
        self.cfg = cfg
        self.cams = plan.rig.by_role("pose")
        rig = Rig(list(self.cams), dict(plan.rig.metadata))
        cv2.setNumThreads(1)
        sensor = replace(NOISE_PRESETS[cfg.noise], occluders=0)
        self.renderer = SiteRenderer(rig, build_static_scene(plan.geometry, plan.targets),
                                     sensor, cache_dir=cache_dir)
        self.processor = FrameProcessor(self.cams, plan.targets, None,
                                        ProcessorConfig(cables=False, sigma_px=plan.noise.pose_px))
        self.margin_px = max(48.0, cfg.roi_margin_px * cfg.resolution_scale)
        lo, hi = plan.geometry.platform_box_min, plan.geometry.platform_box_max
        self._box = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                              for z in (lo[2], hi[2])])
        self._canvas = {c.name: np.zeros((c.resolution[1], c.resolution[0]), np.uint8)
                        for c in self.cams}

    def close(self) -> None:
        """Stop the processor's threads."""
        self.processor.close()

    def state(self, T: FloatArray) -> FrameState:
        """The platform at ``T`` with the robot's cables (the centroid tension distribution's
        catenaries), or without cables."""
        robot = self.plan.robot
        polys = cable_polylines(cable_truth(robot, T)) if self.cfg.cables else []
        return FrameState(T, polys, float(robot.cable.diameter_m))

    def measure(self, state: FrameState, seed: Sequence[int]
                ) -> tuple[FloatArray | None, list[CameraCorners], dict[str, str]]:  # fmt: skip
        """Render one frame set of ``state`` (image noise seeded by ``seed``; the platform
        box's tiles with :attr:`margin_px`, the rest of each image black) and process it from
        a cold tracking state with the true pose as the previous one: the fused pose (None
        when lost), the fused corners and each camera's detection mode."""
        T = np.asarray(state.T_base_platform, dtype=float)
        box = self._box @ T[:3, :3].T + T[:3, 3]
        imgs = {}
        for k, (name, r) in enumerate(self.renderer.renderers.items()):
            canvas = self._canvas[name]
            canvas[:] = 0
            rois = rois_of_points(r.cam, box, self.margin_px)
            r.render_into(state, np.random.default_rng([*seed, k]), rois, canvas,
                          adaptive=True)
            imgs[name] = canvas
        p = self.processor
        p.reset()
        p.last_pose = T.copy()
        m, ex = p.process(imgs, 0)
        return m.T_base_platform, list(ex.fused_corners), dict(ex.detection_modes)


def rendered_pose_check(plan: SitePlan, cfg: RenderedCheckConfig | None = None,
                        grid: tuple[int, int, int] = (3, 3, 3),
                        pose_indices: Sequence[int] | None = None,
                        progress: Callable[[int], object] | None = None,
                        cache_dir: Path | None = None) -> dict[str, Any]:
    """Predicted against measured pose error at the :func:`check_poses` of ``plan`` (module
    docstring); ``pose_indices`` selects some of them (to split a run); ``progress`` is
    called with 1 after each rendered frame set; ``cache_dir`` keeps the ray maps. Returns
    the per-pose table and the pooled ratios (JSON-ready; mm, deg, px)."""
    cfg = cfg or RenderedCheckConfig()
    sp = scaled_plan(plan, cfg.resolution_scale)
    poses = check_poses(sp, grid)
    chosen = range(len(poses)) if pose_indices is None else pose_indices
    target = PlatformCorners.of_plan(sp)
    cams = sp.rig.by_role("pose")
    sigma = sp.noise.pose_px
    rend = PoseRenderer(sp, cfg, cache_dir)
    rng = np.random.default_rng([cfg.seed, 29])
    rows = []
    try:
        for pi in chosen:
            idx, T = poses[pi]
            scale = [sp.detect_factor(c.name) for c in cams]
            obs = platform_observations(cams, target, T, scale)
            jit = np.random.default_rng([cfg.seed, 37, pi])
            errs, corners, n_fused, lost = [], [], [], 0
            mode_count: dict[str, int] = {}
            pred_cov, detected_cov = np.zeros((6, 6)), np.zeros((6, 6))
            for s in range(cfg.seeds):
                Ts = jittered(T, cfg.jitter_m, cfg.jitter_rad, jit)
                pred_cov += pose_bound(cams, platform_observations(cams, target, Ts, scale), Ts,
                                       sigma) / cfg.seeds
                T_est, fused, modes = rend.measure(rend.state(Ts), [cfg.seed, pi, s])
                for mode in modes.values():
                    mode_count[mode] = mode_count.get(mode, 0) + 1
                if progress is not None:
                    progress(1)
                if T_est is None:
                    lost += 1
                    continue
                errs.append(pose_error_base(T_est, Ts))
                corners.append(_corner_errors(cams, fused, Ts))
                n_fused.append({cams[o.cam_index].name: int(o.n) for o in fused})
                detected_cov += pose_bound(cams, fused, Ts, sigma)
            st = float(np.sqrt(np.trace(pred_cov[3:, 3:])))
            sr = float(np.sqrt(np.trace(pred_cov[:3, :3])))
            row: dict[str, Any] = {
                "grid_index": list(idx),
                "p_base_m": [float(v) for v in T[:3, 3]],
                "predicted_translation_mm": 1e3 * st,
                "predicted_rotation_deg": float(np.degrees(sr)),
                "predicted_corners": {cams[o.cam_index].name: int(o.n) for o in obs},
                "seeds": cfg.seeds, "lost": lost,
                "detection_modes": mode_count,
            }
            if errs:
                row.update(_measured(np.array(errs), st, sr, cfg, rng))
                dc = detected_cov / len(errs)
                row["predicted_with_detected_corners_translation_mm"] = \
                    1e3 * float(np.sqrt(np.trace(dc[3:, 3:])))
                row["predicted_with_detected_corners_rotation_deg"] = \
                    float(np.degrees(np.sqrt(np.trace(dc[:3, :3]))))
                row["fused_corners_mean"] = {
                    c.name: float(np.mean([n.get(c.name, 0) for n in n_fused])) for c in cams}
                row.update(_corner_stats(corners))
            rows.append(row)
    finally:
        rend.close()
    return {"site": plan.name, "resolution_scale": cfg.resolution_scale,
            "resolution": {c.name: list(c.resolution) for c in cams},
            "noise_preset": cfg.noise, "pose_px": sigma, "seeds": cfg.seeds,
            "jitter_mm": 1e3 * cfg.jitter_m, "jitter_deg": float(np.degrees(cfg.jitter_rad)),
            "cables": cfg.cables, "grid": list(grid), "poses_total": len(poses),
            "poses": rows, "pooled": pooled(rows, cfg)}


def _measured(e: FloatArray, st: float, sr: float, cfg: RenderedCheckConfig,
              rng: np.random.Generator) -> dict[str, Any]:
    """Measured RMS, ratio and interval, bias and spread of the errors ``e`` (n, 6)."""
    out: dict[str, Any] = {}
    for key, blk, sig, unit in (("translation", slice(3, 6), st, 1e3),
                                ("rotation", slice(0, 3), sr, float(np.degrees(1.0)))):
        v = e[:, blk]
        e2 = np.sum(v**2, axis=1)
        rms = float(np.sqrt(e2.mean()))
        mean = v.mean(axis=0)
        dof = max(len(v) - 1, 1)
        spread = float(np.sqrt(np.sum((v - mean) ** 2) / dof))
        suffix = "mm" if key == "translation" else "deg"
        out[f"measured_{key}_{suffix}"] = unit * rms
        out[f"ratio_{key}"] = rms / sig
        out[f"ratio_{key}_ci95"] = list(_bootstrap_ratio(e2, sig, cfg.bootstrap, rng))
        out[f"bias_{key}_{suffix}"] = unit * float(np.linalg.norm(mean))
        out[f"spread_{key}_{suffix}"] = unit * spread
        out[f"spread_ratio_{key}"] = spread / sig
        out[f"e2_{key}"] = [float(x) for x in e2]
    return out


def _corner_stats(corners: Sequence[dict[tuple[int, int], FloatArray]]) -> dict[str, float]:
    """The detected corners' error per image axis (px): all, the part repeated over the seeds
    (each corner's mean, for corners found in at least two seeds) and the seed-to-seed part."""
    keys: dict[tuple[int, int], list[FloatArray]] = {}
    for c in corners:
        for k, d in c.items():
            keys.setdefault(k, []).append(d)
    allv = np.array([d for v in keys.values() for d in v])
    rep = [v for v in keys.values() if len(v) >= 2]
    means = np.array([np.mean(v, axis=0) for v in rep]) if rep else np.zeros((0, 2))
    dev = [np.asarray(v) - np.mean(v, axis=0) for v in rep]
    n_dev = sum((len(v) - 1) * 2 for v in rep)
    return {
        "corner_rms_px": float(np.sqrt(np.mean(allv**2))) if len(allv) else float("nan"),
        "corner_repeated_rms_px": float(np.sqrt(np.mean(means**2))) if rep else float("nan"),
        "corner_spread_rms_px": (float(np.sqrt(sum(float(np.sum(d**2)) for d in dev) / n_dev))
                                 if n_dev else float("nan")),
        "corner_max_px": float(np.max(np.abs(allv))) if len(allv) else float("nan"),
    }


def pooled(rows: Sequence[dict[str, Any]], cfg: RenderedCheckConfig) -> dict[str, Any]:
    """Over the poses: ``sqrt(mean e^2 / sigma^2)`` pooled over poses and seeds with its
    bootstrap interval (seeds resampled within each pose), and the per-pose ratios' range;
    ``*_detected_*``: the same against the bound on the corners the detector fused."""
    rng = np.random.default_rng([cfg.seed, 31])
    out: dict[str, Any] = {"poses": len([r for r in rows if "ratio_translation" in r])}
    for key, unit in (("translation", 1e-3), ("rotation", float(np.radians(1.0)))):
        suffix = "mm" if key == "translation" else "deg"
        use = [r for r in rows if f"e2_{key}" in r]
        if not use:
            continue
        z = [np.asarray(r[f"e2_{key}"]) / (unit * r[f"predicted_{key}_{suffix}"]) ** 2
             for r in use]
        out[f"ratio_{key}"] = float(np.sqrt(np.mean(np.concatenate(z))))
        boots = []
        for _ in range(cfg.bootstrap):
            boots.append(np.mean(np.concatenate([a[rng.integers(0, len(a), len(a))]
                                                 for a in z])))
        out[f"ratio_{key}_ci95"] = [float(np.sqrt(v)) for v in np.percentile(boots, [2.5, 97.5])]
        r = [u[f"ratio_{key}"] for u in use]
        out[f"ratio_{key}_min_median_max"] = [float(np.min(r)), float(np.median(r)),
                                              float(np.max(r))]
        s = [u[f"spread_ratio_{key}"] for u in use]
        out[f"spread_ratio_{key}_min_median_max"] = [float(np.min(s)), float(np.median(s)),
                                                     float(np.max(s))]
        out[f"within_1.3_{key}"] = int(sum(1 / 1.3 <= v <= 1.3 for v in r))
        # the same against the bound on the corners the detector fused (the proxy aside)
        det = f"predicted_with_detected_corners_{key}_{suffix}"
        rd = [u[f"ratio_{key}"] * u[f"predicted_{key}_{suffix}"] / u[det] for u in use]
        zd = [np.asarray(u[f"e2_{key}"]) / (unit * u[det]) ** 2 for u in use]
        out[f"ratio_detected_{key}"] = float(np.sqrt(np.mean(np.concatenate(zd))))
        out[f"ratio_detected_{key}_min_median_max"] = [float(np.min(rd)), float(np.median(rd)),
                                                       float(np.max(rd))]
        out[f"within_1.3_detected_{key}"] = int(sum(1 / 1.3 <= v <= 1.3 for v in rd))
    return out


class CableRenderer:
    """The site's stereo cameras (true rig) rendering the cables' first metres (the loop's ROI
    bands: the horizontal span perception fits plus 0.5 m from each drawing point), and the
    frame processor's cable measurement at the true platform pose on their images."""

    def __init__(self, plan: SitePlan, cfg: RenderedCheckConfig,
                 cache_dir: Path | None = None) -> None:
        self.plan = plan
        self.cfg = cfg
        self.cams = plan.rig.by_role("stereo")
        if not self.cams:
            raise ValueError(f"{plan.name}: the rig has no stereo camera")
        rig = Rig(list(self.cams), dict(plan.rig.metadata))
        cv2.setNumThreads(1)
        sensor = replace(NOISE_PRESETS[cfg.noise], occluders=0)
        self.renderer = SiteRenderer(rig, build_static_scene(plan.geometry, plan.targets),
                                     sensor, cache_dir=cache_dir)
        pcfg = ProcessorConfig(sigma_px=plan.noise.pose_px)
        self.processor = FrameProcessor([*plan.rig.by_role("pose"), *self.cams], plan.targets,
                                        RobotCablePrior(plan.robot), pcfg)
        tc = pcfg.tangent
        self.tangent = tc
        self.reach_m = tc.x_start_m + tc.fit_length_m + 0.5
        self.margin_px = max(48.0, cfg.roi_margin_px * cfg.resolution_scale)
        self._canvas = {c.name: np.zeros((c.resolution[1], c.resolution[0]), np.uint8)
                        for c in self.cams}

    def close(self) -> None:
        """Stop the processor's threads."""
        self.processor.close()

    def measure(self, T: FloatArray, seed: Sequence[int]) -> tuple[list[FloatArray | None],
                                                                  FloatArray]:
        """Render the cable bands at pose ``T`` (image noise seeded by ``seed``) and measure
        every cable's tangent at ``T``: the measured ``u_A`` (None when not measured) and the
        true ones (k, 3)."""
        robot = self.plan.robot
        st = cable_truth(robot, T)
        polys = cable_polylines(st)
        state = FrameState(T, polys, float(robot.cable.diameter_m))
        near = [p[np.linalg.norm(p[:, :2] - p[0, :2], axis=1) <= self.reach_m] for p in polys]
        imgs = {}
        for k, (name, r) in enumerate(self.renderer.renderers.items()):
            canvas = self._canvas[name]
            canvas[:] = 0
            rois = [b for p in near if len(p) >= 2
                    for b in rois_of_polyline(r.cam, p, self.margin_px, piece_px=32.0)]
            r.render_into(state, np.random.default_rng([*seed, 100 + k]), rois, canvas)
            imgs[name] = canvas
        obs, _ = self.processor.measure_cables(imgs, T)
        return [o.u_A_base for o in obs], np.asarray(st.u_A_base, float)


def rendered_tangent_check(plan: SitePlan, cfg: RenderedCheckConfig | None = None,
                           grid: tuple[int, int, int] = (3, 3, 3),
                           pose_indices: Sequence[int] | None = None,
                           progress: Callable[[int], object] | None = None,
                           cache_dir: Path | None = None) -> dict[str, Any]:
    """Predicted against measured tangent error per cable at the :func:`check_poses` (the
    same jittered poses as :func:`rendered_pose_check`): the stereo cameras render the cable
    bands, the frame processor measures the tangents at the true pose; measured
    ``sqrt(mean angle^2)`` over the seeds against the plan's ``sqrt(trace)`` of the fit's
    bound (``ratio_fit``) and of the bound with its model floor (``ratio``, what the plan's
    maps show). Cables the plan or the perception does not measure are listed as such."""
    cfg = cfg or RenderedCheckConfig()
    sp = scaled_plan(plan, cfg.resolution_scale, role="all")
    poses = check_poses(sp, grid)
    chosen = range(len(poses)) if pose_indices is None else pose_indices
    rend = CableRenderer(sp, cfg, cache_dir)
    stereo = rend.cams
    rng = np.random.default_rng([cfg.seed, 41])
    rows: list[dict[str, Any]] = []
    try:
        for pi in chosen:
            idx, T = poses[pi]
            jit = np.random.default_rng([cfg.seed, 37, pi])
            k = sp.robot.n_cables
            fit2, full2 = np.zeros(k), np.zeros(k)
            e2: list[list[float]] = [[] for _ in range(k)]
            for s in range(cfg.seeds):
                Ts = jittered(T, cfg.jitter_m, cfg.jitter_rad, jit)
                th = tension_distribution(sp.robot, Ts, method=TENSION_METHOD)
                curves = [curve_of_state(cable_state(sp.robot, Ts, th), i) for i in range(k)]
                cams_of = tangent_cameras(stereo, curves, rend.tangent)
                for i, cv in enumerate(curves):
                    fit, full, _ = tangent_bound([stereo[j] for j in cams_of[i]], cv,
                                                 rend.tangent, sp.diameter_m, sp.noise.ridge_px)
                    fit2[i] += float(np.trace(fit)) / cfg.seeds
                    full2[i] += float(np.trace(full)) / cfg.seeds
                u_meas, u_true = rend.measure(Ts, [cfg.seed, pi, s])
                if progress is not None:
                    progress(1)
                for i, u in enumerate(u_meas):
                    if u is not None:
                        ang = float(np.arccos(np.clip(np.dot(u, u_true[i]), -1.0, 1.0)))
                        e2[i].append(ang**2)
            for i in range(k):
                row: dict[str, Any] = {"grid_index": list(idx), "cable": i + 1,
                                       "measured_seeds": len(e2[i])}
                if np.isfinite(full2[i]):
                    row["predicted_deg"] = float(np.degrees(np.sqrt(full2[i])))
                    row["predicted_fit_deg"] = float(np.degrees(np.sqrt(fit2[i])))
                if e2[i]:
                    a = np.asarray(e2[i])
                    row["measured_deg"] = float(np.degrees(np.sqrt(a.mean())))
                    row["e2"] = [float(v) for v in a]
                    if "predicted_deg" in row:
                        for key, v in (("ratio", full2[i]), ("ratio_fit", fit2[i])):
                            sig = float(np.sqrt(v))
                            row[key] = float(np.sqrt(a.mean())) / sig
                            row[f"{key}_ci95"] = list(_bootstrap_ratio(a, sig, cfg.bootstrap,
                                                                       rng))
                rows.append(row)
    finally:
        rend.close()
    summary = tangent_summary(rows)
    return {"site": plan.name, "resolution_scale": cfg.resolution_scale,
            "resolution": {c.name: list(c.resolution) for c in stereo},
            "noise_preset": cfg.noise, "ridge_px": sp.noise.ridge_px, "seeds": cfg.seeds,
            "jitter_mm": 1e3 * cfg.jitter_m, "jitter_deg": float(np.degrees(cfg.jitter_rad)),
            "grid": list(grid), "cables": rows, "summary": summary}


def tangent_summary(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Over the pose-cables of :func:`rendered_tangent_check`: counts (compared, planned but
    not measured, measured but not planned), the ratios' min / median / max, the pooled ratio
    ``sqrt(mean angle^2 / sigma^2)`` and how many are within 1.3."""
    both = [r for r in rows if "ratio" in r]
    summary: dict[str, Any] = {"pose_cables": len(rows), "compared": len(both),
                               "plan_only": sum(1 for r in rows if "predicted_deg" in r
                                                and "measured_deg" not in r),
                               "measured_only": sum(1 for r in rows if "measured_deg" in r
                                                    and "predicted_deg" not in r)}
    for key in ("ratio", "ratio_fit"):
        if both:
            v = [r[key] for r in both]
            summary[f"{key}_min_median_max"] = [float(np.min(v)), float(np.median(v)),
                                                float(np.max(v))]
            z = np.concatenate([np.asarray(r["e2"]) / np.radians(
                r["predicted_deg" if key == "ratio" else "predicted_fit_deg"]) ** 2
                for r in both])
            summary[f"{key}_pooled"] = float(np.sqrt(z.mean()))
            summary[f"within_1.3_{key}"] = int(sum(1 / 1.3 <= x <= 1.3 for x in v))
    return summary


def calibration_vs_rig(plan: SitePlan, calibrated: Rig, truth: Rig, frames: int, seed: int,
                       resolution_scale: float = 1.0, bootstrap: int = 2000
                       ) -> dict[str, Any]:  # fmt: skip
    """The plan's per-camera calibration sigma against the errors of a calibration of a
    rendered set (``calibrated`` against the set's ``truth`` rig,
    :func:`cdpr_calib.ba_problem.pose_error`): the plan with the set's view plan
    (``frames``, ``seed`` of ``cdpr dataset make --kind calibration``) at its resolution
    (every camera scaled by ``resolution_scale``). One calibration is one draw per camera:
    the per-camera ratios scatter like ``sqrt(chi2_3 / 3)``; the pooled ratio
    ``sqrt(mean |e|^2 / sigma^2)`` over the cameras has its 95 % interval by a bootstrap
    over the cameras (the cameras' errors are correlated through the gauge: a rough one)."""
    from cdpr_calib.ba_problem import pose_error
    from cdpr_datasets.plan_calib import calibration_bound, calibration_scene

    sp = scaled_plan(plan, resolution_scale, role="all")
    sp.calibration = replace(sp.calibration, frames=frames, seed=seed)
    bound = calibration_bound(calibration_scene(sp))
    rows, zr, zt = [], [], []
    for cam in truth.cameras:
        n = cam.name
        if n not in calibrated.names or n in bound.singular:
            rows.append({"camera": n, "missing": True})
            continue
        e = pose_error(calibrated[n].T_base_cam, cam.T_base_cam)
        sr, st = bound.rotation_sigma_rad(n), bound.translation_sigma_m(n)
        er, et = float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
        zr.append((er / sr) ** 2)
        zt.append((et / st) ** 2)
        rows.append({"camera": n, "predicted_rotation_deg": float(np.degrees(sr)),
                     "predicted_translation_mm": 1e3 * st,
                     "measured_rotation_deg": float(np.degrees(er)),
                     "measured_translation_mm": 1e3 * et,
                     "ratio_rotation": er / sr, "ratio_translation": et / st})
    rng = np.random.default_rng([seed, 43])
    out: dict[str, Any] = {"site": plan.name, "resolution_scale": resolution_scale,
                           "frames": frames, "seed": seed, "cameras": rows}
    for key, z in (("rotation", np.asarray(zr)), ("translation", np.asarray(zt))):
        if len(z):
            k = rng.integers(0, len(z), size=(bootstrap, len(z)))
            out[f"pooled_ratio_{key}"] = float(np.sqrt(z.mean()))
            out[f"pooled_ratio_{key}_ci95"] = [float(v) for v in
                                               np.sqrt(np.percentile(z[k].mean(axis=1),
                                                                     [2.5, 97.5]))]
    return out
