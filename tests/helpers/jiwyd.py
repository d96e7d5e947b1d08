"""jiwyd as a real subprocess: its config, its command line, and its exit summary."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

MOUNT = {"x_m": 27.3, "y_m": 11.9, "height_m": 2.5, "heading_deg": -90.0}
JIWYD = [sys.executable, "-c", "from driverwom.jiwy.daemon import main; main()"]


def write_config(tmp_path: Path, robot: str, **targets: object) -> Path:
    path = tmp_path / "jiwy.json"
    doc = {
        "robot": robot,
        "mount": MOUNT,
        "targets": {"stale_after_s": 1.0, **targets},
        "loop": {"cpu": (os.cpu_count() or 1) - 1},
    }
    path.write_text(json.dumps(doc))
    return path


def jiwyd(config: Path, *args: str, env: dict | None = None) -> subprocess.Popen:
    return subprocess.Popen(
        [*JIWYD, "-c", str(config), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def summary_of(proc: subprocess.Popen, timeout: float = 60.0) -> dict:
    out, err = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, err
    return json.loads(out.strip().splitlines()[-1])
