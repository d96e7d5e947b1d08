"""All three APs on one channel: one short scan hears them all, so rows hold all three."""

from __future__ import annotations

from pathlib import Path

import harness
from kernel_site import Ap, csv_freshness, write_config

SAME = [Ap("wlan0", 6, 0, 0), Ap("wlan1", 6, 10, 0), Ap("wlan2", 6, 5, 8)]


def test_three_aps_on_one_channel_fill_the_rows(guest: harness.Guest, summary: list[str]) -> None:
    guest.run("\n".join(f"start_ap {ap.ifname} {ap.channel}" for ap in SAME), timeout=60).check()
    try:
        config = write_config(guest.job / "same" / "site.xml", SAME)
        out = guest.job / "same" / "cli.csv"
        guest.run(
            f"$DW -c {guest.guest_path(config)} -w wlan3 -C 8 -o {guest.guest_path(out)} -l 100",
            timeout=90,
        ).check()
    finally:
        guest.run("stop_all_aps").check()
    fresh = csv_freshness(Path(out), SAME)
    summary.append(fresh.line("one channel (6), CLI"))
    assert fresh.rows == 100
    assert fresh.all_aps >= 0.95
