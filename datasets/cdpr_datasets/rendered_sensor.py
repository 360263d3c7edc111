"""Vision in the loop: the 12 rendered cameras and the project's perception as the servo's sensor.

:class:`RenderedSensor` implements :class:`cdpr_servo.sensor.Sensor`. At each control period
the closed loop hands it the plant's **true** state; it

1. renders every camera of the site at that state with :class:`~cdpr_datasets.render.
   SiteRenderer`: the platform at its true pose and the plant's own cable centrelines (the
   elastic catenaries on the catenary plant, so the tangent fit sees the real model error),
   optionally with motion blur from the platform's twist over the exposure;
2. applies the scenario's faults to the images (:class:`CameraFault`: a camera lost, the
   platform target half occluded, images arriving late or out of order);
3. delivers the images through :class:`FrameSync` (by capture time: an image that misses the
   processing deadline is dropped, never used later as a new one);
4. runs the same :class:`~cdpr_perception.frame_processor.FrameProcessor` as ``cdpr perceive``
   (tracking, ROIs, the cable tangents from the robot's prior) on the camera model it is given:
   the set's true rig or a calibrated ``rig.yaml``; the first frame's tracking prior is the
   pose the robot was parked at (``processor.initial_pose``; default the robot's home pose),
   and after a lost pose the last pose perception measured (where the platform was last
   seen: at quarter resolution the markers alone do not find the platform);
5. reads the tensions from the force-sensor model (cameras cannot measure tension).

Nothing from the truth reaches the measurement except through the images. The truth is used
after the fact for the figures of each reading (pose error, NEES, tangent error), which the
loop records in its history (``sensor_*``).

ROI rendering (``roi_margin_px``): each camera renders only what perception reads, at the
true state with a margin: the pose cameras the platform box, the stereo cameras the bands
along the first ``roi_cable_reach_m`` of each cable from its drawing point (perception fits
the first ``fit_length_m``); the cables are clipped to those tiles before their pixels are
enumerated (:meth:`CameraRenderer.render_into`). The rest of the image is the static scene
rendered once with its own noise sample (the noise there is frozen; the content is exact),
kept in a per-camera canvas: each frame restores the previous frame's rectangles and writes
its own, so no full-frame array is touched per period (the images of a ROI-mode render are
valid until the next render). Off by default.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import cv2
import numba
import numpy as np
from numpy.typing import NDArray

from cdpr_calib.camera_model import CameraModel
from cdpr_calib.rig_io import Rig, RigFileError, load_rig
from cdpr_calib.targets import Targets
from cdpr_core.geometry import move_by_twist, pose_error_base
from cdpr_core.types import FloatArray
from cdpr_core.types import ImageU8 as Image
from cdpr_datasets.render import NOISE_PRESETS, Roi, SiteRenderer
from cdpr_datasets.scene import FrameState, build_static_scene
from cdpr_datasets.sensor_model import at_resolution, unknown_preset_message
from cdpr_datasets.site_presets import SiteGeometry, load_site_preset
from cdpr_perception.frame_processor import FrameProcessor, ProcessorConfig
from cdpr_perception.measurement import Measurement, tangent_basis
from cdpr_servo.perception_cable_prior import RobotCablePrior
from cdpr_servo.robot import RobotModel
from cdpr_servo.sensor import SensorReading, TrueState, force_sensors

SITE_OF_ROBOT = {"cogiro": "cogiro-12"}
"""Robot preset -> the site preset whose cameras and targets the renderer draws."""

FaultKind = Literal["lost", "occluded", "late", "reorder"]
FAULT_KINDS = ("lost", "occluded", "late", "reorder")
OCCLUDER_GREY = 70
"""Grey level of the occluder drawn over half the platform target (a dark-clothed person)."""


@dataclass(frozen=True)
class CameraFault:
    """A fault of some cameras over a time window of the run.

    Attributes
    ----------
    kind : ``"lost"`` (no image), ``"occluded"`` (the half of the platform target's image on
        the side of ``-u`` covered by an occluder), ``"late"`` (every image arrives
        ``delay_s`` after its capture), ``"reorder"`` (every other image arrives ``delay_s``
        late, so images arrive out of order).
    cameras : a camera name, ``"pose"``, ``"stereo"`` or ``"all"``.
    start_s, duration_s : the window (``duration_s`` may be ``inf``).
    delay_s : arrival delay of ``late`` and ``reorder``, s.
    """

    kind: FaultKind
    cameras: str
    start_s: float
    duration_s: float
    delay_s: float = 0.0

    def active(self, t_s: float) -> bool:
        """Whether the fault is on at ``t_s``."""
        return self.start_s - 1e-9 <= t_s < self.start_s + self.duration_s - 1e-9

    def applies_to(self, cam: CameraModel) -> bool:
        """Whether the fault concerns camera ``cam``."""
        return self.cameras in ("all", cam.role) or self.cameras == cam.name

    def describe(self) -> str:
        """One line for the run's log."""
        what = {"lost": "lost (no images)", "occluded": "platform target half occluded",
                "late": f"images {self.delay_s:.3g} s late",
                "reorder": f"every other image {self.delay_s:.3g} s late (out of order)"}
        sel = {"pose": "every pose camera", "stereo": "every stereo camera",
               "all": "every camera"}.get(self.cameras, f"camera {self.cameras}")
        return f"fault: {sel} {what[self.kind]}"


def parse_fault(spec: str) -> CameraFault:
    """``KIND:CAMERAS:START_S:DURATION_S[:DELAY_S]`` -> :class:`CameraFault`, e.g.
    ``lost:cam00:5:5``, ``occluded:pose:3:3``, ``lost:pose:10:inf``, ``late:cam02:0:inf:0.25``.

    Raises
    ------
    ValueError
        A malformed spec (the message shows the expected form).
    """
    form = "KIND:CAMERAS:START_S:DURATION_S[:DELAY_S] with KIND in " + ", ".join(FAULT_KINDS)
    parts = spec.split(":")
    if len(parts) not in (4, 5) or parts[0] not in FAULT_KINDS or not parts[1]:
        raise ValueError(f"fault '{spec}': expected {form}")
    try:
        start, dur = float(parts[2]), float(parts[3])
        delay = float(parts[4]) if len(parts) == 5 else 0.0
    except ValueError:
        raise ValueError(f"fault '{spec}': expected {form}") from None
    if start < 0 or not dur > 0 or delay < 0 or not math.isfinite(start):
        raise ValueError(f"fault '{spec}': start must be >= 0, duration > 0, delay >= 0")
    if parts[0] in ("late", "reorder") and not delay > 0:
        raise ValueError(f"fault '{spec}': {parts[0]} needs a delay > 0 (fifth field, s)")
    return CameraFault(parts[0], parts[1], start, dur, delay)  # type: ignore[arg-type]


@dataclass
class FrameSync:
    """Per-camera delivery of images by capture time.

    Each image is pushed with its capture time and arrival time; :meth:`collect` gives the
    frame set of one capture time at a processing deadline: an image that has not arrived by
    then is missing (and discarded when it arrives: never used as a newer frame), and an
    image that arrives after one captured later is reported as out of order.
    """

    _last_arrival: dict[str, tuple[int, float]] = field(default_factory=dict)

    def deliver(self, camera: str, capture_ns: int, arrival_s: float, deadline_s: float
                ) -> tuple[bool, list[str]]:
        """Whether the image of ``camera`` captured at ``capture_ns`` is in its frame set, and
        the events of its delivery."""
        events = []
        prev = self._last_arrival.get(camera)
        if prev is not None and capture_ns > prev[0] and arrival_s < prev[1]:
            events.append(f"{camera}: images arrive out of order (sorted by capture time)")
        self._last_arrival[camera] = (capture_ns, arrival_s)
        if arrival_s > deadline_s + 1e-9:
            events.append(f"{camera}: image late ({arrival_s - capture_ns * 1e-9:.3g} s after "
                          f"capture, deadline {deadline_s - capture_ns * 1e-9:.3g} s): dropped")
            return False, events
        return True, events


@dataclass(frozen=True)
class RenderedSensorConfig:
    """Settings of :class:`RenderedSensor` (SI).

    Attributes
    ----------
    resolution_scale : the site's cameras scaled by this (0.5: half resolution).
    noise : sensor noise preset of the renderer (``clean``, ``ideal``, ``nominal``,
        ``harsh``; default ``ideal``, sensor noise only: ``nominal``'s defocus, illumination
        and JPEG need full frames, which ROI mode then renders).
    deadline_s : images arriving later than this after their capture are dropped (the loop's
        latency: ``latency_periods * period_s``).
    blur_samples : sub-exposure states averaged for motion blur (1: none); the sub-poses
        follow the platform's last true twist over ``exposure_s`` (the cables are drawn at
        the capture state in every sub-exposure).
    exposure_s : exposure time for motion blur, s.
    roi_margin_px : render only around the moving parts with this margin (px); None: full
        frames (module docstring).
    tension_rel_sigma : relative 1σ of the force sensors.
    seed : seed of the image noise and the force sensors.
    faults : the scenario's camera faults.
    cable_samples : samples of each cable's centreline handed to the renderer.
    roi_cable_reach_m : ROI mode: horizontal span from the drawing point of the cable drawn
        in the stereo cameras, m; None: perception's fitted span plus 0.5 m.
    roi_supersample : ROI mode: ``"adaptive"`` supersamples the platform box only along its
        edges (:mod:`cdpr_datasets.adaptive_box`: equivalent to the full render, not
        identical), ``"full"`` every pixel of its tiles (each written pixel equals the full
        frame's).
    render_cache : folder of the renderer's set-up cache (ray maps, static layers:
        :mod:`cdpr_datasets.render_cache`; the same images with and without it); None: none.
    """

    resolution_scale: float = 0.5
    noise: str = "ideal"
    deadline_s: float = 0.1
    blur_samples: int = 1
    exposure_s: float = 0.02
    roi_margin_px: float | None = None
    tension_rel_sigma: float = 0.01
    seed: int = 0
    faults: tuple[CameraFault, ...] = ()
    cable_samples: int = 400
    roi_cable_reach_m: float | None = None
    roi_supersample: Literal["adaptive", "full"] = "adaptive"
    render_cache: Path | None = None


class RenderedSensor:
    """The rendered cameras and the project's perception as a closed-loop sensor.

    Parameters
    ----------
    robot : the robot (cable prior of perception; the cable diameter drawn).
    render_rig : the cameras as they really are (the site's rig, at the rendered resolution).
    perception_rig : the camera model perception uses (the true rig, or a calibrated one at
        the same resolution).
    targets, site : the site's targets and geometry.
    config : settings.
    processor : the frame processor's tuning (default: ``cdpr perceive``'s, with the robot's
        home pose as the first frame's tracking prior).
    """

    def __init__(self, robot: RobotModel, render_rig: Rig, perception_rig: Rig,
                 targets: Targets, site: SiteGeometry,
                 config: RenderedSensorConfig | None = None,
                 processor: ProcessorConfig | None = None) -> None:
        self.cfg = config or RenderedSensorConfig()
        if self.cfg.noise not in NOISE_PRESETS:
            raise ValueError(unknown_preset_message(self.cfg.noise))
        if self.cfg.blur_samples < 1:
            raise ValueError("blur_samples must be >= 1")
        if self.cfg.roi_supersample not in ("adaptive", "full"):
            raise ValueError(f"roi_supersample must be 'adaptive' or 'full', got "
                             f"'{self.cfg.roi_supersample}'")
        check_rigs_match(render_rig, perception_rig)
        self.robot = robot
        self.targets = targets
        self.render_rig = render_rig
        self.site = site
        cv2.setNumThreads(1)
        sensor = replace(at_resolution(NOISE_PRESETS[self.cfg.noise], self.cfg.resolution_scale),
                         motion_blur_samples=self.cfg.blur_samples, occluders=0)
        c0 = time.process_time()
        self.renderer = SiteRenderer(render_rig, build_static_scene(site, targets), sensor,
                                     cache_dir=self.cfg.render_cache)
        self.setup_cache_hits = sum(r.cache_hit for r in self.renderer.renderers.values())
        """Cameras whose set-up came from the disk cache."""
        self._static: dict[str, Image] = {}
        self._canvas: dict[str, tuple[Image, list[Roi]]] = {}
        if self.cfg.roi_margin_px is not None:
            self._static_images()
        self.setup_cpu_s = time.process_time() - c0
        cams = [perception_rig[n] for n in render_rig.names]
        pcfg = processor or ProcessorConfig()
        home = pcfg.initial_pose if pcfg.initial_pose is not None else robot.home_T_base_platform
        pcfg = replace(pcfg, initial_pose=np.asarray(home, float))
        self.processor = FrameProcessor(cams, targets, RobotCablePrior(robot), pcfg,
                                        rig_covariance=perception_rig.joint_covariance)
        tc = pcfg.tangent
        self.cable_reach_m = (self.cfg.roi_cable_reach_m if self.cfg.roi_cable_reach_m
                              is not None else tc.x_start_m + tc.fit_length_m + 0.5)
        self.rng = np.random.default_rng([self.cfg.seed, 1])
        self.sync = FrameSync()
        self._frame = 0
        self.last_images: dict[str, Image | None] = {}

    # ------------------------------------------------------------------ rendering
    def _states(self, truth: TrueState) -> FrameState | list[FrameState]:
        return exposure_states(truth, float(self.robot.cable.diameter_m),
                               self.cfg.blur_samples, self.cfg.exposure_s)

    def _static_images(self) -> None:
        """The static scene's image of every camera, with its own noise (ROI mode)."""
        if self._static:
            return
        for k, (name, r) in enumerate(self.renderer.renderers.items()):
            self._static[name] = r.render(FrameState(None, []),
                                          np.random.default_rng([self.cfg.seed, 7, k]))

    def rois(self, truth: TrueState, margin_px: float,
             polylines: Sequence[FloatArray] | None = None) -> dict[str, Sequence[Roi]]:
        """The rectangles each camera renders in ROI mode (true state, ``margin_px``): the
        platform box in the pose cameras, the first :attr:`cable_reach_m` of horizontal span
        of every cable in the stereo cameras (cut into pieces of ~32 px: a band)."""
        lo, hi = np.asarray(self.site.platform_box_min), np.asarray(self.site.platform_box_max)
        box = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
        T = truth.T_base_platform
        box_base = box @ T[:3, :3].T + T[:3, 3]
        polys = truth.polylines() if polylines is None else polylines
        near = [p[np.linalg.norm(p[:, :2] - p[0, :2], axis=1) <= self.cable_reach_m]
                for p in polys]
        out: dict[str, Sequence[Roi]] = {}
        for cam in self.render_rig.cameras:
            rois: list[Roi] = []
            if cam.role == "pose":
                rois = rois_of_points(cam, box_base, margin_px)
            else:
                for p in near:
                    if len(p) >= 2:
                        rois += rois_of_polyline(cam, p, margin_px, piece_px=32.0)
            out[cam.name] = rois
        return out

    def render(self, truth: TrueState, roi_margin_px: float | None = None
               ) -> dict[str, Image]:
        """Every camera's image of the true state (full frames, or the ROIs over the static
        image with ``roi_margin_px``: then each image is the camera's canvas, valid until the
        next ROI render; copy it to keep it)."""
        states = self._states(truth)
        seed = [self.cfg.seed, self._frame]
        if roi_margin_px is None:
            return self.renderer.render_all(states, seed)
        self._static_images()
        first = states if isinstance(states, FrameState) else states[0]
        rois = self.rois(truth, roi_margin_px, first.cables)
        imgs: dict[str, Image] = {}
        for k, (name, r) in enumerate(self.renderer.renderers.items()):
            static = self._static[name]
            if name not in self._canvas:
                self._canvas[name] = (static.copy(), [])
            canvas, prev = self._canvas[name]
            for x0, y0, x1, y1 in prev:  # the background back where the last frame drew
                canvas[y0:y1, x0:x1] = static[y0:y1, x0:x1]
            rng = np.random.default_rng([*seed, k])
            written = r.render_into(states, rng, rois[name], canvas,
                                    adaptive=self.cfg.roi_supersample == "adaptive")
            self._canvas[name] = (canvas, written)
            imgs[name] = canvas
        return imgs

    # ------------------------------------------------------------------ faults
    def _apply_faults(self, truth: TrueState, imgs: dict[str, Image | None]
                      ) -> tuple[dict[str, Image | None], list[str]]:
        events: list[str] = []
        t = truth.t_s
        capture_ns = int(round(t * 1e9))
        delays = dict.fromkeys(imgs, 0.0)
        for f in self.cfg.faults:
            if not f.active(t):
                continue
            events.append(f.describe())
            for cam in self.render_rig.cameras:
                if not f.applies_to(cam) or imgs.get(cam.name) is None:
                    continue
                if f.kind == "lost":
                    imgs[cam.name] = None
                elif f.kind == "occluded":
                    imgs[cam.name] = self._occlude(cam, truth.T_base_platform, imgs[cam.name])
                elif f.kind == "late":
                    delays[cam.name] = max(delays[cam.name], f.delay_s)
                elif f.kind == "reorder" and self._frame % 2 == 0:
                    delays[cam.name] = max(delays[cam.name], f.delay_s)
        for name in imgs:
            if imgs[name] is None:
                continue
            ok, ev = self.sync.deliver(name, capture_ns, t + delays[name], t + self.cfg.deadline_s)
            events += ev
            if not ok:
                imgs[name] = None
        return imgs, events

    def _occlude(self, cam: CameraModel, T: FloatArray, img: Image | None) -> Image | None:
        """The image with the half of the platform box's projection at smaller ``u`` covered."""
        if img is None:
            return None
        lo, hi = np.asarray(self.site.platform_box_min), np.asarray(self.site.platform_box_max)
        box = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])]) @ T[:3, :3].T + T[:3, 3]
        if not np.all(cam.points_in_front(box)):
            return img
        uv = cam.project(box)
        x0, y0 = np.floor(uv.min(axis=0)).astype(int)
        x1, y1 = np.ceil(uv.max(axis=0)).astype(int)
        xm = (x0 + x1) // 2
        out = img.copy()
        h, w = out.shape
        out[max(0, y0 - 2):min(h, y1 + 3), max(0, x0 - 2):max(0, min(w, xm))] = OCCLUDER_GREY
        return out

    # ------------------------------------------------------------------ the sensor call
    def read(self, truth: TrueState) -> SensorReading:
        """Render, fault, deliver and perceive the frame captured at ``truth.t_s``."""
        c0 = time.thread_time()
        rendered = self.render(truth, self.cfg.roi_margin_px)
        cpu_render = time.thread_time() - c0
        imgs: dict[str, Image | None] = dict(rendered)
        imgs, events = self._apply_faults(truth, imgs)
        self.last_images = imgs
        m, ex = self.processor.process(imgs, int(round(truth.t_s * 1e9)))
        if m.pose_valid and m.T_base_platform is not None:
            # after a loss, tracking restarts from the last pose perception measured
            self.processor.cfg.initial_pose = np.array(m.T_base_platform, dtype=float)
        self._frame += 1
        tension = force_sensors(self.rng, truth.cables.tension_A_N, self.cfg.tension_rel_sigma)
        events += perception_events(m)
        figures = reading_figures(m, truth, ex.cov_rig)
        figures.update({
            "cpu_render_s": cpu_render,
            "cpu_detection_s": ex.cpu_s.get("detection", 0.0),
            "cpu_fusion_s": ex.cpu_s.get("pnp", 0.0) + ex.cpu_s.get("graph", 0.0),
            "cpu_tangents_s": ex.cpu_s.get("cables", 0.0),
        })
        return SensorReading(m, tension, events, figures)

    def close(self) -> None:
        """Stop the processor's worker threads."""
        self.processor.close()


def exposure_states(truth: TrueState, cable_diameter_m: float, samples: int, exposure_s: float
                    ) -> FrameState | list[FrameState]:
    """What the renderer draws for one frame: the true state, or ``samples`` sub-exposure
    states whose platform poses follow the last true twist over ``exposure_s`` centred on the
    capture time (motion blur; the cables at the capture state in each)."""
    poly = truth.polylines()
    if samples <= 1:
        return FrameState(truth.T_base_platform, poly, cable_diameter_m)
    offs = np.linspace(-0.5, 0.5, samples) * exposure_s
    return [FrameState(move_by_twist(truth.T_base_platform, truth.twist_true, float(dt)),
                       poly, cable_diameter_m) for dt in offs]


def perception_events(m: Measurement) -> list[str]:
    """What went missing in a measurement: no pose (with the cameras' reasons), each cable
    without a tangent (with its reason)."""
    out = []
    if not m.pose_valid:
        why = "; ".join(f"{d.camera}: {d.message}" for d in m.cameras if d.message)
        out.append("no platform pose" + (f" ({why})" if why else ""))
    for i, c in enumerate(m.cables):
        if c.u_A_base is None:
            out.append(f"cable {i + 1}: no tangent ({c.reason or 'not measured'})")
    return out


def reading_figures(m: Measurement, truth: TrueState, cov_rig: FloatArray | None = None
                    ) -> dict[str, float]:  # fmt: skip
    """The reading against the truth at its capture: pose error (mm, deg), pose NEES (per
    degree of freedom), tangent error (deg, mean and max over the measured cables), tangent
    NEES, the reported 1σ per axis (``pose_sigma_mm``, ``pose_sigma_deg``, ``tangent_sigma_deg``:
    root mean of the covariance's diagonal), and the counts of pose cameras with corners and
    of measured tangents. With ``cov_rig`` (6, 6, the part of ``cov_pose`` the rig's
    calibration causes): its 1σ (``pose_rig_sigma_mm``, ``pose_rig_sigma_deg``) and the NEES
    without it (``pose_nees_no_rig``)."""
    nan = float("nan")
    out = {"pose_err_mm": nan, "pose_err_deg": nan, "pose_nees": nan,
           "tangent_err_deg_mean": nan, "tangent_err_deg_max": nan, "tangent_nees": nan,
           "pose_sigma_mm": nan, "pose_sigma_deg": nan, "tangent_sigma_deg": nan,
           "pose_nees_no_rig": nan, "pose_rig_sigma_mm": nan, "pose_rig_sigma_deg": nan}
    if m.pose_valid and m.T_base_platform is not None:
        e = pose_error_base(m.T_base_platform, truth.T_base_platform)
        out["pose_err_mm"] = 1e3 * float(np.linalg.norm(e[3:]))
        out["pose_err_deg"] = math.degrees(float(np.linalg.norm(e[:3])))
        if m.cov_pose is not None:
            out["pose_nees"] = float(e @ np.linalg.solve(m.cov_pose, e)) / 6.0
            d = np.diag(m.cov_pose)
            out["pose_sigma_deg"] = math.degrees(math.sqrt(float(np.mean(d[:3]))))
            out["pose_sigma_mm"] = 1e3 * math.sqrt(float(np.mean(d[3:])))
            out["pose_nees_no_rig"] = out["pose_nees"]
            if cov_rig is not None:
                out["pose_nees_no_rig"] = float(
                    e @ np.linalg.solve(m.cov_pose - cov_rig, e)) / 6.0
                dr = np.diag(cov_rig)
                out["pose_rig_sigma_deg"] = math.degrees(math.sqrt(float(np.mean(dr[:3]))))
                out["pose_rig_sigma_mm"] = 1e3 * math.sqrt(float(np.mean(dr[3:])))
    errs, nees, sig = [], [], []
    for c, u_true in zip(m.cables, truth.cables.u_A_base, strict=False):
        if c.u_A_base is None:
            continue
        cosang = float(np.clip(np.dot(c.u_A_base, u_true), -1.0, 1.0))
        errs.append(math.degrees(math.acos(cosang)))
        if c.cov_tangent is not None:
            et = tangent_basis(c.u_A_base) @ (u_true - c.u_A_base)
            nees.append(float(et @ np.linalg.solve(c.cov_tangent, et)) / 2.0)
            sig.append(math.degrees(math.sqrt(float(np.trace(c.cov_tangent)) / 2.0)))
    if errs:
        out["tangent_err_deg_mean"] = float(np.mean(errs))
        out["tangent_err_deg_max"] = float(np.max(errs))
    if nees:
        out["tangent_nees"] = float(np.mean(nees))
        out["tangent_sigma_deg"] = float(np.mean(sig))
    out["pose_cameras_with_corners"] = float(sum(1 for d in m.cameras if d.n_corners > 0))
    out["tangents_measured"] = float(len(errs))
    return out


def _clip_roi(cam: CameraModel, uv: FloatArray, margin: float) -> list[Roi]:
    x0, y0 = np.floor(uv.min(axis=0) - margin).astype(int)
    x1, y1 = np.ceil(uv.max(axis=0) + margin).astype(int) + 1
    w, h = cam.resolution
    x0, y0, x1, y1 = max(0, x0), max(0, y0), min(w, x1), min(h, y1)
    return [(int(x0), int(y0), int(x1), int(y1))] if x1 > x0 and y1 > y0 else []


def rois_of_points(cam: CameraModel, pts: FloatArray, margin: float) -> list[Roi]:
    """The image rectangle (x0, y0, x1, y1), px, bounding base-frame points ``pts`` (n, 3), m,
    grown by ``margin`` px and clipped to the image (none if outside it); the whole image when
    some are behind the camera, none when all are."""
    front = cam.points_in_front(pts)
    if not np.any(front):
        return []
    if not np.all(front):  # partly behind the camera: the whole image
        w, h = cam.resolution
        return [(0, 0, int(w), int(h))]
    uv = cam.project(pts)
    return _clip_roi(cam, uv, margin)


def rois_of_polyline(cam: CameraModel, poly: FloatArray, margin: float,
                     piece_px: float = 64.0) -> list[Roi]:
    """Rectangles covering a projected polyline in pieces of ~``piece_px`` px."""
    front = cam.points_in_front(poly)
    if not np.any(front):
        return []
    uv = cam.project(poly[front])
    w, h = cam.resolution
    ins = cam.in_image(uv, -margin)
    if not np.any(ins):
        return []
    boxes = _polyline_pieces(np.ascontiguousarray(uv, dtype=np.float64),
                             np.ascontiguousarray(ins, dtype=np.bool_), float(piece_px),
                             float(margin), int(w), int(h))
    return [(int(a), int(b), int(c), int(d)) for a, b, c, d in boxes.tolist()]


@numba.njit(cache=True, nogil=True)
def _polyline_pieces(uv: FloatArray, ins: NDArray[np.bool_], piece_px: float, margin: float,
                     w: int, h: int) -> NDArray[np.int64]:  # pragma: no cover - compiled
    """The pieces of :func:`rois_of_polyline`: from each piece's first point, the next
    point at least ``piece_px`` away along u or v (or the last point) ends it; each piece with
    a point inside the image (``ins``) gives its bounding box with ``margin``, clipped
    (:func:`_clip_roi`'s arithmetic). Returns (k, 4) ``x0, y0, x1, y1``."""
    n = uv.shape[0]
    out = np.empty((max(n, 1), 4), dtype=np.int64)
    k = 0
    start = 0
    while start < n - 1:
        stop = start + 1
        while stop < n - 1 and max(abs(uv[stop, 0] - uv[start, 0]),
                                   abs(uv[stop, 1] - uv[start, 1])) < piece_px:
            stop += 1
        seen = False
        umin, vmin, umax, vmax = np.inf, np.inf, -np.inf, -np.inf
        for i in range(start, stop + 1):
            seen = seen or ins[i]
            umin, umax = min(umin, uv[i, 0]), max(umax, uv[i, 0])
            vmin, vmax = min(vmin, uv[i, 1]), max(vmax, uv[i, 1])
        if seen:
            x0 = max(0, int(math.floor(umin - margin)))
            y0 = max(0, int(math.floor(vmin - margin)))
            x1 = min(w, int(math.ceil(umax + margin)) + 1)
            y1 = min(h, int(math.ceil(vmax + margin)) + 1)
            if x1 > x0 and y1 > y0:
                out[k, 0], out[k, 1], out[k, 2], out[k, 3] = x0, y0, x1, y1
                k += 1
        start = stop
    return out[:k]


def check_rigs_match(render_rig: Rig, perception_rig: Rig) -> None:
    """The perception rig must have every rendered camera at the same resolution.

    Raises
    ------
    ValueError
        Naming the camera that is missing or whose resolution differs.
    """
    for cam in render_rig.cameras:
        if cam.name not in perception_rig.names:
            raise ValueError(f"camera {cam.name} is rendered but not in the perception rig "
                             f"(cameras {perception_rig.names})")
        other = perception_rig[cam.name]
        if tuple(other.resolution) != tuple(cam.resolution):
            raise ValueError(f"camera {cam.name}: the perception rig says {other.resolution[0]}x"
                             f"{other.resolution[1]} px, the rendered images are "
                             f"{cam.resolution[0]}x{cam.resolution[1]} px (use the rig "
                             "calibrated at the same --resolution-scale)")


def site_rendered_sensor(robot: RobotModel, robot_name: str,
                         config: RenderedSensorConfig | None = None,
                         rig_path: str | Path | None = None,
                         processor: ProcessorConfig | None = None) -> RenderedSensor:
    """The rendered sensor of a robot preset's site (``cogiro``: the ``cogiro-12`` rig),
    with the true rig or the calibrated ``rig_path`` for perception.

    Raises
    ------
    ValueError
        No site for the robot, a rig file that does not load or does not match.
    """
    cfg = config or RenderedSensorConfig()
    site_name = SITE_OF_ROBOT.get(robot_name)
    if site_name is None:
        raise ValueError(f"no rendered site for robot '{robot_name}' (sites exist for "
                         f"{sorted(SITE_OF_ROBOT)})")
    if not 0.02 <= cfg.resolution_scale <= 1.0:
        raise ValueError(f"--resolution-scale must be in [0.02, 1], got {cfg.resolution_scale}")
    rig, targets, site = load_site_preset(site_name)
    if cfg.resolution_scale != 1.0:
        rig = rig.scaled(cfg.resolution_scale)
    perception_rig = rig
    if rig_path is not None:
        try:
            perception_rig = load_rig(rig_path)
        except RigFileError as exc:
            raise ValueError(str(exc)) from None
    return RenderedSensor(robot, rig, perception_rig, targets, site, cfg, processor)


def faults_of(specs: Sequence[str]) -> tuple[CameraFault, ...]:
    """:func:`parse_fault` of each spec."""
    return tuple(parse_fault(s) for s in specs)
