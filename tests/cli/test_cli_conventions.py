"""The command line as people expect it: every flag explained with its default, ``--version``,
one ``--jobs`` default, ``--json`` and ``--quiet`` on every command, errors as JSON, and
distinct exit statuses (bad input 2, failed computation 1, untrustworthy result 3)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from cdpr_cli.main import (
    DEFAULT_JOBS,
    EXIT_BAD_INPUT,
    EXIT_CODES,
    EXIT_FAILED,
    EXIT_UNTRUSTWORTHY,
    build_parser,
    leaf_parsers,
    main,
)

COMMANDS = list(leaf_parsers(build_parser()))


def test_there_are_commands_to_check() -> None:
    names = {p.prog for p in COMMANDS}
    assert {"cdpr calibrate", "cdpr perceive", "cdpr servo sim", "cdpr demo"} <= names


@pytest.mark.parametrize("parser", COMMANDS, ids=lambda p: p.prog)
def test_every_flag_has_help_and_the_common_options(parser: argparse.ArgumentParser) -> None:
    actions = [a for a in parser._actions if a.dest != "help"]
    assert [a.dest for a in actions if not a.help] == [], parser.prog
    opts = {o for a in actions for o in a.option_strings}
    assert {"--json", "--quiet"} <= opts, parser.prog
    for a in actions:
        if "--jobs" in a.option_strings:
            assert a.default == DEFAULT_JOBS, parser.prog
    text = parser.format_help()
    for a in actions:  # a default worth knowing is printed
        if a.default not in (None, False) and not a.required and a.help:
            assert f"(default: {a.default})" in " ".join(text.split()), (parser.prog, a.dest)


def test_version_and_exit_codes_in_help(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.startswith("cdpr ")
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    for code, meaning in EXIT_CODES.items():
        assert f"{code:3d}  {meaning}" in out
    assert len({EXIT_BAD_INPUT, EXIT_FAILED, EXIT_UNTRUSTWORTHY}) == 3


def test_bad_input_is_exit_2_and_json_with_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    missing = tmp_path / "nope"
    rc = main(["perceive", str(missing), "--out", str(tmp_path / "m.csv"), "--json"])
    out, err = capsys.readouterr()
    assert rc == EXIT_BAD_INPUT
    doc = json.loads(out)
    assert doc["exit_status"] == 2 and str(missing) in doc["error"]
    assert "Traceback" not in err and str(missing) in err


def test_quiet_prints_nothing_on_stderr(capsys: pytest.CaptureFixture[str]) -> None:
    args = ["servo", "sim", "--measure", "none", "--duration", "1", "--seeds", "2", "--json",
            "--jobs", "1"]  # in process: the pool is not what this checks
    assert main(args) == 0
    loud = capsys.readouterr()
    assert main([*args, "--quiet"]) == 0
    quiet = capsys.readouterr()
    assert "servo sim" in loud.err and quiet.err == ""
    a, b = json.loads(quiet.out), json.loads(loud.out)
    assert a["runs"] == b["runs"] == 2
    assert a["final_translation_error_mm_mean"] == b["final_translation_error_mm_mean"]


def test_untrustworthy_calibration_is_exit_3(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
    tmp_path_factory: pytest.TempPathFactory,
) -> None:
    """A calibration whose trust checks fail (here: an RMS limit no real fit meets) exits 3
    and writes no rig."""
    from cdpr_calib import pipeline
    from tests.calib.calib_images import make_image_set
    from tests.shared_sets import shared_set

    set_dir, _ = shared_set(tmp_path_factory, make_image_set, n_cams=2, n_frames=6, seed=1)
    strict = pipeline.TrustLimits(max_rms_px=1e-9)
    monkeypatch.setattr(pipeline, "TrustLimits", lambda: strict)
    rc = main(["calibrate", str(set_dir), "--targets",
               str(set_dir / "targets.yaml"), "--out", str(tmp_path / "rig.yaml"),
               "--jobs", "1", "--json"])  # fmt: skip
    out = capsys.readouterr().out
    assert rc == EXIT_UNTRUSTWORTHY, out
    doc = json.loads(out.strip().splitlines()[-1])
    assert doc["exit_status"] == 3 and "not trustworthy" in doc["error"] and "RMS" in doc["error"]
    assert not (tmp_path / "rig.yaml").exists()


@pytest.mark.parametrize("value", ["0", "-3", "two"])
def test_jobs_must_be_a_positive_whole_number(
    value: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["perceive", str(tmp_path), "--out", str(tmp_path / "m.csv"), "--jobs", value])
    assert exc.value.code == EXIT_BAD_INPUT and "--jobs" in capsys.readouterr().err
