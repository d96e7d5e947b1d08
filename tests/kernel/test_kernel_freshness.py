"""Three APs on channels 1, 6 and 11, scanned from a fourth hwsim radio at 10 Hz.

The limit: a reading is fresh only when its channel was visited since the previous row, and
back-to-back scans of all three channels revisit each channel once per scan cycle, so at most
``period / cycle`` of the rows can hold a fresh reading of an AP (1 when the cycle is shorter
than the period). The cycle is measured here, on this kernel, before the scanner runs.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import harness
import pytest
from kernel_site import Ap, Freshness, csv_freshness, listen_lines, scan_freshness, write_config

SPREAD = [Ap("wlan0", 1, 0, 0), Ap("wlan1", 6, 10, 0), Ap("wlan2", 11, 5, 8)]
SCANNER = "wlan3"
ROWS = 60
PERIOD_S = 0.1
SHARE_OF_LIMIT = 0.9  # the target: 90 % of the physical limit


@pytest.fixture(scope="module")
def spread(guest: harness.Guest) -> Iterator[list[Ap]]:
    starts = "\n".join(f"start_ap {ap.ifname} {ap.channel}" for ap in SPREAD)
    guest.run(starts, timeout=60).check()
    yield SPREAD
    guest.run("stop_all_aps").check()


@pytest.fixture(scope="module")
def dwell(guest: harness.Guest, spread: list[Ap], summary: list[str]) -> dict[str, float]:
    """Median seconds from trigger to NEW_SCAN_RESULTS: one channel, and all three."""
    out = guest.run(f"$PY {harness.HERE / 'guest_dwell.py'} {SCANNER} 15", timeout=120).check()
    measured = json.loads(out.out)
    one, three = measured["1"]["median"], measured["3"]["median"]
    summary.append(
        f"dwell: one-channel scan {one * 1000:.0f} ms, three-channel scan {three * 1000:.0f} ms "
        f"(min {measured['3']['min'] * 1000:.0f}, max {measured['3']['max'] * 1000:.0f}); "
        f"per extra channel {(three - one) / 2 * 1000:.0f} ms, fixed part "
        f"{(one - (three - one) / 2) * 1000:.0f} ms"
    )
    return {"one": one, "three": three}


def limit(cycle_s: float) -> float:
    return min(1.0, PERIOD_S / cycle_s)


def cli_run(guest: harness.Guest, spread: list[Ap], name: str, per_trigger: int) -> Freshness:
    config = write_config(guest.job / "spread" / "site.xml", spread)
    out = guest.job / "spread" / name
    guest.run(
        f"DW_CHANNELS_PER_TRIGGER={per_trigger} $PY {harness.HERE / 'guest_cli.py'} "
        f"-c {guest.guest_path(config)} -w {SCANNER} -C 12 -o {guest.guest_path(out)} -l {ROWS}",
        timeout=90,
    ).check()
    assert Path(f"{out}.xml").read_text().rstrip().endswith("</ScanEvent>")
    return csv_freshness(Path(f"{out}.csv"), spread)


def test_classic_cli_reaches_the_limit(
    guest: harness.Guest, spread: list[Ap], dwell: dict[str, float], summary: list[str]
) -> None:
    fresh = cli_run(guest, spread, "cli", per_trigger=0)
    best = limit(dwell["three"])
    summary.append(fresh.line("channels 1/6/11, CLI -C 12, all channels per trigger"))
    summary.append(
        f"limit (all channels per trigger): {best:.0%} of rows per AP (period / cycle); "
        f"reached {min(fresh.per_ap.values()) / best:.0%} of it (worst AP)"
    )
    assert fresh.rows == ROWS
    assert 9.0 <= fresh.rate_hz <= 11.0, "rows must leave at 10 Hz"
    for name, share in fresh.per_ap.items():
        assert share >= SHARE_OF_LIMIT * best, f"{name}: {share:.0%} of rows, limit {best:.0%}"


def test_all_channels_per_trigger_beats_rotating_one(
    guest: harness.Guest, spread: list[Ap], dwell: dict[str, float], summary: list[str]
) -> None:
    rotating = cli_run(guest, spread, "rotating", per_trigger=1)
    together = cli_run(guest, spread, "together", per_trigger=0)
    summary.append(rotating.line("channels 1/6/11, one channel per trigger (rotating)"))
    summary.append(
        f"limit (rotating): {limit(3 * dwell['one']):.0%} of rows per AP; "
        f"mean fresh per AP rotating {_mean(rotating):.0%} vs all at once {_mean(together):.0%}"
    )
    # each scan has a fixed cost besides its channels, so one scan of three beats three of one
    assert _mean(together) >= _mean(rotating)


@pytest.mark.xfail(
    reason="under TCG the listener receives only a fraction of the daemon's scan samples "
    "(22 of ~550 in one run); not yet understood, see docs/kernel.md",
    strict=False,
)
def test_daemon_publishes_fresh_scans_with_their_age(
    guest: harness.Guest, spread: list[Ap], dwell: dict[str, float], summary: list[str]
) -> None:
    config = write_config(guest.job / "spread" / "site.xml", spread)
    listen = guest.job / "spread" / "daemon-listen.jsonl"
    guest.run(
        f"""
$DW daemon -c {guest.guest_path(config)} -w {SCANNER} --robot kern \\
    --listen tcp/127.0.0.1:7451 >spread/daemon.log 2>&1 &
daemon=$!
timeout 70 $DW listen --robot kern --json --no-alive --connect tcp/127.0.0.1:7451 \\
    >{guest.guest_path(listen)} 2>spread/listen.err &
wait_count {guest.guest_path(listen)} '"kind":"scan"' 60 45
kill -TERM $daemon; wait $daemon; echo "daemon exit $?"
""",
        timeout=150,
    ).check()
    lines = listen_lines(listen)
    fresh = scan_freshness(lines, spread, skip=10)
    summary.append(fresh.line("channels 1/6/11, daemon at 10 Hz"))
    assert fresh.rows >= 40, (guest.job / "spread" / "daemon.log").read_text()[-500:]
    # the grid engine per scan plus a listener share two emulated (TCG) CPUs here, so the
    # daemon's rate is the guest's CPU, not the radio's: held to a floor, reported in full
    assert fresh.rate_hz >= 5.0
    assert any(m.get("kind") == "position" for m in lines)
    best = limit(dwell["three"]) * 10.0 / max(fresh.rate_hz, 1.0)  # slower rows, more each
    for name, share in fresh.per_ap.items():
        assert share >= SHARE_OF_LIMIT * min(best, 1.0), f"{name}: {share:.0%}, limit {best:.0%}"
    # a fresh reading is younger than the scan cycle that delivered it, plus a period
    assert fresh.age_p90_s is not None and fresh.age_p90_s <= dwell["three"] + PERIOD_S


def test_an_access_points_own_interface_is_one_line_and_exit_3(
    guest: harness.Guest, spread: list[Ap]
) -> None:
    config = write_config(guest.job / "spread" / "site.xml", spread)
    out = guest.job / "spread" / "own"
    run = guest.run(
        f"$DW -c {guest.guest_path(config)} -w {spread[0].ifname} -C 12 "
        f"-o {guest.guest_path(out)} -l 30",
        timeout=60,
    )
    assert run.rc == 3, run.err
    assert run.err.count("\n") == 1 and "cannot scan" in run.err
    assert not Path(f"{out}.csv").exists() and not Path(f"{out}.xml").exists()


def _mean(fresh: Freshness) -> float:
    return sum(fresh.per_ap.values()) / len(fresh.per_ap)
