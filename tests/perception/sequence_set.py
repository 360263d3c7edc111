"""A small rendered sequence set for the perception tests (a stand-in for the dataset renderer).

Test-data generation needs the site presets and writer of ``cdpr_datasets`` and the robot and
cable models of ``cdpr_servo``: it lives here, not in ``cdpr_perception``.
"""

from __future__ import annotations

import dataclasses
from importlib import resources
from typing import Any

import numpy as np
import yaml

from cdpr_calib.rig_io import Rig
from cdpr_datasets.dataset_io import DatasetWriter
from cdpr_datasets.site_presets import load_site_preset
from cdpr_perception.synthetic import render_cable, render_platform_boards
from cdpr_servo.cable_parabolic import cable_profile_base, cable_state
from cdpr_servo.robot import load_robot
from cdpr_servo.statics import tension_distribution


def write_sequence_set(
    out: Any, n_frames: int = 3, seed: int = 0, stereo_scale: float = 0.5,
    pose_scale: float = 1.0,
    step_m: float = 0.02, cable_width_px: float = 3.0, overwrite: bool = False,
    targets: Any = None, fixed_boards: bool = False,
) -> Any:
    """Write a small sequence set of the cogiro-12 site with the test renderers of
    :mod:`cdpr_perception.synthetic` (distortion-free cameras, pose cameras scaled by
    ``pose_scale``, stereo cameras by ``stereo_scale``; dark cables on a uniform background),
    with ground truth and the ``cogiro`` preset as ``robot.yaml``. ``targets``: instead of the
    preset's; ``fixed_boards``: its fixed boards drawn in the pose cameras' images too.
    Returns the set's path."""
    rig, preset_targets, _ = load_site_preset()
    targets = preset_targets if targets is None else targets
    cams = []
    for c in rig.cameras:
        c = dataclasses.replace(c, dist=np.zeros(5))
        cams.append(c.scaled(stereo_scale if c.role == "stereo" else pose_scale))
    rig = Rig(cams, dict(rig.metadata))
    robot = load_robot("cogiro")
    robot_text = (resources.files("cdpr_servo") / "presets" / "cogiro.yaml").read_text()
    rng = np.random.default_rng(seed)
    with DatasetWriter(out, "sequence", rig.names, overwrite=overwrite) as w:
        w.write_rig(rig)
        w.write_targets(targets)
        w.write_yaml("robot.yaml", yaml.safe_load(robot_text))
        T = robot.home_T_base_platform.copy()
        for f in range(n_frames):
            ts = int(f * 50_000_000)
            T = T.copy()
            T[:3, 3] += rng.normal(0, step_m, 3)
            H = tension_distribution(robot, T)
            st = cable_state(robot, T, H)
            w.add_platform(f, T)
            w.add_cables(f, st.u_A_base, st.tension_A_N, st.tension_B_N, st.length_m)
            pts = [cable_profile_base(st, i, np.linspace(0, min(1.0, 3.0 / st.B_cable[i, 0]),
                                                           1500))
                   for i in range(robot.n_cables)]
            for c in cams:
                if c.role == "pose":
                    img = render_platform_boards(c, targets, T, rng=rng,
                                                 fixed_boards=fixed_boards)
                else:
                    img = np.full((c.resolution[1], c.resolution[0]), 200, np.uint8)
                    for p in pts:
                        img = np.minimum(img, render_cable(c, p, cable_width_px,
                                                           noise_grey=0.0, rng=rng))
                    img = np.clip(img + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8)
                w.add_image(c.name, f, ts, img)
        w.set_manifest(generator="tests.perception.sequence_set.write_sequence_set", seed=seed)
    return out
