"""``robot.yaml`` on malformed input: RobotFileError naming the file, never a traceback."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import yaml
from hypothesis import given

from cdpr_servo.robot import RobotFileError, load_robot
from tests.fuzz_docs import FUZZ_SETTINGS, assert_reader_error, keys_of, malformed_documents

VALID = yaml.safe_load((resources.files("cdpr_servo") / "presets" / "cogiro.yaml").read_text())
KEYS = keys_of(VALID)


def test_valid_preset_loads(tmp_path: Path) -> None:
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(VALID))
    assert load_robot(path).n_cables == 8


@FUZZ_SETTINGS
@given(doc=malformed_documents(VALID, KEYS))
def test_malformed_robot_raises_robot_file_error(tmp_path: Path, doc: object) -> None:
    assert_reader_error(doc, tmp_path / "robot.yaml", load_robot, RobotFileError)
