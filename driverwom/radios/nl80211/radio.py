"""A real WLAN interface as a 10 Hz scan source (nl80211 through pyroute2).

A full scan of every channel takes 1.5-4 s, so 10 scans per second cannot mean 10 full scans.
Instead the radio keeps short active scans, restricted to the configured APs' channels, running
back to back: the next one is triggered the moment the kernel's ``scan`` multicast group says
the last ended (NEW_SCAN_RESULTS / SCAN_ABORTED), not at the next period, so the radio is never
idle between scans. Rows still leave once per period: each reads the kernel's BSS cache with the
GET_SCAN dump (allowed without CAP_NET_ADMIN) through the raw decoder, keeps the configured APs
and reports only observations made since the last report (``fresh.py``). A row therefore holds
the APs whose channel was visited since the previous row; on real hardware a channel visit takes
longer than a period, so rows are partial (docs/kernel.md has the measured dwell and cycle).

A config without ``<Freq>`` costs one full scan first; the channels heard there are used from
then on, and any AP unheard for ``RESCAN_ALL_S`` triggers another full scan (it may have moved).

The constructor triggers the first scan, so that a radio that can never scan (interface down,
an access point's own interface: EOPNOTSUPP) fails there, in one line, before any output file
is created. At run time, EBUSY (someone else is scanning: their results land in the same cache),
SCAN_ABORTED and lost scans are counted and retried; EPERM switches to reading the cache only; a
downed or vanished interface, or one that cannot scan, raises ``RadioError``, or with
``recover=True`` (the daemon) is warned about and waited out.
"""

from __future__ import annotations

import errno
import logging
import math
import os
import socket
import threading
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass
from typing import Any

from pyroute2.netlink.exceptions import NetlinkError
from pyroute2.netlink.nl80211 import NL80211

from ...config import SiteConfig
from ...errors import RadioError
from ...scan import Reading, Scan
from ..base import DEFAULT_PERIOD_S, Pacer, Radio
from .decode import Bss, MalformedMessage
from .fresh import FreshnessFilter, boottime_ns
from .link import (
    CMD_NEW_SCAN_RESULTS,
    CMD_SCAN_ABORTED,
    REPLY_TIMEOUT_S,
    LinkTimeout,
    Nl80211Link,
    ScanEvent,
)

log = logging.getLogger(__name__)

DEVICE_GONE = {
    errno.ENETDOWN: "interface is down",
    errno.ENODEV: "device vanished (unplugged, or its driver unloaded)",
}
TRIGGER_DENIED = (errno.EPERM, errno.EACCES)
CANNOT_SCAN = {
    errno.EOPNOTSUPP: "this interface cannot scan (operation not supported: is it an access "
    "point's own interface?)",
}
RUN_TIME_ERRORS = (NetlinkError, LinkTimeout, MalformedMessage, OSError)


@dataclass
class Nl80211Stats:
    """Counters for the daemon's status; they only ever grow (except ``mode``)."""

    # scanning | dump-only (no CAP_NET_ADMIN) | down (recovering) | cannot-scan (EOPNOTSUPP)
    mode: str = "scanning"
    triggered: int = 0  # scans the kernel accepted
    completed: int = 0  # ... that ended with NEW_SCAN_RESULTS
    aborted: int = 0  # ... that ended with SCAN_ABORTED (retried)
    timeouts: int = 0  # ... that never reported back (retried)
    busy: int = 0  # triggers refused with EBUSY: another program's scan was running
    dumps: int = 0  # cache reads that succeeded
    errors: int = 0  # everything else that went wrong (netlink errors, outages, bad bytes)
    last_error: str = ""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


class _DeviceGone(Exception):
    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class Nl80211Radio(Radio):
    name = "nl80211"

    FULL_SCAN_TIMEOUT_S = 10.0  # all of 2.4 + 5 GHz incl. passive DFS channels: 1.5-4 s
    CHANNEL_TIMEOUT_S = 0.25  # per channel of a restricted scan (≈60 ms active, 110 ms passive)
    MIN_SCAN_TIMEOUT_S = 1.0
    RESCAN_ALL_S = 30.0  # an AP unheard this long may have changed channel
    RECOVER_WAIT_S = 1.0  # between reconnection attempts with recover=True
    CANNOT_SCAN_WARN_S = 10.0  # how often the daemon repeats that its radio cannot scan
    # channels per trigger: 0 = every configured channel in one scan, k = rotate k at a time.
    # All at once wins on the kernel harness (fewer per-scan overheads per channel visit).
    CHANNELS_PER_TRIGGER = 0
    REPLY_TIMEOUT_S = REPLY_TIMEOUT_S  # a kernel answers in microseconds: this means never

    def __init__(
        self,
        config: SiteConfig,
        ifname: str,
        period: float = DEFAULT_PERIOD_S,
        recover: bool = False,
        all_aps: bool = False,
    ) -> None:
        super().__init__(config, period)
        if not ifname:
            raise RadioError("nl80211: no interface name given (e.g. -w wlan0)")
        self.ifname = ifname
        self.recover = recover
        self.all_aps = all_aps
        self.stats = Nl80211Stats()
        self._wanted = None if all_aps else frozenset(_bssid(mac) for mac in config.macs())
        self._freq_mhz = {_bssid(ap.mac): round(ap.freq_hz / 1e6) for ap in config if ap.freq_hz}
        self._fresh = FreshnessFilter(first_max_age_ns=int(max(period, 0.5) * 1e9))
        self._started = time.monotonic()
        self._heard: dict[bytes, float] = {}  # monotonic time each wanted AP was last reported
        self._last_full_scan = -math.inf
        self._scan_deadline: float | None = None  # set while a scan of ours is running
        self._restrict = True  # False after the kernel refused our channel list (EINVAL)
        self._dump_only = False
        self._rotation = 0  # next channel index when CHANNELS_PER_TRIGGER rotates
        self._cannot_scan_warned = -math.inf
        self._link: Nl80211Link | None = None
        self._first: tuple[Nl80211Link, int] | None = None
        # fail now, in one line, if this can never work; else the first scan is under way
        link, ifindex = self._connect()
        try:
            self._maybe_trigger(link, ifindex, time.monotonic())
        except _DeviceGone as gone:
            link.close()
            if not recover:
                raise RadioError(f"{self.ifname}: {gone.reason}") from None
            self._outage(gone.reason)
        except BaseException:
            link.close()
            raise
        else:
            self._first = (link, ifindex)

    # -- sockets ---------------------------------------------------------------------------------

    def _new_socket(self) -> Any:
        """pyroute2's nl80211 socket; tests substitute one whose other end is a fake kernel."""
        return NL80211()

    def _open_link(self) -> Nl80211Link:
        try:
            sock = self._new_socket()
        except OSError as exc:
            raise RadioError(f"{self.ifname}: cannot open a netlink socket: {exc}") from None
        try:
            sock.asyncore.module_err_level = "debug"  # ENOENT is explained below, in one line
            sock.bind()
            sock.add_membership("scan")
            return Nl80211Link(sock, self.REPLY_TIMEOUT_S)
        except NetlinkError as exc:
            sock.close()
            if exc.code == errno.ENOENT:
                raise RadioError(
                    f"{self.ifname}: no nl80211 on this machine (no WLAN driver loaded)"
                ) from None
            raise RadioError(f"{self.ifname}: nl80211: {os.strerror(exc.code)}") from None
        except (OSError, KeyError) as exc:
            sock.close()
            raise RadioError(f"{self.ifname}: cannot set up nl80211: {exc!r}") from None
        except BaseException:
            sock.close()
            raise

    def _connect(self) -> tuple[Nl80211Link, int]:
        """An open link and the interface's current ifindex, or a one-line RadioError."""
        link = self._open_link()
        try:
            return link, self._find_ifindex(link)
        except BaseException:
            link.close()
            raise

    def _find_ifindex(self, link: Nl80211Link) -> int:
        try:
            wireless = link.interfaces()
        except RUN_TIME_ERRORS as exc:
            raise RadioError(f"{self.ifname}: cannot list wireless interfaces: {exc}") from None
        if self.ifname in wireless:
            return wireless[self.ifname]
        names = [name for _, name in socket.if_nameindex()]
        if self.ifname in names:
            others = ", ".join(sorted(wireless)) or "none here"
            raise RadioError(f"{self.ifname}: not a wireless interface (wireless: {others})")
        raise RadioError(f"{self.ifname}: no such network interface (have: {', '.join(names)})")

    def close(self) -> None:
        if self._first is not None:
            self._first[0].close()
            self._first = None
        if self._link is not None:
            self._link.close()
            self._link = None

    # -- the scan loop ---------------------------------------------------------------------------

    def scans(self, stop: threading.Event) -> Iterator[Scan]:
        pacer = Pacer(self.period, stop)
        while not stop.is_set():
            session = self._session(stop)
            if session is None:
                return
            link, ifindex = session
            self._link = link
            try:
                while self._link is link and self._idle(pacer, link, ifindex):  # close() ends it
                    yield self._one_scan(link, ifindex)
                return
            except _DeviceGone as gone:
                if not self.recover:
                    raise RadioError(f"{self.ifname}: {gone.reason}") from None
                self._outage(gone.reason)
            finally:
                self.close()
            if stop.wait(self.RECOVER_WAIT_S):
                return

    def _session(self, stop: threading.Event) -> tuple[Nl80211Link, int] | None:
        """Connect; with ``recover`` keep trying (once per RECOVER_WAIT_S) until ``stop``."""
        if self._first is not None:  # the constructor's link, its first scan running
            first, self._first = self._first, None
            return first
        while True:
            try:
                return self._connect()
            except RadioError as exc:
                if not self.recover:
                    raise
                self._outage(str(exc))
            if stop.wait(self.RECOVER_WAIT_S):
                return None

    def _outage(self, reason: str) -> None:
        if self.stats.mode != "down":
            log.warning("%s: %s; retrying every %g s", self.ifname, reason, self.RECOVER_WAIT_S)
        self.stats.mode = "down"
        self._error(reason)
        self._scan_deadline = None

    def _error(self, what: object) -> None:
        self.stats.errors += 1
        self.stats.last_error = str(what)

    def _idle(self, pacer: Pacer, link: Nl80211Link, ifindex: int) -> bool:
        """Wait for the next period, starting the next scan as soon as the kernel ends one."""
        while not self._dump_only:
            self._take_events(link, ifindex)
            self._maybe_trigger(link, ifindex, time.monotonic())
            remaining = pacer.next - time.monotonic()
            if remaining <= 0 or not link.wait_readable(remaining):
                break
        return pacer.wait()

    def _take_events(self, link: Nl80211Link, ifindex: int) -> None:
        try:
            for event in link.poll_events():
                self._on_event(event, ifindex)
        except RUN_TIME_ERRORS as exc:  # e.g. ENOBUFS: events were lost, the timeout covers it
            self._error(exc)

    def _one_scan(self, link: Nl80211Link, ifindex: int) -> Scan:
        now = time.monotonic()
        self._take_events(link, ifindex)
        try:
            entries = link.dump_scan(ifindex, self._wanted)
        except RUN_TIME_ERRORS as exc:
            self._check_gone(exc)
            self._error(exc)
            return Scan(time.time(), ())
        read_ns = boottime_ns()
        stamp = time.time()
        self.stats.dumps += 1
        if self.stats.mode == "down":
            self.stats.mode = "dump-only" if self._dump_only else "scanning"
            log.warning("%s: back, scanning again", self.ifname)
        if self._wanted is not None:
            self._learn_channels(entries)
        return Scan(stamp, self._readings(entries, read_ns, now))

    def _readings(self, entries: list[Bss], read_ns: int, now: float) -> tuple[Reading, ...]:
        readings = []
        for bss, age_ns in self._fresh.fresh(entries, read_ns):
            if bss.signal_mbm is None or bss.freq_mhz is None:
                continue  # a driver without dBm (SIGNAL_UNSPEC only) gives nothing to position on
            mhz = bss.freq_mhz
            readings.append(
                Reading(bss.mac, bss.signal_mbm / 100, mhz * 1_000_000, _ssid(bss), age_ns / 1e9)
            )
            self._heard[bss.bssid] = now
        return tuple(readings)

    def _on_event(self, event: ScanEvent, ifindex: int) -> None:
        if event.ifindex != ifindex or self._scan_deadline is None:
            return  # another interface's scan, or one we did not start
        if event.cmd == CMD_NEW_SCAN_RESULTS:
            self.stats.completed += 1
            self._scan_deadline = None
        elif event.cmd == CMD_SCAN_ABORTED:
            self.stats.aborted += 1
            self._scan_deadline = None

    def _maybe_trigger(self, link: Nl80211Link, ifindex: int, now: float) -> None:
        if self._scan_deadline is not None:
            if now < self._scan_deadline:
                return
            self.stats.timeouts += 1
            self._scan_deadline = None
        freqs = self._next_chunk(self._scan_freqs(now))
        try:
            link.trigger_scan(ifindex, freqs)
        except NetlinkError as exc:
            if exc.code == errno.EBUSY:
                self.stats.busy += 1
            elif exc.code in TRIGGER_DENIED:
                self._enter_dump_only()
            elif exc.code in CANNOT_SCAN:
                self._cannot_scan(CANNOT_SCAN[exc.code], now)
            elif exc.code == errno.EINVAL and freqs:
                log.warning(
                    "%s: the driver refused channels %s MHz; scanning all channels instead",
                    self.ifname,
                    ",".join(map(str, freqs)),
                )
                self._restrict = False
                self._error(exc)
            else:
                self._check_gone(exc)
                self._error(exc)
            return
        except (LinkTimeout, MalformedMessage, OSError) as exc:
            self._error(exc)
            return
        self.stats.triggered += 1
        if self.stats.mode == "cannot-scan":
            self.stats.mode = "scanning"
        if freqs is None:
            self._last_full_scan = now
            timeout = self.FULL_SCAN_TIMEOUT_S
        else:
            timeout = max(self.MIN_SCAN_TIMEOUT_S, self.CHANNEL_TIMEOUT_S * len(freqs))
        self._scan_deadline = now + timeout

    def _scan_freqs(self, now: float) -> list[int] | None:
        """The channels (MHz) to scan next; None = all of them."""
        if self._wanted is None or not self._restrict:
            return None
        known = sorted({self._freq_mhz[b] for b in self._wanted if b in self._freq_mhz})
        lost = any(
            b not in self._freq_mhz or now - self._heard.get(b, self._started) > self.RESCAN_ALL_S
            for b in self._wanted
        )
        if not known or (lost and now - self._last_full_scan > self.RESCAN_ALL_S):
            return None
        return known

    def _next_chunk(self, freqs: list[int] | None) -> list[int] | None:
        """The part of ``freqs`` this trigger scans (all of it unless CHANNELS_PER_TRIGGER)."""
        per = self.CHANNELS_PER_TRIGGER
        if not freqs or per <= 0 or per >= len(freqs):
            return freqs
        start = self._rotation % len(freqs)
        self._rotation = start + per
        return [freqs[(start + i) % len(freqs)] for i in range(per)]

    def _cannot_scan(self, reason: str, now: float) -> None:
        """A trigger the kernel will never accept: fatal in the CLI, a repeated warning else."""
        if not self.recover:
            raise RadioError(f"{self.ifname}: {reason}")
        self._error(reason)
        self.stats.mode = "cannot-scan"
        if now - self._cannot_scan_warned >= self.CANNOT_SCAN_WARN_S:
            self._cannot_scan_warned = now
            log.warning(
                "%s: %s; no readings until it can (retrying, this repeats every %g s)",
                self.ifname,
                reason,
                self.CANNOT_SCAN_WARN_S,
            )

    def _learn_channels(self, entries: list[Bss]) -> None:
        # stale cache entries are fine for this: an AP's channel is what the kernel last saw
        for bss in entries:
            if bss.freq_mhz:
                self._freq_mhz[bss.bssid] = bss.freq_mhz

    def _enter_dump_only(self) -> None:
        self._dump_only = True
        self.stats.mode = "dump-only"
        log.warning(
            "%s: no permission to trigger scans (needs CAP_NET_ADMIN); reading the kernel's "
            "scan cache only, which is fresh only while another program scans",
            self.ifname,
        )

    def _check_gone(self, exc: BaseException) -> None:
        if isinstance(exc, NetlinkError) and exc.code in DEVICE_GONE:
            raise _DeviceGone(DEVICE_GONE[exc.code])


def _bssid(mac: str) -> bytes:
    return bytes.fromhex(mac.replace(":", ""))


def _ssid(bss: Bss) -> str:
    if not bss.ssid or not bss.ssid.strip(b"\0"):
        return ""  # absent, or hidden (empty or all-zero SSID)
    return bss.ssid.decode("utf-8", "replace")
