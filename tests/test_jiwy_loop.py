"""The fixed-rate loop's bookkeeping, counted (never timed): skips after stalls, histogram."""

from __future__ import annotations

import itertools
import math
import sys
import time

import pytest

from driverwom.jiwy.loop import (
    BIN_US,
    HOLD_SWITCH_INTERVAL_S,
    QUIET_AFTER_S,
    QUIET_GUARD_S,
    FixedRateLoop,
    percentiles_us,
    sparse_histogram,
)


def test_a_stall_is_skipped_and_counted_not_run_back_to_back():
    starts: list[float] = []

    def tick(deadline: float) -> None:
        starts.append(deadline)
        if len(starts) == 50:
            time.sleep(0.030)  # a 30 ms stall in the 50th tick

    loop = FixedRateLoop(tick, period_s=0.002, spin_s=0.0002)
    loop.run(duration_s=0.4)
    assert loop.overruns >= 1
    assert loop.missed >= 14  # 30 ms / 2 ms periods skipped
    # Deadlines stay on the grid and no two ticks share a deadline or come closer than a period.
    gaps = [b - a for a, b in itertools.pairwise(starts)]
    assert min(gaps) == pytest.approx(0.002, abs=1e-9)
    assert all(round(g / 0.002) >= 1 for g in gaps)
    assert round((starts[-1] - starts[0]) / 0.002) == loop.ticks - 1 + loop.missed


def test_every_tick_lands_in_the_histogram():
    loop = FixedRateLoop(lambda d: None, period_s=0.001)
    loop.run(duration_s=0.2)
    assert sum(loop.hist) == loop.ticks > 0
    stats = loop.stats()
    assert stats["ticks"] == loop.ticks and stats["p50_us"] >= BIN_US
    assert 0.0 < stats["cpu_share"] <= 1.0


def test_stop_ends_the_run():
    calls = []
    loop = FixedRateLoop(lambda d: calls.append(d) if len(calls) < 5 else loop.stop(), 0.001)
    loop.run()
    assert 5 <= loop.ticks <= 6


def test_percentiles_from_histogram():
    loop = FixedRateLoop(lambda d: None)
    hist = loop.hist
    hist[0] = 900  # 900 ticks in the first bin
    hist[9] = 99  # 99 in the tenth
    hist[-1] = 1  # one beyond the last bin
    p50, p99, p999, p9999 = percentiles_us(hist, (0.5, 0.99, 0.999, 0.9999))
    assert (p50, p99, p999) == (BIN_US, 10 * BIN_US, 10 * BIN_US)
    assert p9999 == len(hist) * BIN_US
    assert sparse_histogram(hist) == {
        str(BIN_US): 900,
        str(10 * BIN_US): 99,
        str(len(hist) * BIN_US): 1,
    }
    assert percentiles_us(FixedRateLoop(lambda d: None).hist, (0.5,)) == (0.0,)


def test_bad_period_is_refused():
    with pytest.raises(ValueError):
        FixedRateLoop(lambda d: None, period_s=0.0)


def test_the_gil_is_held_through_the_tick_and_given_back_to_sleep():
    """While the loop spins and ticks a waiting thread cannot force a switch (the interval is
    HOLD_SWITCH_INTERVAL_S); before it sleeps, and after run() (even when a tick raises), the
    interval is what it was."""
    before = sys.getswitchinterval()
    seen: list[float] = []
    loop = FixedRateLoop(lambda d: seen.append(sys.getswitchinterval()), period_s=0.001)
    loop.run(duration_s=0.05)
    assert seen and set(seen) == {HOLD_SWITCH_INTERVAL_S}
    assert sys.getswitchinterval() == before

    def boom(deadline: float) -> None:
        raise RuntimeError("tick failed")

    with pytest.raises(RuntimeError):
        FixedRateLoop(boom, period_s=0.001).run(duration_s=0.05)
    assert sys.getswitchinterval() == before
    plain: list[float] = []
    FixedRateLoop(
        lambda d: plain.append(sys.getswitchinterval()), period_s=0.001, hold_gil=False
    ).run(duration_s=0.02)
    assert plain and set(plain) == {before}


def test_quiet_windows_lie_between_a_tick_and_the_next_wake_up():
    loop = FixedRateLoop(lambda d: None, period_s=0.001, spin_s=120e-6)
    assert loop.quiet_window(5.0) == (5.0, math.inf)  # not running: any time
    loop.next_deadline = 10.0  # waiting for the deadline at t = 10 s
    end = 10.0 - 120e-6 - QUIET_GUARD_S
    assert loop.quiet_window(9.9995) == (9.9995, pytest.approx(end))  # asleep now: go
    # too close to the wake-up, or the tick running: the stretch after this tick
    for now in (end, 10.0, 10.0 + 50e-6):
        start, stop = loop.quiet_window(now)
        assert start == pytest.approx(10.0 + QUIET_AFTER_S)
        assert stop == pytest.approx(end + 0.001)
    # the loop fell behind (a stall): the next window on the loop's grid
    start, stop = loop.quiet_window(10.0042)
    assert start == pytest.approx(10.004 + QUIET_AFTER_S)
    assert stop == pytest.approx(end + 0.005)
