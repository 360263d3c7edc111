"""Benchmarks of the synthetic site: rendering speed and the corner error of each noise preset.

- :func:`bench_render`: time to render a full 12-camera frame set (CPU time of this process
  with OpenCV limited to one thread, so "on one core"), the one-off set-up (ray maps, static
  layer), and the ROI mode used in closed loops (platform box for the pose cameras, the first
  2.5 m of the cables for the stereo pairs).
- :func:`bench_corners`: per noise preset, OpenCV's ChArUco corners (ArUco detection,
  ChArUco interpolation, ``cornerSubPix``) against the projected truth, median and p95 px.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import replace
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from cdpr_calib.camera_model import CameraModel
from cdpr_calib.image_set import DatasetReader
from cdpr_calib.targets import Targets, cv_board
from cdpr_core.types import FloatArray
from cdpr_datasets.corner_check import auto_refine_window, true_corners_px
from cdpr_datasets.make_sets import (
    SITE_PRESETS,
    cable_truth,
    calibration_plan,
    frame_state,
    paper_task_poses,
)
from cdpr_datasets.render import NOISE_PRESETS, CameraRenderer, Roi, SiteRenderer
from cdpr_datasets.scene import build_static_scene
from cdpr_datasets.sensor_model import at_resolution
from cdpr_datasets.site_presets import load_site_preset
from cdpr_servo.cable_parabolic import cable_profile_base
from cdpr_servo.robot import load_robot


def _roi_of(cam: CameraModel, pts: FloatArray, margin: int) -> list[Roi]:
    front = cam.points_in_front(pts)
    if not np.any(front):
        return []
    uv = cam.project(pts[front])
    uv = uv[cam.in_image(uv, -200)]
    if len(uv) == 0:
        return []
    x0, y0 = np.floor(uv.min(axis=0)).astype(int) - margin
    x1, y1 = np.ceil(uv.max(axis=0)).astype(int) + margin
    x0, y0 = max(0, x0), max(0, y0)
    x1, y1 = min(cam.width, x1), min(cam.height, y1)
    return [(int(x0), int(y0), int(x1), int(y1))] if x1 > x0 and y1 > y0 else []


def closed_loop_rois(rig: Any, robot: Any, T: FloatArray, site: Any, margin: int = 16
                     ) -> dict[str, list[Roi]]:  # fmt: skip
    """ROIs a closed loop would ask for: the platform in the pose cameras, the first 2.5 m of
    each corner's cables in its stereo pair."""
    lo, hi = site.platform_box_min, site.platform_box_max
    box = np.array(
        [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    )
    box_base = box @ T[:3, :3].T + T[:3, 3]
    st = cable_truth(robot, T)
    out: dict[str, list[Roi]] = {}
    for cam in rig.cameras:
        if cam.role == "pose":
            out[cam.name] = _roi_of(cam, box_base, margin)
        else:
            rois: list[Roi] = []
            for i in range(robot.n_cables):
                p = cable_profile_base(st, i, np.linspace(0, 1, 400))
                d = np.linalg.norm(p - st.A_base[i], axis=1)
                rois += _roi_of(cam, p[d < 2.5], margin)
            out[cam.name] = rois
    return out


def bench_render(resolution_scale: float = 1.0, noise: str = "nominal", frames: int = 3,
                 preset: str = "cogiro", progress: Any = None) -> dict[str, Any]:  # fmt: skip
    """Time the renderer on the paper's task poses; see the module docstring."""
    cv2.setNumThreads(1)
    robot_name, site_name = SITE_PRESETS[preset]
    robot = load_robot(robot_name)
    rig, targets, site = load_site_preset(site_name)
    rig = rig.scaled(resolution_scale) if resolution_scale != 1.0 else rig
    scene = build_static_scene(site, targets)
    c0, w0 = time.process_time(), time.perf_counter()
    sr = SiteRenderer(rig, scene, at_resolution(NOISE_PRESETS[noise], resolution_scale))
    setup_cpu, setup_wall = time.process_time() - c0, time.perf_counter() - w0
    poses = paper_task_poses(robot, 150)[:: max(1, 150 // frames)][:frames]
    cpu, wall, roi_cpu = [], [], []
    per_role: dict[str, list[float]] = {"pose": [], "stereo": []}
    for k, T in enumerate(poses):
        st = frame_state(robot, T, [])
        c0, w0 = time.process_time(), time.perf_counter()
        for j, (name, r) in enumerate(sr.renderers.items()):
            c1 = time.process_time()
            r.render(st, np.random.default_rng([k, j]))
            per_role[rig[name].role].append(time.process_time() - c1)
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - w0)
        rois = closed_loop_rois(rig, robot, T, site)
        c0 = time.process_time()
        for j, (name, r) in enumerate(sr.renderers.items()):
            r.render(st, np.random.default_rng([k, j]), rois=rois[name])
        roi_cpu.append(time.process_time() - c0)
        if progress is not None:
            progress.update(1)
    mpx = sum(c.width * c.height for c in rig.cameras) / 1e6
    return {
        "resolution_scale": resolution_scale,
        "noise": noise,
        "cameras": len(rig),
        "megapixels_per_frame_set": round(mpx, 2),
        "frames": len(poses),
        "frame_set_cpu_s_mean": float(np.mean(cpu)),
        "frame_set_cpu_s_max": float(np.max(cpu)),
        "frame_set_wall_s_mean": float(np.mean(wall)),
        "pose_camera_cpu_s_mean": float(np.mean(per_role["pose"])),
        "stereo_camera_cpu_s_mean": float(np.mean(per_role["stereo"])),
        "roi_frame_set_cpu_s_mean": float(np.mean(roi_cpu)),
        "setup_cpu_s": setup_cpu,
        "setup_wall_s": setup_wall,
        "target_frame_set_s": 5.0,
        "meets_target": bool(np.mean(cpu) <= 5.0),
        "opencv_threads": int(cv2.getNumThreads()),
    }


# ---- corner errors ------------------------------------------------------------------------
class CornerMeter:
    """Detect all boards of the targets in an image and compare with the truth."""

    def __init__(self, targets: Targets) -> None:
        self.targets = targets
        dicts = {b.dictionary for b in targets.boards}
        self.detectors = {
            d: cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, d)))
            for d in dicts
        }
        self.charuco = {b.name: cv2.aruco.CharucoDetector(cv_board(b)) for b in targets.boards}

    def errors(self, img: NDArray[np.uint8], cam: CameraModel,
               poses: Iterable[tuple[str, FloatArray]]) -> FloatArray:  # fmt: skip
        """Corner errors (n,) px over the boards at the given true poses."""
        found: dict[str, tuple[Any, Any]] = {}
        for d, det in self.detectors.items():
            corners, ids, _ = det.detectMarkers(img)
            if ids is not None:
                found[d] = (corners, np.asarray(ids).ravel())
        out = []
        for name, T in poses:
            spec = self.targets.board(name)
            if spec.dictionary not in found:
                continue
            corners, ids = found[spec.dictionary]
            mine = np.isin(ids, spec.marker_ids)
            if mine.sum() < 2:
                continue
            mc = [corners[i] for i in np.flatnonzero(mine)]
            ch_c, ch_ids, _, _ = self.charuco[name].detectBoard(
                img, markerCorners=mc, markerIds=ids[mine].reshape(-1, 1)
            )
            if ch_ids is None or len(ch_ids) < 4:
                continue
            c = np.asarray(ch_c, dtype=np.float32).reshape(-1, 1, 2)
            margin = 0.5 * (spec.square_m - spec.marker_m) / spec.square_m
            win = auto_refine_window(c.reshape(-1, 2).astype(float), margin)
            crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 100, 1e-4)
            c = np.asarray(cv2.cornerSubPix(img, c, (win, win), (-1, -1), crit), dtype=float)
            truth = true_corners_px(cam, spec, T)[np.asarray(ch_ids).ravel()]
            out.append(np.linalg.norm(c.reshape(-1, 2) - truth, axis=1))
        return np.concatenate(out) if out else np.zeros(0)


def _summary(err: FloatArray) -> dict[str, Any]:
    if len(err) == 0:
        return {"corners": 0, "median_px": None, "p95_px": None, "mean_px": None}
    return {"corners": int(len(err)), "median_px": float(np.median(err)),
            "p95_px": float(np.percentile(err, 95)), "mean_px": float(np.mean(err))}  # fmt: skip


def bench_corners(noises: Iterable[str] = ("clean", "ideal", "nominal", "harsh"), frames: int = 24,
                  resolution_scale: float = 0.5, seed: int = 0, preset: str = "cogiro",
                  progress: Any = None) -> dict[str, Any]:  # fmt: skip
    """Render a small calibration plan per noise preset in memory and measure the corners."""
    robot_name, site_name = SITE_PRESETS[preset]
    robot = load_robot(robot_name)
    rig, targets, site = load_site_preset(site_name)
    rig = rig.scaled(resolution_scale) if resolution_scale != 1.0 else rig
    scene = build_static_scene(site, targets)
    plans = calibration_plan(robot, rig, targets, site, frames, seed)
    meter = CornerMeter(targets)
    res: dict[str, Any] = {"resolution_scale": resolution_scale, "frames": frames}
    for noise in noises:
        errs: dict[str, list[FloatArray]] = {"pose": [], "stereo": []}
        # the pixels of a scaled rig are wider (the thin lens's blur in px follows them)
        sensor = at_resolution(NOISE_PRESETS[noise], resolution_scale)
        renderers = {c.name: CameraRenderer(c, scene, sensor) for c in rig.cameras}
        for pl in plans:
            st = frame_state(robot, pl.T_base_platform, pl.boards)
            poses = list(pl.boards)
            poses += [(p.board, pl.T_base_platform @ p.T_platform_board) for p in targets.platform]
            poses += [(f.board, f.T_base_board) for f in targets.fixed]
            for j, cam in enumerate(rig.cameras):
                img = renderers[cam.name].render(st, np.random.default_rng([seed, pl.frame_id, j]))
                errs[cam.role].append(meter.errors(img, cam, poses))
            if progress is not None:
                progress.update(1)
        allerr = np.concatenate(errs["pose"] + errs["stereo"])
        res[noise] = {
            **_summary(allerr),
            "pose_cameras": _summary(np.concatenate(errs["pose"])),
            "stereo_cameras": _summary(np.concatenate(errs["stereo"])),
            "sensor": replace(sensor).__dict__,
        }
    return res


def corners_of_set(path: str, progress: Any = None) -> dict[str, Any]:
    """Corner errors of an existing calibration set (needs its rig.yaml and boards.csv)."""
    r = DatasetReader(path)
    rig = r.rig()
    targets = r.targets()
    boards = r.groundtruth_boards()
    meter = CornerMeter(targets)
    errs: dict[str, list[FloatArray]] = {"pose": [], "stereo": []}
    for fid in r.frames():
        poses = list(boards.get(fid, {}).items()) + [
            (f.board, f.T_base_board) for f in targets.fixed
        ]
        for cam in rig.cameras:
            if r.has_image(cam.name, fid):
                errs[cam.role].append(meter.errors(r.image(cam.name, fid), cam, poses))
        if progress is not None:
            progress.update(1)
    allerr = np.concatenate(errs["pose"] + errs["stereo"]) if any(errs.values()) else np.zeros(0)
    noise = r.manifest.get("generator", {}).get("noise", "unknown")
    return {
        "set": str(path),
        "noise": noise,
        **_summary(allerr),
        "pose_cameras": _summary(np.concatenate(errs["pose"]) if errs["pose"] else np.zeros(0)),
        "stereo_cameras": _summary(
            np.concatenate(errs["stereo"]) if errs["stereo"] else np.zeros(0)
        ),
    }
