"""The progress bar of the long-running commands (evaluate, calibrate)."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any


@contextmanager
def progress_bar(desc: str, total: int, unit: str) -> Iterator[Any]:
    """A tqdm bar on stderr that shows up only once a run has taken a second (a quick run
    stays quiet) and never when stderr is not a terminal (a log or a pipe gets no
    carriage-return noise); ``bar.update(k)`` works either way."""
    from tqdm import tqdm

    with tqdm(
        total=total,
        desc=desc,
        unit=unit,
        file=sys.stderr,
        disable=not sys.stderr.isatty(),
        delay=1.0,
    ) as bar:
        yield bar
