"""The fixed-rate loop's bookkeeping, counted (never timed): skips after stalls, histogram."""

from __future__ import annotations

import itertools
import time

import pytest

from driverwom.jiwy.loop import BIN_US, FixedRateLoop, percentiles_us, sparse_histogram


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
    assert sparse_histogram(hist) == {str(BIN_US): 900, str(10 * BIN_US): 99,
                                      str(len(hist) * BIN_US): 1}
    assert percentiles_us(FixedRateLoop(lambda d: None).hist, (0.5,)) == (0.0,)


def test_bad_period_is_refused():
    with pytest.raises(ValueError):
        FixedRateLoop(lambda d: None, period_s=0.0)
