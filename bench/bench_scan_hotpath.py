"""The scanner's whole hot path per scan, against its budget (< 1 ms, i.e. < 1 % of a core at
10 Hz): decode a 60-BSS GET_SCAN dump, keep the configured APs' fresh readings, and feed the
scan to all four writers (screen piped to /dev/null, UDP to a loopback socket, XML and CSV to
temporary files).

    .venv/bin/python bench/bench_scan_hotpath.py
"""

from __future__ import annotations

import os
import socket
import sys
import tempfile
import time
import timeit
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_nl80211_parse import ROOT, build_dump, read_period

from driverwom.config import load_config
from driverwom.io.channels import open_writers
from driverwom.radios.nl80211.fresh import FreshnessFilter
from driverwom.scan import Scan

SCANS = 2000


def main() -> None:
    site = load_config(ROOT / "etc" / "driverwom" / "floor8.xml")
    wanted_list = [bytes.fromhex(mac.replace(":", "")) for mac in site.macs()]
    wanted = frozenset(wanted_list)
    dump = build_dump(wanted_list)
    fresh = FreshnessFilter(first_max_age_ns=10**12)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setblocking(False)

    def radio_part() -> Scan:
        return Scan(time.time(), read_period(dump, wanted, fresh))

    with tempfile.TemporaryDirectory() as tmp, open(os.devnull, "w") as devnull:
        writers = open_writers(
            15,
            site,
            output=str(Path(tmp) / "bench"),
            address="127.0.0.1",
            port=sink.getsockname()[1],
            stream=devnull,
        )

        def drain() -> None:
            try:
                while True:
                    sink.recv(65536)
            except BlockingIOError:
                pass

        def whole_scan() -> None:
            scan = radio_part()
            for writer in writers:
                writer.on_scan(scan)

        radio_us = min(timeit.repeat(radio_part, number=SCANS, repeat=3)) / SCANS * 1e6
        totals = []
        for _ in range(3):
            totals.append(timeit.timeit(whole_scan, number=SCANS) / SCANS * 1e6)
            drain()
        for writer in writers:
            writer.close()
    sink.close()
    total_us = min(totals)
    print(f"scan hot path, {site.path}: 60-BSS dump -> 3 APs -> screen+UDP+XML+CSV")
    print(f"  netlink decode + filter + readings   {radio_us:8.1f} us/scan")
    print(f"  four writers                         {total_us - radio_us:8.1f} us/scan")
    print(
        f"  total                                {total_us:8.1f} us/scan"
        f"  (budget 1000 us: {total_us / 1000:.2f} of it)"
    )
    print(f"  at 10 Hz                             {total_us * 10 / 1e6 * 100:8.3f} % of one core")


if __name__ == "__main__":
    main()
