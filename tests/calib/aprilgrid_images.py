"""Rendered Kalibr AprilGrids for the tests: the project's texture through calib_images.render."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cdpr_calib.camera_model import CameraModel
from cdpr_calib.projection import intrinsics_to_K_dist
from cdpr_calib.rig_io import Rig
from cdpr_calib.targets import (
    BoardSpec,
    FixedBoard,
    Targets,
    aprilgrid_spec,
    corner_points_board,
)
from cdpr_datasets.dataset_io import DatasetWriter
from cdpr_datasets.textures import AprilGridTexture

from .calib_images import PPM, render
from .calib_synth import board_facing, look_at

MARGIN_M = 0.02
FLIP = np.diag([1.0, -1.0, -1.0, 1.0])  # board_facing shows -z; an AprilGrid is seen from +z


def grid_texture(spec: BoardSpec) -> tuple[np.ndarray, np.ndarray]:
    """Texture image (rows along +y) and ``T_board_texture`` (its pixel (0, 0) corner)."""
    tex = AprilGridTexture(spec, MARGIN_M)
    w, h = tex.plate_size
    xs = (np.arange(round(w * PPM)) + 0.5) / PPM
    ys = (np.arange(round(h * PPM)) + 0.5) / PPM
    lx, ly = np.meshgrid(xs.astype(np.float32), ys.astype(np.float32))
    img = 255.0 * tex.albedo(lx, ly)
    T = np.eye(4)
    T[:2, 3] = np.asarray(spec.origin_m) - MARGIN_M
    return img, T


def facing_grid(origin: np.ndarray, toward: np.ndarray, tilt_rad: float, rng) -> np.ndarray:
    """``T_base_board`` of an AprilGrid whose printed (+z) side faces ``toward``."""
    return board_facing(origin, toward, tilt_rad, rng) @ FLIP


def make_grid_set(
    out: Path, n_cams: int = 3, n_frames: int = 10, resolution: tuple[int, int] = (640, 480),
    seed: int = 0,
) -> dict[str, object]:
    """A calibration set like calib_images.make_image_set with AprilGrids: a fixed grid facing
    the cameras and a hand-carried one (tag ids 0.. and 100..); returns the truth."""
    rng = np.random.default_rng(seed)
    w, h = resolution
    cams = [f"cam{i:02d}" for i in range(n_cams)]
    models, intrs = [], {}
    for i, c in enumerate(cams):
        a = 2 * np.pi * i / (2 * n_cams) - np.pi / 4
        T = look_at(np.array([1.6 * np.cos(a), 1.6 * np.sin(a), 1.6]),
                    np.array([0.0, 0.0, 0.6]) + rng.normal(0, 0.05, 3))  # fmt: skip
        f = 560.0 * (1 + rng.normal(0, 0.02))
        intr = np.array([f, f, w / 2 - 0.5 + rng.normal(0, 3), h / 2 - 0.5 + rng.normal(0, 3),
                         -0.1, 0.04, 1e-4, -2e-4, 0.0])  # fmt: skip
        intrs[c] = intr
        K, dist = intrinsics_to_K_dist(intr)
        models.append(CameraModel(c, "pose", None, "opencv", (w, h), K, dist, T))
    fixed = aprilgrid_spec("fixed0", 4, 3, 0.15, 0.3)
    wand = aprilgrid_spec("wand", 4, 3, 0.12, 0.3, first_marker_id=100)
    mean_cam = np.mean([m.T_base_cam[:3, 3] for m in models], axis=0)

    def centred(T: np.ndarray, spec: BoardSpec) -> np.ndarray:
        T = T.copy()
        c = np.asarray(spec.origin_m) + 0.5 * np.asarray(spec.size_m)
        T[:3, 3] -= T[:3, :3] @ np.array([c[0], c[1], 0.0])
        return T

    T_fixed = centred(facing_grid(np.zeros(3), mean_cam, 0.0, rng), fixed)
    targets = Targets([fixed, wand], [], [FixedBoard("fixed0", T_fixed)])
    tex = {b.name: grid_texture(b) for b in (fixed, wand)}
    wand_poses = {}
    with DatasetWriter(out, kind="calibration", cameras=cams) as wr:
        wr.write_rig(Rig(models, {}))
        wr.write_targets(targets)
        for f in range(n_frames):
            toward = models[f % n_cams].T_base_cam[:3, 3] if f % 3 else mean_cam
            origin = np.array([0.0, 0.0, 0.7]) + rng.uniform(-0.3, 0.3, 3)
            origin = origin + rng.uniform(0.0, 0.4) * (toward - origin)
            T_w = centred(facing_grid(origin, toward, np.radians(rng.uniform(10, 40)), rng), wand)
            wand_poses[f] = T_w
            wr.add_board(f, "wand", T_w)
            wr.add_board(f, "fixed0", T_fixed)
            for m in models:
                scene = [(tex[n][0], T @ tex[n][1])
                         for n, T in (("fixed0", T_fixed), ("wand", T_w))]  # fmt: skip
                wr.add_image(m.name, f, f * 1000, render(m.T_base_cam, intrs[m.name], (w, h),
                                                         scene, rng))  # fmt: skip
    return {
        "models": models,
        "targets": targets,
        "wand": wand_poses,
        "points": {"fixed0": corner_points_board(fixed), "wand": corner_points_board(wand)},
    }
