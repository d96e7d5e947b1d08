"""Which APs to range next, and when: one peer-measurement request at a time, with back-off.

The radio thread asks ``due`` whenever it is between scans; a request goes out when none is in
flight, the last one started at least ``interval_s`` ago, and some AP is due. Up to
``max_peers`` due APs go in one request, taken round-robin so that a card that ranges fewer
peers at once than the site has FTM APs still visits them all.

An AP whose burst fails (refused, timed out, failed, or no result before the request ended) is
skipped for ``backoff_base_s``, doubled per further consecutive failure up to ``backoff_max_s``
(or longer, if a busy peer asked for it); one success clears it. A request the kernel never
completes is given up after ``timeout_s``. Nothing here waits: the scan loop stays in charge of
time, and the clock is the caller's (tests inject theirs).

An AP the kernel will not even start a measurement to (its channel refused: ``reject``) is
dropped while its channel stays the one refused, and tried again if the scans find it on
another. A refusal that names no peer, of a request to several, cannot say whose it is:
``isolate`` has each of those peers asked alone from then on, until the kernel accepts it
alone (the caller decides whose a lone peer's refusal is).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from .pmsr import STATUS_SUCCESS, FtmPeer, PeerResult


@dataclass
class ApRanging:
    """One FTM AP's record, for the stats and the back-off."""

    ranges: int = 0  # successful bursts
    failures: int = 0  # failed bursts, all told
    consecutive: int = 0  # failures since the last success: the back-off exponent
    next_try: float = 0.0  # not before this (the caller's clock)
    last_failure: str = ""
    refused_mhz: int | None = None  # the channel the kernel refused to range it on
    solo: bool = False  # to be asked alone: a refusal of a request with it named nobody


@dataclass
class RangingScheduler:
    bssids: list[bytes]  # the FTM APs, in config order
    max_peers: int
    interval_s: float
    timeout_s: float = 2.0
    backoff_base_s: float = 1.0
    backoff_max_s: float = 60.0
    aps: dict[bytes, ApRanging] = field(init=False)
    in_flight: dict[bytes, bool] | None = field(init=False, default=None)  # peer -> answered
    _deadline: float = field(init=False, default=0.0)
    _last_start: float = field(init=False, default=-1e300)
    _rotation: int = field(init=False, default=0)
    accepted: bool = field(init=False, default=False)  # the kernel started one of ours

    def __post_init__(self) -> None:
        self.aps = {bssid: ApRanging() for bssid in self.bssids}

    def due(self, now: float, freq_mhz: Mapping[bytes, int]) -> list[FtmPeer]:
        """The peers to measure now (empty: not now). An AP of unknown channel waits for it."""
        if self.in_flight is not None or now - self._last_start < self.interval_s:
            return []
        count = len(self.bssids)
        ready: list[tuple[int, FtmPeer]] = []  # (rotation step, peer) of each AP due now
        for step in range(count):
            bssid = self.bssids[(self._rotation + step) % count]
            ap, mhz = self.aps[bssid], freq_mhz.get(bssid)
            if ap.next_try <= now and mhz is not None and mhz != ap.refused_mhz:
                ready.append((step, FtmPeer(bssid, mhz)))
        alone = [(step, peer) for step, peer in ready if self.aps[peer.bssid].solo][:1]
        chosen = alone or ready[: self.max_peers]
        if alone or len(chosen) == self.max_peers:
            self._rotation = (self._rotation + chosen[-1][0] + 1) % count
        return [peer for _step, peer in chosen]

    def started(self, now: float, peers: list[FtmPeer]) -> None:
        self.in_flight = {peer.bssid: False for peer in peers}
        self._deadline = now + self.timeout_s
        self._last_start = now
        self.accepted = True
        for peer in peers:  # accepted on this channel: a refusal on another is history
            self.aps[peer.bssid].refused_mhz = None
        if len(peers) == 1:
            self.aps[peers[0].bssid].solo = False

    def refused(self, now: float) -> None:
        """The kernel would not start it (busy): try again after an interval."""
        self._last_start = now

    def reject(self, now: float, peer: FtmPeer, why: str) -> None:
        """The kernel refused to range to ``peer`` on its channel: drop it while it stays."""
        ap = self.aps[peer.bssid]
        ap.refused_mhz = peer.freq_mhz
        ap.solo = False
        ap.last_failure = why
        self._last_start = now

    def isolate(self, now: float, peers: list[FtmPeer]) -> None:
        """A refusal of ``peers`` named none of them: ask each alone from now on."""
        for peer in peers:
            self.aps[peer.bssid].solo = True
        self._last_start = now

    def result(self, now: float, result: PeerResult) -> bool:
        """Book one peer's result; True if it is a range to report."""
        ap = self.aps.get(result.bssid)
        if ap is None:
            return False  # not an AP we asked for (another program's request on this socket?)
        # any result answers the peer: iwlwifi leaves FINAL clear on every one of them
        if self.in_flight is not None and result.bssid in self.in_flight:
            self.in_flight[result.bssid] = True
        if result.status == STATUS_SUCCESS and result.range is not None:
            ap.ranges += 1
            ap.consecutive = 0
            ap.next_try = 0.0
            return True
        self._failed(ap, now, result.why, result.busy_retry_s)
        return False

    def complete(self, now: float) -> None:
        """The request ended: peers it never answered count as failed."""
        if self.in_flight is None:
            return
        for bssid, answered in self.in_flight.items():
            if not answered:
                self._failed(self.aps[bssid], now, "no result", None)
        self.in_flight = None

    def expired(self, now: float) -> bool:
        """True (once) if the request in flight has run past its deadline; it is then over."""
        if self.in_flight is None or now < self._deadline:
            return False
        self.complete(now)
        return True

    def abandon(self) -> None:
        """The socket the request was made on closed: the kernel dropped it."""
        self.in_flight = None

    def _failed(self, ap: ApRanging, now: float, why: str, retry_s: int | None) -> None:
        ap.failures += 1
        ap.consecutive += 1
        ap.last_failure = why
        wait = min(self.backoff_max_s, self.backoff_base_s * 2 ** min(ap.consecutive - 1, 32))
        ap.next_try = now + max(wait, retry_s or 0)
