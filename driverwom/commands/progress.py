"""The progress bar of the long-running commands (evaluate, calibrate), and the figure writing
they share under it."""

from __future__ import annotations

import errno
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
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


def make_plots_folder(directory: str) -> None:
    """Creates the plots folder before the long run that fills it: a folder that cannot be
    made or written fails in one line at once, not after minutes of evaluation."""
    try:
        Path(directory).mkdir(parents=True, exist_ok=True)
        if not os.access(directory, os.W_OK | os.X_OK):
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES))
    except OSError as err:
        raise _cannot_write(directory, err) from None


def write_plots(plots: PlotSet, directory: str) -> None:
    """Writes ``plots`` into ``directory`` under a progress bar; a file that cannot be
    written (a full disk) is one line naming the folder, not a traceback halfway through."""
    with progress_bar("plots", len(plots.figures), "figure") as bar:
        try:
            index = plots.write(directory, bar.update)
        except OSError as err:
            raise UserError(_cannot_write(directory, err)) from None
    click.echo(f"wrote {len(plots.figures)} figures and {index}")


def _cannot_write(directory: str, err: OSError) -> DriverWomError:
    return DriverWomError(f"cannot write plots to {directory}: {err.strerror or err}")
