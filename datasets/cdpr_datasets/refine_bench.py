"""Benchmark of rig refinement from platform views (projection-only, no rendering).

A site (the ``cogiro-12`` preset, or :func:`second_site`, a different layout) provides the
true rig and the platform target. A "short calibration" is simulated by drawing every
camera's extrinsics from a calibration covariance around the truth (the drawn rig carries that
covariance, as a ``rig.yaml`` from ``cdpr calibrate`` would); a sequence of platform poses is
projected exactly through the true rig (the target's corners, white Gaussian noise of the
corner sigma). The rig is refined from the sequence (:func:`cdpr_calib.rig_refine.refine_rig`)
and the platform pose is estimated on *other* frames (fresh noise) with the true, the drawn and
the refined rig (:class:`cdpr_perception.pose_fusion.PoseFusion`), so that the figures compare
rigs, not fits to the refinement's own frames.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from cdpr_calib.camera_model import CameraModel
from cdpr_calib.rig_io import Rig
from cdpr_calib.rig_refine import (
    PlatformView,
    RefineOptions,
    common_motion_cov_at,
    refine_rig,
)
from cdpr_calib.targets import Targets
from cdpr_core.progress import progress_bar
from cdpr_core.types import FloatArray
from cdpr_perception import synthetic as S
from cdpr_perception.observations import CameraCorners
from cdpr_perception.pose_fusion import PoseFusion, pose_error_base
from cdpr_perception.pose_init import GeneralizedPnP
from cdpr_perception.target_detection import PlatformTarget


def calibration_cov(sigma_rot_deg: float, sigma_mm: float) -> FloatArray:
    """Isotropic ``cov_T_base_cam`` (6, 6): ``sigma_rot_deg`` per rotation axis,
    ``sigma_mm`` per translation axis (base-frame convention of CameraModel)."""
    return np.diag([np.radians(sigma_rot_deg) ** 2] * 3 + [(1e-3 * sigma_mm) ** 2] * 3)


def perturb_camera(cam: CameraModel, xi_base: FloatArray) -> CameraModel:
    """``cam`` moved by ``xi_base = (dtheta, dt)`` (6,) in the base frame: ``R' = Exp(dtheta)
    R``, ``t' = t + dt`` (the convention of ``cov_T_base_cam``)."""
    T = cam.T_base_cam.copy()
    T[:3, :3] = Rotation.from_rotvec(xi_base[:3]).as_matrix() @ T[:3, :3]
    T[:3, 3] = T[:3, 3] + xi_base[3:]
    return replace(cam, T_base_cam=T, extra=dict(cam.extra))


def draw_rig(rig_true: Rig, cov: FloatArray, rng: np.random.Generator) -> Rig:
    """A calibrated rig: every camera drawn from ``cov`` (6, 6) around the truth, carrying
    ``cov`` as its ``cov_T_base_cam``."""
    L = np.linalg.cholesky(cov)
    cams = [replace(perturb_camera(c, L @ rng.normal(size=6)), cov_T_base_cam=cov.copy())
            for c in rig_true.cameras]
    return Rig(cams, dict(rig_true.metadata))


def sequence_poses(n: int, T_center: FloatArray, rng: np.random.Generator,
                   spread_m: tuple[float, float, float] = (2.0, 1.5, 0.6),
                   tilt_deg: float = 8.0) -> list[FloatArray]:
    """``n`` platform poses (4, 4) of a smooth random motion around ``T_center`` (sums of a
    few sines per axis, like a robot going through its workspace)."""
    t = np.linspace(0.0, 1.0, n)
    out = []
    freqs = rng.uniform(0.5, 2.5, (6, 2))
    phases = rng.uniform(0, 2 * np.pi, (6, 2))
    amp = np.array([*spread_m, *(np.radians(tilt_deg),) * 3])
    for tk in t:
        s = np.sum(np.sin(2 * np.pi * freqs * tk + phases), axis=1) / 2.0 * amp
        T = np.array(T_center, float)
        T[:3, 3] += s[:3]
        T[:3, :3] = Rotation.from_rotvec(s[3:]).as_matrix() @ T[:3, :3]
        out.append(T)
    return out


def project_frames(pose_cams: list[Any], target: S.SyntheticTarget, poses: list[FloatArray],
                   sigma_px: float, rng: np.random.Generator) -> list[list[CameraCorners]]:
    """Exact projection of the target's corners through ``pose_cams`` plus white noise."""
    return [S.observe(pose_cams, target, T, sigma_px, rng) for T in poses]


def platform_views(names: list[str], frames: list[list[CameraCorners]]) -> list[PlatformView]:
    """Refinement views from per-frame corner observations (``cam_index`` into ``names``)."""
    return [PlatformView(names[o.cam_index], f, o.corner_id, o.p_platform, o.uv)
            for f, obs in enumerate(frames) for o in obs]


def estimate_poses(pose_cams: list[Any], frames: list[list[CameraCorners]], sigma_px: float,
                   rig_uncertainty: bool = False, common_cov_origin: FloatArray | None = None,
                   ) -> list[tuple[FloatArray, FloatArray] | None]:  # fmt: skip
    """Fused platform pose (4, 4) and covariance (6, 6) per frame (None when lost).

    ``rig_uncertainty``: add the cameras' ``cov_T_base_cam`` as independent
    (:class:`PoseFusion`); ``common_cov_origin``: add the rig's common rigid motion
    (:func:`cdpr_calib.rig_refine.common_motion_cov_at`, the refined rig's unobservable part).
    """
    gp = GeneralizedPnP(pose_cams)
    fu = PoseFusion(pose_cams, sigma_px=sigma_px, rig_uncertainty=rig_uncertainty)
    out: list[tuple[FloatArray, FloatArray] | None] = []
    for obs in frames:
        g = gp.estimate(obs) if obs else None
        if g is None:
            out.append(None)
            continue
        f = fu.fuse(obs, g.T_base_platform)
        cov = f.cov_pose
        if common_cov_origin is not None:
            cov = cov + common_motion_cov_at(common_cov_origin, f.T_base_platform[:3, 3])
        out.append((f.T_base_platform, cov))
    return out


def _pose_stats(est: list[tuple[FloatArray, FloatArray] | None], truth: list[FloatArray]
                ) -> dict[str, float]:  # fmt: skip
    et, er, nees = [], [], []
    for e, T in zip(est, truth, strict=True):
        if e is None:
            continue
        xi = pose_error_base(e[0], T)
        et.append(1e3 * float(np.linalg.norm(xi[3:])))
        er.append(float(np.degrees(np.linalg.norm(xi[:3]))))
        nees.append(float(xi @ np.linalg.solve(e[1], xi)) / 6.0)
    return {"trans_mm_mean": float(np.mean(et)), "rot_deg_mean": float(np.mean(er)),
            "nees_mean": float(np.mean(nees)), "frames": float(len(et))}


def rig_errors(rig: Rig, rig_true: Rig, names: list[str]) -> dict[str, float]:
    """Median / max over ``names`` of the extrinsic errors (deg, mm of the camera centre) and
    the NEES ``xi^T cov^-1 xi / 6`` of ``cov_T_base_cam``."""
    rot, tr, nees = [], [], []
    for n in names:
        c, t = rig.camera(n), rig_true.camera(n)
        xi = pose_error_base(c.T_base_cam, t.T_base_cam)
        rot.append(float(np.degrees(np.linalg.norm(xi[:3]))))
        tr.append(1e3 * float(np.linalg.norm(xi[3:])))
        if c.cov_T_base_cam is not None:
            nees.append(float(xi @ np.linalg.solve(c.cov_T_base_cam, xi)) / 6.0)
    return {"rot_deg_median": float(np.median(rot)), "rot_deg_max": float(np.max(rot)),
            "trans_mm_median": float(np.median(tr)), "trans_mm_max": float(np.max(tr)),
            "nees_mean": float(np.mean(nees)) if nees else float("nan")}


def second_site(seed: int = 3) -> tuple[Rig, Targets, FloatArray]:
    """A site unlike the preset: 6 pose cameras on a 14 x 9 m hexagon at 3.5-6 m height
    (another lens: 2048 x 1536, f = 1900 px), aimed at the workspace from various heights;
    the preset's platform target. Returns the rig, the targets and the platform's centre
    pose ``T_base_platform`` (4, 4)."""
    from cdpr_datasets.site_presets import load_site_preset

    _, targets, _ = load_site_preset()
    rng = np.random.default_rng(seed)
    cams = []
    centre = np.array([0.3, -0.2, 1.2])
    for j in range(6):
        a = np.radians(15.0 + 60.0 * j) + rng.normal(0, 0.05)
        eye = np.array([7.0 * np.cos(a), 4.5 * np.sin(a), 3.5 + 2.5 * (j % 2)])
        T = S.look_at(eye, centre + rng.normal(0, 0.3, 3))
        w, h = 2048, 1536
        K = np.array([[1900.0, 0.0, (w - 1) / 2 + rng.normal(0, 6)],
                      [0.0, 1900.0, (h - 1) / 2 + rng.normal(0, 6)], [0.0, 0.0, 1.0]])
        dist = np.array([-0.08, 0.02, 0.0, 0.0, 0.0])
        cams.append(CameraModel(f"hex{j}", "pose", None, "opencv", (w, h), K, dist, T))
    T_c = np.eye(4)
    T_c[:3, 3] = [0.3, -0.2, 0.6]
    return Rig(cams, {"site": "second site (hexagon, refine_bench.second_site)"}), targets, T_c


def preset_site() -> tuple[Rig, Targets, FloatArray]:
    """The ``cogiro-12`` preset: rig, targets and the task frame's origin as platform centre."""
    from cdpr_datasets.site_presets import load_site_preset
    from cdpr_servo.robot import load_robot

    rig, targets, _ = load_site_preset()
    robot = load_robot("cogiro")
    return rig, targets, robot.task_pose([0.5, 0.0, 0.0], [0.0, 0.0, 0.0])


def _ratios(r: dict[str, Any]) -> dict[str, float]:
    """The ratios the targets are stated in, from ``pose_true|drawn|refined`` and
    ``rig_drawn|refined`` figures."""
    pt, pd, pr = r["pose_true"], r["pose_drawn"], r["pose_refined"]
    rd, rr = r["rig_drawn"], r["rig_refined"]
    return {
        "pose_trans_refined_over_true": pr["trans_mm_mean"] / pt["trans_mm_mean"],
        "pose_rot_refined_over_true": pr["rot_deg_mean"] / pt["rot_deg_mean"],
        "pose_trans_drawn_over_true": pd["trans_mm_mean"] / pt["trans_mm_mean"],
        "pose_rot_drawn_over_true": pd["rot_deg_mean"] / pt["rot_deg_mean"],
        "pose_trans_refined_over_drawn": pr["trans_mm_mean"] / pd["trans_mm_mean"],
        "pose_rot_refined_over_drawn": pr["rot_deg_mean"] / pd["rot_deg_mean"],
        "rig_rot_drawn_over_refined": rd["rot_deg_median"] / rr["rot_deg_median"],
        "rig_trans_drawn_over_refined": rd["trans_mm_median"] / rr["trans_mm_median"],
    }


def refine_case(rig_true: Rig, targets: Targets, T_center: FloatArray, *,
                sigma_rot_deg: float, sigma_mm: float, n_frames: int = 150,
                n_test: int = 60, sigma_px: float = 0.08, seed: int = 0) -> dict[str, Any]:
    """One benchmark case: draw the rig, refine it from ``n_frames`` frames, compare the rig
    and the pose on ``n_test`` fresh frames with the true, drawn and refined rigs."""
    rng = np.random.default_rng(seed)
    pose_true = rig_true.by_role("pose")
    names = [c.name for c in pose_true]
    tgt = S.target_from_platform(PlatformTarget.from_targets(targets))
    drawn = draw_rig(rig_true, calibration_cov(sigma_rot_deg, sigma_mm), rng)
    poses = sequence_poses(n_frames, T_center, rng)
    frames = project_frames(pose_true, tgt, poses, sigma_px, rng)
    pose_drawn = [drawn.camera(n) for n in names]
    init = estimate_poses(pose_drawn, frames, sigma_px)
    views = platform_views(names, frames)
    start = {f: e[0] for f, e in enumerate(init) if e is not None}
    res = refine_rig(drawn, [v for v in views if v.frame_id in start], start, RefineOptions())
    test_poses = sequence_poses(n_test, T_center, rng)
    test = project_frames(pose_true, tgt, test_poses, sigma_px, rng)
    out: dict[str, Any] = {"frames": n_frames, "test_frames": n_test, "sigma_px": sigma_px,
                           "calibration_sigma": {"rot_deg": sigma_rot_deg, "mm": sigma_mm}}
    cm0 = np.asarray(res.rig.metadata["refinement"]["common_motion_cov_base_origin"])
    for key, rig in (("true", rig_true), ("drawn", drawn), ("refined", res.rig)):
        cams = [rig.camera(n) for n in names]
        out[f"pose_{key}"] = _pose_stats(
            estimate_poses(cams, test, sigma_px, rig_uncertainty=key == "drawn",
                           common_cov_origin=cm0 if key == "refined" else None), test_poses)
        if key != "true":
            out[f"rig_{key}"] = rig_errors(rig, rig_true, names)
    out["ratios"] = _ratios(out)
    out["refinement"] = res.summary()
    return out


CASES = {
    "preset_short_calibration": ("preset", 0.016, 0.5),
    "second_site_short_calibration": ("second", 0.016, 0.5),
    "preset_well_calibrated": ("preset", 0.0015, 0.15),
}
"""Benchmark cases: site, calibration 1-sigma per axis (deg, mm). The short calibration's
sigma gives the median camera errors of a short calibration measured on a foreign site
(0.024 deg / 0.74 mm); the well-calibrated one those of the 300-frame calibration."""

_MEAN_KEYS = ("trans_mm_mean", "rot_deg_mean", "nees_mean")


def run_refine_bench(n_seeds: int = 5, n_frames: int = 150, n_test: int = 60,
                     sigma_px: float = 0.08, cases: list[str] | None = None,
                     progress: bool = False) -> dict[str, Any]:
    """Every case of :data:`CASES` over ``n_seeds`` rig draws: the means over the draws of
    the pose figures (true / drawn / refined rig) and of the rig's median errors, with the
    ratios the targets are stated in, and the per-draw ratios' worst value."""

    out: dict[str, Any] = {"seeds": n_seeds, "frames": n_frames, "test_frames": n_test,
                           "sigma_px": sigma_px, "cases": {}}
    names = cases or list(CASES)
    todo = [(c, s) for c in names for s in range(n_seeds)]
    per: dict[str, list[dict[str, Any]]] = {c: [] for c in names}
    for case, seed in progress_bar(todo, desc="refine bench", enabled=progress):
        site, s_rot, s_mm = CASES[case]
        rig, targets, T_c = preset_site() if site == "preset" else second_site()
        per[case].append(refine_case(rig, targets, T_c, sigma_rot_deg=s_rot, sigma_mm=s_mm,
                                     n_frames=n_frames, n_test=n_test, sigma_px=sigma_px,
                                     seed=seed))
    for case, runs in per.items():
        agg: dict[str, Any] = {"calibration_sigma": runs[0]["calibration_sigma"]}
        for key in ("pose_true", "pose_drawn", "pose_refined"):
            agg[key] = {k: float(np.mean([r[key][k] for r in runs])) for k in _MEAN_KEYS}
        for key in ("rig_drawn", "rig_refined"):
            agg[key] = {k: float(np.mean([r[key][k] for r in runs])) for k in runs[0][key]}
        agg["ratios"] = _ratios(agg)
        agg["gauge_held_by_prior"] = runs[0]["refinement"]["gauge_held_by_prior"]
        agg["max_change_over_prior_sigma"] = float(max(
            max(c["change_deg"] / c["prior_sigma_deg"], c["change_mm"] / c["prior_sigma_mm"])
            for r in runs for c in r["refinement"]["cameras"].values()))
        agg["refine_runtime_s_mean"] = float(np.mean([r["refinement"]["runtime_s"]
                                                      for r in runs]))
        out["cases"][case] = agg
    return out


def health_case(rig_true: Rig, targets: Targets, T_center: FloatArray, *, n_frames: int,
                bump_frame: int | None = None, bump_camera: str | None = None,
                bump_xi_base: FloatArray | None = None, rig_sigma: tuple[float, float] | None
                = None, sigma_px: float = 0.08, fps: float = 30.0, seed: int = 0,
                options: Any = None, fused_start: bool = False, refine_frames: int = 0,
                drift_frames: int = 0) -> dict[str, Any]:  # fmt: skip
    """Bumped-camera detection on projection-only frames: the true rig projects, the camera
    ``bump_camera`` moved by ``bump_xi_base`` ((6,), base frame, :func:`perturb_camera`) from
    ``bump_frame`` on; the monitor holds the rig (the truth, or drawn from ``rig_sigma`` =
    (deg, mm) per axis when given: a refined rig's residual error) and is given the true
    platform pose moved by 0.02 deg / 2 mm as its starting point (it refines it from the
    admitted cameras; ``fused_start``: the pose fused from all the cameras instead, slower).
    ``drift_frames > 0``: the move grows linearly from 0 at ``bump_frame`` to
    ``bump_xi_base`` ``drift_frames`` later (a drifting camera) instead of at once.
    ``refine_frames > 0``: the drawn rig is first refined from that many frames
    (:func:`refine_rig`), and the monitor holds the refined rig with its covariances and noise.
    Returns the events, the detection delay
    [frames] and the false alarms (flags of other cameras, or before the bump; a drifting
    camera flagged again after its re-admission is not one)."""
    import time

    from cdpr_calib.camera_health import CameraHealthMonitor, HealthOptions
    from cdpr_calib.projection import K_dist_to_intrinsics
    from cdpr_calib.rig_refine import cov_right_from_base

    rng = np.random.default_rng(seed)
    names = [c.name for c in rig_true.by_role("pose")]
    tgt = S.target_from_platform(PlatformTarget.from_targets(targets))
    rig = rig_true if rig_sigma is None else draw_rig(rig_true, calibration_cov(*rig_sigma),
                                                      rng)
    if refine_frames:
        rp = sequence_poses(refine_frames, T_center, rng)
        fr = project_frames(rig_true.by_role("pose"), tgt, rp, sigma_px, rng)
        init = estimate_poses([rig.camera(n) for n in names], fr, sigma_px)
        start = {f: e[0] for f, e in enumerate(init) if e is not None}
        rig = refine_rig(rig, [v for v in platform_views(names, fr) if v.frame_id in start],
                         start).rig
    mon_cams = {}
    for n in names:
        c = rig.camera(n)
        cov = c.cov_T_base_cam if c.cov_T_base_cam is not None else \
            calibration_cov(*(rig_sigma or (0.003, 0.3)))
        s_px = c.extra.get("refinement", {}).get("sigma_px", sigma_px)
        mon_cams[n] = {"T_base_cam": c.T_base_cam, "intrinsics": K_dist_to_intrinsics(c.K, c.dist),
                       "cov_T_base_cam_right": cov_right_from_base(c.T_base_cam, cov),
                       "sigma_px": s_px}
    mon = CameraHealthMonitor(mon_cams, options or HealthOptions())
    def moved_rig(f: int) -> list[CameraModel]:
        if bump_frame is None or bump_xi_base is None or f < bump_frame:
            return rig_true.by_role("pose")
        k = min(1.0, (f - bump_frame) / drift_frames) if drift_frames else 1.0
        return [perturb_camera(c, k * np.asarray(bump_xi_base)) if c.name == bump_camera
                else c for c in rig_true.by_role("pose")]

    poses = sequence_poses(n_frames, T_center, rng)
    fu = PoseFusion([rig.camera(n) for n in names], sigma_px=sigma_px)
    gp = GeneralizedPnP([rig.camera(n) for n in names])
    excluded_frames = 0
    monitor_cpu = 0.0
    start_offset = np.eye(4)
    start_offset[:3, :3] = Rotation.from_rotvec(np.radians([0.02, 0.0, 0.0])).as_matrix()
    start_offset[:3, 3] = [0.002, 0.0, 0.0]
    for f, T in enumerate(poses):
        obs = project_frames(moved_rig(f), tgt, [T], sigma_px, rng)[0]
        if fused_start:
            g = gp.estimate(obs) if obs else None
            T0 = None if g is None else fu.fuse(obs, g.T_base_platform).T_base_platform
        else:
            T0 = T @ start_offset
        t_cpu = time.process_time()
        st = mon.update(f, f / fps, T0, {names[o.cam_index]: (o.p_platform, o.uv) for o in obs})
        monitor_cpu += time.process_time() - t_cpu
        excluded_frames += int(st.degraded)
    flags = [e for e in mon.events if e.kind == "flagged"]
    true_flags = [e for e in flags if bump_frame is not None and e.camera == bump_camera
                  and e.frame_id >= bump_frame]
    return {
        "frames": n_frames, "bump_frame": bump_frame, "bump_camera": bump_camera,
        "events": [e.as_dict() for e in mon.events],
        "detection_delay_frames": (true_flags[0].frame_id - int(bump_frame))
        if true_flags and bump_frame is not None else None,
        "false_alarms": len(flags) - len(true_flags),
        "flags_of_the_moved_camera": len(true_flags),
        "degraded_frames": excluded_frames,
        "threshold": mon.opts.threshold,
        "monitor_cpu_ms_per_frame": 1e3 * monitor_cpu / n_frames,
    }


def run_health_bench(n_frames: int = 1000, bump_frames: int = 100, sigma_px: float = 0.08,
                     camera: str = "cam02", seed: int = 0) -> dict[str, Any]:
    """Bumped-camera detection on the ``cogiro-12`` preset: false alarms over ``n_frames`` of
    an unmoved rig (the true rig, and a short-calibration rig refined from 150 frames), and
    the detection delay of a 0.05 deg rotation about each camera axis (x, y across the view;
    z the optical axis) and a 1 mm move along each, made at frame 60 of ``60 +
    bump_frames``."""
    rig, targets, T_c = preset_site()
    out: dict[str, Any] = {"sigma_px": sigma_px, "unmoved": {}, "bumps": {}}
    for key, kw in (("true_rig", {}),
                    ("refined_rig", {"rig_sigma": (0.016, 0.5), "refine_frames": 150})):
        r = health_case(rig, targets, T_c, n_frames=n_frames, sigma_px=sigma_px, seed=seed,
                        **kw)  # type: ignore[arg-type]
        out["unmoved"][key] = {"frames": n_frames, "false_alarms": r["false_alarms"],
                               "threshold": r["threshold"],
                               "monitor_cpu_ms_per_frame": r["monitor_cpu_ms_per_frame"]}
    R = rig.camera(camera).T_base_cam[:3, :3]
    for kind in ("rot", "trans"):
        for k, axis in enumerate("xyz"):
            a = R[:, k]
            xi = np.r_[np.radians(0.05) * a, 0, 0, 0] if kind == "rot" else \
                np.r_[0, 0, 0, 1e-3 * a]
            r = health_case(rig, targets, T_c, n_frames=60 + bump_frames, bump_frame=60,
                            bump_camera=camera, bump_xi_base=xi, sigma_px=sigma_px,
                            seed=seed + 1 + k, rig_sigma=(0.016, 0.5), refine_frames=150)
            back = [e for e in r["events"] if e["kind"] == "readmitted"]
            out["bumps"][f"{'0.05deg' if kind == 'rot' else '1mm'}_{axis}"] = {
                "detection_delay_frames": r["detection_delay_frames"],
                "false_alarms": r["false_alarms"],
                "readmitted_after_frames": back[0]["frame_id"] - 60 if back else None,
                "reestimated_shift_px": back[0]["shift_px"] if back else None,
            }
    a = R[:, 0]
    r = health_case(rig, targets, T_c, n_frames=60 + 400, bump_frame=60, bump_camera=camera,
                    bump_xi_base=np.r_[np.radians(0.05) * a, 0, 0, 0], sigma_px=sigma_px,
                    seed=seed + 9, rig_sigma=(0.016, 0.5), refine_frames=150,
                    drift_frames=300)
    first = [e for e in r["events"] if e["kind"] == "flagged"]
    out["drift_0.05deg_x_over_300_frames"] = {
        "detection_delay_frames": r["detection_delay_frames"],
        "drift_at_detection_deg": 0.05 * min(1.0, r["detection_delay_frames"] / 300)
        if r["detection_delay_frames"] is not None else None,
        "flags": len(first), "false_alarms": r["false_alarms"]}
    return out


def run_online_bench(n_frames: int = 1200, every_n: int = 600, window: int = 150,
                     stride: int = 4, fps: float = 30.0, sigma_px: float = 0.08, seed: int = 0
                     ) -> dict[str, Any]:  # fmt: skip
    """Online refinement on the ``cogiro-12`` preset (short-calibration rig drawn as in
    :data:`CASES`): ``n_frames`` projection-only frames fed to
    :class:`cdpr_perception.online_refine.OnlineRefiner` (refinement every ``every_n`` frames
    over the last ``window`` kept frames, every ``stride``-th, in a worker process). The frames
    are fed as fast as they come here, so fewer refinements run than in real time; CPU cost at
    ``fps`` frame sets/s: the worker's CPU time per refinement over the ``every_n / fps``
    seconds between refinements, plus the loop's own bookkeeping (``add``) per second, as a
    fraction of one core. Rig error of the prior and of the last swapped-in rig."""
    import time

    from cdpr_perception.online_refine import OnlineRefiner

    rig_true, targets, T_c = preset_site()
    rng = np.random.default_rng(seed)
    names = [c.name for c in rig_true.by_role("pose")]
    prior = draw_rig(rig_true, calibration_cov(0.016, 0.5), rng)
    tgt = S.target_from_platform(PlatformTarget.from_targets(targets))
    poses = sequence_poses(n_frames, T_c, rng)
    frames = project_frames(rig_true.by_role("pose"), tgt, poses, sigma_px, rng)
    est = estimate_poses([prior.camera(n) for n in names], frames, sigma_px)
    online = OnlineRefiner(prior, names, every_n=every_n, window=window, stride=stride)
    loop_cpu = 0.0
    try:
        for f, (obs, e) in enumerate(zip(frames, est, strict=True)):
            t0 = time.process_time()
            online.add(f, None if e is None else e[0], obs)
            loop_cpu += time.process_time() - t0
        online.wait()
    finally:
        online.close()
    per_refinement = online.worker_cpu_s / max(online.version, 1)
    return {
        "frames": n_frames, "every_n": every_n, "window": window, "stride": stride, "fps": fps,
        "refinements": online.version, "errors": online.errors,
        "worker_cpu_s_per_refinement": per_refinement, "loop_add_cpu_s": loop_cpu,
        "cpu_fraction_of_one_core": per_refinement / (every_n / fps)
        + loop_cpu / (n_frames / fps),
        "rig_prior": rig_errors(prior, rig_true, names),
        "rig_online": rig_errors(online.rig, rig_true, names),
    }
