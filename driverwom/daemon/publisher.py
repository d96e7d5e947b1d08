"""The daemon's listeners: scans in, positions out on the bus, failures counted not fatal.

``BusPublisher`` is one more ``Listener`` next to the file/UDP writers (python-can style), so
the daemon is the ordinary scan loop with this listener added. It runs on the scan thread:
every put uses congestion control DROP, so a slow or frozen subscriber costs samples, never a
late scan.
"""

from __future__ import annotations

import logging
from typing import Protocol

import zenoh

from .. import bus, payloads
from ..io.base import Listener
from ..scan import Scan
from .health import Health

log = logging.getLogger("driverwom.daemon")
LOGGED_ERRORS = 10  # then every 100th, so a broken writer cannot flood the journal


class PositionEngine(Protocol):
    def update(self, scan: Scan) -> payloads.PositionLike: ...


def report_error(health: Health, where: str, exc: BaseException) -> None:
    count = health.error(where, exc)
    if count <= LOGGED_ERRORS or count % 100 == 0:
        log.warning("error %d: %s", count, health.last_error)


class BusPublisher(Listener):
    """Publish each raw scan, its position estimate, and zone changes for one robot."""

    def __init__(
        self, session: zenoh.Session, robot: str, engine: PositionEngine, health: Health
    ) -> None:
        self.robot = robot
        self.engine = engine
        self.health = health
        self._scan = bus.declare_json_publisher(session, bus.scan_key(robot))
        self._position = bus.declare_json_publisher(session, bus.position_key(robot))
        self._room = bus.declare_json_publisher(session, bus.room_key(robot))
        self._zone: str | None = None
        self._closed = False

    def on_scan(self, scan: Scan) -> None:
        self.health.scan_seen(scan)
        if self._closed:
            return
        try:
            self._scan.put(payloads.encode_scan(self.robot, scan))
            estimate = self.engine.update(scan)
            self._position.put(payloads.encode_position(self.robot, estimate))
            self.health.position_published(scan.timestamp)
            if estimate.zone != self._zone:
                self._room.put(
                    payloads.encode_room(self.robot, scan.timestamp, estimate.zone, self._zone)
                )
                self._zone = self.health.zone = estimate.zone
        except Exception as exc:  # one bad scan (engine, encoding) must not end the service
            report_error(self.health, "publish", exc)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            for publisher in (self._scan, self._position, self._room):
                publisher.undeclare()


class Guarded(Listener):
    """A writer whose failures (disk full, unreachable UDP target) are counted, not raised."""

    def __init__(self, inner: Listener, health: Health, name: str) -> None:
        self.inner, self.health, self.name = inner, health, name

    def on_scan(self, scan: Scan) -> None:
        try:
            self.inner.on_scan(scan)
        except Exception as exc:
            report_error(self.health, self.name, exc)

    def close(self) -> None:
        try:
            self.inner.close()
        except Exception as exc:
            report_error(self.health, self.name, exc)
