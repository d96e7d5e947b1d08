"""Reading a small file (a site config, a Zenoh config) without trusting what the name points at.

A config named on the command line may be a device (/dev/zero), a FIFO or a huge file given
by mistake; reading it whole would exhaust memory before any check could say so. Every config
reader goes through ``read_bounded`` instead of ``open().read()``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path


def read_bounded(path: str | Path, limit: int, fail: Callable[[str], Exception]) -> bytes:
    """The whole of ``path``, holding at most ``limit`` + 1 bytes in memory.

    Past ``limit`` bytes the file is refused with ``fail(problem)`` (the caller's one-line
    error: ``ConfigError``, ``BusError``); an unreadable file raises ``fail(strerror)`` too. A
    FIFO is read like a file (a shell's ``<(...)``), so its writer decides when it ends.
    """
    try:
        with open(path, "rb") as source:
            data = source.read(limit + 1)
    except OSError as err:
        raise fail(err.strerror or str(err)) from None
    if len(data) > limit:
        raise fail(f"larger than {limit} bytes: not a config file")
    return data
