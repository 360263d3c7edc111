"""Synthetic image sets of the CoGiRo site: calibration sets and sequences.

- ``calibration``: the hand-carried board (``wand``, carried by a person or lifted by the
  robot, always inside the hall, clear of the posts) is brought in front of every camera in
  turn: each pose camera twice per round at 1.6-3.6 m (the board fills 25-60 % of the image
  width), each stereo pair once per round at 1.2-2.4 m, wholly inside both images of the pair,
  and once per round a "bridge" view 1.8-3.6 m from each pair, wholly inside the images of the
  pair and of its corner's pose camera (facing between them, near the pulleys), which ties
  the pair to the pose cameras instead of to its pulley plate alone.
  A camera's successive views are centred in the cells of a 3 x 3 grid of its image in turn
  (centre, edges, corners) and tilted 25-50 deg, so that focal length, principal point and
  distortion are pinned. In the remaining 20 % of the frames the robot moves the platform
  target through the workspace (links the pose cameras). The fixed reference boards (floor,
  pulley plates) are in every view. Cameras connect only through what they really share
  (floor and pulley boards, the platform, the wand when two views overlap).
- ``sequence``: the paper's task (task frame (0,0,0) -> (2,1,1) m, (0,10,20) deg) as an
  exponential decay along the straight path (rotation along the geodesic) at the control rate
  (10 Hz, lambda = 0.22 /s), or a given list of poses; true platform poses, cable directions
  at A_i, tensions at both ends and lengths (parabolic model with the centroid tension
  distribution of ``cdpr_servo.statics``).

Deterministic from the seed. Images are rendered by tasks of consecutive frames of one camera
on the execution layer (:mod:`cdpr_core.executor`: in this process, a process pool or Ray;
the bytes written do not depend on which), each worker keeping its camera's ray map and
static layer for its next task; they are streamed to a temporary folder beside the output as
tasks finish, which is renamed when complete.
"""

from __future__ import annotations

import os
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import cv2
import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from cdpr_calib.rig_io import Rig
from cdpr_calib.targets import Targets, targets_to_dict
from cdpr_core.executor import Executor, chunks, executor_scope, worker_cache
from cdpr_core.progress import progress_bar
from cdpr_core.types import FloatArray
from cdpr_datasets.dataset_io import DatasetError, DatasetWriter, encode_png, image_file
from cdpr_datasets.moving_board import BoardTrajectory
from cdpr_datasets.render import NOISE_PRESETS, SensorParams, SiteRenderer, sensor_to_dict
from cdpr_datasets.rolling_shutter import band_times, render_rolling
from cdpr_datasets.scene import FrameState, build_static_scene
from cdpr_datasets.sensor_model import at_resolution, unknown_preset_message
from cdpr_datasets.site_errors import SiteErrors, site_errors_for, surveyed_targets
from cdpr_datasets.site_presets import (
    CARRIED_BOARD,
    SiteGeometry,
    _board_pose_facing,
    load_site_preset,
    site_to_dict,
)
from cdpr_datasets.survey_plates import plate_quad, site_survey_plates, survey_document
from cdpr_datasets.trigger_jitter import capture_jitter_s, jitter_table, validate_jitter_s
from cdpr_servo.cable_parabolic import CableState, cable_profile_base, cable_state
from cdpr_servo.robot import RobotModel, euler_xyz_deg_to_rotvec, load_robot, robot_to_dict
from cdpr_servo.statics import InfeasiblePoseError, tension_distribution

GENERATOR = "cdpr_datasets.make_sets 0.1"
SITE_PRESETS = {"cogiro": ("cogiro", "cogiro-12")}
"""``--preset`` name -> (robot preset, site preset)."""
SEQUENCE_PERIOD_S = 0.1
SEQUENCE_GAIN_PER_S = 0.22
DEFAULT_SEQUENCE_FRAMES = 150
DEFAULT_CALIBRATION_FRAMES = 300
CABLE_SAMPLES = 400
TENSION_METHOD: Literal["min_norm", "centroid"] = "centroid"
EXPOSURE_S = 0.02
"""Exposure time used for motion blur (harsh preset, sequences)."""


@dataclass
class FramePlan:
    """One frame to render and its ground truth (base frame, SI)."""

    frame_id: int
    timestamp_ns: int
    T_base_platform: FloatArray
    boards: list[tuple[str, FloatArray]] = field(default_factory=list)
    sub_poses: list[FloatArray] = field(default_factory=list)  # motion blur sub-exposures
    readout_poses: list[FloatArray] = field(default_factory=list)  # rolling-shutter bands
    note: str = ""
    camera_boards: dict[str, list[tuple[str, FloatArray]]] = field(default_factory=dict)
    """Carried boards as a camera whose clock is off sees them (at ``t + dt_c``, plus its
    trigger jitter), where they differ from ``boards`` (the poses at the frame's time stamp,
    the truth files')."""
    camera_plans: dict[str, FramePlan] = field(default_factory=dict)
    """Sequences with trigger jitter: the frame as a camera whose exposure starts at
    ``t + j`` sees it (platform, sub-exposures, rolling-shutter bands), rendered instead of
    this one for that camera (:mod:`cdpr_datasets.trigger_jitter`)."""


@dataclass
class SetSpec:
    """Everything that defines a set (written to the manifest)."""

    preset: str = "cogiro"
    kind: str = "calibration"
    seed: int = 0
    frames: int | None = None
    resolution_scale: float = 1.0
    noise: str = "nominal"
    supersample: int | None = None
    cameras: list[str] | None = None
    survey_plates: int = 0
    """Survey marker plates on the floor and walls (:mod:`cdpr_datasets.survey_plates`); the
    set then has ``survey.yaml`` (centres perturbed by ``survey_sigma_mm``) and
    ``survey_truth.yaml``."""
    survey_sigma_mm: float = 0.5
    survey_plate_m: float = 0.4
    """Marker side of the survey plates [m] (larger for sets rendered at low resolution)."""
    wand_fps: float | None = None
    """Calibration sets: the carried board moves through each of its views in a burst of
    :data:`WAND_BURST_FRAMES` frames at this rate (0.2-0.5 m/s, 0.2-0.4 rad/s) instead of
    being held still (:func:`wand_bursts`); None: still views, one frame each."""
    camera_time_offset_s: dict[str, float] | None = None
    """Per camera, how much later than its time stamp an image is taken [s] (free-running
    cameras): the camera sees the moving board at ``t + dt``. Truth in ``sync_truth.yaml``."""
    board_scale: float = 1.0
    """Printed size of the carried board over its nominal size (targets.yaml keeps the
    nominal size; truth in ``sync_truth.yaml``)."""
    trigger_jitter_s: float = 0.0
    """1-sigma of each camera's random capture delay in each frame [s]
    (:mod:`cdpr_datasets.trigger_jitter`): calibration sets with a moving board, sequences
    along the task's motion law. Truth in ``sync_truth.yaml``."""
    sensor: SensorParams | None = None  # replaces the noise preset's sensor (benchmarks)
    site_errors: SiteErrors | None = None  # replaces the noise preset's site errors

    def validate(self) -> None:
        """Raise ValueError with a clear message on impossible parameters."""
        if self.preset not in SITE_PRESETS:
            raise ValueError(f"unknown preset '{self.preset}'; known: {sorted(SITE_PRESETS)}")
        if self.kind not in ("calibration", "sequence"):
            raise ValueError(f"kind must be calibration or sequence, got '{self.kind}'")
        if self.noise not in NOISE_PRESETS:
            raise ValueError(unknown_preset_message(self.noise))
        if self.frames is not None and not 1 <= self.frames <= 100000:
            raise ValueError(f"--frames must be in 1..100000, got {self.frames}")
        if not 0.02 <= self.resolution_scale <= 1.0:
            raise ValueError(
                f"--resolution-scale must be in [0.02, 1], got {self.resolution_scale}"
            )
        if self.supersample is not None and not 1 <= self.supersample <= 8:
            raise ValueError("--supersample must be in 1..8")
        if not 0 <= self.survey_plates <= 50:
            raise ValueError(f"--survey-plates must be in 0..50, got {self.survey_plates}")
        if not self.survey_sigma_mm > 0:
            raise ValueError(f"--survey-sigma-mm must be > 0, got {self.survey_sigma_mm}")
        if self.wand_fps is not None and not 1.0 <= self.wand_fps <= 120.0:
            raise ValueError(f"--wand-fps must be in 1..120 Hz, got {self.wand_fps}")
        for cam, dt in (self.camera_time_offset_s or {}).items():
            if not abs(dt) <= 0.1:
                raise ValueError(f"camera time offset of {cam} must be within +-100 ms, "
                                 f"got {1e3 * dt:g} ms")
        if not 0.9 <= self.board_scale <= 1.1:
            raise ValueError(f"--board-scale must be in [0.9, 1.1], got {self.board_scale}")
        validate_jitter_s(self.trigger_jitter_s)


# ---- plans --------------------------------------------------------------------------------
def _feasible(robot: RobotModel, T: FloatArray) -> bool:
    try:
        tension_distribution(robot, T, method=TENSION_METHOD)
    except (InfeasiblePoseError, ValueError):
        return False
    return True


WAND_TILT_DEG = (25.0, 50.0)
"""Tilt of the carried board away from facing the camera (pins focal length vs depth)."""
WAND_DIST_M = {"pose": (1.6, 3.6), "stereo": (1.2, 2.4)}
"""Camera-to-board distance per role: the 1.2 x 1.0 m wand fills 25-60 % of the image width."""
WAND_GRID = 3
"""The wand views of a camera visit the cells of a WAND_GRID x WAND_GRID grid of its image in
turn (centre, edges and corners), so the distortion and principal point are pinned."""
POSE_WAND_SHARE = 2
"""Each pose camera gets this many wand views per round; each stereo pair one (seen by both)."""
BRIDGE_DIST_M = (1.8, 3.6)
"""Distance from a stereo pair of the views it shares with its corner's pose camera."""
BRIDGE_TILT_DEG = 15.0
PLATFORM_SHARE = 0.2
"""Fraction of the frames in which the robot moves the platform target (links the pose cameras)."""


def _wand_pose(cam: Any, rng: np.random.Generator, cell: int, dmin: float, dmax: float,
               size: tuple[float, float], site: SiteGeometry,
               bridge: Any = None) -> FloatArray | None:  # fmt: skip
    """A wand pose in front of ``cam``: centred on a point of image grid cell ``cell``, at
    ``dmin..dmax`` m, tilted by WAND_TILT_DEG about a random axis, random roll; None if the
    board would be outside the hall, under 0.4 m or in a post. With a ``bridge`` camera the
    board faces the bisector of the directions to both cameras (each sees it obliquely),
    tilted by up to BRIDGE_TILT_DEG more."""
    w, h = cam.resolution
    gx, gy = cell % WAND_GRID, (cell // WAND_GRID) % WAND_GRID
    lo, span = 0.14, 0.72 / WAND_GRID
    fx, fy = lo + span * (gx + rng.uniform()), lo + span * (gy + rng.uniform())
    uv = np.array([[fx * w, fy * h]])
    ray = cam.pixel_rays_base(uv)[0]
    d = rng.uniform(dmin, dmax)
    c = cam.center_base + d * ray
    if not (0.4 < c[2] < site.hall_max[2] - 0.5):
        return None
    if np.any(c[:2] < np.asarray(site.hall_min[:2]) + 0.5) or np.any(
        c[:2] > np.asarray(site.hall_max[:2]) - 0.5
    ):
        return None
    for pxy, (sx, sy), ph in site.posts:
        if abs(c[0] - pxy[0]) < sx / 2 + 0.8 and abs(c[1] - pxy[1]) < sy / 2 + 0.8 and c[2] < ph:
            return None
    # printed side toward the camera(s), tilted about a random axis, random roll
    n0 = -ray
    tilt = np.radians(rng.uniform(*WAND_TILT_DEG))
    if bridge is not None:
        to_b = bridge.center_base - c
        n0 = n0 + to_b / np.linalg.norm(to_b)
        n0 /= np.linalg.norm(n0)
        tilt = np.radians(rng.uniform(0.0, BRIDGE_TILT_DEG))
    axis = np.cross(n0, rng.normal(size=3))
    axis /= np.linalg.norm(axis)
    n_out = Rotation.from_rotvec(tilt * axis).apply(n0)
    x_dir = Rotation.from_rotvec(rng.uniform(-np.pi, np.pi) * n_out).apply(cam.T_base_cam[:3, 0])
    return _board_pose_facing(c, n_out, x_dir, size)


def _wand_rounds(rig: Rig) -> list[list[Any]]:
    """One round of wand views: each entry is the cameras the view is aimed at (a pose camera
    alone, POSE_WAND_SHARE times; a stereo pair once; a stereo pair with its nearest pose
    camera once)."""
    entries: list[list[Any]] = []
    pose = [c for c in rig.cameras if c.role != "stereo"]
    for _ in range(POSE_WAND_SHARE):
        entries.extend([c] for c in pose)
    paired: set[str] = set()
    for left, right in rig.stereo_pairs().values():
        entries.append([left, right])
        paired.update([left.name, right.name])
    for left, right in rig.stereo_pairs().values():
        if pose:  # a bridge view: the pair and the nearest pose camera see the same board
            mid = 0.5 * (left.center_base + right.center_base)
            near = min(pose, key=lambda c: float(np.linalg.norm(c.center_base - mid)))
            entries.append([left, right, near])
    entries.extend([c] for c in rig.cameras if c.role == "stereo" and c.name not in paired)
    return entries


def _in_view(cam: Any, T_base_board: FloatArray, size: tuple[float, float]) -> bool:
    corners = np.array([[0, 0, 0], [size[0], 0, 0], [0, size[1], 0], [size[0], size[1], 0]], float)
    p = corners @ T_base_board[:3, :3].T + T_base_board[:3, 3]
    if not np.all(cam.points_in_front(p)):
        return False
    return bool(np.all(cam.in_image(cam.project(p), margin_px=2.0)))


def calibration_plan(robot: RobotModel, rig: Rig, targets: Targets, site: SiteGeometry,
                     n_frames: int, seed: int) -> list[FramePlan]:  # fmt: skip
    """Frames of a calibration set: wand views, then platform poses.

    The wand views go round :func:`_wand_rounds` (each pose camera twice, each stereo pair
    once alone and once with its nearest pose camera per round); the k-th view aimed at a
    camera group is centred in cell ``k`` of its image grid (:data:`WAND_GRID`), at
    :data:`WAND_DIST_M` (:data:`BRIDGE_DIST_M`), tilted by :data:`WAND_TILT_DEG`; a view must
    be wholly in the images of all the cameras it is aimed at. The remaining
    :data:`PLATFORM_SHARE` of the frames move the platform target through the workspace.
    """
    rng = np.random.default_rng([seed, 1])
    wand = targets.board(CARRIED_BOARD)
    n_plat = max(1, int(round(PLATFORM_SHARE * n_frames))) if n_frames >= 4 else 0
    n_wand = n_frames - n_plat
    home = robot.home_T_base_platform
    plans: list[FramePlan] = []
    rounds = _wand_rounds(rig)
    visits: dict[str, int] = {}
    for k in range(n_wand):
        aim = rounds[k % len(rounds)]
        cam = aim[0]
        dmin, dmax = WAND_DIST_M["stereo" if cam.role == "stereo" else "pose"]
        bridge = aim[2] if len(aim) > 2 else None
        if bridge is not None:
            dmin, dmax = BRIDGE_DIST_M
        key = "+".join(c.name for c in aim)
        cell = visits.get(key, 0) * 4 % (WAND_GRID * WAND_GRID)
        T = None
        for attempt in range(600):  # the grid cell first, then any cell
            c_try = cell if attempt < 200 else int(rng.integers(WAND_GRID * WAND_GRID))
            T = _wand_pose(cam, rng, c_try, dmin, dmax, wand.size_m, site, bridge)
            if T is not None and all(_in_view(c, T, wand.size_m) for c in aim):
                break
            T = None
        if T is None:
            raise RuntimeError(f"no valid wand pose found for camera {cam.name}")
        visits[key] = visits.get(key, 0) + 1
        plans.append(FramePlan(len(plans), 0, home, [(CARRIED_BOARD, T)], note=f"wand@{key}"))
    for _ in range(n_plat):
        for _ in range(500):
            p = rng.uniform([-2.5, -2.0, -0.9], [3.0, 2.0, 1.6])
            ang = rng.uniform(-18, 18, 3)
            T = robot.task_pose(p, euler_xyz_deg_to_rotvec(ang))
            if _feasible(robot, T):
                break
        else:
            raise RuntimeError("no feasible platform pose found")
        plans.append(FramePlan(len(plans), 0, T, [], note="platform"))
    for i, pl in enumerate(plans):
        pl.timestamp_ns = int(round(i * 0.5e9))
    return plans


WAND_BURST_FRAMES = 8
"""Frames per wand view when the board moves (:attr:`SetSpec.wand_fps`)."""
WAND_BURST_GAP_S = 0.5
"""Time between two bursts (the crew walks to the next view)."""


def _burst_trajectory(T_view: FloatArray, rng: np.random.Generator) -> Any:
    """A smooth motion about a wand view's pose: 0.1 m / 0.08 rad amplitudes at 2-3.5 rad/s
    (0.2-0.4 m/s, 0.2-0.3 rad/s)."""
    return BoardTrajectory(T_view, amp_m=np.array([0.1, 0.1, 0.05]),
                           amp_rad=np.array([0.08, 0.08, 0.1]),
                           omega_rad_s=rng.uniform(2.0, 3.5, 6), phase=rng.uniform(0, 2 * np.pi, 6))


def wand_bursts(plans: list[FramePlan], fps: float, time_offset_s: dict[str, float] | None,
                seed: int, jitter_s: float = 0.0, cam_index: dict[str, int] | None = None
                ) -> list[FramePlan]:  # fmt: skip
    """Make the carried board move: each wand view of ``plans`` becomes a burst of
    :data:`WAND_BURST_FRAMES` frames at ``fps`` along a smooth motion centred (in time) on the
    view's pose, bursts :data:`WAND_BURST_GAP_S` apart; the other frames follow, 0.5 s apart.
    ``time_offset_s``: each camera sees the board where it is at ``t + dt_c``
    (:attr:`FramePlan.camera_boards`); the boards in the truth are at ``t``. ``jitter_s``:
    each camera of ``cam_index`` (name -> index in the rig) sees it at ``t + dt_c + j``, ``j``
    its trigger jitter in the frame (:func:`cdpr_datasets.trigger_jitter.capture_jitter_s`).
    The total number of frames is that of ``plans``.
    """
    rng = np.random.default_rng([seed, 7])
    offsets = {c: dt for c, dt in (time_offset_s or {}).items() if dt != 0.0}
    jittered = (cam_index or {}) if jitter_s > 0 else {}
    wand = [p for p in plans if p.boards]
    rest = [p for p in plans if not p.boards]
    out: list[FramePlan] = []
    t = 0.0
    n_wand = len(wand)
    for view in wand:
        if len(out) >= n_wand:
            break
        name, T_view = view.boards[0]
        traj = _burst_trajectory(T_view, rng)
        t_mid = (WAND_BURST_FRAMES - 1) / (2 * fps)
        for i in range(min(WAND_BURST_FRAMES, n_wand - len(out))):
            tau = i / fps - t_mid  # the burst's middle is the planned view
            delay = {c: offsets.get(c, 0.0) + capture_jitter_s(seed, len(out), ci, jitter_s)
                     for c, ci in jittered.items()}
            delay.update({c: dt for c, dt in offsets.items() if c not in delay})
            cams = {c: [(name, traj.pose(tau + dt))] for c, dt in delay.items() if dt != 0.0}
            out.append(FramePlan(len(out), int(round((t + i / fps) * 1e9)), view.T_base_platform,
                                 [(name, traj.pose(tau))], note=view.note, camera_boards=cams))
        t += (WAND_BURST_FRAMES - 1) / fps + WAND_BURST_GAP_S
    for p in rest:
        out.append(replace(p, frame_id=len(out), timestamp_ns=int(round(t * 1e9))))
        t += 0.5
    return out


def scaled_carried_board(targets: Targets, scale: float) -> Targets:
    """``targets`` with the carried board printed ``scale`` times its size (squares,
    markers and margins; the board frame's origin stays): what the renderer draws."""
    if scale == 1.0:
        return targets
    boards = [replace(b, square_m=b.square_m * scale, marker_m=b.marker_m * scale)
              if b.name == CARRIED_BOARD else b for b in targets.boards]
    return replace(targets, boards=boards)


def paper_task_poses(robot: RobotModel, n_frames: int, period_s: float = SEQUENCE_PERIOD_S,
                     gain_per_s: float = SEQUENCE_GAIN_PER_S) -> list[FloatArray]:  # fmt: skip
    """The paper's task as an exponential decay along the straight path / geodesic."""
    T0 = robot.task_pose([0.0, 0.0, 0.0], euler_xyz_deg_to_rotvec([0.0, 0.0, 0.0]))
    T1 = robot.task_pose([2.0, 1.0, 1.0], euler_xyz_deg_to_rotvec([0.0, 10.0, 20.0]))
    return decay_poses(T0, T1, np.arange(n_frames, dtype=float) * period_s, gain_per_s)


def decay_poses(T0: FloatArray, T1: FloatArray, t_s: FloatArray, gain_per_s: float
                ) -> list[FloatArray]:  # fmt: skip
    """Poses ``T0 -> T1`` with progress ``1 - exp(-gain t)``: straight path, geodesic rotation."""
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([T0[:3, :3], T1[:3, :3]])))
    out = []
    for t in np.atleast_1d(t_s):
        a = float(np.clip(1.0 - np.exp(-gain_per_s * float(t)), 0.0, 1.0))
        T = np.eye(4)
        T[:3, :3] = slerp([a]).as_matrix()[0]
        T[:3, 3] = T0[:3, 3] + a * (T1[:3, 3] - T0[:3, 3])
        out.append(T)
    return out


def _task_frame(T0: FloatArray, T1: FloatArray, k: int, t: float, readout_s: float,
                bands: int, stamp_s: float | None = None) -> FramePlan:  # fmt: skip
    """Frame ``k`` of the task as captured at time ``t`` [s] (stamped ``stamp_s``, default
    ``t``): the decay law's pose, sub-exposure poses and rolling-shutter band poses."""
    sub = decay_poses(T0, T1, t + np.linspace(-0.5, 0.5, 4) * EXPOSURE_S, SEQUENCE_GAIN_PER_S)
    (T,) = decay_poses(T0, T1, np.array([t]), SEQUENCE_GAIN_PER_S)
    ro = (decay_poses(T0, T1, np.array(band_times(t, readout_s, bands)),
                      SEQUENCE_GAIN_PER_S) if readout_s > 0 else [])  # fmt: skip
    stamp = t if stamp_s is None else stamp_s
    return FramePlan(k, int(round(stamp * 1e9)), T, [], sub, ro, note="task")


def sequence_plan(robot: RobotModel, n_frames: int, poses: list[FloatArray] | None = None,
                  period_s: float = SEQUENCE_PERIOD_S, readout_s: float = 0.0,
                  bands: int = 16, jitter_s: float = 0.0,
                  cam_index: dict[str, int] | None = None, seed: int = 0
                  ) -> list[FramePlan]:  # fmt: skip
    """Frames of a sequence; sub-exposure poses for motion blur and, with ``readout_s``, the
    poses of the rolling-shutter bands (:func:`rolling_shutter.band_times`) from the decay law.
    ``jitter_s``: each camera of ``cam_index`` (name -> index in the rig) captures frame ``k``
    at ``t_k + j`` (:func:`cdpr_datasets.trigger_jitter.capture_jitter_s`), its frame as it
    sees it in :attr:`FramePlan.camera_plans` (the decay law only: not with ``poses``).
    """
    T0 = robot.task_pose([0.0, 0.0, 0.0], np.zeros(3))
    T1 = robot.task_pose([2.0, 1.0, 1.0], euler_xyz_deg_to_rotvec([0.0, 10.0, 20.0]))
    plans = []
    if jitter_s > 0 and poses is not None:
        raise ValueError("--trigger-jitter-ms needs the task's motion law between frames: "
                         "not with --poses")
    if poses is None:
        for k in range(n_frames):
            t = k * period_s
            pl = _task_frame(T0, T1, k, t, readout_s, bands)
            if jitter_s > 0:
                pl.camera_plans = {
                    c: _task_frame(T0, T1, k, t + capture_jitter_s(seed, k, ci, jitter_s),
                                   readout_s, bands, stamp_s=t)
                    for c, ci in (cam_index or {}).items()}
            plans.append(pl)
    else:
        for k, T in enumerate(poses):
            plans.append(FramePlan(k, int(round(k * period_s * 1e9)), np.asarray(T, float)))
    for pl in plans:
        if not _feasible(robot, pl.T_base_platform):
            raise ValueError(f"frame {pl.frame_id}: platform pose is not wrench-feasible")
    return plans


# ---- cables --------------------------------------------------------------------------------
def cable_truth(robot: RobotModel, T: FloatArray) -> CableState:
    """True cable state at a pose (parabolic model, centroid tension distribution)."""
    return cable_state(robot, T, tension_distribution(robot, T, method=TENSION_METHOD))


def cable_polylines(st: CableState, n: int = CABLE_SAMPLES) -> list[FloatArray]:
    """Centreline polylines (n, 3) of all cables, denser near A (where the stereo pairs look)."""
    s = np.unique(np.concatenate([np.linspace(0.0, 0.3, n // 2), np.linspace(0.3, 1.0, n // 2)]))
    return [cable_profile_base(st, i, s) for i in range(len(st.L_m))]


def frame_state(robot: RobotModel, T: FloatArray, boards: list[tuple[str, FloatArray]],
                st: CableState | None = None) -> FrameState:  # fmt: skip
    """The renderer's state for a platform pose and carried boards."""
    st = st if st is not None else cable_truth(robot, T)
    return FrameState(T, cable_polylines(st), robot.cable.diameter_m, list(boards))


# ---- workers -----------------------------------------------------------------------------
@dataclass
class _RenderContext:
    """What every render task of a set shares (sent once per worker)."""

    key: str
    rig: Rig
    targets: Targets
    site: SiteGeometry
    robot: RobotModel
    sensor: SensorParams
    seed: int
    cam_index: dict[str, int]
    extra_quads: tuple[Any, ...] = ()
    """Survey marker plates (:func:`cdpr_datasets.survey_plates.plate_quad`)."""
    bow_m: dict[str, float] = field(default_factory=dict)  # bowed carried boards
    out_root: str | None = None
    """The set's folder being written (:attr:`DatasetWriter.root`): a worker on ``out_host``
    writes its PNG images there itself instead of sending their bytes to the driver."""
    out_host: str = ""
    """The host of ``out_root`` (``os.uname().nodename`` of the driver)."""
    cache_dir: Path | None = None
    """The renderer's set-up cache (:mod:`cdpr_datasets.render_cache`); None: none."""


@dataclass
class _RenderTask:
    """Consecutive frames of one camera."""

    camera: str
    plans: list[FramePlan]


RESULT_BUDGET_PX = 48_000_000
"""Pixels per render task at most (4 frames of a 12 MP pose camera): a task's PNG images
travel back to the writer together, so this bounds what one task holds in memory."""


def _camera_renderer(ctx: _RenderContext, camera: str) -> Any:
    # the set's static scene is built once per worker, not once per camera (~16 ms each)
    scene = worker_cache("cdpr_datasets.scene", ctx.key, lambda: build_static_scene(
        ctx.site, ctx.targets, extra_quads=ctx.extra_quads, bow_m=ctx.bow_m))
    return SiteRenderer(ctx.rig, scene, ctx.sensor, cameras=[camera],
                        cache_dir=ctx.cache_dir).renderers[camera]


def _render_chunk(ctx: _RenderContext, task: _RenderTask
                  ) -> list[tuple[int, int, bytes | None]]:  # fmt: skip
    """Render ``task``'s frames of its camera: ``(frame_id, timestamp_ns, PNG bytes)`` each.

    On the host of ``ctx.out_root`` (the set being written) the worker writes each PNG to its
    :func:`image_file` there and returns None for its bytes: the images do not travel back to
    the driver (the set's folder is renamed into place only when complete, so a failed set
    leaves nothing behind). The camera's renderer (ray map, static layer) is cached in the
    worker for the next task of the same camera. Noise is seeded by ``(seed, frame, camera
    index)``, so the bytes do not depend on how frames are split into tasks, in which order
    they run, on which worker, or on who writes them.
    """
    cv2.setNumThreads(1)
    here = (ctx.out_root is not None and ctx.out_host == os.uname().nodename
            and image_file(ctx.out_root, task.camera, 0).parent.is_dir())  # the same disk
    r = worker_cache("cdpr_datasets.renderer", f"{ctx.key}/{task.camera}",
                     lambda: _camera_renderer(ctx, task.camera))  # fmt: skip
    out: list[tuple[int, int, bytes | None]] = []
    cache: dict[bytes, CableState] = {}
    for frame in task.plans:
        pl = frame.camera_plans.get(task.camera, frame)  # as this camera captured it
        key = pl.T_base_platform.tobytes()
        if key not in cache:
            cache = {key: cable_truth(ctx.robot, pl.T_base_platform)}
        own_boards = pl.camera_boards.get(task.camera)  # the board at this camera's capture time
        states: FrameState | list[FrameState]
        if own_boards:
            states = frame_state(ctx.robot, pl.T_base_platform, own_boards, cache[key])
        elif pl.sub_poses and ctx.sensor.motion_blur_samples > 1:
            states = [frame_state(ctx.robot, T, pl.boards) for T in pl.sub_poses]
        else:
            states = frame_state(ctx.robot, pl.T_base_platform, pl.boards, cache[key])
        rng = np.random.default_rng([ctx.seed, pl.frame_id, ctx.cam_index[task.camera]])
        if pl.readout_poses and ctx.sensor.rolling_shutter_s > 0:
            img = render_rolling(r, [frame_state(ctx.robot, T, pl.boards)
                                     for T in pl.readout_poses], rng)  # fmt: skip
        else:
            img = r.render(states, rng)
        png = encode_png(img, f"frame {pl.frame_id} of {task.camera}")
        if here:
            assert ctx.out_root is not None
            with open(image_file(ctx.out_root, task.camera, pl.frame_id), "wb") as fh:
                fh.write(png)
            out.append((pl.frame_id, pl.timestamp_ns, None))
        else:
            out.append((pl.frame_id, pl.timestamp_ns, png))
    return out


def render_tasks(rig: Rig, names: list[str], plans: list[FramePlan], jobs: int
                 ) -> list[_RenderTask]:  # fmt: skip
    """The set's frames cut into tasks of consecutive frames of one camera, longest first.

    Each camera gets at least ``ceil(jobs / cameras)`` tasks (so every worker has work) and
    at most :data:`RESULT_BUDGET_PX` pixels per task. A camera split over several tasks may
    have its renderer built by several workers (its set-up is ~8 frames' worth). The tasks
    are ordered by their pixel count, largest first (longest-processing-time-first: the
    short tasks fill the last wave, so no worker waits long at the end for the last large
    one); ties keep the camera order.
    """
    tasks: list[_RenderTask] = []
    per_cam_min = -(-max(jobs, 1) // max(len(names), 1))
    for n in names:
        px = rig[n].width * rig[n].height
        size = max(1, min(RESULT_BUDGET_PX // px, -(-len(plans) // per_cam_min)))
        tasks.extend(_RenderTask(n, c) for c in chunks(plans, size))
    return sorted(tasks, key=lambda t: -rig[t.camera].width * rig[t.camera].height
                  * len(t.plans))  # fmt: skip


def set_plans(spec: SetSpec, robot: RobotModel, rig: Rig, targets: Targets, site: SiteGeometry,
              poses: list[FloatArray] | None = None, *, readout_s: float = 0.0,
              bands: int = 16) -> list[FramePlan]:  # fmt: skip
    """The frames :func:`make_set` renders for ``spec`` (with their exact truth); sequences
    with ``readout_s`` > 0 get the poses of their ``bands`` rolling-shutter bands.

    Raises
    ------
    ValueError
        Time offsets or trigger jitter without a moving board, offsets of cameras the rig
        does not have, a board scale or moving board on a sequence (no carried board there),
        trigger jitter on a sequence of given poses.
    """
    unknown = sorted(set(spec.camera_time_offset_s or {}) - set(rig.names))
    if unknown:
        raise ValueError(f"camera time offsets of unknown cameras {unknown}; the rig has "
                         f"{rig.names}")
    rendered = spec.cameras or rig.names
    cam_index = {c: i for i, c in enumerate(rig.names) if c in rendered}
    if spec.kind != "calibration":
        if spec.camera_time_offset_s or spec.board_scale != 1.0 or spec.wand_fps is not None:
            raise ValueError("--wand-fps, --camera-time-offset-ms and --board-scale are for "
                             "calibration sets (the carried board)")
        return sequence_plan(robot, spec.frames or DEFAULT_SEQUENCE_FRAMES, poses,
                             readout_s=readout_s, bands=bands, jitter_s=spec.trigger_jitter_s,
                             cam_index=cam_index, seed=spec.seed)  # fmt: skip
    plans = calibration_plan(robot, rig, targets, site, spec.frames or DEFAULT_CALIBRATION_FRAMES,
                             spec.seed)  # fmt: skip
    if spec.wand_fps is not None:
        return wand_bursts(plans, spec.wand_fps, spec.camera_time_offset_s, spec.seed,
                           spec.trigger_jitter_s, cam_index)  # fmt: skip
    if spec.camera_time_offset_s or spec.trigger_jitter_s > 0:
        raise ValueError("camera time offsets and trigger jitter need a moving board "
                         "(--wand-fps)")
    return plans


def make_set(spec: SetSpec, out: str | Path, *, overwrite: bool = False, jobs: int = 2,
             poses: list[FloatArray] | None = None, progress: bool = True,
             executor: Executor | None = None, render_cache: str | Path | None = None
             ) -> Path:  # fmt: skip
    """Generate a set; returns the output folder.

    ``executor``: where the render tasks run (default: the one installed by
    :func:`cdpr_core.executor.default_executor`, else ``jobs`` local processes).
    ``render_cache``: folder of the renderer's set-up cache (ray maps, static layers;
    :mod:`cdpr_datasets.render_cache`: the same images with or without it); None: none.

    Raises
    ------
    ValueError
        Impossible parameters (message names the parameter).
    DatasetError
        Output exists (without ``overwrite``) or cannot be written; nothing is left behind.
    """
    spec.validate()
    robot_name, site_name = SITE_PRESETS[spec.preset]
    robot = load_robot(robot_name)
    rig_full, targets, site = load_site_preset(site_name)
    rig = rig_full.scaled(spec.resolution_scale) if spec.resolution_scale != 1.0 else rig_full
    names = spec.cameras or rig.names
    unknown = [n for n in names if n not in rig.names]
    if unknown:
        raise ValueError(f"unknown cameras {unknown}; the rig has {rig.names}")
    sensor = spec.sensor if spec.sensor is not None else NOISE_PRESETS[spec.noise]
    if spec.supersample is not None:
        sensor = replace(sensor, supersample=spec.supersample)
    # pixels of a set rendered at scale k are 1/k as many, k times wider (same lens)
    sensor = at_resolution(sensor, spec.resolution_scale)
    errors = spec.site_errors if spec.site_errors is not None else site_errors_for(spec.noise)
    shipped = surveyed_targets(targets, errors, np.random.default_rng([spec.seed, 0x5E5]))
    plans = set_plans(spec, robot, rig, targets, site, poses,
                      readout_s=sensor.rolling_shutter_s, bands=sensor.rolling_bands)
    cam_index = {c: i for i, c in enumerate(rig.names)}
    plates = site_survey_plates(site, rig, spec.survey_plates, spec.survey_plate_m,
                                seed=spec.seed) if spec.survey_plates else []
    t0 = time.perf_counter()
    with DatasetWriter(out, spec.kind, names, overwrite=overwrite) as w, \
            ThreadPoolExecutor(1, thread_name_prefix="set-metadata") as side:
        # the metadata files and the ground truth are written by a thread while the workers
        # render: the driver has little else to do then, and its file syncs would otherwise
        # be a serial part of the job (rendering cannot start before them)
        meta = side.submit(_write_metadata, w, spec, plans, rig, shipped, targets, errors, robot,
                           site, plates)  # fmt: skip
        ctx = _RenderContext(uuid.uuid4().hex, rig, scaled_carried_board(targets, spec.board_scale),
                             site, robot, sensor, spec.seed, cam_index,
                             tuple(plate_quad(p, site.light_dir_base) for p in plates),
                             errors.bow_m(targets), str(w.root), os.uname().nodename,
                             None if render_cache is None else Path(render_cache))  # fmt: skip
        bar = progress_bar(total=len(plans) * len(names), desc="rendering", unit="img",
                           enabled=progress)  # fmt: skip
        try:
            with executor_scope(jobs, executor) as ex:
                tasks = render_tasks(rig, names, plans, ex.jobs)
                results = ex.map(_render_chunk, tasks, shared=ctx, ordered=False)
                try:
                    for res in results:
                        task = tasks[res.index]
                        if not res.ok:
                            raise DatasetError(
                                f"rendering failed ({task.camera}, frames "
                                f"{task.plans[0].frame_id}-{task.plans[-1].frame_id}): "
                                f"{res.error}")  # fmt: skip
                        # streamed to disk as tasks finish: by the worker itself on this
                        # host, else here from the bytes it sent
                        for fid, ts, png in res.value:
                            if png is not None:
                                with open(w.image_path(task.camera, fid), "wb") as fh:
                                    fh.write(png)
                            w.record_image(task.camera, fid, ts)
                            bar.update(1)
                finally:  # on an error, the tasks still running stop before the folder goes
                    close = getattr(results, "close", None)
                    if close is not None:
                        close()
        finally:
            bar.close()
        meta.result()
        w.set_manifest(
            generator={
                "name": GENERATOR,
                "preset": spec.preset,
                "site": site_name,
                "robot": robot_name,
                "seed": spec.seed,
                "frames": len(plans),
                "resolution_scale": spec.resolution_scale,
                "noise": spec.noise,
                "sensor": sensor_to_dict(sensor),
                "site_errors": errors.to_dict(),
                "tension_method": TENSION_METHOD,
                "sequence_period_s": SEQUENCE_PERIOD_S if spec.kind == "sequence" else None,
                "sequence_gain_per_s": SEQUENCE_GAIN_PER_S if spec.kind == "sequence" else None,
                "render_time_s": round(time.perf_counter() - t0, 2),
                "survey_plates": len(plates),
                "survey_sigma_mm": spec.survey_sigma_mm if plates else None,
                "wand_fps": spec.wand_fps,
                "camera_time_offset_s": dict(spec.camera_time_offset_s or {}),
                "board_scale": spec.board_scale,
                "trigger_jitter_s": spec.trigger_jitter_s,
            },
            frame_notes={pl.frame_id: pl.note for pl in plans if pl.note},
            description=f"synthetic CoGiRo {spec.kind} set ({spec.noise} noise)",
        )
        if spec.camera_time_offset_s or spec.board_scale != 1 or spec.trigger_jitter_s > 0:
            w.write_yaml("sync_truth.yaml", sync_truth(spec, names, cam_index,
                                                       [pl.frame_id for pl in plans]))
    return Path(out)




def _write_metadata(w: DatasetWriter, spec: SetSpec, plans: list[FramePlan], rig: Rig,
                    shipped: Targets, targets: Targets, errors: SiteErrors, robot: RobotModel,
                    site: SiteGeometry, plates: list[Any]) -> None:  # fmt: skip
    """The set's metadata files (rig, targets as surveyed and as true, robot, site, survey)
    and its ground truth (platform, cables, boards per frame), into ``w``."""
    w.write_rig(rig)
    w.write_targets(shipped)  # rendered at the true poses, shipped as surveyed
    if errors.any:
        w.write_yaml("groundtruth/targets.yaml", targets_to_dict(targets))
    w.write_robot(robot_to_dict(robot))
    w.write_yaml("site.yaml", site_to_dict(site))
    if plates:
        w.write_yaml("survey.yaml", survey_document(
            plates, spec.survey_sigma_mm, np.random.default_rng([spec.seed, 17])))
        w.write_yaml("survey_truth.yaml", survey_document(plates, spec.survey_sigma_mm))
    cache: dict[bytes, CableState] = {}
    for pl in plans:
        key = pl.T_base_platform.tobytes()
        if key not in cache:
            cache = {key: cable_truth(robot, pl.T_base_platform)}
        st = cache[key]
        w.add_platform(pl.frame_id, pl.T_base_platform)
        w.add_cables(pl.frame_id, st.u_A_base, st.tension_A_N, st.tension_B_N, st.length_m)
        if spec.kind == "calibration":
            for name, T in pl.boards:
                w.add_board(pl.frame_id, name, T)
            for pb in targets.platform:
                w.add_board(pl.frame_id, pb.board, pl.T_base_platform @ pb.T_platform_board)


def sync_truth(spec: SetSpec, names: list[str], cam_index: dict[str, int],
               frame_ids: list[int]) -> dict[str, Any]:  # fmt: skip
    """``sync_truth.yaml`` of a set: each camera's constant time offset [s], its trigger
    jitter in every frame [s] (with ``trigger_jitter_s``; lists in the order of
    ``frame_ids``) and the carried board's printed scale (calibration sets)."""
    out: dict[str, Any] = {
        "camera_time_offset_s": {c: float((spec.camera_time_offset_s or {}).get(c, 0.0))
                                 for c in names},
    }
    convention = "the image of a camera stamped t was taken at t + offset"
    if spec.trigger_jitter_s > 0:
        out["trigger_jitter_sigma_s"] = float(spec.trigger_jitter_s)
        out["frame_ids"] = list(frame_ids)
        out["trigger_jitter_s"] = jitter_table(frame_ids, names, cam_index, spec.seed,
                                               spec.trigger_jitter_s)  # fmt: skip
        convention = ("the image of a camera of frame k stamped t_k was taken at t_k + offset "
                      "+ trigger_jitter_s[camera][k]")
    if spec.kind == "calibration":
        out["board_scale"] = {CARRIED_BOARD: float(spec.board_scale)}
        convention += ("; the carried board is printed board_scale times its size in "
                       "targets.yaml")
    out["convention"] = convention
    return out


def make_demo_sets(out_dir: str | Path, seed: int = 0, resolution_scale: float = 0.25,
                   calibration_frames: int = 48, sequence_frames: int = 30, noise: str = "nominal",
                   jobs: int = 2, overwrite: bool = True, progress: bool = False
                   ) -> tuple[Path, Path]:  # fmt: skip
    """A small calibration set and a small sequence for ``cdpr demo``.

    Returns
    -------
    (calibration set folder, sequence set folder) under ``out_dir``.
    """
    out_dir = Path(out_dir)
    cal = make_set(SetSpec("cogiro", "calibration", seed, calibration_frames, resolution_scale,
                           noise), out_dir / "calibration", overwrite=overwrite, jobs=jobs,
                   progress=progress)  # fmt: skip
    seq = make_set(
        SetSpec("cogiro", "sequence", seed, sequence_frames, resolution_scale, noise),
        out_dir / "sequence", overwrite=overwrite, jobs=jobs, progress=progress,
    )  # fmt: skip
    return cal, seq
