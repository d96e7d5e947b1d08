"""SIGINT/SIGTERM as a ``threading.Event``: every long-running command stops the same way.

Signals only set the event; the command's own ``with`` blocks close files, sessions and motors
in order, so a SIGTERM from systemd ends a run as cleanly as ``--loops`` or ``--duration``.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def stop_on_signals(stop: threading.Event) -> Iterator[threading.Event]:
    """Turn SIGINT/SIGTERM into ``stop.set()`` for the duration of the block.

    A second SIGINT while stopping falls through to the default handler, so a wedged run can
    still be interrupted.
    """

    def handler(signum: int, frame: object) -> None:
        if stop.is_set() and signum == signal.SIGINT:
            raise KeyboardInterrupt
        stop.set()

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield stop
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
