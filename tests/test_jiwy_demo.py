"""The whole chain as separate processes: sim radio -> driverwom daemon -> Zenoh -> jiwyd."""

from __future__ import annotations

import csv
import re
import subprocess
import sys
from pathlib import Path

DEMO = Path(__file__).resolve().parents[1] / "tools" / "jiwy_demo.py"


def test_demo_camera_follows_the_positioning_daemons_walker(tmp_path):
    done = subprocess.run(
        [sys.executable, str(DEMO), "--seconds", "3", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr + done.stdout
    assert (tmp_path / "demo.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with (tmp_path / "demo.csv").open() as f:
        rows = list(csv.DictReader(f))
    # status at 20 Hz from the first target on; how soon that is depends on the machine's load
    t = [float(r["t"]) for r in rows]
    assert t[-1] - t[0] >= 1.0  # of the 3 s jiwyd ran
    assert len(rows) >= 0.8 * 20 * (t[-1] - t[0])
    assert {r["faults"] for r in rows} == {""}
    # The camera ends up where jiwyd was told to look (the WLAN estimate), within a few degrees.
    last = rows[-1]
    assert abs(float(last["target_bearing"]) - float(last["pan"])) < 5.0
    mean = re.search(r"error vs target bearing: mean ([\d.]+) deg", done.stdout)
    assert mean and float(mean.group(1)) < 5.0
    assert "p99.9 lateness" in done.stdout
