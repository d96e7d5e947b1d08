"""Simulated recordings with their ground truth, for the tests that calibrate and evaluate."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from driverwom.config import load_config
from driverwom.io.csv import CsvWriter
from driverwom.sim import SimParams, simulate, write_truth_csv

from .paths import FLOOR8


def write_sim_recording(
    directory: Path,
    name: str,
    config_path: Path = FLOOR8,
    scenario: str = "walk",
    n_scans: int = 400,
    seed: int = 1,
    params: SimParams | None = None,
    walls: bool = True,
) -> Path:
    """A simulated recording (listing B.1 CSV) with its truth file beside it."""
    config = load_config(config_path)
    if not walls:
        config = dataclasses.replace(config, walls=())
    sim = simulate(config, scenario, n_scans=n_scans, period=0.1, seed=seed, params=params)
    path = directory / f"{name}.csv"
    writer = CsvWriter(config, path, comment=f"sim {scenario}")
    for scan in sim.scans:
        writer.on_scan(scan)
    writer.close()
    write_truth_csv(directory / f"{name}.truth.csv", sim.truth)
    return path
