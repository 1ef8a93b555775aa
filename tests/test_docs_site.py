"""The documentation site: `make docs` builds it in strict mode (docs/build_site.py), and in headless
Chromium every page named here loads, every tutorial page shows its pictures (each <img> loaded, none
broken) and a screenshot of the home page is a picture, not a blank page."""

from __future__ import annotations

import functools
import http.server
import json
import os
import re
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
SITE = ROOT / "build" / "site"
TUTORIALS = sorted((ROOT / "tutorials").glob("[0-9][0-9]_*.py"))
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")

#: a page that loads a site page in a frame, waits for its images and writes what it found into #result
CHECK_PAGE = """<!doctype html><html><body><pre id="result">pending</pre><script>
const page = new URLSearchParams(location.search).get("page");
const frame = document.createElement("iframe");
frame.style.width = "1200px"; frame.style.height = "900px";
frame.onload = () => {
  const started = Date.now();
  const poll = () => {
    const images = Array.from(frame.contentDocument.images);
    if (images.some(i => !i.complete) && Date.now() - started < 20000) { setTimeout(poll, 200); return; }
    const broken = images.filter(i => !i.complete || i.naturalWidth === 0).map(i => (i.currentSrc || i.src).slice(0, 80));
    document.getElementById("result").textContent = JSON.stringify(
      {title: frame.contentDocument.title, images: images.length, broken: broken,
       text: frame.contentDocument.body.innerText.length});
  };
  poll();
};
frame.src = "site/" + page;
document.body.appendChild(frame);
</script></body></html>"""

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("site"),   # one process builds build/site
              pytest.mark.skipif(CHROMIUM is None, reason="needs Debian's chromium (.ci/run installs it)")]


@pytest.fixture(scope="module")
def site():
    """Build the site (the tutorials run as notebooks unless build/notebooks is fresh), then serve it."""
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    proc = subprocess.run([sys.executable, str(ROOT / "docs" / "build_site.py")], capture_output=True, text=True,
                          timeout=1800, cwd=ROOT, env=env)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    warnings = [line for line in proc.stderr.splitlines() if re.match(r"(\x1b\[\d+m)?(WARNING|ERROR)\b", line)]
    assert not warnings, warnings
    return SITE


@pytest.fixture(scope="module")
def server(site, tmp_path_factory):
    root = tmp_path_factory.mktemp("served")
    (root / "site").symlink_to(site, target_is_directory=True)
    (root / "check.html").write_text(CHECK_PAGE)
    handler = functools.partial(_QuietHandler, directory=str(root))
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()
    httpd.server_close()


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


def chromium(*args: str, timeout: int = 120) -> subprocess.CompletedProcess:
    return subprocess.run([CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                           "--user-data-dir=" + str(Path(os.environ.get("TMPDIR", "/tmp")) / f"chromium-{os.getpid()}"),
                           *args], capture_output=True, text=True, timeout=timeout)


def page_report(server: str, page: str) -> dict:
    proc = chromium("--virtual-time-budget=30000", "--dump-dom", f"{server}/check.html?page={page}")
    match = re.search(r'<pre id="result">([^<]*)</pre>', proc.stdout)
    assert match and match.group(1) != "pending", f"{page}: no report ({proc.stderr[-500:]})"
    return json.loads(match.group(1).replace("&quot;", '"').replace("&amp;", "&"))


def test_the_site_has_every_page(site):
    for page in ("index.html", "tutorials/index.html", "paper-to-code.html", "glossary.html", "pitfalls.html",
                 "problems.html", "compare.html", "results/index.html", "api/task.html", "api/control.html"):
        assert (site / page).is_file(), page
    for script in TUTORIALS:
        assert (site / "tutorials" / f"{script.stem}.html").is_file(), script.name
    reference = (site / "api" / "control.html").read_text()
    assert "OptionExecutor" in reference and "arm_mpc_objective" in reference, "the API reference is generated"


@pytest.mark.parametrize("script", TUTORIALS, ids=[t.stem for t in TUTORIALS])
def test_every_tutorial_page_shows_its_pictures(server, script):
    report = page_report(server, f"tutorials/{script.stem}.html")
    assert report["images"] >= 1, report
    assert report["broken"] == [], report
    assert report["text"] > 2000, "the page holds the tutorial's prose and printed output"


def test_home_page_loads_with_its_replays_and_a_screenshot_is_a_picture(server, tmp_path):
    report = page_report(server, "index.html")
    assert report["title"].startswith("ARL Toolkit") and report["images"] >= 2 and not report["broken"], report
    shot = tmp_path / "home.png"
    chromium(f"--screenshot={shot}", "--window-size=1200,900", f"{server}/site/index.html")
    from PIL import Image

    image = Image.open(shot).convert("L")
    assert image.size == (1200, 900)
    low, high = image.getextrema()
    assert high - low > 100, "a rendered page has text and a header, not one flat colour"
