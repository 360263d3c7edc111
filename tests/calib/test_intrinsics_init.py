"""Per-camera intrinsics initialisation (cv2.calibrateCamera) on projection-only views."""

from __future__ import annotations

import numpy as np

from cdpr_calib.intrinsics_init import IntrinsicsInitOptions, calibrate_intrinsics
from cdpr_calib.rig_io import load_rig
from cdpr_calib.targets import load_targets
from cdpr_datasets.site_presets import preset_dir

from .calib_synth import cogiro_scene


def test_views_that_make_calibrate_camera_diverge_are_dropped() -> None:
    """cogiro-12 with the preset's 10x8 wand, projection only: on cam07 a few close, partial
    views make calibrateCamera diverge for all (focal ~38 000 px off, RMS ~38 px); dropping
    the worst-fitting quarter of the views and solving again recovers the lens. The other
    cameras converge at once and are unchanged."""
    wand = load_targets(preset_dir() / "targets.yaml").board("wand")
    s = cogiro_scene(n_frames=300, sigma_px=0.04, seed=0, wand=wand)
    rig = load_rig(preset_dir() / "rig.yaml")
    for cam in ("cam07", "cam11"):
        ds = [d for d in s.detections if d.camera == cam and d.board == "wand"]
        intr, rms = calibrate_intrinsics(cam, ds, s.layout, rig[cam].resolution)
        assert rms < 0.1, (cam, rms)
        assert abs(intr[0] / s.intrinsics[cam][0] - 1) < 1e-3, (cam, intr[0])
        assert np.allclose(intr[2:4], s.intrinsics[cam][2:4], atol=1.0), (cam, intr[2:4])
    ds = [d for d in s.detections if d.camera == "cam07" and d.board == "wand"]
    _, rms_once = calibrate_intrinsics("cam07", ds, s.layout, rig["cam07"].resolution,
                                       IntrinsicsInitOptions(max_retries=0))  # fmt: skip
    assert rms_once > 5.0  # without the retry it diverges: the test exercises the retry
