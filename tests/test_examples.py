"""The runnable examples (``scripts/examples/``) run, on tiny synthetic sets, and reach the accuracy
their docstrings promise (each is executed as a user would: its ``main(argv)``)."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

from tests.calib.calib_images import make_image_set
from tests.perception.sequence_set import write_sequence_set
from tests.shared_sets import shared_set

EXAMPLES = Path(__file__).resolve().parents[1] / "scripts" / "examples"


def load_example(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def calibrated(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """The calibration example run on a 3-camera, 12-frame rendered set."""
    root = tmp_path_factory.mktemp("example_calib")
    set_dir, _ = shared_set(tmp_path_factory, make_image_set, n_cams=3, n_frames=12, seed=0)
    out = load_example("calibrate_rig").main(["--set", str(set_dir),
                                              "--out", str(root / "out")])  # fmt: skip
    return root / "out", out


def test_calibrate_rig_example_recovers_the_true_rig(calibrated) -> None:
    folder, out = calibrated
    assert (folder / "rig.yaml").is_file() and (folder / "report" / "index.html").is_file()
    assert set(out["cameras"]) == {"cam00", "cam01", "cam02"}
    for name, c in out["cameras"].items():
        # within 4 sigma of the truth (and sigmas of a useful size)
        assert c["rot_err_deg"] < 4 * c["rot_sigma_deg"] + 0.01, (name, c)
        assert c["trans_err_mm"] < 4 * c["trans_sigma_mm"] + 0.5, (name, c)
        assert c["rot_sigma_deg"] < 0.2 and c["trans_sigma_mm"] < 5.0, (name, c)
        assert abs(c["focal_err_rel"]) < 3e-3 and c["rms_px"] < 0.3, (name, c)


def test_perceive_sequence_example_measures_pose_and_tangents(
        tmp_path: Path, tmp_path_factory: pytest.TempPathFactory) -> None:  # fmt: skip
    set_dir, _ = shared_set(tmp_path_factory, write_sequence_set, n_frames=2, seed=3,
                            pose_scale=0.5, stereo_scale=0.4)  # fmt: skip
    out = load_example("perceive_sequence").main(["--set", str(set_dir),
                                                  "--out", str(tmp_path / "out")])  # fmt: skip
    assert out["frames"] == 2 and out["poses"] == 2 and out["cable_tangents"] >= 12
    assert (tmp_path / "out" / "measurements.csv").is_file()
    assert out["pose_trans_err_mm_max"] < 5.0 and out["pose_rot_err_deg_max"] < 0.5
    assert out["tangent_err_deg_median"] < 0.05


def test_run_servo_example_converges() -> None:
    out = load_example("run_servo").main(["--duration", "5"])
    assert out["status"] == "completed" and out["steps"] == 50
    # the task starts 2.45 m from its goal; the exponential decay halves it within 5 s
    assert out["initial_translation_error_mm"] == pytest.approx(2449.5, abs=1.0)
    assert out["final_translation_error_mm"] < 0.5 * out["initial_translation_error_mm"]
    assert out["error_halved_after_s"] < 5.0
