"""The fixed-rate loop: absolute deadlines, sleep-then-spin wake-up, skipped overruns.

Relative sleeps drift, and plain absolute sleeps wake late by the scheduler's timer slack, so
the loop sleeps until shortly before the deadline and spins the rest (docs/jiwy.md measures
both against cyclictest). After a stall the loop skips to the next future deadline and counts
what it skipped: running missed ticks back to back would feed the motors a burst of stale
commands.

Everything the loop touches per tick is preallocated or a plain float; the lateness histogram is
an ``array('l')`` of fixed-width bins that the non-real-time service thread reads (a torn read of
one bin is harmless for statistics).

From its wake-up to the end of the tick the loop holds the GIL against the other threads
(``hold_gil``): CPython makes a thread that wants the GIL wait one switch interval and then
forces the holder to drop it, so the service thread waking during the spin would take the GIL
for a switch interval right before the deadline. The loop raises the switch interval
for that window (a thread waiting meanwhile gets the GIL when the loop next sleeps) and puts it
back before it sleeps, when the GIL is released anyway.

The clock and the sleep are parameters so that the bookkeeping (ticks, skips, histogram, quiet
windows, switch interval) can be checked in simulated time, where a stall is exactly as long as
the test says, whatever else the machine is doing.
"""

from __future__ import annotations

import bisect
import itertools
import math
import sys
import threading
import time
from array import array
from collections.abc import Callable

BIN_US = 5  # lateness histogram bin width
MAX_US = 10_000  # last bin collects everything later than this
HOLD_SWITCH_INTERVAL_S = 1.0  # while the loop spins and ticks: longer than either
QUIET_AFTER_S = 250e-6  # a tick is over this long after its deadline (a margin over the bodies)
QUIET_GUARD_S = 100e-6  # helpers stop starting work this long before the loop wakes


class FixedRateLoop:
    """Calls ``tick(deadline)`` once per period until ``stop()`` or ``duration`` runs out.

    ``deadline`` is the ideal start time of the tick on ``clock`` (CLOCK_MONOTONIC): the cycle
    uses it as "now", so its arithmetic sees a perfect 1 ms grid even when the wake-up jitters.
    """

    def __init__(
        self,
        tick: Callable[[float], object],
        period_s: float = 0.001,
        spin_s: float = 120e-6,
        clock: Callable[[], float] = time.perf_counter,
        hold_gil: bool = True,
        sleep: Callable[[float], object] = time.sleep,
    ) -> None:
        if period_s <= 0 or spin_s < 0:
            raise ValueError("period must be positive and spin non-negative")
        self.tick = tick
        self.period = period_s
        self.spin = min(spin_s, period_s)
        self.clock = clock
        self.sleep = sleep
        self.hold_gil = hold_gil
        self.hist = array("l", bytes(8 * (MAX_US // BIN_US + 1)))
        self.ticks = 0  # ticks run
        self.missed = 0  # deadlines skipped after an overrun
        self.overruns = 0  # ticks whose end passed the next deadline
        self.max_lateness_s = 0.0
        self.max_body_s = 0.0
        self.next_deadline: float | None = None  # the deadline being waited for, while running
        self._cpu_clock: int | None = None  # the loop thread's CPU-time clock, once running
        self._cpu0 = 0.0
        self._start = 0.0
        self._finished: tuple[float, float] | None = None  # (cpu_s, wall_s) after run()
        self.stop_event = threading.Event()

    def stop(self) -> None:
        """Ask the loop to finish after the current tick; safe from a signal handler."""
        self.stop_event.set()

    def run(self, duration_s: float | None = None, stop: threading.Event | None = None) -> None:
        """Run for ``duration_s`` (None: forever) or until ``stop`` (default: ``stop_event``)
        is set."""
        stopped = (stop or self.stop_event).is_set
        released = sys.getswitchinterval()  # what the other threads get while the loop sleeps
        held = max(HOLD_SWITCH_INTERVAL_S, released) if self.hold_gil else released
        self._finished = None
        self._cpu_clock = time.pthread_getcpuclockid(threading.get_ident())
        self._cpu0 = time.clock_gettime(self._cpu_clock)
        start = self._start = self.clock()
        end = start + duration_s if duration_s is not None else math.inf
        try:
            self._run(start + self.period, end, stopped, released, held)
        finally:
            self.next_deadline = None
            sys.setswitchinterval(released)
            self._finished = self._cpu_and_wall()

    def quiet_window(self, now: float) -> tuple[float, float]:
        """(start, end) on ``clock`` of the next stretch in which the loop sleeps, for threads
        that need the GIL (see ``ServiceThread``): from ``QUIET_AFTER_S`` after one deadline
        to ``QUIET_GUARD_S`` before the wake-up for the next. ``(now, inf)`` while the loop
        is not running."""
        deadline = self.next_deadline
        if deadline is None:
            return now, math.inf
        end = deadline - self.spin - QUIET_GUARD_S
        if now >= end:  # too late for this one (or the tick is running): the next window
            deadline += self.period * (1 + int((now - end) // self.period))
            end = deadline - self.spin - QUIET_GUARD_S
        return max(now, deadline - self.period + QUIET_AFTER_S), end

    def _run(
        self, deadline: float, end: float, stopped: Callable[[], bool], released: float, held: float
    ) -> None:
        period, spin, clock, tick = self.period, self.spin, self.clock, self.tick
        hist, last_bin, per_bin = self.hist, len(self.hist) - 1, 1e6 / BIN_US
        sleep, set_switch = self.sleep, sys.setswitchinterval
        while deadline <= end and not stopped():
            self.next_deadline = deadline
            wait = deadline - clock() - spin
            if wait > 0:
                set_switch(released)
                sleep(wait)
                set_switch(held)
            else:  # no sleep, so no GIL release this tick: the others may force a switch
                set_switch(released)
            while clock() < deadline:
                pass
            late = clock() - deadline
            b = int(late * per_bin)
            hist[b if b < last_bin else last_bin] += 1
            if late > self.max_lateness_s:
                self.max_lateness_s = late
            tick(deadline)
            self.ticks += 1
            done = clock()
            if done - deadline - late > self.max_body_s:
                self.max_body_s = done - deadline - late
            deadline += period
            if done >= deadline:
                skipped = int((done - deadline) // period) + 1
                self.overruns += 1
                self.missed += skipped
                deadline += skipped * period

    def _cpu_and_wall(self) -> tuple[float, float]:
        if self._finished is not None:
            return self._finished
        if self._cpu_clock is None:
            return 0.0, 0.0
        cpu = time.clock_gettime(self._cpu_clock) - self._cpu0
        return cpu, self.clock() - self._start

    def stats(self) -> dict[str, float | int]:
        """Timing summary (read from any thread; percentiles are bin upper edges, µs)."""
        total = self.ticks + self.missed
        cpu, wall = self._cpu_and_wall()
        p50, p99, p999 = percentiles_us(self.hist, (0.50, 0.99, 0.999))
        return {
            "ticks": self.ticks,
            "missed": self.missed,
            "overruns": self.overruns,
            "missed_fraction": self.missed / total if total else 0.0,
            "p50_us": p50,
            "p99_us": p99,
            "p999_us": p999,
            "max_us": round(self.max_lateness_s * 1e6, 1),
            "max_body_us": round(self.max_body_s * 1e6, 1),
            "cpu_share": round(cpu / wall, 4) if wall > 0 else 0.0,
            "run_s": round(wall, 3),
        }


def percentiles_us(hist: array, qs: tuple[float, ...]) -> tuple[float, ...]:
    """Upper edges of the bins holding each quantile: bounds the true values do not exceed.

    C-level accumulate and bisect, so the service thread holds the GIL for microseconds, not
    for a Python walk over two thousand bins.
    """
    cumulative = list(itertools.accumulate(hist.tolist()))
    total = cumulative[-1]
    if total == 0:
        return tuple(0.0 for _ in qs)
    return tuple(float((bisect.bisect_left(cumulative, q * total) + 1) * BIN_US) for q in qs)


def sparse_histogram(hist: array) -> dict[str, int]:
    """Non-empty bins as ``{"<upper edge µs>": count}``, compact enough for the status message."""
    return {str((i + 1) * BIN_US): n for i, n in enumerate(hist.tolist()) if n}
