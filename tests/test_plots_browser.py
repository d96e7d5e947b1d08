"""The ``index.html`` of the plots folder ``evaluate --plots`` wrote, opened from the file system
in a real browser (headless Chromium, Debian's ``chromium``): every image loads and the page
renders to a screenshot.

Starting Chromium is most of these tests' time, so one launch serves them all: it loads the
page, waits out its loading in virtual time, then dumps the DOM and takes the screenshot."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import pytest
from helpers.plotting import WrittenPlots

# the plot tests share session fixtures (an evaluation, a written plots folder): one worker
# builds them once instead of each worker its own
pytestmark = pytest.mark.xdist_group("plots")

# the page itself has no script; this probe, appended to a copy, reports what loaded
PROBE = """<script>
window.addEventListener("load", () => {
  const images = Array.from(document.images);
  const loaded = images.filter((i) => i.complete && i.naturalWidth > 0).length;
  document.body.setAttribute("data-images", loaded + "/" + images.length);
});
</script>"""


@pytest.fixture(scope="module")
def chromium() -> str:
    """Debian's chromium, installed with apt-get when missing and we are root."""
    found = shutil.which("chromium")
    if found:
        return found
    if os.geteuid() != 0:
        pytest.skip("chromium is not installed, and installing it (apt-get) needs root")
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    for command in (
        ["apt-get", "install", "-y", "--no-install-recommends", "chromium"],
        ["sh", "-c", "apt-get update && apt-get install -y --no-install-recommends chromium"],
    ):
        proc = subprocess.run(command, capture_output=True, text=True, timeout=1200, env=env)
        if proc.returncode == 0 and shutil.which("chromium"):
            return str(shutil.which("chromium"))
    tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
    pytest.skip(f"apt-get could not install chromium: {tail}")


def run_chromium(chromium: str, profile: Path, *args: str) -> subprocess.CompletedProcess[str]:
    profile.mkdir(exist_ok=True)
    return subprocess.run(
        [
            chromium,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-background-networking",
            "--no-first-run",
            "--disable-component-update",
            "--disable-sync",
            f"--user-data-dir={profile}",
            *args,
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )


@dataclass(frozen=True)
class Rendered:
    """What one Chromium launch made of the plots folder's index page."""

    pngs: list[Path]  # the figures written beside the index
    dom: str  # the DOM after every image loaded (or failed to)
    shot: Path  # the screenshot of the page


@pytest.fixture(scope="module")
def rendered(
    chromium: str, plots_written: WrittenPlots, tmp_path_factory: pytest.TempPathFactory
) -> Rendered:
    """The folder ``evaluate --plots`` wrote, copied (the probe goes beside the index without
    touching the folder other tests read) and rendered."""
    assert plots_written.exit_code == 0, plots_written.output
    directory = tmp_path_factory.mktemp("plots_browser")
    plots = Path(shutil.copytree(plots_written.directory, directory / "plots"))
    pngs = list(plots.glob("*.png"))
    assert pngs
    # the probe only sets an attribute: the page looks the same with it
    index = plots / "index.html"
    probe = index.with_name("probe.html")
    probe.write_text(index.read_text().replace("</body>", PROBE + "</body>"))
    shot = directory / "index.png"
    proc = run_chromium(
        chromium,
        directory / "profile",
        "--virtual-time-budget=10000",
        "--window-size=1280,2400",
        "--hide-scrollbars",
        "--dump-dom",
        f"--screenshot={shot}",
        probe.as_uri(),
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    return Rendered(pngs, proc.stdout, shot)


def test_index_opens_from_the_file_system_with_every_image(rendered: Rendered) -> None:
    marker = re.search(r'data-images="(\d+)/(\d+)"', rendered.dom)
    assert marker, rendered.dom[-2000:]
    assert marker.group(1) == marker.group(2) == str(len(rendered.pngs))
    assert "<table>" in rendered.dom and "default" in rendered.dom


def test_index_renders_to_a_screenshot(rendered: Rendered) -> None:
    shot = rendered.shot.read_bytes()
    assert shot[:8] == b"\x89PNG\r\n\x1a\n" and len(shot) > 50_000
