"""Host side of the scenarios: site configs for the guest's APs and what a recording shows."""

from __future__ import annotations

import bisect
import itertools
import json
import statistics
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from driverwom.io.csv import CsvReader
from driverwom.scan import Scan

CHANNEL_MHZ = {1: 2412, 6: 2437, 11: 2462}


@dataclass(frozen=True)
class Ap:
    ifname: str
    channel: int
    x: float
    y: float
    mac: str = ""  # filled in once the guest says

    @property
    def name(self) -> str:
        return f"AP-{self.ifname}"


# three APs on the three non-overlapping 2.4 GHz channels, scanned from a fourth radio
SPREAD = (Ap("wlan0", 1, 0, 0), Ap("wlan1", 6, 10, 0), Ap("wlan2", 11, 5, 8))
SCANNER = "wlan3"


def hwsim_mac(ifname: str) -> str:
    """mac80211_hwsim numbers its radios' addresses 02:00:00:00:NN:00 (wlanN)."""
    return f"02:00:00:00:{int(ifname.removeprefix('wlan')):02X}:00"


def write_config(
    path: Path, aps: Sequence[Ap], with_freq: bool = True, power_dbm: float = 20
) -> Path:
    """A site config (metres) for ``aps``; tx power 20 dBm by default, as hostapd's."""
    parts = ['<?xml version="1.0" ?>', '<AP-config units="m" environment="office">']
    for ap in aps:
        freq = f"<Freq>{CHANNEL_MHZ[ap.channel] * 1_000_000}</Freq>" if with_freq else ""
        parts.append(
            f"  <AP><ID>{hwsim_mac(ap.ifname)}</ID><Name>{ap.name}</Name>"
            f"<X>{ap.x}</X><Y>{ap.y}</Y><Z>2</Z><AntenneGain>0</AntenneGain>"
            f"<Power>{power_dbm:g}</Power>{freq}</AP>"
        )
    parts.append("</AP-config>")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(parts) + "\n")
    return path


@dataclass(frozen=True)
class Freshness:
    rows: int
    per_ap: dict[str, float]  # name -> fraction of rows with a fresh reading
    all_aps: float  # fraction of rows holding every AP
    none: float  # fraction of rows holding no AP
    age_median_s: float | None = None
    age_p90_s: float | None = None
    rate_hz: float = 0.0
    gaps_s: tuple[float, ...] = ()  # between consecutive rows

    def line(self, label: str) -> str:
        aps = " ".join(f"{k} {v:.0%}" for k, v in self.per_ap.items())
        age = ""
        if self.age_median_s is not None:
            age = f", age median {self.age_median_s * 1000:.0f} ms p90 {self.age_p90_s or 0:.3f} s"
        return (
            f"{label}: {self.rows} rows at {self.rate_hz:.1f} Hz; fresh per AP: {aps}; "
            f"all APs {self.all_aps:.0%}, none {self.none:.0%}{age}"
        )


def _fractions(
    rows: list[set[str]], names: dict[str, str], stamps: list[float], ages: list[float]
) -> Freshness:
    n = max(len(rows), 1)
    per_ap = {name: sum(mac in r for r in rows) / n for mac, name in names.items()}
    span = stamps[-1] - stamps[0] if len(stamps) > 1 else 0.0
    ages = sorted(ages)
    return Freshness(
        rows=len(rows),
        per_ap=per_ap,
        all_aps=sum(set(names) <= r for r in rows) / n,
        none=sum(not (set(names) & r) for r in rows) / n,
        age_median_s=statistics.median(ages) if ages else None,
        age_p90_s=ages[int(0.9 * (len(ages) - 1))] if ages else None,
        rate_hz=(len(stamps) - 1) / span if span > 0 else 0.0,
        gaps_s=tuple(b - a for a, b in itertools.pairwise(stamps)),
    )


def csv_freshness(path: Path, aps: Sequence[Ap]) -> Freshness:
    return scans_freshness(list(CsvReader(path)), aps)


def listen_lines(path: Path) -> list[dict]:
    """``driverwom listen --json`` output, one message per line (a cut-off last line dropped)."""
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def scan_freshness(lines: list[dict], aps: Sequence[Ap], skip: int = 0) -> Freshness:
    """Freshness of the daemon's published scans (these carry each reading's age)."""
    names = {hwsim_mac(ap.ifname): ap.name for ap in aps}
    scans = [m["data"] for m in lines if m.get("kind") == "scan" and "data" in m][skip:]
    rows = [{r["mac"] for r in s["aps"]} for s in scans]
    ages = [float(r["age"]) for s in scans for r in s["aps"]]
    return _fractions(rows, names, [float(s["t"]) for s in scans], ages)


def while_listening(lines: list[dict], recorded: Path) -> tuple[list[Scan], float]:
    """The scans the daemon wrote to its CSV while the listener was subscribed (between the
    first and the last scan it received), and the fraction of those that reached it. Start-up
    (the listener's imports compete for the guest's CPU) is left out of both. The CSV keeps
    6 decimals, the bus the whole float: a scan matches within 2 µs."""
    got = sorted(float(m["data"]["t"]) for m in lines if m.get("kind") == "scan")
    if not got:
        return [], 0.0
    sent = [s for s in CsvReader(recorded) if got[0] - 2e-6 <= s.timestamp <= got[-1] + 2e-6]
    matched = 0
    for scan in sent:
        i = bisect.bisect_left(got, scan.timestamp - 2e-6)
        matched += i < len(got) and abs(got[i] - scan.timestamp) <= 2e-6
    return sent, matched / max(len(sent), 1)


def scans_freshness(scans: Sequence[Scan], aps: Sequence[Ap]) -> Freshness:
    names = {hwsim_mac(ap.ifname): ap.name for ap in aps}
    rows = [{r.mac for r in s.readings} for s in scans]
    return _fractions(rows, names, [s.timestamp for s in scans], [])
