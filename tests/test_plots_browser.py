"""The plots folder's ``index.html`` opened from the file system in a real browser (headless
Chromium, Debian's ``chromium``): every image loads and the page renders to a screenshot."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from helpers.paths import FLOOR8
from helpers.plotting import WANTED, evaluate_sim_site, write_sim_site

from driverwom.config import load_config
from driverwom.plots.plotset import evaluation_plots
from driverwom.positioning.evaluate import Evaluation

# the page itself has no script; this probe, appended to a copy, reports what loaded
PROBE = """<script>
window.addEventListener("load", () => {
  const images = Array.from(document.images);
  const loaded = images.filter((i) => i.complete && i.naturalWidth > 0).length;
  document.body.setAttribute("data-images", loaded + "/" + images.length);
});
</script>"""


@pytest.fixture(scope="module")
def evaluation(tmp_path_factory) -> Evaluation:
    return evaluate_sim_site(write_sim_site(tmp_path_factory.mktemp("plots_sim")))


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


def test_index_opens_from_the_file_system_with_every_image(chromium, evaluation, tmp_path):
    plots = evaluation_plots(load_config(FLOOR8), evaluation, WANTED)
    index = plots.write(tmp_path / "plots")
    pngs = list((tmp_path / "plots").glob("*.png"))
    assert len(pngs) == len(plots.figures)
    probe = index.with_name("probe.html")
    probe.write_text(index.read_text().replace("</body>", PROBE + "</body>"))
    proc = run_chromium(
        chromium,
        tmp_path / "profile",
        "--virtual-time-budget=10000",
        "--dump-dom",
        probe.as_uri(),
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    marker = re.search(r'data-images="(\d+)/(\d+)"', proc.stdout)
    assert marker, proc.stdout[-2000:]
    assert marker.group(1) == marker.group(2) == str(len(pngs))
    assert "<table>" in proc.stdout and "default" in proc.stdout
    shot = tmp_path / "index.png"
    proc = run_chromium(
        chromium,
        tmp_path / "profile",
        "--window-size=1280,2400",
        "--hide-scrollbars",
        f"--screenshot={shot}",
        index.as_uri(),
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and shot.stat().st_size > 50_000
