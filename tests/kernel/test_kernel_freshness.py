"""Three APs on channels 1, 6 and 11, scanned from a fourth hwsim radio at 10 Hz."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import harness
import pytest
from kernel_site import Ap, csv_freshness, write_config

SPREAD = [Ap("wlan0", 1, 0, 0), Ap("wlan1", 6, 10, 0), Ap("wlan2", 11, 5, 8)]
SCANNER = "wlan3"
ROWS = 60


@pytest.fixture(scope="module")
def spread(guest: harness.Guest) -> Iterator[list[Ap]]:
    starts = "\n".join(f"start_ap {ap.ifname} {ap.channel}" for ap in SPREAD)
    guest.run(starts, timeout=60).check()
    yield SPREAD
    guest.run("stop_all_aps").check()


def test_classic_cli_three_channels(
    guest: harness.Guest, spread: list[Ap], summary: list[str]
) -> None:
    config = write_config(guest.job / "spread" / "site.xml", spread)
    out = guest.job / "spread" / "cli"
    run = guest.run(
        f"$DW -c {guest.guest_path(config)} -w {SCANNER} -C 12 -o {guest.guest_path(out)} "
        f"-l {ROWS}",
        timeout=90,
    ).check()
    fresh = csv_freshness(Path(f"{out}.csv"), spread)
    summary.append(fresh.line("channels 1/6/11, CLI -C 12"))
    assert fresh.rows == ROWS, run.err
    assert 9.0 <= fresh.rate_hz <= 11.0, "rows must leave at 10 Hz"
    xml = Path(f"{out}.xml").read_text()
    assert xml.rstrip().endswith("</ScanEvent>")
    # every AP is heard: each channel is visited every scan cycle (a few hundred ms)
    for name, share in fresh.per_ap.items():
        assert share >= 0.2, f"{name} fresh in only {share:.0%} of rows"
