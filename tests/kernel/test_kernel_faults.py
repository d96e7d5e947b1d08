"""What a user sees when things go wrong around a running scanner, on the real kernel.

One daemon run (default engine, ``-C 12``) lives through a timeline of faults played by the guest
script, each stamped with the guest's wall clock (the clock of the daemon's rows): an AP's
hostapd killed and restarted, the scanning interface downed and brought up, deleted and re-added,
a second scanner (the classic CLI) on the same interface, a status query, and SIGTERM at the
end. Separate short CLI runs cover the unprivileged user with and without ambient CAP_NET_ADMIN
and a config without ``<Freq>``.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import harness
import pytest
from kernel_site import Ap, csv_freshness, hwsim_mac, write_config

from driverwom.io.csv import CsvReader
from driverwom.scan import Scan

SPREAD = [Ap("wlan0", 1, 0, 0), Ap("wlan1", 6, 10, 0), Ap("wlan2", 11, 5, 8)]
SCANNER = "wlan3"
KILLED = SPREAD[1]
# hostapd beaconing again (seconds under TCG), a scan cycle and a row, with room for a loaded host
AP_BACK_S = 4.0
# the daemon retries its radio once per RECOVER_WAIT_S (1 s); then a scan cycle and a row
RECOVER_S = 4.0
# a fault is stamped once its command returned, the repair just before its command starts; a
# reading noted just before the fault still goes out with the next row, which a loaded guest
# may write a few periods late
STALE_GRACE_S = 0.5


def _marks(path: Path) -> dict[str, float]:
    out = {}
    for line in path.read_text().split("\n"):
        if line.strip():
            name, stamp = line.split()
            out[name] = float(stamp)
    return out


def _between(rows: list[Scan], start: float, end: float) -> list[Scan]:
    return [s for s in rows if start <= s.timestamp < end]


def _first_with(rows: list[Scan], mac: str, after: float) -> float | None:
    for scan in rows:
        if scan.timestamp >= after and scan.get(mac) is not None:
            return scan.timestamp - after
    return None


def _first_any(rows: list[Scan], after: float) -> float | None:
    for scan in rows:
        if scan.timestamp >= after and scan.readings:
            return scan.timestamp - after
    return None


@pytest.fixture(scope="module")
def faults(guest: harness.Guest) -> Iterator[dict[str, Any]]:
    folder = guest.job / "faults"
    config = write_config(folder / "site.xml", SPREAD)
    g = guest.guest_path
    starts = "\n".join(f"start_ap {ap.ifname} {ap.channel}" for ap in SPREAD)
    endpoint = "tcp/127.0.0.1:7453"
    run = guest.run(
        f"""
mark() {{ echo "$1 $(date +%s.%N)" >>/tmp/marks.txt; say "$1"; }}
rm -f /tmp/marks.txt
{starts}
phy=$(cat /sys/class/net/{SCANNER}/phy80211/name)
$DW daemon -c {g(config)} -w {SCANNER} --robot faults -C 12 -o /tmp/faults \\
    --listen {endpoint} >/tmp/daemon.log 2>&1 &
daemon=$!
wait_count /tmp/faults.csv '#endLine' 30 120 || say "daemon: no rows in time"
stop_ap {KILLED.ifname}
mark ap_gone
sleep 5
mark ap_restart
start_ap {KILLED.ifname} {KILLED.channel}
mark ap_started
sleep {AP_BACK_S + 1}
ip link set {SCANNER} down
mark down
sleep 3
mark up_start
ip link set {SCANNER} up
mark up
sleep {RECOVER_S + 1}
iw dev {SCANNER} del
mark del
sleep 3
mark add_start
iw phy "$phy" interface add {SCANNER} type managed && ip link set {SCANNER} up
mark add
sleep {RECOVER_S + 1}
mark second
$DW -c {g(config)} -w {SCANNER} -C 8 -o /tmp/second.csv -l 50 >/tmp/second.out 2>/tmp/second.err &
second=$!
# meanwhile (imports cost the emulated CPU tens of seconds): the outages in the status
$DW listen --robot faults --status --connect {endpoint} >/tmp/status.json 2>/tmp/status.err
wait $second
echo $? >/tmp/second.rc
mark second_done
mark sigterm
stop_pid $daemon daemon 20 >/tmp/daemon.rc
cp /tmp/marks.txt /tmp/daemon.log /tmp/faults.csv /tmp/faults.xml /tmp/second.* /tmp/status.* \\
    /tmp/daemon.rc {g(folder)}/
stop_all_aps
""",
        timeout=420,
    )
    run.check()
    yield {
        "marks": _marks(folder / "marks.txt"),
        "rows": list(CsvReader(folder / "faults.csv")),
        "log": (folder / "daemon.log").read_text(),
        "folder": folder,
    }


def test_a_killed_ap_is_empty_then_back(faults: dict[str, Any], summary: list[str]) -> None:
    marks, rows = faults["marks"], faults["rows"]
    mac = hwsim_mac(KILLED.ifname)
    gone = _between(rows, marks["ap_gone"] + STALE_GRACE_S, marks["ap_restart"])
    assert len(gone) >= 30, "rows while the AP was away"
    assert not [s.timestamp for s in gone if s.get(mac) is not None], "a stale reading reported"
    back = _first_with(rows, mac, marks["ap_started"])
    summary.append(
        f"faults: AP killed -> absent from all {len(gone)} rows; back "
        f"{back if back is None else round(back, 2)} s after hostapd was enabled again"
    )
    assert back is not None and back <= AP_BACK_S


@pytest.mark.parametrize(("fault", "back_mark"), [("down", "up"), ("del", "add")])
def test_the_interface_going_away_is_one_warning_and_recovers(
    faults: dict[str, Any], summary: list[str], fault: str, back_mark: str
) -> None:
    marks, rows, log = faults["marks"], faults["rows"], faults["log"]
    away = _between(rows, marks[fault] + STALE_GRACE_S, marks[f"{back_mark}_start"])
    assert away, "the daemon kept writing rows while its radio was away"
    assert not [s for s in away if s.readings]
    recovered = _first_any(rows, marks[back_mark])
    summary.append(
        f"faults: interface {fault}/{back_mark}: {len(away)} empty rows, readings again "
        f"{recovered if recovered is None else round(recovered, 2)} s after it was back"
    )
    assert recovered is not None and recovered <= RECOVER_S
    warnings = [line for line in log.splitlines() if "retrying every" in line]
    assert warnings, log[-1500:]
    assert any("interface is down" in w or "vanished" in w for w in warnings)
    assert "Traceback" not in log


def test_two_scanners_on_one_interface_both_keep_producing(
    faults: dict[str, Any], summary: list[str]
) -> None:
    folder, marks, rows = faults["folder"], faults["marks"], faults["rows"]
    assert (folder / "second.rc").read_text().strip() == "0", (folder / "second.err").read_text()
    second = csv_freshness(folder / "second.csv", SPREAD)
    busy = re.search(r"(\d+) refused busy", faults["log"])
    assert busy, faults["log"][-800:]
    overlap = _between(rows, marks["second"], marks["second_done"])
    daemon_heard = sum(bool(s.readings) for s in overlap) / max(len(overlap), 1)
    summary.append(
        second.line("faults: a second scanner (CLI) on the daemon's interface")
        + f"; daemon rows with readings meanwhile {daemon_heard:.0%}, its triggers refused "
        f"busy {busy[1]}"
    )
    assert second.rows == 50
    assert min(second.per_ap.values()) >= 0.2, "the CLI hears every AP (shared scans)"
    assert daemon_heard >= 0.3, "... and so does the daemon"
    assert int(busy[1]) >= 1, "EBUSY (the other's scan running) is counted"


def test_the_outages_are_counted_in_the_status(faults: dict[str, Any], summary: list[str]) -> None:
    status = json.loads((faults["folder"] / "status.json").read_text().splitlines()[0])
    radio = _find(status, "radio")["stats"]
    summary.append(
        "faults: daemon status after the outages: radio "
        + ", ".join(f"{k} {radio[k]}" for k in ("mode", "triggered", "completed", "errors"))
        + f", last error {radio['last_error']!r}"
    )
    assert radio["mode"] == "scanning"
    assert radio["errors"] >= 2, "the interface down and the interface deleted"


def test_sigterm_leaves_complete_files(faults: dict[str, Any]) -> None:
    folder = faults["folder"]
    assert (folder / "daemon.rc").read_text().split()[-1] == "0"
    assert (folder / "faults.xml").read_text().rstrip().endswith("</ScanEvent>")
    assert (folder / "faults.csv").read_text().rstrip().endswith("#endLine")
    assert not CsvReader(folder / "faults.csv").truncated


def _find(tree: Any, key: str) -> Any:
    """The first value under ``key`` anywhere in a JSON tree (the status reply's layout)."""
    if isinstance(tree, dict):
        if key in tree:
            return tree[key]
        tree = list(tree.values())
    if isinstance(tree, list):
        for item in tree:
            found = _find(item, key)
            if found is not None:
                return found
    return None


# -- short CLI runs ------------------------------------------------------------------------------

NOFREQ_ROWS = 100
# a full scan of every channel hwsim offers (2.4 and 5 GHz) takes seconds in this guest (see
# docs/kernel.md); from here on the radio has long been on the three channels it learnt
RESTRICTED_FROM_ROW = 60
NOBODY = "setpriv --reuid=nobody --regid=nogroup --clear-groups"
AMBIENT = f"{NOBODY} --inh-caps=+net_admin --ambient-caps=+net_admin"


@pytest.fixture(scope="module")
def cli_runs(guest: harness.Guest) -> Iterator[dict[str, Any]]:
    """Three CLI runs against the same three APs: as nobody, as nobody with ambient
    CAP_NET_ADMIN, and root with a config that has no ``<Freq>``."""
    folder = guest.job / "cli"
    config = write_config(folder / "site.xml", SPREAD)
    nofreq = write_config(folder / "nofreq.xml", SPREAD, with_freq=False)
    os.chmod(folder, 0o777)  # nobody writes its recordings here
    g = guest.guest_path
    starts = "\n".join(f"start_ap {ap.ifname} {ap.channel}" for ap in SPREAD)
    runs = {
        "nobody": f"{NOBODY} $DW -c {g(config)} -w {SCANNER} -C 8 -l 40",
        "ambient": f"{AMBIENT} $DW -c {g(config)} -w {SCANNER} -C 8 -l 40",
        "nofreq": f"$DW -c {g(nofreq)} -w {SCANNER} -C 8 -l {NOFREQ_ROWS}",
    }
    script = [starts]
    for name, cmd in runs.items():
        script.append(
            f"{cmd} -o {g(folder / name)}.csv >{g(folder / name)}.out 2>{g(folder / name)}.err; "
            f"echo $? >{g(folder / name)}.rc; say '{name} done'"
        )
    script.append("stop_all_aps")
    guest.run("\n".join(script), timeout=240).check()
    yield {
        name: {
            "rc": int((folder / f"{name}.rc").read_text()),
            "err": (folder / f"{name}.err").read_text(),
            "rows": list(CsvReader(folder / f"{name}.csv")),
            "path": folder / f"{name}.csv",
        }
        for name in runs
    }


def test_unprivileged_reads_the_cache_with_one_warning(
    cli_runs: dict[str, Any], summary: list[str]
) -> None:
    run = cli_runs["nobody"]
    fresh = csv_freshness(run["path"], SPREAD)
    summary.append(fresh.line("unprivileged (nobody) CLI"))
    assert run["rc"] == 0, run["err"]
    lines = run["err"].strip().splitlines()
    assert sum("CAP_NET_ADMIN" in line for line in lines) == 1, run["err"]
    assert len(lines) == 2 and " scans in " in lines[-1], "the warning, then the summary"
    assert len(run["rows"]) == 40
    # nobody else scans here: the cache's old entries must not pass for readings
    assert not any(s.readings for s in run["rows"])


def test_ambient_cap_net_admin_scans_like_root(
    cli_runs: dict[str, Any], summary: list[str]
) -> None:
    run = cli_runs["ambient"]
    fresh = csv_freshness(run["path"], SPREAD)
    summary.append(fresh.line("nobody + ambient CAP_NET_ADMIN CLI"))
    assert run["rc"] == 0, run["err"]
    assert "CAP_NET_ADMIN" not in run["err"]
    # it triggers its own scans: each AP fresh in about period / cycle of the rows, not
    # only when someone else scans (nobody else does here)
    assert min(fresh.per_ap.values()) >= 0.3


def test_a_config_without_freq_scans_all_once_then_restricts(
    cli_runs: dict[str, Any], summary: list[str]
) -> None:
    run = cli_runs["nofreq"]
    assert run["rc"] == 0, run["err"]
    rows = run["rows"]
    assert len(rows) == NOFREQ_ROWS

    def share(part: list[Scan]) -> dict[str, float]:
        macs = {ap.name: hwsim_mac(ap.ifname) for ap in SPREAD}
        return {n: sum(s.get(m) is not None for s in part) / len(part) for n, m in macs.items()}

    # the first scan visits every channel once: each AP at most once in it, and once more after
    early = [sum(s.get(hwsim_mac(ap.ifname)) is not None for s in rows[:15]) for ap in SPREAD]
    later = share(rows[RESTRICTED_FROM_ROW:])
    summary.append(
        f"no <Freq>: readings per AP in the first 1.5 s {early} (one full scan), then fresh "
        "per AP " + ", ".join(f"{k} {v:.0%}" for k, v in later.items()) + " (restricted)"
    )
    # (the full scan of every channel ends within the 1.5 s, so one restricted visit may follow)
    assert max(early) <= 2
    # a radio that kept scanning every channel would refresh each AP in a few % of the rows;
    # restricted to the three channels it learnt, in about period / cycle
    assert min(later.values()) >= 0.3
