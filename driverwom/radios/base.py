"""What every radio backend is: a source of ``Scan`` objects, chosen by name on the command line.

Backends pace themselves: a live radio (nl80211, sim) delivers one scan per period on absolute
deadlines (``Pacer``); a replay delivers scans at their recorded pace. The scanner loop only
iterates ``Radio.scans()`` and hands each scan to the writers.
"""

from __future__ import annotations

import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Iterator

from ..config import SiteConfig
from ..scan import Scan

DEFAULT_PERIOD_S = 0.1  # 10 Hz, the report's scan rate (section 3.4.3)


class Radio(ABC):
    """A scan source. Subclasses set ``name`` and implement ``scans``."""

    name = "radio"

    def __init__(self, config: SiteConfig, period: float = DEFAULT_PERIOD_S) -> None:
        self.config = config
        self.period = period

    @abstractmethod
    def scans(self, stop: threading.Event) -> Iterator[Scan]:
        """Yield scans until ``stop`` is set or the source is exhausted."""

    def close(self) -> None:
        """Release sockets and files; safe to call twice."""

    def __enter__(self) -> Radio:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Pacer:
    """Absolute-deadline pacing: period k starts at t0 + k*period, never drifting.

    After a stall the missed deadlines are skipped (and counted in ``missed``) instead of being
    run back to back, so a 1 s hiccup costs 10 scans, not a burst of 10 stale ones.
    """

    def __init__(self, period: float, stop: threading.Event) -> None:
        self.period = period
        self.stop = stop
        self.next = time.monotonic()
        self.missed = 0

    def wait(self) -> bool:
        """Sleep until the next deadline; False if ``stop`` was set meanwhile."""
        now = time.monotonic()
        if now > self.next + self.period:
            skipped = int((now - self.next) // self.period)
            self.missed += skipped
            self.next += skipped * self.period
        delay = self.next - now
        self.next += self.period
        if delay > 0:
            return not self.stop.wait(delay)
        return not self.stop.is_set()
