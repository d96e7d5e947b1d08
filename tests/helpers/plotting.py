"""What the plot tests share: the combinations they draw and a small simulated evaluation."""

from __future__ import annotations

from pathlib import Path

from driverwom.config import load_config
from driverwom.positioning import evaluate as ev
from driverwom.positioning.dataset import load_recordings
from helpers.paths import FLOOR8
from helpers.recordings import write_sim_recording

# the rows a user reads first, one per kind of filter input (RSSI, ranges, fixes, none)
WANTED = [
    ev.BASELINE,
    ev.DEFAULT,
    ev.ROBUST_BASELINE,
    ev.Combination("log-distance", "gauss-newton", "ekf-rssi"),
    ev.Combination("log-distance", "linear", "kalman"),
]


def write_sim_site(directory: Path) -> Path:
    """Two short simulated recordings of floor 8, so leave-one-out gives a baseline."""
    write_sim_recording(directory, "point", scenario="static", n_scans=40, seed=3)
    write_sim_recording(directory, "hall", scenario="hallway", n_scans=80, seed=3)
    return directory


def evaluate_sim_site(directory: Path) -> ev.Evaluation:
    config = load_config(FLOOR8)
    return ev.evaluate(
        config, load_recordings(config, [directory]), cv="leave-one-out", wanted=WANTED
    )
