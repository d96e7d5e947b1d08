"""The fixed-rate loop's bookkeeping, counted in simulated time (never timed): skips after
stalls, the lateness histogram, the switch interval around sleeps, quiet windows. A few checks
on the real clock remain, with bounds that hold however loaded the machine is."""

from __future__ import annotations

import itertools
import math
import sys
import time
from collections.abc import Callable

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

STEP = 1e-6  # simulated time one clock read takes: what moves a spinning loop forward


class SimTime:
    """A clock that moves only when the loop reads it or sleeps, so a stall or a late wake-up is
    exactly as long as the test says. ``late[k]`` makes the sleep before tick ``k`` (from 0)
    overshoot by that much, as a busy scheduler would."""

    def __init__(self) -> None:
        self.now = 0.0
        self.late: dict[int, float] = {}
        self.ticks_seen = 0  # advanced by the tick wrapper below
        self.slept = False
        self.on_sleep: Callable[[float], None] = lambda seconds: None

    def clock(self) -> float:
        self.now += STEP
        return self.now

    def sleep(self, seconds: float) -> None:
        assert seconds > 0
        self.on_sleep(seconds)
        self.slept = True
        self.now += seconds + self.late.get(self.ticks_seen, 0.0)

    def advance(self, seconds: float) -> None:
        """A tick body that takes ``seconds``."""
        self.now += seconds

    def loop(
        self,
        tick: Callable[[float], object],
        period_s: float,
        spin_s: float = 120e-6,
        hold_gil: bool = True,
    ) -> FixedRateLoop:
        def counted(deadline: float) -> None:
            tick(deadline)
            self.ticks_seen += 1

        return FixedRateLoop(counted, period_s, spin_s, self.clock, hold_gil, self.sleep)


def test_a_stall_is_skipped_and_counted_not_run_back_to_back() -> None:
    sim = SimTime()
    starts: list[float] = []

    def tick(deadline: float) -> None:
        starts.append(deadline)
        if len(starts) == 50:
            sim.advance(0.030)  # a 30 ms stall in the 50th tick

    loop = sim.loop(tick, period_s=0.002, spin_s=0.0002)
    loop.run(duration_s=200.5 * 0.002)  # deadlines 1..200 of the run
    # the tick ending 30 ms after its deadline skips the 15 deadlines it overlapped, no more
    assert (loop.overruns, loop.missed, loop.ticks) == (1, 15, 185)
    gaps = [round((b - a) / 0.002, 6) for a, b in itertools.pairwise(starts)]
    assert gaps == [1.0] * 49 + [16.0] + [1.0] * 134  # on the grid, never two in one period
    assert round((starts[-1] - starts[0]) / 0.002) == loop.ticks - 1 + loop.missed


def test_on_the_real_clock_a_stall_is_skipped_and_deadlines_stay_on_the_grid() -> None:
    starts: list[float] = []

    def tick(deadline: float) -> None:
        starts.append(deadline)
        if len(starts) == 5:
            time.sleep(0.030)  # sleeps at least 30 ms, so at least 14 whole periods pass
        if len(starts) == 30:
            loop.stop()

    loop = FixedRateLoop(tick, period_s=0.002, spin_s=0.0002)
    loop.run(duration_s=30.0)  # the stop ends it; a loaded machine only skips more
    assert loop.ticks == 30 and loop.overruns >= 1 and loop.missed >= 14
    periods = [(b - a) / 0.002 for a, b in itertools.pairwise(starts)]
    assert all(p >= 1 - 1e-6 and abs(p - round(p)) < 1e-6 for p in periods)
    assert max(periods) >= 15 - 1e-6


def test_every_tick_lands_in_its_lateness_bin() -> None:
    sim = SimTime()
    spin = 100e-6
    # tick 3 wakes 12.5 us after its deadline, tick 7 20 ms after it (beyond the last bin)
    sim.late = {3: spin + 10.5e-6, 7: 0.020}

    def tick(deadline: float) -> None:
        sim.advance(40e-6)
        if loop.ticks == 19:
            loop.stop()

    loop = sim.loop(tick, period_s=0.001, spin_s=spin)
    loop.run()
    last = str(len(loop.hist) * BIN_US)
    assert loop.ticks == 20 and sum(loop.hist) == 20
    # a tick on time spins up to its deadline and starts within one clock read or two
    assert sparse_histogram(loop.hist) == {str(BIN_US): 18, str(3 * BIN_US): 1, last: 1}
    # the 20 ms late tick overlapped 19 later deadlines: skipped, not run back to back
    assert (loop.overruns, loop.missed) == (1, 19)
    stats = loop.stats()
    assert stats["p50_us"] == BIN_US and stats["max_us"] == pytest.approx(0.020e6 - 98, abs=0.2)
    assert stats["max_body_us"] == pytest.approx(41.0, abs=0.2)  # the body and the final read
    assert stats["missed_fraction"] == pytest.approx(19 / 39)


def test_stop_ends_the_run() -> None:
    sim = SimTime()
    calls: list[float] = []
    loop = sim.loop(lambda d: calls.append(d) if len(calls) < 5 else loop.stop(), period_s=0.001)
    loop.run()
    assert loop.ticks == 6  # five ticks append, the sixth asks to stop and is the last


def test_on_the_real_clock_every_tick_lands_in_the_histogram() -> None:
    loop = FixedRateLoop(lambda d: None, period_s=0.001)
    loop.run(duration_s=0.2)
    assert sum(loop.hist) == loop.ticks > 0
    stats = loop.stats()
    assert stats["ticks"] == loop.ticks and stats["p50_us"] >= BIN_US
    assert 0.0 < stats["cpu_share"] <= 1.0


def test_percentiles_from_histogram() -> None:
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


def test_bad_period_is_refused() -> None:
    with pytest.raises(ValueError):
        FixedRateLoop(lambda d: None, period_s=0.0)


def test_the_gil_is_held_through_the_tick_and_given_back_to_sleep() -> None:
    """A tick after a sleep runs with HOLD_SWITCH_INTERVAL_S, so no waiting thread can force a
    switch; a tick that had no time to sleep (the one before overran into the spin margin)
    never released the GIL, so it runs with the normal interval and lets the others have it.
    Every sleep, and the time after run() (even when a tick raises), has the normal one."""
    before = sys.getswitchinterval()
    sim = SimTime()
    at_sleep: list[float] = []
    sim.on_sleep = lambda seconds: at_sleep.append(sys.getswitchinterval())
    seen: list[tuple[bool, float]] = []

    def tick(deadline: float) -> None:
        seen.append((sim.slept, sys.getswitchinterval()))
        sim.slept = False
        if len(seen) % 4 == 0:
            sim.advance(0.00095)  # into the next tick's spin margin: no sleep before it

    loop = sim.loop(tick, period_s=0.001, spin_s=100e-6)
    loop.run(duration_s=0.0205)
    assert len(seen) == 20 and at_sleep and set(at_sleep) == {before}
    assert seen == [
        (True, HOLD_SWITCH_INTERVAL_S) if k % 4 != 0 or k == 0 else (False, before)
        for k in range(20)
    ]
    assert sys.getswitchinterval() == before

    def boom(deadline: float) -> None:
        raise RuntimeError("tick failed")

    with pytest.raises(RuntimeError):
        SimTime().loop(boom, period_s=0.001).run(duration_s=0.05)
    assert sys.getswitchinterval() == before
    plain: list[float] = []
    SimTime().loop(
        lambda d: plain.append(sys.getswitchinterval()), period_s=0.001, hold_gil=False
    ).run(duration_s=0.02)
    assert plain and set(plain) == {before}


def test_quiet_windows_lie_between_a_tick_and_the_next_wake_up() -> None:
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


def test_a_running_loops_quiet_windows_fall_inside_its_sleeps() -> None:
    """Asked while the loop is about to sleep, the window starts once the tick is surely over
    and ends a guard before the wake-up: a helper working in it never meets the spin."""
    sim = SimTime()
    windows: list[tuple[float, float, float, float]] = []

    def on_sleep(seconds: float) -> None:
        assert loop.next_deadline is not None
        windows.append((sim.now, sim.now + seconds, *loop.quiet_window(sim.now)))

    sim.on_sleep = on_sleep
    loop = sim.loop(lambda d: sim.advance(40e-6), period_s=0.001, spin_s=120e-6)
    loop.run(duration_s=0.0105)
    assert len(windows) == 10
    for asleep, wake, start, end in windows[1:]:  # the first sleep follows no tick
        assert asleep < start < end <= wake - QUIET_GUARD_S + 1e-9
        assert end - start == pytest.approx(0.001 - QUIET_AFTER_S - 120e-6 - QUIET_GUARD_S)
