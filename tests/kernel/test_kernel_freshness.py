"""Three APs on channels 1, 6 and 11, scanned from a fourth hwsim radio at 10 Hz.

The limit: a reading is fresh only when its channel was visited since the previous row, and
back-to-back scans of all three channels revisit each channel once per scan cycle, so at most
``period / cycle`` of the rows can hold a fresh reading of an AP (1 when the cycle is shorter
than the period). The cycle is measured here, on this kernel, before the scanner runs.
"""

from __future__ import annotations

import itertools
import json
import re
from collections.abc import Iterator
from pathlib import Path

import harness
import pytest
from kernel_site import (
    Ap,
    Freshness,
    csv_freshness,
    listen_lines,
    scan_freshness,
    scans_freshness,
    while_listening,
    write_config,
)

SPREAD = [Ap("wlan0", 1, 0, 0), Ap("wlan1", 6, 10, 0), Ap("wlan2", 11, 5, 8)]
SCANNER = "wlan3"
ROWS = 100  # 10 s: a host that stalls the guest for a moment costs a visit, not 2 % of them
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


@pytest.fixture(scope="module")
def cli(guest: harness.Guest, spread: list[Ap]) -> dict[str, Freshness]:
    """The classic CLI (-C 12) with all channels per trigger, then rotating one channel per
    trigger: one guest job, back to back, so both meet the same host load."""
    config = write_config(guest.job / "spread" / "site.xml", spread)
    runs = {"together": 0, "rotating": 1}
    outs = {name: guest.job / "spread" / name for name in runs}
    guest.run(
        "\n".join(
            f"DW_CHANNELS_PER_TRIGGER={per} $PY {harness.HERE / 'guest_cli.py'} "
            f"-c {guest.guest_path(config)} -w {SCANNER} -C 12 "
            f"-o {guest.guest_path(outs[name])} -l {ROWS} || exit 1"
            for name, per in runs.items()
        ),
        timeout=150,
    ).check()
    for out in outs.values():
        assert Path(f"{out}.xml").read_text().rstrip().endswith("</ScanEvent>")
    return {name: csv_freshness(Path(f"{out}.csv"), spread) for name, out in outs.items()}


def test_classic_cli_reaches_the_limit(
    cli: dict[str, Freshness], dwell: dict[str, float], summary: list[str]
) -> None:
    fresh = cli["together"]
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
    cli: dict[str, Freshness], dwell: dict[str, float], summary: list[str]
) -> None:
    rotating, together = cli["rotating"], cli["together"]
    summary.append(rotating.line("channels 1/6/11, one channel per trigger (rotating)"))
    summary.append(
        f"limit (rotating): {limit(3 * dwell['one']):.0%} of rows per AP; "
        f"mean fresh per AP rotating {_mean(rotating):.0%} vs all at once {_mean(together):.0%}"
    )
    # each scan has a fixed cost besides its channels, so one scan of three beats three of one
    assert _mean(together) >= _mean(rotating)


# The daemon runs its default engine. Its rows are its scan thread's CPU: each row costs the
# engine and the bus in turn, and under TCG the grid engine alone costs tens of ms per scan
# (measured and reported below), so on a busy host a row overruns its period and the pacer
# skips some. The radio no longer waits for that work: its own thread triggers the next scan as
# soon as the last ends and notes the readings, and each row takes every AP visited since the
# last one. What the radio controls is held here, from its own counters (logged when it
# closes): it keeps the radio scanning, and the rows deliver the scans' visits.
DAEMON_SCANS = 120  # received by the listener: ~12-40 s of rows once both have started
RECEIVED_SHARE = 0.98  # loopback TCP at 10 Hz of ~300-byte samples never fills zenoh's queue
# between the end of a scan and the next trigger the radio thread only waits for the CPU
DAEMON_SCANNING_SHARE = 0.9
# each completed scan visits every channel once; when the rows come slower than the scans
# (below), two visits of one AP can fall between two rows and only the latest is kept
DAEMON_VISITS_OF_SCANS = 0.85
# The engine, the bus and the listener load the guest's two emulated CPUs, and the kernel's own
# scan work (mac80211, hwsim) waits for them too: in the daemon a scan takes longer than the
# idle dwell measured above, so its cycle limit is lower. Held to half the idle limit; the
# summary shows both.
DAEMON_VISITS_OF_IDLE_LIMIT = 0.5
# rows: 10 Hz less the periods the pacer skipped when the engine overran one (the engine is the
# daemon's, not the radio's): 9-10 Hz on an idle host, 3-6 Hz on this one shared with others
DAEMON_MIN_ROWS_HZ = 2.5
CLOSED = re.compile(
    r"closed after ([\d.]+) s: \d+ scans triggered, (\d+) completed \(([\d.]+)/s\), "
    r"scanning (\d+) % of the time"
)


def test_daemon_publishes_fresh_scans_with_their_age(
    guest: harness.Guest, spread: list[Ap], dwell: dict[str, float], summary: list[str]
) -> None:
    config = write_config(guest.job / "spread" / "site.xml", spread)
    listen = guest.job / "spread" / "daemon-listen.jsonl"
    recorded = guest.job / "spread" / "daemon.csv"
    cost = guest.run(f"$PY {harness.HERE / 'guest_engine_cost.py'} {guest.guest_path(config)}")
    engine_ms = json.loads(cost.check().out)
    # outputs go to the guest's tmpfs first: a flushed write per line over 9p costs the
    # emulated CPU more than the line itself
    guest.run(
        f"""
$DW daemon -c {guest.guest_path(config)} -w {SCANNER} --robot kern \\
    -C 8 -o /tmp/daemon.csv --listen tcp/127.0.0.1:7451 >/tmp/daemon.log 2>&1 &
daemon=$!
$DW listen --robot kern --json --no-alive --connect tcp/127.0.0.1:7451 \\
    >/tmp/listen.jsonl 2>/tmp/listen.err &
listener=$!
wait_count /tmp/listen.jsonl '"kind":"scan"' {DAEMON_SCANS} 150 || say "too few scans in time"
stop_pid $daemon daemon 20
sleep 1
stop_pid $listener listener 10
cp /tmp/daemon.csv {guest.guest_path(recorded)}; cp /tmp/listen.jsonl {guest.guest_path(listen)}
cp /tmp/daemon.log /tmp/listen.err spread/
""",
        timeout=200,
    ).check()
    lines = listen_lines(listen)
    fresh = scan_freshness(lines, spread, skip=10)
    sent, got = while_listening(lines, recorded)
    published = scans_freshness(sent, spread)
    summary.append(fresh.line("channels 1/6/11, daemon (default engine) over Zenoh"))
    summary.append(
        f"daemon: {published.rows} rows at {published.rate_hz:.1f} Hz written while the listener "
        f"listened, {got:.1%} of them received; default grid engine per scan in "
        f"this guest: median {engine_ms['median_ms']:.0f} ms, p90 {engine_ms['p90_ms']:.0f} ms"
    )
    log = (guest.job / "spread" / "daemon.log").read_text()
    assert fresh.rows >= DAEMON_SCANS - 10, log[-500:]
    assert DAEMON_MIN_ROWS_HZ <= published.rate_hz <= 11.0, "the daemon's rows: ~10 Hz"
    assert DAEMON_MIN_ROWS_HZ <= fresh.rate_hz <= 11.0, "... and reach the listener so"
    # a row waiting out one of the radio's 1 s timeouts (a lost reply, a blocked put) would
    # leave a gap of a second or more; a host stall of the guest up to ~0.7 s was seen
    stamps = [scan.timestamp for scan in sent]
    assert max(b - a for a, b in itertools.pairwise(stamps)) < 1.0
    assert got >= RECEIVED_SHARE
    assert any(m.get("kind") == "position" for m in lines)
    closed = CLOSED.search(log)
    assert closed, log[-800:]
    seconds, completed = float(closed[1]), int(closed[2])
    scans_per_s, scanning = float(closed[3]), int(closed[4]) / 100
    idle_limit = 1.0 / dwell["three"]  # fresh readings per AP per second: one per scan cycle
    visits = {name: share * fresh.rate_hz for name, share in fresh.per_ap.items()}
    summary.append(
        f"daemon radio: {scans_per_s:.2f} scans/s, scanning {scanning:.0%} of the time, a scan "
        f"{scanning * seconds / max(completed, 1) * 1000:.0f} ms as seen (idle dwell "
        f"{dwell['three'] * 1000:.0f} ms); fresh readings per second per AP "
        + ", ".join(f"{name} {v:.2f}" for name, v in visits.items())
        + f": worst {min(visits.values()) / scans_per_s:.0%} of the scans, "
        f"{min(visits.values()) / idle_limit:.0%} of the idle limit {idle_limit:.2f}/s"
    )
    assert scanning >= DAEMON_SCANNING_SHARE
    for name, per_s in visits.items():
        assert per_s >= DAEMON_VISITS_OF_SCANS * scans_per_s, f"{name}: {per_s:.2f}/s"
        assert per_s >= DAEMON_VISITS_OF_IDLE_LIMIT * idle_limit, f"{name}: {per_s:.2f}/s"
    # a reading is new since the previous row, so it was taken during the scan that ended
    # since then: at most one scan (as seen in the daemon) plus the gap to its row old
    scan_s = scanning * seconds / max(completed, 1)
    row_gap = 1.0 / fresh.rate_hz
    assert fresh.age_p90_s is not None and fresh.age_p90_s <= scan_s + row_gap
    assert "0 errors" in log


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
