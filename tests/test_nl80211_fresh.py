"""FreshnessFilter: a cached BSS is reported once per observation, with its age."""

from __future__ import annotations

from driverwom.radios.nl80211.decode import Bss
from driverwom.radios.nl80211.fresh import SEEN_MS_AGO_SLACK_NS, FreshnessFilter, boottime_ns

MS = 1_000_000
A, B = bytes.fromhex("00070e15a490"), bytes.fromhex("00070e15a000")


def bss(bssid: bytes, seen_ms_ago: int | None = None, last_seen: int | None = None) -> Bss:
    return Bss(bssid, 2437, -6000, seen_ms_ago, last_seen, None, b"x")


def test_last_seen_boottime_is_exact() -> None:
    fresh = FreshnessFilter(first_max_age_ns=500 * MS)
    now = 10_000 * MS
    assert fresh.fresh([bss(A, 3, now - 3 * MS)], now) == [(bss(A, 3, now - 3 * MS), 3 * MS)]
    # same frame, read 100 ms later: not new, although SEEN_MS_AGO moved on
    assert fresh.fresh([bss(A, 103, now - 3 * MS)], now + 100 * MS) == []
    # one nanosecond later is another frame
    later = bss(A, 0, now - 3 * MS + 1)
    assert fresh.fresh([later], now + 100 * MS) == [(later, 100 * MS + 3 * MS - 1)]


def test_seen_ms_ago_wobble_within_slack_is_the_same_frame() -> None:
    fresh = FreshnessFilter(first_max_age_ns=500 * MS)
    now = 10_000 * MS
    assert len(fresh.fresh([bss(A, 20)], now)) == 1
    # 100 ms later the kernel says 118 ms ago (jiffies rounding): observed 2 ms "later", same frame
    assert fresh.fresh([bss(A, 118)], now + 100 * MS) == []
    # a beacon 100 ms after the first one is new
    assert [age for _, age in fresh.fresh([bss(A, 20)], now + 100 * MS)] == [20 * MS]
    assert SEEN_MS_AGO_SLACK_NS < 100 * MS  # below one beacon interval


def test_first_read_drops_old_cache_entries_but_remembers_them() -> None:
    fresh = FreshnessFilter(first_max_age_ns=500 * MS)
    now = 100_000 * MS
    old, recent = bss(A, 20_000), bss(B, 40)
    assert fresh.fresh([old, recent], now) == [(recent, 40 * MS)]
    assert fresh.fresh([bss(A, 20_100)], now + 100 * MS) == []  # still the old frame
    assert len(fresh.fresh([bss(A, 10)], now + 100 * MS)) == 1  # heard again: reported
    # the age limit applies to the first read only: later an old-but-new frame is reported
    assert len(fresh.fresh([bss(B, 900)], now + 2_000 * MS)) == 1


def test_entries_without_any_age_are_never_reported() -> None:
    assert FreshnessFilter(first_max_age_ns=500 * MS).fresh([bss(A)], 1_000 * MS) == []


def test_boottime_is_the_clock_the_kernel_stamps_with() -> None:
    first = boottime_ns()
    assert 0 < first <= boottime_ns()
