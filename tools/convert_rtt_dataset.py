"""Convert a site of the public RTT/RSSI dataset (github haiyaoyu/RTT-Indoor-localization-
data-set, MIT) into DriverWOM files, the way ``../shared/datasets/conference-room`` was made,
so ``driverwom evaluate`` can be run on the sites the shared folder does not carry.

    python tools/convert_rtt_dataset.py CLONE "Shopping Mall" OUT_DIR

CLONE is a checkout of that repository; the site's walks are ``raw_data/<site>/<n>/<n>13.csv``
and ``<n>24.csv``. What comes out (see ``../shared/datasets/README.md``): ``config.xml`` with
the positions of ``AP_idx_<site>.csv`` as given (APs never heard or ranged left out; Z, gains,
power and frequency nominal, since the source publishes none), one ``walk<n>_<route>.csv`` per
walk (listing B.1, an RSSI of 0 = not heard = empty), its ``.truth.csv``, and
``rtt/walk<n>_<route>.rtt.csv`` (a range of 0 = not ranged = no row). Recording ``i`` (sorted
by walk, then route) starts at 1664550000 + 3600 i s, as the shared files do.
"""

from __future__ import annotations

import argparse
import csv
import re
from dataclasses import dataclass
from pathlib import Path

from driverwom_files import (
    SIDECAR_HEADER,
    TRUTH_HEADER,
    config_xml,
    mac,
    scan_cell,
    scan_header,
    write_lines,
)

EPOCH = 1664550000  # 2022-09-30 15:00 UTC: the shared files' first recording
STEP_S = 3600  # one hour between recordings, so no two share a timestamp


@dataclass(frozen=True)
class Walk:
    name: str  # walk<n>_<route>
    header: list[str]
    rows: list[list[str]]

    def column(self, ap: str, what: str) -> int:
        return self.header.index(f"{ap} {what}")

    def truth(self, row: list[str]) -> tuple[float, float]:
        """The ground truth: a quoted "[x, y]" in some sites, two columns in others."""
        if "M1 Ground Truth_x" in self.header:
            i = self.header.index("M1 Ground Truth_x")
            return float(row[i]), float(row[i + 1])
        x, y = row[len(self.header) - 1].strip("[]").split(",")
        return float(x), float(y)


def read_walks(site_dir: Path) -> list[Walk]:
    found = []
    for path in site_dir.glob("*/*.csv"):
        match = re.fullmatch(rf"{re.escape(path.parent.name)}(13|24)\.csv", path.name)
        if match:
            found.append((int(path.parent.name), match.group(1), path))
    walks = []
    for n, route, path in sorted(found):
        with path.open(newline="", encoding="utf-8-sig") as f:
            header, *rows = list(csv.reader(f))
        walks.append(Walk(f"walk{n}_{route}", header, [r for r in rows if r]))
    return walks


def read_aps(site_dir: Path, site: str) -> dict[str, tuple[float, float]]:
    with (site_dir / f"AP_idx_{site}.csv").open(newline="", encoding="utf-8-sig") as f:
        rows = list(csv.reader(f))[1:]
    return {r[0].strip(): (float(r[1]), float(r[2])) for r in rows if r and r[0].strip()}


def heard(walks: list[Walk], aps: dict[str, tuple[float, float]]) -> list[str]:
    """The APs some walk heard or ranged, in the walks' column order."""
    names = [c.split(" ")[0] for c in walks[0].header if c.endswith("True Distance (m)")]
    kept = []
    for ap in names:
        if ap not in aps:
            continue
        for walk in walks:
            rtt, rssi = walk.column(ap, "RTT Distance (m)"), walk.column(ap, "RSS (dBm)")
            if any(float(r[rtt]) != 0 or float(r[rssi]) != 0 for r in walk.rows):
                kept.append(ap)
                break
    return kept


def write_walk(
    out: Path,
    site: str,
    walk: Walk,
    start: int,
    aps: dict[str, tuple[float, float]],
    kept: list[str],
) -> None:
    scans = scan_header(start, f"{site} walk {walk.name}", kept)
    truth = [TRUTH_HEADER]
    ranges = [SIDECAR_HEADER]
    for row in walk.rows:
        stamp = f"{start + float(row[0]) / 1000:.6f}"
        cells = [stamp]
        for ap in kept:
            i = walk.column(ap, "RTT Distance (m)")
            distance, std, rssi = float(row[i]), float(row[i + 1]), float(row[i + 2])
            cells.append(scan_cell(aps[ap], None if rssi == 0 else rssi))
            if distance != 0:
                ranges.append(f"{stamp},{mac(ap)},{distance:.3f},{std:.3f}")
        scans.append(", ".join(cells) + " #endLine")
        x, y = walk.truth(row)
        truth.append(f"{stamp},{x:g},{y:g},0")
    write_lines(out / f"{walk.name}.csv", scans)
    write_lines(out / f"{walk.name}.truth.csv", truth)
    write_lines(out / "rtt" / f"{walk.name}.rtt.csv", ranges)


def convert(clone: Path, site: str, out: Path) -> list[str]:
    """Write the site's DriverWOM files into ``out``; the recordings' names."""
    site_dir = clone / "raw_data" / site
    walks = read_walks(site_dir)
    if not walks:
        raise SystemExit(f"convert_rtt_dataset: no walks <n>/<n>13.csv or <n>24.csv in {site_dir}")
    aps = read_aps(site_dir, site)
    kept = heard(walks, aps)
    (out / "rtt").mkdir(parents=True, exist_ok=True)
    comment = (
        f"{site}: AP positions from haiyaoyu/RTT-Indoor-localization-data-set (MIT);"
        " Z, gain, power nominal"
    )
    (out / "config.xml").write_text(config_xml(comment, {ap: aps[ap] for ap in kept}))
    for i, walk in enumerate(walks):
        write_walk(out, site, walk, EPOCH + STEP_S * i, aps, kept)
    return [w.name for w in walks]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("clone", type=Path, help="checkout of the source repository")
    parser.add_argument("site", help='the site folder under raw_data, e.g. "Shopping Mall"')
    parser.add_argument("out", type=Path, help="where to write the DriverWOM files")
    args = parser.parse_args()
    names = convert(args.clone, args.site, args.out)
    print(f"{args.out}: {len(names)} recordings ({', '.join(names)})")


if __name__ == "__main__":
    main()
