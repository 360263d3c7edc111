"""robot.yaml loading and validation: presets load, bad files name the field and file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from cdpr_servo.robot import (
    RobotFileError,
    euler_xyz_deg_to_rotvec,
    load_robot,
    preset_names,
    robot_to_dict,
)


def test_presets_load_with_cogiro_geometry() -> None:
    names = preset_names()
    for expected in ["cogiro", "paper-10.8x14x5.5", "paper-16.2x22.2x8.3",
                     "paper-27x37x13.9", "paper-75x98x38.9"]:
        assert expected in names
    r = load_robot("cogiro")
    assert r.n_cables == 8
    np.testing.assert_allclose(r.A_base[0], [-7.1775, -5.4361, 5.3911])
    np.testing.assert_allclose(r.B_platform[3], [0.4960, 0.3561, 0.9996])
    assert r.platform.mass_kg == pytest.approx(91.058)
    assert r.tension_limits_N == [100.0, 5000.0]
    # the paper's task frame is an explicit offset from CoGiRo's frame
    assert r.T_base_task_matrix[2, 3] > 0


def test_paper_cases_scale_the_geometry() -> None:
    base = load_robot("cogiro").A_base
    big = load_robot("paper-27x37x13.9").A_base
    np.testing.assert_allclose(big[:, 0] / base[:, 0], 37 / 14, rtol=1e-5)
    np.testing.assert_allclose(big[:, 1] / base[:, 1], 27 / 10.8, rtol=1e-5)
    np.testing.assert_allclose(big[:, 2] / base[:, 2], 13.9 / 5.5, rtol=1e-5)


def _write(tmp_path: Path, data: dict) -> Path:
    p = tmp_path / "robot.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


@pytest.mark.parametrize(
    ("mutate", "field"),
    [
        (lambda d: d["platform"].update(mass_kg=-1.0), "platform.mass_kg"),
        (lambda d: d["cable"].update(rho0_kg_per_m=-0.1), "cable.rho0_kg_per_m"),
        (lambda d: d["cables"][2].update(A_base=[1.0, 2.0]), "cables[2].A_base"),
        (lambda d: d["cables"][0].update(B_platform=[float("nan"), 0, 0]), "cables[0].B_platform"),
        (lambda d: d.pop("drum_radius_m"), "drum_radius_m"),
        (lambda d: d.update(tension_limits_N=[500, 100]), "tension_limits_N"),
    ],
)
def test_bad_robot_file_names_field_and_file(tmp_path: Path, mutate, field: str) -> None:
    data = robot_to_dict(load_robot("cogiro"))
    mutate(data)
    path = _write(tmp_path, data)
    with pytest.raises(RobotFileError) as err:
        load_robot(path)
    assert str(path) in str(err.value)
    assert field in str(err.value)


def test_round_trip_and_unknown_preset(tmp_path: Path) -> None:
    r = load_robot("cogiro")
    again = load_robot(_write(tmp_path, robot_to_dict(r)))
    assert again == r
    with pytest.raises(RobotFileError, match="unknown robot preset"):
        load_robot("no-such-robot")
    (tmp_path / "bad.yaml").write_text("cables: [unclosed")
    with pytest.raises(RobotFileError, match="not valid YAML"):
        load_robot(tmp_path / "bad.yaml")


def test_paper_euler_angles() -> None:
    rv = euler_xyz_deg_to_rotvec([0, 10, 20])
    assert np.degrees(np.linalg.norm(rv)) == pytest.approx(22.3, abs=0.1)


def test_cached_views_follow_copies() -> None:
    """The array views are cached (the model is frozen); a copy with changes recomputes them."""
    r = load_robot("cogiro")
    assert r.w_N_per_m > 0 and r.com_platform[2] > 0  # computed and cached
    assert r.with_cable(rho0_kg_per_m=0.0).w_N_per_m == 0.0
    moved = r.model_copy(
        update={"platform": r.platform.model_copy(update={"com_platform": [0.0, 0.0, 0.0]})}
    )
    np.testing.assert_array_equal(moved.com_platform, 0.0)
    assert not r.A_base.flags.writeable
