"""Camera roles inferred from what each camera sees, on the CoGiRo site's rig (projection only)."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cdpr_calib.projection import K_dist_to_intrinsics
from cdpr_calib.roles import RobotGeometryError, cable_starts, infer_roles
from cdpr_datasets.site_presets import load_site_preset


def _site(perturb_deg: float = 0.0, seed: int = 0):
    rig, _, _ = load_site_preset()
    rng = np.random.default_rng(seed)
    T = {}
    for c in rig.cameras:
        Tc = c.T_base_cam.copy()
        if perturb_deg:  # a calibration's error, far larger than a real one
            Tc[:3, :3] = Rotation.from_rotvec(np.radians(perturb_deg) * rng.normal(size=3)
                                              / np.sqrt(3)).as_matrix() @ Tc[:3, :3]
            Tc[:3, 3] += rng.normal(0, 0.02, 3)
        T[c.name] = Tc
    intr = {c.name: K_dist_to_intrinsics(c.K, c.dist) for c in rig.cameras}
    res = {c.name: c.resolution for c in rig.cameras}
    A, d = cable_starts(resources.files("cdpr_servo") / "presets" / "cogiro.yaml")
    return rig, T, intr, res, A, d


@pytest.mark.parametrize("with_platform_views", [True, False])
@pytest.mark.parametrize("perturb_deg", [0.0, 1.0])
def test_roles_and_pairs_of_the_cogiro_rig_are_recovered(with_platform_views, perturb_deg) -> None:
    rig, T, intr, res, A, d = _site(perturb_deg)
    saw = {c.name for c in rig.cameras if c.role == "pose"} if with_platform_views else set()
    roles, reasons = infer_roles(rig.names, T, intr, res, A, d, saw)
    for c in rig.cameras:
        assert roles[c.name] == (c.role, c.pair), (c.name, reasons)
    assert len(reasons) == len(rig.cameras)


def test_a_stereo_camera_without_its_partner_stays_pose() -> None:
    rig, T, intr, res, A, d = _site()
    names = [n for n in rig.names if n != "cam05"]  # cam04's partner lost
    roles, reasons = infer_roles(names, T, intr, res, A, d, set())
    assert roles["cam04"] == ("pose", None)
    assert any(r.startswith("cam04: pose (sees a cable but no partner") for r in reasons)
    assert roles["cam06"] == ("stereo", {"index": 0, "side": "left"})  # pairs renumbered


def test_robot_file_without_home_pose_is_named(tmp_path) -> None:
    p = tmp_path / "robot.yaml"
    p.write_text("cables:\n- {A_base: [0, 0, 5], B_platform: [0, 0, 0]}\n")
    with pytest.raises(RobotGeometryError, match="robot.yaml: .*home_pose"):
        cable_starts(p)
