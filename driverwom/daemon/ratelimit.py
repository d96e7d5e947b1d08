"""A token bucket for the status queryable, so one peer's query flood cannot take the GIL and
the CPU from the scan thread: positions keep flowing, the excess queries are dropped and
counted.

The check is called from zenoh's threads for every query, so it must cost far less than the
reply it saves: a lock, a clock read and two additions.
"""

from __future__ import annotations

import threading
import time


class TokenBucket:
    """At most ``rate`` admissions per second on average, ``burst`` at once after a quiet spell."""

    def __init__(self, rate: float, burst: float) -> None:
        if not (rate > 0 and burst >= 1):
            raise ValueError(f"token bucket needs rate > 0 and burst >= 1, got {rate}, {burst}")
        self.rate, self.burst = rate, burst
        self.admitted = 0
        self.refused = 0
        self._tokens = burst
        self._last = time.monotonic()
        self._lock = threading.Lock()

    def admit(self) -> bool:
        with self._lock:
            now = time.monotonic()
            self._tokens = min(self.burst, self._tokens + (now - self._last) * self.rate)
            self._last = now
            if self._tokens >= 1:
                self._tokens -= 1
                self.admitted += 1
                return True
            self.refused += 1
            return False

    def counts(self) -> dict[str, float]:
        """What the status reply says about it."""
        with self._lock:
            return {
                "answered": self.admitted,
                "refused": self.refused,
                "limit_per_s": self.rate,
                "burst": self.burst,
            }
