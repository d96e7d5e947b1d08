"""The daemon's output files may not be its inputs: a ``-o``, ``--positions`` (or ``--mcap``)
naming the site config, its radio map, the Zenoh config or the replayed recording would
truncate it at start, as the scanner's own ``-o`` would; refused in one line (exit 2) first."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

from ..config import SiteConfig
from ..io.base import refuse_overwrite
from ..io.channels import recording_outputs
from ..io.rtt import rtt_path
from ..radios import parse_device

if TYPE_CHECKING:
    from .service import DaemonOptions


def refuse_clobbering(
    options: DaemonOptions, site: SiteConfig, more_outputs: Iterable[str | Path | None] = ()
) -> None:
    """Raise ``OverwriteError`` when an output of ``options`` (plus ``more_outputs``, the
    outputs other stages add) is one of the files the daemon reads."""
    backend, arg = parse_device(options.device)
    inputs: list[str | Path | None] = [options.config_path, site.radio_map, options.zenoh_config]
    if backend == "replay":
        inputs += [arg, rtt_path(arg) if arg else None]
    outputs = [options.positions, *more_outputs]
    if options.mask:
        outputs.extend(recording_outputs(options.mask, options.output))
    refuse_overwrite([p for p in outputs if p], [p for p in inputs if p])
