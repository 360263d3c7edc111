"""``rig.yaml``, ``targets.yaml`` (and Kalibr target files) and ``manifest.yaml`` on malformed
input: the project's error naming the file, never a traceback."""

from __future__ import annotations

from pathlib import Path

import yaml
from hypothesis import given
from hypothesis import strategies as st

from cdpr_calib.image_set import DatasetError, DatasetReader
from cdpr_calib.rig_io import RigFileError, load_rig
from cdpr_calib.targets import TargetFileError, load_targets
from tests.fuzz_docs import (
    FUZZ_SETTINGS,
    SCALARS,
    assert_reader_error,
    keys_of,
    malformed_documents,
)

PRESET = Path(__file__).resolve().parents[2] / "datasets/cdpr_datasets/presets/cogiro-12"
RIG = yaml.safe_load((PRESET / "rig.yaml").read_text())
# three cameras (a pose camera and a stereo pair) keep each example fast
RIG_SMALL = {"metadata": {"rms_px": {"cam00": 0.2}},
             "cameras": [RIG["cameras"][0]] + [c for c in RIG["cameras"] if c["pair"]][:2]}
TARGETS = yaml.safe_load((PRESET / "targets.yaml").read_text())
TARGETS_SMALL = {
    "boards": [b for b in TARGETS["boards"] if b["name"] in
               {TARGETS["platform"][0]["board"], TARGETS["fixed"][0]["board"]}] + [
        {"name": "grid", "type": "aprilgrid", "tagCols": 3, "tagRows": 2, "tagSize": 0.05,
         "tagSpacing": 0.3, "dictionary": "DICT_APRILTAG_36h11", "first_marker_id": 0},
        {"name": "chess", "type": "checkerboard", "squares": [5, 4], "square_m": 0.03},
        {"name": "dots", "type": "circlegrid", "squares": [4, 5], "square_m": 0.02,
         "asymmetric": True},
    ],
    "platform": TARGETS["platform"][:1],
    "fixed": TARGETS["fixed"][:1],
}
SURVEY_KEYS = ["survey_sigma_mm", "survey_corners"]
"""Optional keys of a fixed board (the survey's uncertainty), in the fuzz vocabulary."""
KALIBR = [
    {"target_type": "aprilgrid", "tagCols": 6, "tagRows": 6, "tagSize": 0.088,
     "tagSpacing": 0.3},
    {"target_type": "checkerboard", "targetCols": 6, "targetRows": 7,
     "rowSpacingMeters": 0.06, "colSpacingMeters": 0.06},
    {"target_type": "circlegrid", "targetCols": 6, "targetRows": 7, "spacingMeters": 0.02,
     "asymmetricGrid": False},
]
MANIFEST = {"kind": "sequence", "cameras": ["cam00", "cam01"], "frame_count": 1,
            "generator": {"name": "fuzz", "version": "0", "parameters": {}, "seed": 0},
            "description": "two cameras"}


def test_valid_documents_load(tmp_path: Path) -> None:
    (tmp_path / "rig.yaml").write_text(yaml.safe_dump(RIG_SMALL))
    assert len(load_rig(tmp_path / "rig.yaml")) == 3
    (tmp_path / "targets.yaml").write_text(yaml.safe_dump(TARGETS_SMALL))
    assert len(load_targets(tmp_path / "targets.yaml").boards) == 5
    for k in KALIBR:
        (tmp_path / "target.yaml").write_text(yaml.safe_dump(k))
        assert load_targets(tmp_path / "target.yaml").boards[0].name == "target"


@FUZZ_SETTINGS
@given(doc=malformed_documents(RIG_SMALL, keys_of(RIG_SMALL)))
def test_malformed_rig_raises_rig_file_error(tmp_path: Path, doc: object) -> None:
    assert_reader_error(doc, tmp_path / "rig.yaml", load_rig, RigFileError)


@FUZZ_SETTINGS
@given(doc=malformed_documents(TARGETS_SMALL, keys_of(TARGETS_SMALL) + SURVEY_KEYS))
def test_malformed_targets_raise_target_file_error(tmp_path: Path, doc: object) -> None:
    assert_reader_error(doc, tmp_path / "targets.yaml", load_targets, TargetFileError)


@FUZZ_SETTINGS
@given(doc=st.sampled_from(KALIBR).flatmap(lambda k: malformed_documents(k, keys_of(KALIBR))))
def test_malformed_kalibr_target_raises_target_file_error(tmp_path: Path, doc: object) -> None:
    assert_reader_error(doc, tmp_path / "april.yaml", load_targets, TargetFileError)


def _two_camera_set(root: Path) -> Path:
    for cam in ("cam00", "cam01"):
        (root / cam / "data").mkdir(parents=True, exist_ok=True)
        (root / cam / "data.csv").write_text("frame_id,timestamp_ns,filename\n")
    return root


CAMERA_LISTS = st.fixed_dictionaries(
    {"kind": st.sampled_from(["sequence", "calibration"]),
     "cameras": st.lists(st.sampled_from(["cam00", "a\x00b", "../x", "a/b", ".", ""])
                         | SCALARS | st.text(max_size=4), min_size=1, max_size=3)})
"""Valid kinds with random camera lists (camera names become folder names)."""


@FUZZ_SETTINGS
@given(doc=malformed_documents(MANIFEST, keys_of(MANIFEST)) | CAMERA_LISTS)
def test_malformed_manifest_raises_dataset_error(tmp_path: Path, doc: object) -> None:
    root = _two_camera_set(tmp_path / "set")
    # the manifest's own errors name it; a listed camera without data.csv names that file
    assert_reader_error(doc, root / "manifest.yaml", lambda p: DatasetReader(p.parent),
                        DatasetError, names=str(root))
