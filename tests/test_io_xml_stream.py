"""XmlReader's memory does not grow with the size of any one element.

A recording is read while the scanner may still be writing it, and a hostile or broken file can
hold one element with millions of children; the reader must free each finished element, at any
depth, instead of letting the pull parser build the tree. Peak memory is measured in a fresh
subprocess (``ru_maxrss`` counts libxml2's own allocations, which tracemalloc does not see).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

CHILDREN = 10**6  # in the one huge top-level element
INNER = 10**5  # in a <Measurement> and in an <AP>
BOUND_MB = 32  # building the tree of CHILDREN elements alone takes several times this

MAC = "00:07:0E:15:A4:90"

MEASURE = """
import json, resource, sys
from driverwom.io.xml import XmlReader
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
scans = [(s.timestamp, [(r.mac, r.rssi_dbm) for r in s.readings]) for s in XmlReader(sys.argv[1])]
grown = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024
print(json.dumps({"scans": scans, "grown_mb": grown}))
"""


def _measurement(stamp: str, inner: str = "", rssi: int = -54, ap_inner: str = "") -> str:
    return (
        f'<Measurement timestamp="{stamp}">{inner}'
        f'<AP ID="{MAC}">{ap_inner}<RSSI>{rssi}</RSSI></AP></Measurement>\n'
    )


def write_hostile_recording(path: Path) -> None:
    with path.open("w") as out:
        out.write('<?xml version="1.0" ?>\n<ScanEvent>\n')
        out.write("<ScanOptions><Time>Fri May 16 14:50:22 2008</Time></ScanOptions>\n")
        out.write(_measurement("1.0"))
        out.write("<Blob>" + "<x>y</x>" * CHILDREN + "</Blob>\n")
        out.write(_measurement("2.0", inner="<junk/>" * INNER, rssi=-50))
        out.write(_measurement("3.0", rssi=-40, ap_inner="<junk/>" * INNER))
        out.write("</ScanEvent>\n")


def test_one_huge_element_is_streamed_in_bounded_memory(tmp_path: Path) -> None:
    path = tmp_path / "huge.xml"
    write_hostile_recording(path)
    done = subprocess.run(
        [sys.executable, "-c", MEASURE, str(path)],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    result = json.loads(done.stdout)
    assert result["scans"] == [
        [1.0, [[MAC, -54]]],
        [2.0, [[MAC, -50]]],
        [3.0, [[MAC, -40]]],
    ]
    assert result["grown_mb"] < BOUND_MB, result["grown_mb"]
