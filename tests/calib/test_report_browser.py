"""The calibration report opened in a real browser (Debian's headless chromium): every image
loads, no link is broken, and a screenshot is kept.

The check runs in the browser: a copy of ``index.html`` with a script that, once the page has
loaded, lists each ``<img>`` (loaded = complete with a natural width) and each link target in
the DOM, which chromium's ``--dump-dom`` returns. A copy with one image deleted shows that the
check sees a broken image. The screenshot goes to the test's temporary folder, and to
``$CDPR_TEST_ARTIFACTS`` when that is set (CI can keep it).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest

from cdpr_calib.pipeline import calibrate_set
from tests.shared_sets import shared_set

from .calib_images import make_image_set

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="chromium is not installed (apt-get install chromium)"
)

_CHECK_JS = """<script>
window.addEventListener('load', () => {
  const imgs = [...document.images].map(i => ({src: i.getAttribute('src'),
                                               ok: i.complete && i.naturalWidth > 0}));
  const links = [...document.querySelectorAll('a[href]')].map(a => a.getAttribute('href'));
  const p = document.createElement('pre');
  p.id = 'cdpr-check';
  p.textContent = JSON.stringify({imgs, links});
  document.body.appendChild(p);
});
</script>"""


def _chromium(args: list[str], profile: Path) -> subprocess.CompletedProcess[str]:
    assert CHROMIUM is not None
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
             "--no-first-run", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={profile}"]  # fmt: skip
    return subprocess.run([CHROMIUM, *flags, *args], capture_output=True, text=True,
                          timeout=120, check=True)  # fmt: skip


def browser_check(report: Path, profile: Path) -> dict[str, Any]:
    """Images and links of ``report/index.html`` as the browser sees them."""
    html = (report / "index.html").read_text()
    probe = report / "_browser_check.html"
    probe.write_text(html.replace("</body>", _CHECK_JS + "</body>") if "</body>" in html
                     else html + _CHECK_JS)  # fmt: skip
    try:
        dom = _chromium(["--virtual-time-budget=10000", "--dump-dom", probe.as_uri()],
                        profile).stdout  # fmt: skip
    finally:
        probe.unlink()
    m = re.search(r'<pre id="cdpr-check">(.*?)</pre>', dom, re.S)
    assert m, "the page did not finish loading in the browser"
    import html as html_lib

    result: dict[str, Any] = json.loads(html_lib.unescape(m.group(1)))
    return result


def broken_links(report: Path, links: list[str]) -> list[str]:
    """Link targets that do not exist (relative links: files of the report; anchors: ids)."""
    html = (report / "index.html").read_text()
    out = []
    for href in links:
        if href.startswith("#"):
            if f'id="{href[1:]}"' not in html:
                out.append(href)
        elif re.match(r"^[a-z]+://", href) is None and not (report / href.split("#")[0]).exists():
            out.append(href)
    return out


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("report_browser")
    set_dir, _ = shared_set(tmp_path_factory, make_image_set, n_cams=2, n_frames=6, seed=1)
    calibrate_set(set_dir, set_dir / "targets.yaml", root / "rig.yaml",
                  report_dir=root / "report", jobs=1)  # fmt: skip
    return root / "report"


def test_report_images_load_and_links_resolve_in_chromium(report: Path, tmp_path: Path) -> None:
    got = browser_check(report, tmp_path / "profile")
    assert len(got["imgs"]) >= 4, got  # camera graph, 3D rig, one panel per camera
    assert [i["src"] for i in got["imgs"] if not i["ok"]] == []
    assert "rig.ply" in got["links"]
    assert broken_links(report, got["links"]) == []
    shot = tmp_path / "calibration_report.png"
    _chromium(["--window-size=1280,1800", "--hide-scrollbars", f"--screenshot={shot}",
               (report / "index.html").as_uri()], tmp_path / "profile")  # fmt: skip
    assert shot.stat().st_size > 10_000  # a rendered page, not a blank one
    if os.environ.get("CDPR_TEST_ARTIFACTS"):
        dest = Path(os.environ["CDPR_TEST_ARTIFACTS"])
        dest.mkdir(parents=True, exist_ok=True)
        shutil.copy(shot, dest / shot.name)


def test_the_browser_check_sees_a_missing_image(report: Path, tmp_path: Path) -> None:
    broken = tmp_path / "report"
    shutil.copytree(report, broken, ignore=shutil.ignore_patterns("cache"))
    (broken / "rig3d.png").unlink()
    (broken / "rig.ply").unlink()
    got = browser_check(broken, tmp_path / "profile")
    assert [i["src"] for i in got["imgs"] if not i["ok"]] == ["rig3d.png"]
    assert broken_links(broken, got["links"]) == ["rig.ply"]
