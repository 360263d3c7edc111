"""The site description that ``cdpr plan`` reads: robot, cameras, boards, view plan, workspace.

A site file (YAML) names the parts the project already reads, so a planned site can be
rendered, calibrated and perceived later with the same files:

.. code-block:: yaml

    robot: cogiro                 # robot preset name, or a robot.yaml path
    preset: cogiro-12             # a shipped site preset: its rig.yaml, targets.yaml, site.yaml
    rig: rig.yaml                 # or the files themselves (paths relative to this file);
    targets: targets.yaml         #   each given file replaces the preset's
    site: site.yaml
    cable_diameter_m: 0.004       # optional, the robot file's otherwise
    noise:                        # corner / ridge noise, 1 sigma per axis, px
      pose_px: 0.027
      stereo_px: 0.025
      fixed_bias_px: 0.04
      ridge_px: 0.02
    calibration: {frames: 300, seed: 0, min_square_px: 40, max_view_angle_deg: 70}
    workspace:                    # task frame, m; orientation of the platform over the grid
      min: [-2.5, -2.0, -0.9]
      max: [3.0, 2.0, 1.6]
      grid: [10, 10, 5]
      rotvec_deg: [0, 0, 0]
    what_if: [...]                # see cdpr_datasets.plan_whatif

:func:`load_site_plan` validates it; every error (:class:`SitePlanError`) names the file and
the field.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cdpr_calib.rig_io import Rig, RigFileError, load_rig
from cdpr_calib.targets import TargetFileError, Targets, load_targets
from cdpr_calib.yaml_io import load_yaml_file, top_level_mapping
from cdpr_core.types import FloatArray
from cdpr_datasets.site_presets import SiteFileError, SiteGeometry, load_site, load_site_preset
from cdpr_servo.robot import RobotFileError, RobotModel, load_robot

SITE_PRESETS = {"cogiro": ("cogiro", "cogiro-12")}
"""``--preset`` name -> (robot preset, site preset)."""


class SitePlanError(ValueError):
    """An invalid site file; the message names the file and the field."""


@dataclass
class PlanNoise:
    """Measurement noise the plan assumes (1 sigma per image axis, px, at each camera's own
    resolution).

    Attributes
    ----------
    pose_px, stereo_px : calibration corner noise of the pose and stereo cameras; also the
        platform corners' noise in the pose cameras (``pose_px``).
    fixed_bias_px : repeated error of a fixed board's corners (the same view in every frame:
        it never averages out), added in quadrature to one view of each fixed board.
    ridge_px : noise of a cable ridge point along its normal.
    """

    pose_px: float = 0.027
    stereo_px: float = 0.025
    fixed_bias_px: float = 0.04
    ridge_px: float = 0.02

    def corner_px(self, role: str) -> float:
        """Corner noise of a camera with ``role``."""
        return self.stereo_px if role == "stereo" else self.pose_px


@dataclass
class CalibrationViews:
    """The calibration view plan and the detectability proxy.

    Attributes
    ----------
    frames, seed : of :func:`cdpr_datasets.make_sets.calibration_plan`.
    min_square_px : a corner counts when the squares around it appear at least this wide.
    max_view_angle_deg : and its board faces the camera within this angle.
    """

    frames: int = 300
    seed: int = 0
    min_square_px: float = 40.0
    max_view_angle_deg: float = 70.0


@dataclass
class Workspace:
    """The grid of platform poses (task frame, m) and its one orientation (rotation vector,
    deg)."""

    lo_task_m: FloatArray = field(default_factory=lambda: np.array([-2.5, -2.0, -0.9]))
    hi_task_m: FloatArray = field(default_factory=lambda: np.array([3.0, 2.0, 1.6]))
    grid: tuple[int, int, int] = (10, 10, 5)
    rotvec_deg: FloatArray = field(default_factory=lambda: np.zeros(3))

    def axes(self) -> list[FloatArray]:
        """Grid coordinates per task axis (x, y, z), m."""
        return [np.linspace(self.lo_task_m[k], self.hi_task_m[k], self.grid[k])
                if self.grid[k] > 1 else np.array([0.5 * (self.lo_task_m[k] + self.hi_task_m[k])])
                for k in range(3)]


@dataclass
class SitePlan:
    """Everything ``cdpr plan`` needs (see the module docstring)."""

    name: str
    robot: RobotModel
    rig: Rig
    targets: Targets
    geometry: SiteGeometry
    noise: PlanNoise = field(default_factory=PlanNoise)
    calibration: CalibrationViews = field(default_factory=CalibrationViews)
    workspace: Workspace = field(default_factory=Workspace)
    cable_diameter_m: float | None = None
    what_if: list[dict[str, Any]] = field(default_factory=list)
    source: str = "<preset>"
    detect_scale: dict[str, float] = field(default_factory=dict)
    """Per camera, a factor on the detectability thresholds in pixels (1 when absent): a
    camera whose resolution a what-if scales by ``s`` detects what it detected before when
    the marker outlines scale with the image, as OpenCV's ``minMarkerPerimeterRate`` does."""

    def detect_factor(self, camera: str) -> float:
        """:attr:`detect_scale` of a camera."""
        return float(self.detect_scale.get(camera, 1.0))

    @property
    def diameter_m(self) -> float:
        """Cable diameter (m): the site's, else the robot file's."""
        if self.cable_diameter_m is not None:
            return float(self.cable_diameter_m)
        return float(self.robot.cable.diameter_m)


def _number(d: dict[str, Any], key: str, default: float, where: str, positive: bool = True,
            minimum: float | None = None) -> float:
    v = d.get(key, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
        raise SitePlanError(f"{where}.{key}: must be a number, got {v!r}")
    if positive and v <= 0:
        raise SitePlanError(f"{where}.{key}: must be > 0, got {v}")
    if minimum is not None and v < minimum:
        raise SitePlanError(f"{where}.{key}: must be >= {minimum}, got {v}")
    return float(v)


def _vector(d: dict[str, Any], key: str, default: FloatArray, where: str, n: int = 3
            ) -> FloatArray:  # fmt: skip
    v = d.get(key, default)
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise SitePlanError(f"{where}.{key}: must be a list of {n} numbers, got {v!r}") from None
    if a.shape != (n,) or not np.all(np.isfinite(a)):
        raise SitePlanError(f"{where}.{key}: must be a list of {n} numbers, got {v!r}")
    return a


def _section(data: dict[str, Any], key: str, where: str) -> dict[str, Any]:
    v = data.get(key) or {}
    if not isinstance(v, dict):
        raise SitePlanError(f"{where}: field '{key}' must be a mapping")
    return v


KNOWN_KEYS = {"name", "robot", "preset", "rig", "targets", "site", "cable_diameter_m", "noise",
              "calibration", "workspace", "what_if", "description"}


def site_plan_from_dict(data: Any, source: str = "<dict>", base_dir: Path | None = None
                        ) -> SitePlan:  # fmt: skip
    """Validate a parsed site file (paths relative to ``base_dir``)."""
    base = base_dir or Path(".")
    d = top_level_mapping(data, source, SitePlanError)
    unknown = sorted(set(d) - KNOWN_KEYS)
    if unknown:
        raise SitePlanError(f"{source}: unknown field(s) {unknown}; known: {sorted(KNOWN_KEYS)}")
    robot_ref = d.get("robot")
    if not isinstance(robot_ref, str) or not robot_ref:
        raise SitePlanError(f"{source}: field 'robot' must name a robot preset or robot.yaml")
    robot_path = base / robot_ref
    try:
        robot = load_robot(robot_path if robot_ref.endswith((".yaml", ".yml")) else robot_ref)
    except RobotFileError as exc:
        raise SitePlanError(f"{source}: field 'robot': {exc}") from None
    rig: Rig | None = None
    targets: Targets | None = None
    geometry: SiteGeometry | None = None
    preset = d.get("preset")
    if preset is not None:
        if not isinstance(preset, str):
            raise SitePlanError(f"{source}: field 'preset' must be a site preset name")
        try:
            rig, targets, geometry = load_site_preset(preset)
        except (ValueError, FileNotFoundError) as exc:
            raise SitePlanError(f"{source}: field 'preset': {exc}") from None
    for key in ("rig", "targets", "site"):
        ref = d.get(key)
        if ref is None:
            continue
        if not isinstance(ref, str):
            raise SitePlanError(f"{source}: field '{key}' must be a file path")
        path = base / ref
        try:
            if key == "rig":
                rig = load_rig(path)
            elif key == "targets":
                targets = load_targets(path)
            else:
                geometry = load_site(path)
        except (RigFileError, TargetFileError, SiteFileError) as exc:
            raise SitePlanError(f"{source}: field '{key}': {exc}") from None
    for key, v in (("rig", rig), ("targets", targets), ("site", geometry)):
        if v is None:
            raise SitePlanError(f"{source}: field '{key}' (or 'preset') is required")
    assert rig is not None and targets is not None and geometry is not None
    if not rig.by_role("pose"):
        raise SitePlanError(f"{source}: the rig has no pose camera (role 'pose')")
    if not targets.fixed:
        raise SitePlanError(f"{source}: the targets have no fixed surveyed board (no gauge)")
    if not targets.platform:
        raise SitePlanError(f"{source}: the targets have no platform board")
    n = _section(d, "noise", source)
    noise = PlanNoise(
        pose_px=_number(n, "pose_px", PlanNoise.pose_px, f"{source}: noise"),
        stereo_px=_number(n, "stereo_px", PlanNoise.stereo_px, f"{source}: noise"),
        fixed_bias_px=_number(n, "fixed_bias_px", PlanNoise.fixed_bias_px, f"{source}: noise",
                              positive=False, minimum=0.0),
        ridge_px=_number(n, "ridge_px", PlanNoise.ridge_px, f"{source}: noise"),
    )
    c = _section(d, "calibration", source)
    frames = _number(c, "frames", CalibrationViews.frames, f"{source}: calibration")
    if frames != int(frames) or frames < 4:
        raise SitePlanError(f"{source}: calibration.frames: must be an integer >= 4")
    seed = _number(c, "seed", 0, f"{source}: calibration", positive=False)
    calib = CalibrationViews(
        frames=int(frames), seed=int(seed),
        min_square_px=_number(c, "min_square_px", CalibrationViews.min_square_px,
                              f"{source}: calibration"),
        max_view_angle_deg=_number(c, "max_view_angle_deg", CalibrationViews.max_view_angle_deg,
                                   f"{source}: calibration"),
    )
    w = _section(d, "workspace", source)
    ws0 = Workspace()
    lo = _vector(w, "min", ws0.lo_task_m, f"{source}: workspace")
    hi = _vector(w, "max", ws0.hi_task_m, f"{source}: workspace")
    if np.any(hi < lo):
        raise SitePlanError(f"{source}: workspace.max must be >= workspace.min on every axis")
    grid = _vector(w, "grid", np.asarray(ws0.grid, float), f"{source}: workspace")
    if np.any(grid < 1) or np.any(grid != np.round(grid)):
        raise SitePlanError(f"{source}: workspace.grid: three integers >= 1, got {grid.tolist()}")
    ws = Workspace(lo, hi, (int(grid[0]), int(grid[1]), int(grid[2])),
                   _vector(w, "rotvec_deg", ws0.rotvec_deg, f"{source}: workspace"))
    diam = d.get("cable_diameter_m")
    if diam is not None:
        diam = _number(d, "cable_diameter_m", 0.0, source)
    what_if = d.get("what_if") or []
    if not isinstance(what_if, list) or not all(isinstance(x, dict) for x in what_if):
        raise SitePlanError(f"{source}: field 'what_if' must be a list of mappings")
    name = d.get("name") or (preset if isinstance(preset, str) else Path(source).stem)
    return SitePlan(str(name), robot, rig, targets, geometry, noise, calib, ws, diam,
                    list(what_if), source)


def load_site_plan(path: str | Path) -> SitePlan:
    """Read and validate a site file (:class:`SitePlanError` naming file and field)."""
    path = Path(path)
    data = load_yaml_file(path, "site file", SitePlanError)
    return site_plan_from_dict(data, str(path), path.parent)


DEFAULT_WHAT_IFS: dict[str, list[dict[str, Any]]] = {
    "cogiro": [
        {"name": "drop pose camera cam00", "drop_cameras": ["cam00"]},
        {"name": "drop stereo camera cam04", "drop_cameras": ["cam04"]},
        {"name": "pose cameras: 8 mm lenses instead of 6 mm",
         "cameras": ["cam00", "cam01", "cam02", "cam03"], "focal_scale": 8.0 / 6.0},
        {"name": "pose cameras: half resolution (2048 x 1500)",
         "cameras": ["cam00", "cam01", "cam02", "cam03"], "resolution_scale": 0.5},
        {"name": "stereo pair 0 moved 0.5 m back along its axis",
         "move_stereo_pair": {"index": 0, "along_axis_m": -0.5}},
        {"name": "a fifth floor board, 6 x 4 squares of 0.25 m, at the workspace centre",
         "add_fixed_board": {"like": "floor0", "name": "floor4",
                             "center_base_m": [0.5, 0.0, 0.003], "yaw_deg": 0.0}},
        {"name": "a fifth floor board, 6 x 4 squares of 0.4 m, at the workspace centre",
         "add_fixed_board": {"like": "floor0", "name": "floor4", "size_scale": 1.6,
                             "center_base_m": [0.5, 0.0, 0.003], "yaw_deg": 0.0}},
    ],
}
"""What-if comparisons of a preset when its site file has none."""


def preset_site_plan(name: str) -> SitePlan:
    """The site of a ``--preset`` (robot and site preset, default noise, view plan and
    workspace, :data:`DEFAULT_WHAT_IFS`)."""
    if name not in SITE_PRESETS:
        raise SitePlanError(f"unknown preset '{name}'; known: {sorted(SITE_PRESETS)}")
    robot_name, site_name = SITE_PRESETS[name]
    plan = site_plan_from_dict({"robot": robot_name, "preset": site_name, "name": name},
                               f"preset '{name}'")
    plan.what_if = [dict(w) for w in DEFAULT_WHAT_IFS.get(name, [])]
    return plan
