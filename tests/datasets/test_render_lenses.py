"""Renderer with each lens model: OpenCV's ChArUco corners on noise-free renders of an
equidistant (fisheye) and a rational camera are as close to the projected truth as on the
radtan camera's, for the same views (board centred and ~30 deg off the axis)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from cdpr_calib.camera_model import CameraModel
from cdpr_calib.targets import FixedBoard, Targets
from cdpr_core.geometry import look_at
from cdpr_datasets.corner_check import detect_charuco, true_corners_px
from cdpr_datasets.render import NOISE_PRESETS, CameraRenderer
from cdpr_datasets.scene import FrameState, build_static_scene

from .test_render import BOARD, _board_pose, _site

LENSES = {
    "opencv": np.array([-0.15, 0.05, 1e-3, -5e-4, 0.0]),
    "rational": np.array([0.2, -0.05, 1e-3, -5e-4, 0.01, 0.38, -0.04, 0.02]),
    "equidistant": np.array([-0.03, 0.006, -0.002, 0.0004]),
}
CENTRE = np.array([0.0, 0.0, 1.1])


def _camera(model: str, direction: np.ndarray, distance: float, off_axis_m: float
            ) -> CameraModel:  # fmt: skip
    """A camera ``distance`` from the board centre along ``direction``, aimed
    ``off_axis_m`` beside it (800 x 600 px, f = 700 px)."""
    w, h = 800, 600
    K = np.array([[700.0, 0, (w - 1) / 2 + 3.3], [0, 702.0, (h - 1) / 2 - 2.1], [0, 0, 1]])
    eye = CENTRE + distance * direction / np.linalg.norm(direction)
    aim = CENTRE + np.array([0.0, 0.0, off_axis_m])
    return CameraModel("cam00", "pose", None, model, (w, h), K, LENSES[model],
                       look_at(eye, aim, x_hint=np.array([1.0, 0.2, 0.0])))  # fmt: skip


def _corner_errors(model: str) -> np.ndarray:
    T_bb = _board_pose()
    scene = build_static_scene(_site(), Targets([BOARD], [], [FixedBoard("b", T_bb)]))
    sensor = replace(NOISE_PRESETS["clean"], supersample=4)
    d_all = []
    for direction, distance, off in (([0.6, -0.55, 1.0], 0.75, 0.0),
                                     ([0.6, -0.3, 1.0], 0.85, 0.35),
                                     ([0.3, -0.5, 1.0], 0.75, -0.3)):  # fmt: skip
        cam = _camera(model, np.array(direction), distance, off)
        img = CameraRenderer(cam, scene, sensor).render(FrameState(), np.random.default_rng(0))
        ids, uv = detect_charuco(img, BOARD)
        assert len(ids) >= 20, (model, direction)
        d_all.append(uv - true_corners_px(cam, BOARD, T_bb)[ids])
    return np.concatenate(d_all)


@pytest.fixture(scope="module")
def radtan_errors() -> np.ndarray:
    return _corner_errors("opencv")


@pytest.mark.parametrize("model", ["equidistant", "rational"])
def test_corner_accuracy_as_good_as_radtan(model: str, radtan_errors: np.ndarray) -> None:
    d = _corner_errors(model)
    err, ref = np.linalg.norm(d, axis=1), np.linalg.norm(radtan_errors, axis=1)
    # OpenCV's cornerSubPix error (~0.03-0.06 px) dominates both; a lens error in the ray
    # map would show as a larger median and a mean offset
    assert np.median(err) <= max(1.2 * np.median(ref), np.median(ref) + 0.01), (
        np.median(err), np.median(ref))
    assert np.percentile(err, 95) <= max(1.2 * np.percentile(ref, 95), 0.12)
    assert np.all(np.abs(d.mean(axis=0)) <= 0.01), d.mean(axis=0)
