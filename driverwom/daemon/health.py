"""What the daemon knows about itself, shared between the scan thread and everyone asking.

The scan thread writes (scans, errors, APs heard, the current zone); the status queryable
(a zenoh thread), the watchdog and the STATUS= line (main thread) read a snapshot. Writes are
a few attribute updates under one lock, cheap enough for every scan.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from typing import Any

from ..io.base import Listener
from ..scan import Scan
from ..scanner import ScanStats

log = logging.getLogger("driverwom.daemon")
LOGGED_ERRORS = 10  # then every 100th, so a broken writer cannot flood the journal
RECENT_SCANS = 50  # the "recent" rate is over this many scans (5 s at 10 Hz)


class Health:
    """Counters and last-seen facts of one daemon run."""

    def __init__(self) -> None:
        self.stats = ScanStats()  # filled by run_scan_loop itself
        self.started_wall = time.time()
        self.errors = 0
        self.last_error: str | None = None
        self.last_error_t: float | None = None
        self.zone: str | None = None
        self.published = 0  # positions put on the bus
        self.last_published_t: float | None = None  # scan timestamp of the last of those
        self._aps_seen: dict[str, float] = {}  # mac -> last RSSI heard, dBm
        self._recent: deque[float] = deque(maxlen=RECENT_SCANS)
        self._beat = time.monotonic()
        self._lock = threading.Lock()

    def beat(self) -> None:
        """The scan thread is making progress (a scan arrived, or a radio retry is under way)."""
        self._beat = time.monotonic()

    def seconds_since_beat(self) -> float:
        return time.monotonic() - self._beat

    def scan_seen(self, scan: Scan) -> None:
        with self._lock:
            for reading in scan.readings:
                self._aps_seen[reading.mac] = reading.rssi_dbm
            self._recent.append(scan.timestamp)
        self.beat()

    def position_published(self, t: float) -> None:
        """Count and stamp together, so a status reply pairs a count with the scan it ends at
        (that is how the tests prove a reconnected subscriber missed nothing)."""
        with self._lock:
            self.published += 1
            self.last_published_t = t

    def error(self, where: str, exc: BaseException) -> int:
        """Count an error; returns the count so callers can log the first few only."""
        with self._lock:
            self.errors += 1
            self.last_error = f"{where}: {type(exc).__name__}: {exc}"
            self.last_error_t = time.time()
            return self.errors

    def recent_rate_hz(self) -> float:
        with self._lock:
            if len(self._recent) < 2:
                return 0.0
            span = self._recent[-1] - self._recent[0]
            return (len(self._recent) - 1) / span if span > 0 else 0.0

    def snapshot(self) -> dict[str, Any]:
        """The counters as JSON-ready values (the config part is added by the service)."""
        with self._lock:
            aps = {mac: self._aps_seen[mac] for mac in sorted(self._aps_seen)}
            published, last_published_t = self.published, self.last_published_t
        return {
            "uptime_s": round(time.time() - self.started_wall, 3),
            "started": self.started_wall,
            "scans": self.stats.scans,
            "published": published,
            "last_published_t": last_published_t,
            "rate_hz": round(self.stats.rate_hz, 3),
            "rate_hz_recent": round(self.recent_rate_hz(), 3),
            "last_scan_t": self.stats.last_timestamp,
            "errors": self.errors,
            "last_error": self.last_error,
            "last_error_t": self.last_error_t,
            "aps_seen": list(aps),
            "last_rssi_dbm": aps,
            "zone": self.zone,
        }

    def summary(self) -> str:
        """One line for systemd's STATUS= (shown by ``systemctl status``)."""
        return (
            f"{self.stats.scans} scans, {self.recent_rate_hz():.1f} Hz, "
            f"{len(self._aps_seen)} APs seen, {self.errors} errors"
            + (f" (last: {self.last_error})" if self.last_error else "")
        )


def report_error(health: Health, where: str, exc: BaseException) -> None:
    """Count an error in ``health`` and log the first few (then every 100th)."""
    count = health.error(where, exc)
    if count <= LOGGED_ERRORS or count % 100 == 0:
        log.warning("error %d: %s", count, health.last_error)


class ScanSeen(Listener):
    """First in the scan loop's listeners: every scan reaches ``Health`` (the APs heard, the
    recent rate, the watchdog's beat) whatever the outputs after it do."""

    def __init__(self, health: Health) -> None:
        self.health = health

    def on_scan(self, scan: Scan) -> None:
        self.health.scan_seen(scan)
