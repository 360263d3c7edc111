"""Robot description (``robot.yaml``): geometry, platform, cable and limits.

Frames
------
- base ``b``: the robot's base frame, in which the drawing points ``A_base`` are written.
- platform ``e``: the end-effector frame; its origin is the reference point E of the paper
  (for CoGiRo, on the bottom face of the platform). ``B_platform`` are written in it.
- mobile ``m``: the target frame on the platform, ``T_platform_target`` (= ``T_e_m``).
- task: the frame in which the paper states its task (initial pose (0, 0, 0), desired
  (2, 1, 1) m), ``T_base_task``. For CoGiRo it sits at the workspace centre.

Poses are 4x4 homogeneous matrices ``T_a_b`` mapping coordinates in b to a (``p_a = T_a_b p_b``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import Field, field_validator, model_validator
from scipy.spatial.transform import Rotation

from cdpr_core.types import FloatArray
from cdpr_core.validation import StrictModel, finite_array, validate_document
from cdpr_core.yaml_io import load_yaml_file, parse_yaml_text

GRAVITY_M_PER_S2 = 9.80665
"""Standard gravity g (m/s²)."""


class RobotFileError(ValueError):
    """A robot file (or preset) is missing, unreadable or invalid; the message names it."""


def _finite_vector(value: Any, n: int, what: str) -> list[float]:
    return [float(v) for v in finite_array(value, (n,), what)]


def _rigid_matrix(value: Any, what: str) -> list[list[float]]:
    arr = finite_array(value, (4, 4), what)
    R = arr[:3, :3]
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise ValueError(f"{what} rotation block is not a rotation matrix")
    if not np.allclose(arr[3], [0, 0, 0, 1]):
        raise ValueError(f"{what} last row must be [0, 0, 0, 1]")
    return arr.tolist()


_Strict = StrictModel


class CableAttachment(_Strict):
    """One cable: drawing point A (base frame, m) and attachment point B (platform frame, m)."""

    A_base: list[float]
    B_platform: list[float]

    @field_validator("A_base", "B_platform", mode="before")
    @classmethod
    def _vec3(cls, v: Any, info: Any) -> list[float]:
        return _finite_vector(v, 3, info.field_name)


class PlatformParams(_Strict):
    """Rigid platform: mass (kg), centre of mass (platform frame, m), inertia (kg m², 3x3)."""

    mass_kg: float = Field(gt=0)
    com_platform: list[float]
    inertia: list[list[float]] = Field(default_factory=lambda: np.eye(3).tolist())

    @field_validator("mass_kg")
    @classmethod
    def _finite_mass(cls, v: float) -> float:
        if not math.isfinite(v):
            raise ValueError("mass_kg must be finite")
        return v

    @field_validator("com_platform", mode="before")
    @classmethod
    def _com(cls, v: Any) -> list[float]:
        return _finite_vector(v, 3, "com_platform")

    @field_validator("inertia", mode="before")
    @classmethod
    def _inertia(cls, v: Any) -> list[list[float]]:
        return finite_array(v, (3, 3), "inertia").tolist()


class CableParams(_Strict):
    """Cable material: linear density ρ0 (kg/m), axial stiffness EA (N), diameter (m).

    CoGiRo's real cable data are not public: these are required, documented assumptions.
    """

    rho0_kg_per_m: float = Field(ge=0)
    EA_N: float = Field(gt=0)
    diameter_m: float = Field(gt=0)

    @field_validator("rho0_kg_per_m", "EA_N", "diameter_m")
    @classmethod
    def _finite(cls, v: float, info: Any) -> float:
        if not math.isfinite(v):
            raise ValueError(f"{info.field_name} must be finite")
        return v


class PoseSpec(_Strict):
    """A pose given as position (m) and rotation vector (rad) of T_base_platform."""

    position_m: list[float]
    rotvec_rad: list[float] = Field(default_factory=lambda: [0.0, 0.0, 0.0])

    @field_validator("position_m", "rotvec_rad", mode="before")
    @classmethod
    def _vec3(cls, v: Any, info: Any) -> list[float]:
        return _finite_vector(v, 3, info.field_name)

    def matrix(self) -> FloatArray:
        """Return the 4x4 homogeneous matrix."""
        return pose_matrix(np.asarray(self.position_m), np.asarray(self.rotvec_rad))


class RobotModel(_Strict):
    """A cable-driven parallel robot. Load with :func:`load_robot`."""

    name: str
    cables: list[CableAttachment] = Field(min_length=6)
    platform: PlatformParams
    cable: CableParams
    drum_radius_m: float = Field(gt=0)
    tension_limits_N: list[float]
    T_platform_target: list[list[float]] = Field(default_factory=lambda: np.eye(4).tolist())
    home_pose: PoseSpec
    T_base_task: list[list[float]] = Field(default_factory=lambda: np.eye(4).tolist())
    description: str = ""

    @field_validator("T_platform_target", "T_base_task", mode="before")
    @classmethod
    def _rigid(cls, v: Any, info: Any) -> list[list[float]]:
        return _rigid_matrix(v, info.field_name)

    @field_validator("tension_limits_N", mode="before")
    @classmethod
    def _limits(cls, v: Any) -> list[float]:
        lim = _finite_vector(v, 2, "tension_limits_N")
        if not 0 <= lim[0] < lim[1]:
            raise ValueError(f"tension_limits_N must satisfy 0 <= min < max, got {lim}")
        return lim

    @model_validator(mode="after")
    def _distinct_anchors(self) -> RobotModel:
        A = np.array([c.A_base for c in self.cables])
        d = np.linalg.norm(A[:, None] - A[None], axis=-1) + np.eye(len(A))
        if np.min(d) < 1e-6:
            raise ValueError("two cables share the same drawing point A_base")
        return self

    # ---- array views (SI) -------------------------------------------------------------
    @property
    def n_cables(self) -> int:
        """Number of cables k."""
        return len(self.cables)

    @cached_property
    def A_base(self) -> FloatArray:
        """Drawing points, shape (k, 3), base frame, m."""
        return _read_only(np.array([c.A_base for c in self.cables], dtype=float))

    @cached_property
    def B_platform(self) -> FloatArray:
        """Attachment points, shape (k, 3), platform frame, m."""
        return _read_only(np.array([c.B_platform for c in self.cables], dtype=float))

    @cached_property
    def com_platform(self) -> FloatArray:
        """Centre of mass, shape (3,), platform frame, m."""
        return _read_only(np.array(self.platform.com_platform, dtype=float))

    @cached_property
    def weight_N(self) -> float:
        """Platform weight m g (N)."""
        return self.platform.mass_kg * GRAVITY_M_PER_S2

    @cached_property
    def w_N_per_m(self) -> float:
        """Cable weight per unit length w = ρ0 g (N/m)."""
        return self.cable.rho0_kg_per_m * GRAVITY_M_PER_S2

    @property
    def T_base_task_matrix(self) -> FloatArray:
        """The paper's task frame in the base frame, 4x4."""
        return np.array(self.T_base_task, dtype=float)

    @property
    def T_platform_target_matrix(self) -> FloatArray:
        """The target (mobile) frame m in the platform frame e, 4x4."""
        return np.array(self.T_platform_target, dtype=float)

    @property
    def home_T_base_platform(self) -> FloatArray:
        """Home pose T_base_platform, 4x4."""
        return self.home_pose.matrix()

    def model_copy(self, *, update: Any = None, deep: bool = False) -> RobotModel:
        """Copy (pydantic), dropping the cached array views so they follow the update."""
        copied = super().model_copy(update=update, deep=deep)
        for name in _CACHED_VIEWS:
            copied.__dict__.pop(name, None)
        return copied

    def with_cable(self, **changes: float) -> RobotModel:
        """Return a copy with cable parameters changed (e.g. ``rho0_kg_per_m=0.0``)."""
        cable = self.cable.model_copy(update=changes)
        return self.model_copy(update={"cable": cable})

    def task_pose(self, position_task_m: Any, rotvec_task_rad: Any) -> FloatArray:
        """T_base_platform of a pose written in the task frame (paper's coordinates)."""
        return self.T_base_task_matrix @ pose_matrix(
            np.asarray(position_task_m, float), np.asarray(rotvec_task_rad, float)
        )


_CACHED_VIEWS = ("A_base", "B_platform", "com_platform", "weight_N", "w_N_per_m")
"""Properties of :class:`RobotModel` computed once (the model is frozen)."""


def _read_only(a: FloatArray) -> FloatArray:
    a.setflags(write=False)
    return a


def pose_matrix(position_m: FloatArray, rotvec_rad: FloatArray) -> FloatArray:
    """Build a 4x4 pose from a position (3,) in m and a rotation vector (3,) in rad."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.asarray(rotvec_rad, float)).as_matrix()
    T[:3, 3] = np.asarray(position_m, float)
    return T


def euler_xyz_deg_to_rotvec(angles_deg: Any) -> FloatArray:
    """Convert the paper's (θx, θy, θz) in degrees (extrinsic x-y-z) to a rotation vector (rad)."""
    return np.asarray(Rotation.from_euler("xyz", angles_deg, degrees=True).as_rotvec())


def robot_from_dict(data: Any, source: str = "<dict>") -> RobotModel:
    """Validate a parsed robot description; errors name the field and ``source``."""
    return validate_document(RobotModel, data, source, RobotFileError)


@dataclass(frozen=True)
class _PresetInfo:
    name: str
    filename: str


def preset_names() -> list[str]:
    """Names of the shipped robot presets (``cogiro``, ``paper-10.8x14x5.5``, ...)."""
    folder = resources.files("cdpr_servo") / "presets"
    return sorted(p.name[: -len(".yaml")] for p in folder.iterdir() if p.name.endswith(".yaml"))


def load_robot(name_or_path: str | Path) -> RobotModel:
    """Load a robot from a preset name or a ``robot.yaml`` path.

    Raises
    ------
    RobotFileError
        When the file is missing, not YAML, or fails validation (the message names the
        file and the offending field).
    """
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.exists():
        return robot_from_dict(load_yaml_file(path, "robot file", RobotFileError), str(path))
    name = str(name_or_path)
    if name not in preset_names():
        raise RobotFileError(
            f"unknown robot preset '{name}'; known presets: {', '.join(preset_names())}"
        )
    res = resources.files("cdpr_servo") / "presets" / f"{name}.yaml"
    source = f"preset '{name}'"
    return robot_from_dict(
        parse_yaml_text(res.read_text(), "robot file", source, RobotFileError), source
    )


def robot_to_dict(robot: RobotModel) -> dict[str, Any]:
    """Plain-data form of a robot, ready for ``yaml.safe_dump``."""
    return robot.model_dump()
