"""``site.yaml`` on malformed input: SiteFileError naming the file, never a traceback."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from hypothesis import given

from cdpr_datasets.site_presets import SiteFileError, load_site, preset_dir, site_to_dict
from tests.fuzz_docs import FUZZ_SETTINGS, assert_reader_error, keys_of, malformed_documents

VALID = yaml.safe_load((preset_dir() / "site.yaml").read_text())


def test_valid_site_round_trips(tmp_path: Path) -> None:
    path = tmp_path / "site.yaml"
    path.write_text(yaml.safe_dump(VALID))
    site = load_site(path)
    assert len(site.posts) == 4
    assert site_to_dict(site)["hall_max"] == VALID["hall_max"]


def test_bad_site_names_file_and_field(tmp_path: Path) -> None:
    bad = yaml.safe_load(yaml.safe_dump(VALID))
    bad["posts"][2]["height"] = -1.0
    bad["hall_max"][2] = -5.0
    path = tmp_path / "site.yaml"
    path.write_text(yaml.safe_dump(bad))
    with pytest.raises(SiteFileError, match=r"site\.yaml: posts\[2\]\.height: .*greater than 0"):
        load_site(path)
    bad["posts"][2]["height"] = 6.0
    path.write_text(yaml.safe_dump(bad))
    with pytest.raises(SiteFileError, match=r"site\.yaml: hall_min must be below hall_max"):
        load_site(path)


@FUZZ_SETTINGS
@given(doc=malformed_documents(VALID, keys_of(VALID)))
def test_malformed_site_raises_site_file_error(tmp_path: Path, doc: object) -> None:
    assert_reader_error(doc, tmp_path / "site.yaml", load_site, SiteFileError)
