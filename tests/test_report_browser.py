"""The report in a real browser (headless Chromium): every image loads, nothing overflows 1280 px, the summary leads.

The screenshot is kept as a test artifact in `tests/artifacts/` (ignored by
git; `JAXUPDATE_ARTIFACTS` moves it). Skipped, with the reason, only when no
Chromium can be found (`.ci/run` installs Debian's `chromium` in CI).
"""

import os
from pathlib import Path

import pytest

from _browser import check_page, find_chromium, screenshot
from test_report import story_report

CHROMIUM = find_chromium()
pytestmark = pytest.mark.skipif(
    CHROMIUM is None, reason="no chromium found (apt-get install chromium; .ci/run installs it in CI)"
)
ARTIFACTS = Path(os.environ.get("JAXUPDATE_ARTIFACTS", Path(__file__).parent / "artifacts"))
WIDTH = 1280


def test_report_in_chromium(tmp_path):
    index = story_report(tmp_path / "report")
    found = check_page(CHROMIUM, index, width=WIDTH)
    assert found["innerWidth"] == WIDTH
    assert found["images"] >= 5 and found["broken"] == [], found
    assert found["scrollWidth"] <= found["clientWidth"], f"horizontal overflow: {found['scrollWidth']} > {found['clientWidth']} px"
    assert found["summary"] and "What the model gets wrong" in found["summary"]
    assert found["summaryTop"] < 200  # the summary block opens the page, right under the title
    shot = screenshot(CHROMIUM, index, ARTIFACTS / "report-1280.png", width=WIDTH, height=min(found["scrollHeight"], 16000))
    assert shot.read_bytes().startswith(b"\x89PNG") and shot.stat().st_size > 20000


def test_the_check_sees_a_broken_image_and_an_overflow(tmp_path):
    # the same check on a page that is wrong in both ways must say so
    page = tmp_path / "bad.html"
    page.write_text("<!doctype html><html><body><div id='summary'>s</div><img src='missing.png'>"
                    "<div style='width:2000px'>wide</div></body></html>")
    found = check_page(CHROMIUM, page, width=WIDTH)
    assert found["broken"] == ["missing.png"]
    assert found["scrollWidth"] > found["clientWidth"]


@pytest.mark.slow
def test_report_of_a_real_update_in_chromium(tmp_path):
    # the report of an update run, through report_data: every part drawn from real results
    from jaxupdate import frame_affine_model
    from jaxupdate.model._loaded import LoadedModel
    from jaxupdate.report._report import write_report
    from jaxupdate.updating._update import update
    from jaxupdate.report._data import report_data

    from _frames import portal
    from test_update import simulated_test

    spec = portal(2, pinned=True)
    measured = simulated_test(spec, ["C1.EI", "mass.3"], [-0.3, 20.0], seed=1, n_modes=6)
    model = LoadedModel(frame_affine_model(spec, kinds=("EI", "mass")), spec, "portal.toml")
    result = update(model, measured)
    index = write_report(tmp_path / "report", report_data(result, measured))
    text = index.read_text()
    assert "changes.png" in text and "shapes.png" in text
    found = check_page(CHROMIUM, index, width=WIDTH)
    assert found["images"] >= 6 and found["broken"] == [], found
    assert found["scrollWidth"] <= found["clientWidth"]
    assert "bending stiffness of C1" in found["summary"] and "mass" in found["summary"], found["summary"]
    screenshot(CHROMIUM, index, ARTIFACTS / "update-report-1280.png", width=WIDTH, height=min(found["scrollHeight"], 16000))
