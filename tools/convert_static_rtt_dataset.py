"""Convert a site of the public static RTT/RSSI dataset (github Fx386483710/
WiFi_RSS_RTT_Dataset_for_Model_Selection, also Zenodo doi 10.5281/zenodo.11558792) into
DriverWOM files, one recording per reference point, the way ``../shared/datasets/office-static``
was made from ``data/database_office_test.csv``:

    python tools/convert_static_rtt_dataset.py database_office_test.csv office-static OUT \\
        --ap AP1=0.6,3 --ap AP2=6.6,-0.6 --ap AP3=9,3.6 --ap AP4=12,-0.6 --ap AP5=15,3

The source's CSV gives each scan's grid point (X, Y in 0.6 m cells), RTT (mm; 100000 = not
ranged) and RSSI (dBm; -200 = not heard) per AP, but no AP positions: those are in its
README's floor plans, so they are given with ``--ap`` (an AP not given is left out). Point
``k`` (in the file's order) is ``point_<X>_<Y>``, its 60 scans 0.1 s apart from
1700000000 + 1000 k s; its truth is one row, the point's centre in metres.
"""

from __future__ import annotations

import argparse
import csv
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

EPOCH = 1700000000  # the shared office-static's first point
STEP_S = 1000  # between points, so no two share a timestamp
SCAN_S = 0.1  # the source gives no times: 10 Hz, as DriverWOM scans
CELL_M = 0.6  # the source's grid
NOT_RANGED_MM = 100000.0
NOT_HEARD_DBM = -200.0


def points(rows: list[dict[str, str]]) -> list[tuple[tuple[str, str], list[dict[str, str]]]]:
    """The rows grouped by reference point, in the file's order."""
    grouped: list[tuple[tuple[str, str], list[dict[str, str]]]] = []
    for row in rows:
        key = (row["X"], row["Y"])
        if not grouped or grouped[-1][0] != key:
            grouped.append((key, []))
        grouped[-1][1].append(row)
    return grouped


def convert(source: Path, site: str, out: Path, aps: dict[str, tuple[float, float]]) -> list[str]:
    """Write the site's DriverWOM files into ``out``; the recordings' names."""
    with source.open(newline="", encoding="utf-8-sig") as f:
        rows = list(csv.DictReader(f))
    missing = [ap for ap in aps if f"{ap} RTT(mm)" not in (rows[0] if rows else {})]
    if not rows or missing:
        raise SystemExit(
            f"convert_static_rtt_dataset: {source}: no rows, or no columns for {missing}"
        )
    (out / "rtt").mkdir(parents=True, exist_ok=True)
    comment = (
        f"{site}: AP positions from Fx386483710/WiFi_RSS_RTT_Dataset_for_Model_Selection"
        f" data/{source.name}; grid 0.6 m"
    )
    (out / "config.xml").write_text(config_xml(comment, aps))
    names = []
    for k, ((x, y), scans) in enumerate(points(rows)):
        start = EPOCH + STEP_S * k
        name = f"point_{int(float(x))}_{int(float(y))}"
        lines = scan_header(start, f"{site} static point ({x}, {y})", list(aps))
        ranges = [SIDECAR_HEADER]
        for i, row in enumerate(scans):
            stamp = f"{start + i * SCAN_S:.6f}"
            cells = [stamp]
            for ap, position in aps.items():
                rssi, rtt_mm = float(row[f"{ap} RSS(dBm)"]), float(row[f"{ap} RTT(mm)"])
                cells.append(scan_cell(position, None if rssi <= NOT_HEARD_DBM else rssi))
                if rtt_mm < NOT_RANGED_MM:
                    ranges.append(f"{stamp},{mac(ap)},{rtt_mm / 1000:.3f},")
            lines.append(", ".join(cells) + " #endLine")
        truth = f"{start:.6f},{float(x) * CELL_M:g},{float(y) * CELL_M:g},0"
        write_lines(out / f"{name}.csv", lines)
        write_lines(out / f"{name}.truth.csv", [TRUTH_HEADER, truth])
        write_lines(out / "rtt" / f"{name}.rtt.csv", ranges)
        names.append(name)
    return names


def ap_position(text: str) -> tuple[str, tuple[float, float]]:
    name, _, xy = text.partition("=")
    try:
        x, y = (float(v) for v in xy.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected AP<n>=x,y (metres)") from None
    return name.strip(), (x, y)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("source", type=Path, help="the source's database_<site>_<part>.csv")
    parser.add_argument("site", help="the site's name in the files' comments, e.g. office-static")
    parser.add_argument("out", type=Path, help="where to write the DriverWOM files")
    parser.add_argument(
        "--ap", type=ap_position, action="append", required=True, help="AP<n>=x,y in metres"
    )
    args = parser.parse_args()
    names = convert(args.source, args.site, args.out, dict(args.ap))
    print(f"{args.out}: {len(names)} recordings")


if __name__ == "__main__":
    main()
