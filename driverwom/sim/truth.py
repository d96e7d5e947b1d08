"""Ground truth files: ``<rec>.truth.csv`` as in /work/shared/datasets/README.md.

A header ``timestamp,x,y,z``, then one row per scan: Unix seconds on the recording's clock and
metres. Written the same way as the recordings themselves (flushed per row), so a simulated
run that is killed still has the truth of every scan it wrote.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import TextIO

import numpy as np

from ..errors import RecordingError

TRUTH_HEADER = "timestamp,x,y,z"


class TruthWriter:
    """Appends ``t, x, y, z`` rows to a truth CSV, one flush per row."""

    def __init__(self, path: str | Path) -> None:
        self.path = str(path)
        try:
            # held open across scans and closed in close(), like the recording writers
            self._file: TextIO | None = open(  # noqa: SIM115
                self.path, "w", encoding="ascii", newline="\n"
            )
        except OSError as e:
            raise RecordingError(
                f"{self.path}: cannot write ground truth: {e.strerror or e}"
            ) from None
        self._file.write(TRUTH_HEADER + "\n")
        self._file.flush()

    def write(self, rows: Iterable[Iterable[float]]) -> None:
        if self._file is None:
            raise RecordingError(f"{self.path}: ground truth file already closed")
        for t, x, y, z in rows:
            self._file.write(f"{t:.6f},{x:.4f},{y:.4f},{z:.4f}\n")
        self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> TruthWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def write_truth_csv(path: str | Path, truth: np.ndarray) -> None:
    """Write an (n, 4) array of ``t, x, y, z`` as a truth CSV."""
    truth = np.asarray(truth, float)
    if truth.ndim != 2 or truth.shape[1] != 4:
        raise ValueError(f"truth must be an (n, 4) array of t, x, y, z, not {truth.shape}")
    with TruthWriter(path) as writer:
        writer.write(truth.tolist())
