"""tools/convert_rtt_dataset.py makes, from the public source's raw files, exactly the files
the shared conference-room site holds, so sites the shared folder lacks are converted the
same way; the fixture is the first three rows of the source's walk 1, route 1-3, as they are."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
from helpers.paths import ROOT, shared_datasets

from driverwom.config import load_config
from driverwom.positioning.dataset import load_recording

TOOL = ROOT / "tools" / "convert_rtt_dataset.py"
SOURCE = Path(__file__).parent / "fixtures" / "rtt_source"


def convert(site: str, out: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(TOOL), str(SOURCE), site, str(out)],
        capture_output=True,
        text=True,
        timeout=60,
    )  # fmt: skip


def test_the_converted_rows_are_the_shared_sites_rows(tmp_path: Path) -> None:
    done = convert("Conference Room", tmp_path)
    assert done.returncode == 0, done.stderr
    shared = shared_datasets() / "conference-room"
    assert (tmp_path / "config.xml").read_bytes() == (shared / "config.xml").read_bytes()
    config = load_config(tmp_path / "config.xml")
    for walk in ("walk1_13", "walk1_24"):
        for name, lines in ((f"{walk}.csv", 6), (f"{walk}.truth.csv", 4)):
            ours = (tmp_path / name).read_text().splitlines()
            assert len(ours) == lines
            assert ours == (shared / name).read_text().splitlines()[:lines]
        ours = (tmp_path / "rtt" / f"{walk}.rtt.csv").read_text().splitlines()
        theirs = (shared / "rtt" / f"{walk}.rtt.csv").read_text().splitlines()
        assert len(ours) > 3 and ours == theirs[: len(ours)]
        rec = load_recording(config, tmp_path / f"{walk}.csv")
        assert len(rec) == 3 and rec.has_rtt and np.isfinite(rec.rssi).sum() > 12


def test_a_site_without_walks_is_one_line(tmp_path: Path) -> None:
    done = convert("Atlantis", tmp_path)
    assert done.returncode != 0
    assert done.stderr.strip().count("\n") == 0 and "no walks" in done.stderr
