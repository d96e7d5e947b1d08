"""The positioning daemon: scan loop -> engine -> Zenoh, supervised, all day, unattended.

Threads and who owns what:

* the **scan thread** runs the ordinary scan loop (``run_scan_loop``) with the chosen writers,
  the raw-scan publisher and the engine stage as listeners; the engine stage hands each
  estimate to the estimate listeners (the position publisher, the ``--positions`` file). A
  radio failure is counted, the radio reopened after a back-off, and the loop resumed, so a
  flaky interface is never fatal;
* the **main thread** only supervises: it sends READY/STATUS/WATCHDOG to systemd, and on
  SIGTERM (which only sets ``stop``) it closes everything in order -- STOPPING=1, scan thread
  joined, files closed, liveliness token withdrawn, session closed -- well within a second;
* zenoh's own threads answer the status queryable from a snapshot of ``Health``.

The watchdog is fed only while the scan thread shows progress (a scan, or a retry), so a
scan thread wedged in a driver call gets the service restarted by systemd.
"""

from __future__ import annotations

import logging
import os
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh

from .. import __version__, bus, payloads
from ..config import SiteConfig, load_config
from ..errors import DriverWomError
from ..io.base import Listener
from ..positioning.blas import one_blas_thread
from ..positioning.engine import Engine
from ..radios import open_radio, parse_device
from ..radios.base import DEFAULT_PERIOD_S, Radio
from ..runtime import Notifier
from ..scanner import run_scan_loop
from .estimates import EngineStage, EstimateListener, PositionFile
from .health import Health, ScanSeen, report_error
from .publisher import Guarded, PositionPublisher, ScanPublisher

log = logging.getLogger("driverwom.daemon")

STATUS_EVERY_S = 5.0  # STATUS= line refresh
RETRY_MIN_S, RETRY_MAX_S = 0.5, 10.0  # radio reopen back-off (below WatchdogSec, see module doc)
JOIN_TIMEOUT_S = 0.5  # SIGTERM -> exit must stay under a second


@dataclass(frozen=True)
class DaemonOptions:
    """Everything ``driverwom daemon`` was told, kept whole for the status reply."""

    config_path: str
    device: str
    robot: str
    zenoh_config: str | None = None
    listen: tuple[str, ...] = ()  # overrides the file's listen endpoints when given
    connect: tuple[str, ...] = ()  # overrides the file's connect endpoints when given
    period: float = DEFAULT_PERIOD_S
    mask: int = 0
    output: str | None = None
    positions: str | None = None  # JSON-lines file of the position payloads
    address: str | None = None
    port: int | None = None
    comment: str = ""
    engine: dict[str, str | None] = field(default_factory=dict)  # model/method/filter
    loops: int | None = None

    def zenoh_overrides(self) -> dict[str, Any]:
        return bus.endpoint_overrides(self.listen, self.connect)


def open_daemon_radio(options: DaemonOptions, site: SiteConfig) -> Radio:
    """Live nl80211 radios retry transient netlink errors themselves (``recover=True``)."""
    backend, _ = parse_device(options.device)
    extra = {"recover": True} if backend == "nl80211" else {}
    return open_radio(options.device, site, period=options.period, **extra)


def build_engine(site: SiteConfig, options: DaemonOptions) -> Engine:
    """An engine choice the engine refuses is a one-line user error, not a traceback."""
    chosen = options.engine
    one_blas_thread()  # for the daemon's lifetime
    try:
        return Engine(
            site,
            model=chosen.get("model"),
            method=chosen.get("method"),
            filter=chosen.get("filter"),
        )
    except ValueError as exc:
        raise DriverWomError(f"positioning engine: {exc}") from None


class Daemon:
    """One run of the service; ``run()`` returns the process exit code."""

    def __init__(
        self,
        options: DaemonOptions,
        notifier: Notifier | None = None,
        stop: threading.Event | None = None,
    ) -> None:
        self.options = options
        self.notifier = notifier or Notifier()
        self.stop = stop or threading.Event()
        self.health = Health()
        self.robot = bus.check_robot(options.robot)
        # fail fast, before any radio or file is touched, on a bad site or zenoh config
        self.site = load_config(options.config_path)
        self.zenoh_config = bus.load_zenoh_config(options.zenoh_config, options.zenoh_overrides())
        self.engine = build_engine(self.site, options)
        self.radio: Radio | None = None

    # -- status ------------------------------------------------------------------------------

    def radio_stats(self) -> dict[str, Any] | None:
        """The radio's own counters (nl80211: triggers, aborts, outages), if it keeps any."""
        as_dict = getattr(getattr(self.radio, "stats", None), "as_dict", None)
        return as_dict() if callable(as_dict) else None

    def status(self) -> dict[str, Any]:
        o = self.options
        health = self.health.snapshot()
        radio = self.radio_stats()
        if radio:  # one error count and last error for the whole service
            health["errors"] += radio.get("errors", 0)
            health["last_error"] = health["last_error"] or radio.get("last_error") or None
        return {
            **health,
            "pid": os.getpid(),
            "version": __version__,
            "radio": {"device": o.device, "stats": radio},
            "period_s": o.period,
            "engine": {
                "model": self.engine.model,
                "method": self.engine.method,
                "filter": self.engine.filter_name,
            },
            "config": {
                "path": str(Path(o.config_path).resolve()),
                "units": self.site.units,
                "aps": [
                    {"mac": ap.mac, "name": ap.name, "x": ap.x, "y": ap.y, "z": ap.z}
                    for ap in self.site.aps
                ],
            },
            "zenoh": {
                "config": str(Path(o.zenoh_config).resolve()) if o.zenoh_config else None,
                "listen": list(o.listen),
                "connect": list(o.connect),
            },
            "outputs": {"channels": o.mask, "output": o.output, "positions": o.positions},
            "keys": {
                "position": bus.position_key(self.robot),
                "scan": bus.scan_key(self.robot),
                "room": bus.room_key(self.robot),
                "alive": bus.alive_key(self.robot),
            },
        }

    def _on_query(self, query: zenoh.Query) -> None:
        try:
            query.reply(
                bus.status_key(self.robot),
                payloads.encode_status(self.robot, self.status()),
                encoding=bus.JSON,
            )
        except Exception as exc:  # a zenoh thread: never let it raise into zenoh
            report_error(self.health, "status query", exc)

    # -- scan thread -------------------------------------------------------------------------

    def _scan_thread(self, listeners: list[Listener]) -> None:
        backoff = RETRY_MIN_S
        try:
            while not self.stop.is_set():
                try:
                    if self.radio is None:
                        self.radio = open_daemon_radio(self.options, self.site)
                    scans_before = self.health.stats.scans
                    run_scan_loop(
                        self.radio,
                        listeners,
                        self.stop,
                        loops=self.options.loops,
                        stats=self.health.stats,
                    )
                    return  # stopped, loops done, or a replay ran out
                except Exception as exc:
                    report_error(self.health, "radio", exc)
                    if self.health.stats.scans > scans_before:
                        backoff = RETRY_MIN_S  # it worked for a while: retry soon
                    self._close_radio()
                    self.health.beat()  # retrying is progress, not a hang
                    self.stop.wait(backoff)
                    backoff = min(backoff * 2, RETRY_MAX_S)
        finally:
            self.stop.set()  # wakes the main thread when a replay ends

    def _close_radio(self) -> None:
        radio, self.radio = self.radio, None
        if radio is not None:
            try:
                radio.close()
            except Exception as exc:
                report_error(self.health, "radio close", exc)

    # -- main thread -------------------------------------------------------------------------

    def run(self) -> int:
        """Run until SIGTERM/SIGINT (which the caller turns into ``self.stop``) or the end of
        a replay. Errors before READY propagate as one-line DriverWomErrors."""
        from ..io.channels import open_writers

        o = self.options
        self.radio = open_daemon_radio(o, self.site)
        try:
            writers = (
                open_writers(
                    o.mask,
                    self.site,
                    output=o.output,
                    address=o.address,
                    port=o.port,
                    comment=o.comment,
                )
                if o.mask
                else []
            )
            guarded: list[Listener] = [Guarded(w, self.health, "writer") for w in writers]
            files: list[EstimateListener] = []
            try:
                if o.positions:
                    files.append(PositionFile(o.positions, self.robot))
                with bus.open_session_from(self.zenoh_config, o.zenoh_config) as session:
                    self._serve(session, guarded, files)
            finally:
                outputs: list[Listener | EstimateListener] = [*guarded, *files]
                for output in outputs:
                    output.close()  # files complete: the last row was flushed whole
        finally:
            self._close_radio()
            self.notifier.close()
        log.info("stopped: %s", self.health.summary())
        return 0

    def _serve(
        self, session: zenoh.Session, writers: list[Listener], files: list[EstimateListener]
    ) -> None:
        scans = ScanPublisher(session, self.robot)
        positions = PositionPublisher(session, self.robot, self.health)
        stage = EngineStage(self.engine, [positions, *files], self.health)
        listeners: list[Listener] = [
            ScanSeen(self.health),
            *writers,
            Guarded(scans, self.health, "scan publish"),
            stage,
        ]
        token = session.liveliness().declare_token(bus.alive_key(self.robot))
        queryable = session.declare_queryable(bus.status_key(self.robot), self._on_query)
        thread = threading.Thread(
            target=self._scan_thread, args=(listeners,), name="scan", daemon=True
        )
        try:
            thread.start()
            self.notifier.ready(f"publishing {bus.all_keys(self.robot)}")
            log.info("publishing %s from %s", bus.all_keys(self.robot), self.options.device)
            self._supervise()
        finally:
            self.notifier.stopping(self.health.summary())
            self.stop.set()
            thread.join(JOIN_TIMEOUT_S)
            if thread.is_alive():  # wedged in a driver call: closing the radio unblocks it
                self._close_radio()
                thread.join(JOIN_TIMEOUT_S)
            scans.close()
            positions.close()
            token.undeclare()
            queryable.undeclare()

    def _supervise(self) -> None:
        watchdog_s = self.notifier.watchdog_s
        interval = self.notifier.watchdog_interval
        tick = min(interval, STATUS_EVERY_S) if interval else STATUS_EVERY_S
        since_status = 0.0
        radio_errors = 0
        while not self.stop.wait(tick):
            errors = (self.radio_stats() or {}).get("errors", 0)
            if errors != radio_errors:  # a radio waiting out an outage retries: not a hang
                radio_errors = errors
                self.health.beat()
            if watchdog_s and self.health.seconds_since_beat() < watchdog_s:
                self.notifier.watchdog()
            since_status += tick
            if since_status >= STATUS_EVERY_S:
                since_status = 0.0
                self.notifier.status(self.health.summary())
