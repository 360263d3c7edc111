"""The synthetic CoGiRo site: the ``cogiro-12`` rig, its targets and the scene geometry.

Everything is derived from the robot preset (drawing points A_i, platform attachment points) so
that the cameras sit where the cables and the platform are:

- 4 posts, one per corner, behind each pair of drawing points; a pose camera on each post top
  (4096x3000, 3.45 um pixels, 6 mm lens: f = 1739 px, barrel distortion), aimed at the
  workspace, and a stereo pair per post (2448x2048, 3.45 um, 8 mm lens: f = 2319 px) looking at
  the first ~0.2-2 m of the two cables that leave that corner, from ~2.3 m, with a 0.4 m baseline
  orthogonal to the plane that holds the cables and the pair (so the cables are far from the
  epipolar planes).
- The platform target: a 3x3 ChArUco board (0.33 m squares, 0.22 m DICT_4X4 markers) on each
  of the platform's 4 side faces and its top (:data:`PLATFORM_LAYOUT`).
- Fixed, surveyed reference boards: 4 on the floor around the workspace centre (seen by the
  pose cameras) and one plate by each pulley block, facing that corner's stereo pair, beside the
  cables in its view (also seen, small, by the pose cameras across the site).

:func:`cogiro_site` builds all of it; :func:`write_preset` writes ``rig.yaml``,
``targets.yaml`` and ``site.yaml`` (the scene geometry used by the renderer) to the preset
folder ``cdpr_datasets/presets/cogiro-12``.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import Field, ValidationInfo, field_validator, model_validator
from scipy.spatial.transform import Rotation

from cdpr_calib.camera_model import CameraModel
from cdpr_calib.rig_io import Rig, load_rig, rig_to_dict, write_yaml_atomic
from cdpr_calib.targets import (
    BoardSpec,
    FixedBoard,
    PlatformBoard,
    Targets,
    load_targets,
    targets_to_dict,
)
from cdpr_core.geometry import look_at
from cdpr_core.types import FloatArray
from cdpr_core.validation import PositiveFiniteFloat, StrictModel, finite_array, validate_document
from cdpr_core.yaml_io import load_yaml_file
from cdpr_servo.cable_parabolic import cable_profile_base, cable_state
from cdpr_servo.robot import RobotModel, load_robot
from cdpr_servo.statics import tension_distribution

PRESET_NAME = "cogiro-12"
PIXEL_PITCH_M = 3.45e-6
POSE_RESOLUTION = (4096, 3000)
POSE_FOCAL_M = 6.0e-3
STEREO_RESOLUTION = (2448, 2048)
STEREO_FOCAL_M = 8.0e-3
STEREO_BASELINE_M = 0.4
STEREO_RANGE_M = 2.3
POST_SIZE_M = 0.3
POST_OUTSET_M = 0.45
"""The post axis sits this far outside the mean drawing point of its corner, in x and y."""
POST_HEIGHT_M = 6.2
DICTIONARY = "DICT_5X5_1000"


@dataclass
class SiteGeometry:
    """Scene geometry of the site besides the boards (all base frame, m).

    Attributes
    ----------
    hall_min, hall_max : (3,) corners of the hall box (floor at ``hall_min[2] = 0``).
    posts : list of (centre_xy (2,), size (sx, sy), height) of vertical box posts on the floor.
    platform_box_min, platform_box_max : (3,) the platform body as a box in the platform frame.
    light_dir_base : (3,) unit direction *toward* the main light (diffuse shading of faces).
    """

    hall_min: FloatArray
    hall_max: FloatArray
    posts: list[tuple[FloatArray, tuple[float, float], float]] = field(default_factory=list)
    platform_box_min: FloatArray = field(default_factory=lambda: np.array([-0.5, -0.5, 0.0]))
    platform_box_max: FloatArray = field(default_factory=lambda: np.array([0.5, 0.5, 1.0]))
    light_dir_base: FloatArray = field(default_factory=lambda: np.array([0.3, 0.2, 1.0]))


def site_to_dict(site: SiteGeometry) -> dict[str, Any]:
    """Plain-data form of the site geometry (``site.yaml``)."""
    return {
        "hall_min": np.asarray(site.hall_min).tolist(),
        "hall_max": np.asarray(site.hall_max).tolist(),
        "posts": [
            {"centre_xy": np.asarray(c).tolist(), "size": list(s), "height": float(h)}
            for c, s, h in site.posts
        ],
        "platform_box_min": np.asarray(site.platform_box_min).tolist(),
        "platform_box_max": np.asarray(site.platform_box_max).tolist(),
        "light_dir_base": np.asarray(site.light_dir_base).tolist(),
    }


class SiteFileError(ValueError):
    """A site file (``site.yaml``) is missing or invalid; the message names file and field."""


def _vector_validator(n: int) -> Any:
    def check(v: Any, info: ValidationInfo) -> list[float]:
        return finite_array(v, (n,), str(info.field_name)).tolist()

    return check


class PostEntry(StrictModel):
    """A vertical box post: centre (x, y) on the floor, size (sx, sy) and height, m."""

    centre_xy: list[float]
    size: tuple[PositiveFiniteFloat, PositiveFiniteFloat]
    height: PositiveFiniteFloat

    _centre = field_validator("centre_xy", mode="before")(_vector_validator(2))


class SiteDocument(StrictModel):
    """``site.yaml``: the scene geometry of :class:`SiteGeometry` (base frame, m)."""

    hall_min: list[float]
    hall_max: list[float]
    posts: list[PostEntry] = Field(default_factory=list)
    platform_box_min: list[float]
    platform_box_max: list[float]
    light_dir_base: list[float]

    _vec3 = field_validator("hall_min", "hall_max", "platform_box_min", "platform_box_max",
                            "light_dir_base", mode="before")(_vector_validator(3))

    @model_validator(mode="after")
    def _boxes(self) -> SiteDocument:
        for lo, hi in (("hall_min", "hall_max"), ("platform_box_min", "platform_box_max")):
            if not all(a < b for a, b in zip(getattr(self, lo), getattr(self, hi), strict=True)):
                raise ValueError(f"{lo} must be below {hi} along x, y and z")
        if not any(self.light_dir_base):
            raise ValueError("light_dir_base must not be zero")
        return self


def site_from_dict(d: Any, source: str = "<dict>") -> SiteGeometry:
    """Inverse of :func:`site_to_dict`: validate a parsed ``site.yaml`` (:class:`SiteDocument`);
    errors (:class:`SiteFileError`) name ``source`` and the field, e.g. ``site.yaml:
    posts[2].height: Input should be greater than 0``."""
    doc = validate_document(SiteDocument, d, source, SiteFileError)
    return SiteGeometry(
        hall_min=np.asarray(doc.hall_min, float),
        hall_max=np.asarray(doc.hall_max, float),
        posts=[(np.asarray(p.centre_xy, float), (p.size[0], p.size[1]), p.height)
               for p in doc.posts],
        platform_box_min=np.asarray(doc.platform_box_min, float),
        platform_box_max=np.asarray(doc.platform_box_max, float),
        light_dir_base=np.asarray(doc.light_dir_base, float),
    )


def load_site(path: str | Path) -> SiteGeometry:
    """Read and validate a ``site.yaml`` (:class:`SiteFileError` naming file and field)."""
    path = Path(path)
    return site_from_dict(load_yaml_file(path, "site file", SiteFileError), str(path))


# ---- geometry helpers -------------------------------------------------------------------


def corner_groups(robot: RobotModel) -> list[list[int]]:
    """Cable indices grouped by corner (sign of x and y of A_i), ordered around the site."""
    A = robot.A_base
    order = [(-1, -1), (-1, 1), (1, 1), (1, -1)]
    groups = []
    for sx, sy in order:
        idx = [i for i in range(len(A)) if np.sign(A[i, 0]) == sx and np.sign(A[i, 1]) == sy]
        if idx:
            groups.append(idx)
    return groups


def workspace_poses(robot: RobotModel) -> list[FloatArray]:
    """Platform poses that bound the region the cameras must cover (base frame).

    The paper's task (task-frame (0,0,0) to (2,1,1) m, up to (0,10,20) deg) plus a margin box
    around it.
    """
    poses = []
    for x in (-2.0, 0.0, 3.0):
        for y in (-2.0, 0.0, 2.0):
            for z in (-0.8, 0.0, 1.5):
                for ang in ((0.0, 0.0, 0.0), (0.0, 10.0, 20.0)):
                    rv = Rotation.from_euler("xyz", ang, degrees=True).as_rotvec()
                    poses.append(robot.task_pose([x, y, z], rv))
    return poses


def _jittered_intrinsics(rng: np.random.Generator, f_px: float, resolution: tuple[int, int],
                         pp_sd_px: float, k1: tuple[float, float], k2: tuple[float, float],
                         tangential_sd: float, k3: float) -> tuple[FloatArray, FloatArray]:
    """A manufactured lens: K (3, 3) with focal ``f_px`` (x scaled by 1 + N(0, 2e-3)) and the
    principal point N(0, ``pp_sd_px``) off the image centre, and OpenCV distortion (5,) with
    ``k1 = N(*k1)``, ``k2 = N(*k2)``, ``p1, p2 = N(0, tangential_sd)``, fixed ``k3``
    (draws in this order, so the preset is reproducible from the seed)."""
    w, h = resolution
    K = np.array(
        [[f_px * (1 + rng.normal(0, 2e-3)), 0.0, (w - 1) / 2 + rng.normal(0, pp_sd_px)],
         [0.0, f_px, (h - 1) / 2 + rng.normal(0, pp_sd_px)],
         [0.0, 0.0, 1.0]]
    )  # fmt: skip
    dist = np.array(
        [k1[0] + rng.normal(0, k1[1]), k2[0] + rng.normal(0, k2[1]),
         rng.normal(0, tangential_sd), rng.normal(0, tangential_sd), k3]
    )  # fmt: skip
    return K, dist


def _pose_camera(robot: RobotModel, name: str, post_xy: FloatArray, rng: np.random.Generator
                 ) -> CameraModel:  # fmt: skip
    center = np.array([post_xy[0], post_xy[1], POST_HEIGHT_M + 0.25])
    inward = -np.sign(post_xy)
    center[:2] += 0.15 * inward
    T_task = robot.T_base_task_matrix
    target = T_task[:3, 3] + np.array([0.6, 0.3, -0.3])
    x_hint = np.cross(target - center, [0.0, 0.0, 1.0])
    T = look_at(center, target, x_hint=x_hint)
    K, dist = _jittered_intrinsics(rng, POSE_FOCAL_M / PIXEL_PITCH_M, POSE_RESOLUTION, 8.0,
                                   (-0.105, 0.005), (0.028, 0.002), 3e-4, -0.0035)
    return CameraModel(name, "pose", None, "opencv", POSE_RESOLUTION, K, dist, T)


def _stereo_pair(
    robot: RobotModel, names: tuple[str, str], index: int, cables: list[int],
    post_xy: FloatArray, rng: np.random.Generator,
) -> list[CameraModel]:  # fmt: skip
    T_home = robot.T_base_task_matrix
    th = tension_distribution(robot, T_home)
    st = cable_state(robot, T_home, th)
    pts = []
    for i in cables:
        pts.append(cable_profile_base(st, i, np.linspace(0.0, 1.0, 400)))
    # cable points between 0.2 m and 2.0 m from A (arc length along the chord is close enough)
    seg = []
    dirs = []
    for i, p in zip(cables, pts, strict=True):
        d = np.linalg.norm(p - st.A_base[i], axis=1)
        sel = p[(d > 0.2) & (d < 2.0)]
        seg.append(sel)
        dirs.append(sel[-1] - sel[0])
    P = np.mean(np.concatenate(seg), axis=0)
    u = np.mean([d / np.linalg.norm(d) for d in dirs], axis=0)
    u /= np.linalg.norm(u)
    # direction from the cables to the pair: below the cables and toward the outside of the site
    # along the long wall, orthogonal to the cables
    outward_y = np.array([0.0, np.sign(post_xy[1]), 0.0])
    down = np.array([0.0, 0.0, -1.0])
    n = 0.55 * down + 0.85 * outward_y
    n -= u * float(n @ u)
    n /= np.linalg.norm(n)
    M = P + STEREO_RANGE_M * n
    b = np.cross(u, n)
    b /= np.linalg.norm(b)
    cams = []
    for side, sgn, name in (("left", -1.0, names[0]), ("right", 1.0, names[1])):
        C = M + sgn * 0.5 * STEREO_BASELINE_M * b
        T = look_at(C, P, x_hint=u)
        K, dist = _jittered_intrinsics(rng, STEREO_FOCAL_M / PIXEL_PITCH_M, STEREO_RESOLUTION,
                                       6.0, (-0.075, 0.004), (0.11, 0.005), 2e-4, -0.05)
        cams.append(
            CameraModel(name, "stereo", {"index": index, "side": side}, "opencv",
                        STEREO_RESOLUTION, K, dist, T)
        )  # fmt: skip
    return cams


def _board_pose_facing(center: FloatArray, normal_out: FloatArray, x_dir: FloatArray,
                       size: tuple[float, float]) -> FloatArray:  # fmt: skip
    """``T_*_board`` of a board centred at ``center`` whose printed side faces ``normal_out``.

    OpenCV's board frame has ``z = x cross y`` pointing into the board, so ``z = -normal_out``.
    """
    z = -np.asarray(normal_out, float)
    z /= np.linalg.norm(z)
    x = np.asarray(x_dir, float) - z * float(np.dot(x_dir, z))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = np.asarray(center, float) - 0.5 * size[0] * x - 0.5 * size[1] * y
    return T


@dataclass(frozen=True)
class BoardLayout:
    """The design of a ChArUco board of the preset (the platform's five, the floor boards, the
    pulley plates: all boards of one kind are alike).

    Attributes
    ----------
    squares : (nx, ny) squares per board.
    square_m, marker_m : square and marker side (m).
    dictionary : cv2.aruco dictionary name.
    """

    squares: tuple[int, int]
    square_m: float
    marker_m: float
    dictionary: str


PLATFORM_LAYOUT = BoardLayout((3, 3), 0.33, 0.26, "DICT_4X4_1000")
"""The platform boards of the shipped preset: 3x3 squares of 0.33 m (the whole 1 m face) with
0.26 m markers of a 4x4 dictionary: 6 bits across with the border, 43 mm = 6.1 px at 12.3 m (the
farthest pose camera on the task), 35 mm white margins around each saddle. The marker outline
is that of the first preset's 5x5 markers (so detectors with OpenCV's default minimum marker
perimeter find them as before), with bigger bits. See ``docs/datasets.md``."""


def platform_boards(bmin: FloatArray, bmax: FloatArray, layout: BoardLayout | None = None
                    ) -> tuple[list[BoardSpec], list[PlatformBoard]]:  # fmt: skip
    """Board specs and ``T_platform_board`` of the platform target.

    Parameters
    ----------
    bmin, bmax : (3,) the platform box in the platform frame (m); each board is centred on a
        face (4 sides and top), printed side out.
    layout : the boards (default :data:`PLATFORM_LAYOUT`); marker ids start at 0.
    """
    layout = layout or PLATFORM_LAYOUT
    bmin, bmax = np.asarray(bmin, float), np.asarray(bmax, float)
    centre = 0.5 * (bmin + bmax)
    half = 0.5 * (bmax - bmin)
    faces = [
        ("plat_px", np.array([1.0, 0, 0]), np.array([0, 1.0, 0])),
        ("plat_py", np.array([0, 1.0, 0]), np.array([-1.0, 0, 0])),
        ("plat_mx", np.array([-1.0, 0, 0]), np.array([0, -1.0, 0])),
        ("plat_my", np.array([0, -1.0, 0]), np.array([1.0, 0, 0])),
        ("plat_top", np.array([0, 0, 1.0]), np.array([1.0, 0, 0])),
    ]
    specs: list[BoardSpec] = []
    placed: list[PlatformBoard] = []
    next_id = 0
    for name, n_out, x_dir in faces:
        spec = BoardSpec(name, "charuco", layout.squares, layout.square_m, layout.marker_m,
                         layout.dictionary, False, next_id)  # fmt: skip
        next_id += spec.n_markers
        specs.append(spec)
        c = centre + n_out * (half @ np.abs(n_out))
        placed.append(PlatformBoard(name, _board_pose_facing(c, n_out, x_dir, spec.size_m)))
    return specs, placed


PULLEY_PLATE = BoardLayout((5, 4), 0.12, 0.09, DICTIONARY)
"""The surveyed reference plate by each pulley block, facing its stereo pair."""

FLOOR_BOARD = BoardLayout((6, 4), 0.25, 0.19, DICTIONARY)
"""The surveyed boards on the floor around the workspace centre, seen by the pose cameras."""

WAND_BOARD = BoardLayout((10, 8), 0.1, 0.075, "DICT_4X4_1000")
"""The hand-carried calibration board (the wand): 1.0 x 0.8 m, 63 inner corners, markers of the
platform's 4x4 dictionary after the platform's ids (12.5 mm bits: 6.0 px at 3.6 m in a pose
camera). With the first preset's 6x5 board of 0.2 m squares (20 corners) the principal point,
not the surveyed boards, limited the extrinsic rotation: on the projection-only simulation of
the calibration set (``tests/calib/calib_synth.cogiro_plan_scene``, full resolution, 300
frames) this board takes the predicted 1-sigma rotation (median over cameras) from 0.0042 to
0.0025 deg; bigger floor boards or pulley plates changed it by less than 5 %."""


def cogiro_site(
    robot: RobotModel | None = None, seed: int = 12,
    platform_layout: BoardLayout | None = None,
) -> tuple[Rig, Targets, SiteGeometry]:
    """Build the ``cogiro-12`` rig, targets and site geometry from the robot preset.

    ``platform_layout`` (default :data:`PLATFORM_LAYOUT`) sets the platform boards, e.g. to
    compare layouts with the pose Cramer-Rao bound.
    """
    robot = robot or load_robot("cogiro")
    rng = np.random.default_rng(seed)
    groups = corner_groups(robot)
    if len(groups) != 4:
        raise ValueError(f"robot {robot.name}: expected 4 corners of drawing points")
    A = robot.A_base
    posts_xy = []
    for g in groups:
        m = A[g, :2].mean(axis=0)
        posts_xy.append(m + POST_OUTSET_M * np.sign(m))
    cams: list[CameraModel] = []
    for j, pxy in enumerate(posts_xy):
        cams.append(_pose_camera(robot, f"cam{j:02d}", pxy, rng))
    for j, (g, pxy) in enumerate(zip(groups, posts_xy, strict=True)):
        names = (f"cam{4 + 2 * j:02d}", f"cam{5 + 2 * j:02d}")
        cams.extend(_stereo_pair(robot, names, j, g, pxy, rng))
    rig = Rig(
        cams,
        {
            "preset": PRESET_NAME,
            "robot": robot.name,
            "description": "ground-truth rig of the synthetic CoGiRo site (site_presets.py)",
            "tool_version": "cdpr_datasets 0.1",
        },
    )
    # ---- targets
    boards: list[BoardSpec] = []
    platform: list[PlatformBoard] = []
    fixed: list[FixedBoard] = []
    bmin = np.array([-0.51, -0.5, 0.0])
    bmax = np.array([0.51, 0.5, 1.0])
    pboards, platform = platform_boards(bmin, bmax, platform_layout)
    boards.extend(pboards)
    # the fixed boards keep the ids they had with the first preset (20 ids of DICTIONARY were
    # its 3x3 platform boards); after the platform's own ids when those share the dictionary
    next_id = 20
    for spec in pboards:
        if spec.dictionary == DICTIONARY:
            next_id = max(next_id, spec.first_marker_id + spec.n_markers)
    # floor boards around the workspace centre
    T_task = robot.T_base_task_matrix
    for k, (dx, dy, yaw) in enumerate(((-2.5, -1.5, 10.0), (2.5, -1.8, -25.0),
                                       (2.2, 2.0, 40.0), (-2.8, 1.7, 80.0))):  # fmt: skip
        fl = FLOOR_BOARD
        spec = BoardSpec(f"floor{k}", "charuco", fl.squares, fl.square_m, fl.marker_m,
                         fl.dictionary, False, next_id)  # fmt: skip
        next_id += spec.n_markers
        boards.append(spec)
        c = np.array([T_task[0, 3] + dx, T_task[1, 3] + dy, 0.003])
        xd = np.array([np.cos(np.radians(yaw)), np.sin(np.radians(yaw)), 0.0])
        fixed.append(
            FixedBoard(spec.name, _board_pose_facing(c, np.array([0.0, 0.0, 1.0]), xd, spec.size_m))
        )
    # reference plates by the pulleys, facing each stereo pair, beside the cables in its view
    centre_xy = robot.T_base_task_matrix[:2, 3]
    for j, (left, right) in rig.stereo_pairs().items():
        pl = PULLEY_PLATE
        spec = BoardSpec(f"pulley{j}", "charuco", pl.squares, pl.square_m, pl.marker_m,
                         pl.dictionary, False, next_id)  # fmt: skip
        next_id += spec.n_markers
        boards.append(spec)
        M = 0.5 * (left.center_base + right.center_base)
        v = left.T_base_cam[:3, 2] + right.T_base_cam[:3, 2]
        v /= np.linalg.norm(v)
        y_img = left.T_base_cam[:3, 1] + right.T_base_cam[:3, 1]
        y_img -= v * float(y_img @ v)
        y_img /= np.linalg.norm(y_img)
        cands = [M + (STEREO_RANGE_M + 0.8) * v + sgn * 0.6 * y_img for sgn in (1.0, -1.0)]
        c = max(cands, key=lambda q: float(np.linalg.norm(q[:2] - centre_xy)))
        x_dir = left.T_base_cam[:3, 0]
        fixed.append(FixedBoard(spec.name, _board_pose_facing(c, -v, x_dir, spec.size_m)))
    # the hand-carried calibration board (not fixed, moved through the views)
    wd = WAND_BOARD
    first_id = max((b.first_marker_id + b.n_markers for b in boards
                    if b.dictionary == wd.dictionary), default=0)  # fmt: skip
    carried = BoardSpec(CARRIED_BOARD, "charuco", wd.squares, wd.square_m, wd.marker_m,
                        wd.dictionary, False, first_id)  # fmt: skip
    boards.append(carried)
    targets = Targets(boards, platform, fixed)
    site = SiteGeometry(
        hall_min=np.array([-13.0, -11.0, 0.0]),
        hall_max=np.array([13.0, 11.0, 12.0]),
        posts=[(p, (POST_SIZE_M, POST_SIZE_M), POST_HEIGHT_M) for p in posts_xy],
        platform_box_min=bmin,
        platform_box_max=bmax,
    )
    return rig, targets, site


CARRIED_BOARD = "wand"
"""Name of the hand-carried calibration board in the preset targets."""


def preset_dir(name: str = PRESET_NAME) -> Path:
    """Folder of a shipped site preset."""
    return Path(str(resources.files("cdpr_datasets") / "presets" / name))


def load_site_preset(name: str = PRESET_NAME) -> tuple[Rig, Targets, SiteGeometry]:
    """Load the shipped ``rig.yaml``, ``targets.yaml`` and ``site.yaml`` of a preset."""
    folder = preset_dir(name)
    if not (folder / "rig.yaml").is_file():
        known = sorted(p.name for p in folder.parent.iterdir() if p.is_dir())
        raise ValueError(f"unknown site preset '{name}'; known presets: {known}")
    site = load_site(folder / "site.yaml")
    return load_rig(folder / "rig.yaml"), load_targets(folder / "targets.yaml"), site


def write_preset(out: Path | None = None) -> Path:
    """Regenerate the ``cogiro-12`` preset files; returns the folder."""
    out = out or preset_dir()
    rig, targets, site = cogiro_site()
    write_yaml_atomic(rig_to_dict(rig), out / "rig.yaml")
    write_yaml_atomic(targets_to_dict(targets), out / "targets.yaml")
    write_yaml_atomic(site_to_dict(site), out / "site.yaml")
    return out


def main() -> None:
    """``python -m cdpr_datasets.site_presets [--out DIR]``: regenerate the preset files."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args()
    print(write_preset(args.out))


if __name__ == "__main__":
    main()
