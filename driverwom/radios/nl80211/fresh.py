"""Which cached BSS entries are new observations, and how old they are.

The kernel's scan cache keeps every BSS for ~30 s after its last frame, and a GET_SCAN dump
returns all of them every time. Read at 10 Hz, the same beacon would be reported ten times over
as if the AP had been heard ten times. Each entry therefore carries its observation time, and an
entry is reported only when that time moved since it was last reported.

* NL80211_BSS_LAST_SEEN_BOOTTIME (CLOCK_BOOTTIME ns, kernel >= 4.7) is exact: same value = same
  frame.
* NL80211_BSS_SEEN_MS_AGO is relative to the dump and counted in jiffies (1-10 ms), so the
  observation time recomputed from it wobbles by a few ms between dumps; a change within
  ``SEEN_MS_AGO_SLACK_NS`` is treated as the same frame. Two genuinely different frames of one
  AP are >= 100 ms apart (beacon interval) unless a scan's probe response follows a beacon
  closely, in which case both are in the same 100 ms period anyway.
"""

from __future__ import annotations

import time
from collections.abc import Iterable

from .decode import Bss

SEEN_MS_AGO_SLACK_NS = 12_000_000


def boottime_ns() -> int:
    """The clock NL80211_BSS_LAST_SEEN_BOOTTIME is on (counts through suspend)."""
    return time.clock_gettime_ns(time.CLOCK_BOOTTIME)


class FreshnessFilter:
    """Remembers each BSSID's last reported observation time (CLOCK_BOOTTIME ns)."""

    def __init__(self, first_max_age_ns: int) -> None:
        # On the first dump every entry is "new" to us, but a cache entry 20 s old is not a
        # reading of now: anything older than ``first_max_age_ns`` is remembered, not reported.
        self.first_max_age_ns = first_max_age_ns
        self.reported: dict[bytes, int] = {}
        self.primed = False

    def fresh(self, entries: Iterable[Bss], now_ns: int) -> list[tuple[Bss, int]]:
        """(entry, age ns) of each entry observed since it was last reported."""
        out = []
        first = not self.primed
        self.primed = True
        for bss in entries:
            if bss.last_seen_boottime_ns is not None:
                observed, slack = bss.last_seen_boottime_ns, 0
            elif bss.seen_ms_ago is not None:
                observed, slack = now_ns - bss.seen_ms_ago * 1_000_000, SEEN_MS_AGO_SLACK_NS
            else:
                continue  # no age at all: it cannot be told apart from a stale entry
            previous = self.reported.get(bss.bssid)
            if previous is not None and observed <= previous + slack:
                continue
            self.reported[bss.bssid] = observed
            age = max(0, now_ns - observed)
            if first and age > self.first_max_age_ns:
                continue
            out.append((bss, age))
        return out
