"""The progress bar of the long-running commands (evaluate, calibrate), and the figure writing
they share under it."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING, Any

import click

from ..errors import DriverWomError
from ..runtime import UserError

if TYPE_CHECKING:
    from ..plots.plotset import PlotSet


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


def write_plots(plots: PlotSet, directory: str) -> None:
    """Writes ``plots`` into ``directory`` under a progress bar; a folder that cannot be
    written is one line naming it, not a traceback halfway through the figures."""
    with progress_bar("plots", len(plots.figures), "figure") as bar:
        try:
            index = plots.write(directory, bar.update)
        except OSError as err:
            raise UserError(DriverWomError(f"cannot write plots to {directory}: {err}")) from None
    click.echo(f"wrote {len(plots.figures)} figures and {index}")
