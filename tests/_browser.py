"""Headless Chromium for the report's browser test: load a page, run a check in it, take a screenshot.

Debian's `chromium` package (`.ci/run` installs it in CI). The check is a
small script injected into a copy of the page: on `load` it writes what it
found as JSON into the DOM, which `--dump-dom` prints after the page's
virtual time has run out (so every image has loaded or failed).
"""

from __future__ import annotations

import html
import json
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

CANDIDATES = ("chromium", "chromium-browser", "/usr/bin/chromium", "/usr/lib/chromium/chromium")
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--hide-scrollbars",
)

_CHECK = """<script>
window.addEventListener('load', function () {
  var imgs = Array.prototype.slice.call(document.images);
  var de = document.documentElement, s = document.getElementById('summary');
  var r = {images: imgs.length,
           broken: imgs.filter(function (i) { return !(i.complete && i.naturalWidth > 0); }).map(function (i) { return i.getAttribute('src'); }),
           scrollWidth: Math.max(de.scrollWidth, document.body.scrollWidth), clientWidth: de.clientWidth,
           innerWidth: window.innerWidth, scrollHeight: de.scrollHeight,
           summary: s ? s.innerText : null,
           summaryTop: s ? s.getBoundingClientRect().top : null};
  var pre = document.createElement('pre'); pre.id = 'jaxupdate-check'; pre.style.display = 'none';
  pre.textContent = JSON.stringify(r); document.body.appendChild(pre);
});
</script>"""


def find_chromium() -> str | None:
    for name in CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


def _run(chromium: str, args: list[str], timeout: float) -> subprocess.CompletedProcess:
    with tempfile.TemporaryDirectory(prefix="jaxupdate-chromium-") as profile:
        return subprocess.run(
            [chromium, *FLAGS, f"--user-data-dir={profile}", *args],
            capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL,
            env={**os.environ, "HOME": profile},
        )


def check_page(chromium: str, page: Path, width: int = 1280, height: int = 900, timeout: float = 90.0) -> dict:
    """Open `page` at `width` x `height` CSS px and return what the injected check found.

    **Returns:** `images` (count), `broken` (their `src`), `scrollWidth`,
    `clientWidth`, `innerWidth`, `scrollHeight`, `summary` (the text of
    `#summary`, or `None`), `summaryTop` (its distance from the top, px).
    """
    page = Path(page)
    probe = page.with_name(f".check-{page.name}")
    text = page.read_text(encoding="utf-8")
    probe.write_text(text.replace("</body>", _CHECK + "</body>") if "</body>" in text else text + _CHECK, encoding="utf-8")
    try:
        out = _run(chromium, [f"--window-size={width},{height}", "--virtual-time-budget=15000", "--dump-dom", probe.as_uri()], timeout)
    finally:
        probe.unlink(missing_ok=True)
    m = re.search(r'<pre id="jaxupdate-check"[^>]*>(.*?)</pre>', out.stdout, re.S)
    if not m:
        raise RuntimeError(f"chromium printed no check result (exit {out.returncode}): {out.stderr[-2000:]}")
    return json.loads(html.unescape(m.group(1)))


def screenshot(chromium: str, page: Path, target: Path, width: int = 1280, height: int = 900, timeout: float = 90.0) -> Path:
    """A PNG of `page` at `width` x `height` CSS px, written to `target`."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    out = _run(chromium, [f"--window-size={width},{height}", "--virtual-time-budget=15000", f"--screenshot={target}", Path(page).as_uri()], timeout)
    if not target.is_file():
        raise RuntimeError(f"chromium wrote no screenshot (exit {out.returncode}): {out.stderr[-2000:]}")
    return target
