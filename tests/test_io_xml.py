"""XML channel: listing B.2's layout, validity after close, recovery after a kill."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from lxml import etree

from driverwom.config import load_config
from driverwom.errors import RecordingError
from driverwom.io.xml import XmlReader, XmlWriter
from driverwom.scan import Reading, Scan

ROOT = Path(__file__).resolve().parents[1]
FLOOR8 = ROOT / "etc/driverwom/floor8.xml"
A4_90, A0_00, LAB = "00:07:0E:15:A4:90", "00:07:0E:15:A0:00", "00:17:31:D6:94:F5"

# Listing B.2 up to its first scan (the listing's fourth Measurement and "....." are elided).
LISTING_B2_HEAD = """\
<?xml version="1.0" ?>
<ScanEvent>
  <!-- Options of this ScanEvent -->
  <ScanOptions>
    <Time>Fri May 16 14:50:22 2008</Time>
    <FileName>export.xml</FileName>
  </ScanOptions>
  <!-- Scan measurements from here -->
  <Measurement timestamp="1210228150.536509">
    <AP ID="00:07:0E:15:A4:90">
      <RSSI>-54</RSSI>
      <Freq>2437000000</Freq>
    </AP>
  </Measurement>
  <Measurement timestamp="1210228150.536509">
    <AP ID="00:07:0E:15:A0:00">
      <RSSI>-27</RSSI>
      <Freq>2462000000</Freq>
    </AP>
  </Measurement>
  <Measurement timestamp="1210228150.536509">
    <AP ID="00:17:31:D6:94:F5">
      <RSSI>-52</RSSI>
      <Freq>2412000000</Freq>
    </AP>
  </Measurement>
"""
FIRST = Scan(
    1210228150.536509,
    (
        Reading(A4_90, -54, 2437000000),
        Reading(A0_00, -27, 2462000000),
        Reading(LAB, -52, 2412000000),
    ),
)
SCANS = [
    FIRST,
    Scan(1210228150.636637, (Reading(LAB, -51.5, 2412000000),)),
    Scan(1210228150.736637, ()),
    Scan(1210228150.836637, (Reading(A4_90, -60, 2437000000), Reading(A0_00, -30, 2462000000))),
]


def write(directory: Path, scans: list[Scan]) -> Path:
    """Write into the current directory (the caller chdirs): FileName echoes -o as given."""
    created = time.mktime(time.strptime("Fri May 16 14:50:22 2008"))
    with XmlWriter(load_config(FLOOR8), "export.xml", created=created) as writer:
        for scan in scans:
            writer.on_scan(scan)
    return directory / "export.xml"


def test_layout_is_listing_b2(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    text = write(tmp_path, SCANS).read_text()
    assert text.startswith(LISTING_B2_HEAD)
    rest = text[len(LISTING_B2_HEAD) :]
    assert rest.startswith(
        '  <!-- Next measurement -->\n  <Measurement timestamp="1210228150.636637">'
    )
    assert '  <Measurement timestamp="1210228150.736637"/>\n' in rest  # no AP heard: kept
    assert rest.count("<!-- Next measurement -->") == len(SCANS) - 1
    assert text.endswith("</ScanEvent>\n")


def test_closed_file_is_valid_xml_and_reads_back(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    path = write(tmp_path, SCANS)
    root = etree.parse(str(path)).getroot()
    assert root.tag == "ScanEvent"
    assert len(root.findall("Measurement")) == 3 + 1 + 1 + 2
    reader = XmlReader(path)
    assert list(reader) == SCANS
    assert (reader.created, reader.filename, reader.truncated) == (
        "Fri May 16 14:50:22 2008",
        "export.xml",
        False,
    )
    assert reader.macs == [A4_90, A0_00, LAB]


def test_listing_without_comments_groups_by_timestamp(tmp_path: Path) -> None:
    path = tmp_path / "old.xml"
    path.write_text(
        LISTING_B2_HEAD.replace(
            '<Measurement timestamp="1210228150.536509">\n    <AP ID="00:17',
            '<Measurement timestamp="1210228150.636637">\n    <AP ID="00:17',
        )
        + "</ScanEvent>\n"
    )
    assert list(XmlReader(path)) == [
        Scan(FIRST.timestamp, FIRST.readings[:2]),
        Scan(1210228150.636637, FIRST.readings[2:]),
    ]


def test_every_truncation_keeps_exactly_the_completed_measurements(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    data = write(tmp_path, SCANS).read_bytes()
    readings = [(scan.timestamp, r) for scan in SCANS for r in scan.readings or (None,)]
    cut = tmp_path / "cut.xml"
    for offset in range(1, len(data) + 1):
        cut.write_bytes(data[:offset])
        reader = XmlReader(cut)
        got = [(scan.timestamp, r) for scan in reader for r in scan.readings or (None,)]
        prefix = data[:offset]
        completed = prefix.count(b"</Measurement>") + prefix.count(b'"/>')
        assert got == readings[:completed], offset
        assert reader.truncated == (offset < len(data.rstrip())), offset


WRITER_SCRIPT = """
import sys
from driverwom.config import load_config
from driverwom.io.xml import XmlWriter
from driverwom.scan import Reading, Scan
config = load_config(sys.argv[1])
writer = XmlWriter(config, sys.argv[2])
n = 0
while True:
    heard = tuple(Reading(mac, -40 - n % 50, 2412000000) for mac in config.macs())
    writer.on_scan(Scan(1e9 + n / 10, heard))
    n += 1
    print(n, flush=True)
"""


def test_sigkill_mid_run_loses_no_completed_scan(tmp_path: Path) -> None:
    path = tmp_path / "killed.xml"
    proc = subprocess.Popen(
        [sys.executable, "-c", WRITER_SCRIPT, str(FLOOR8), str(path)],
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    assert proc.stdout is not None
    reported = 0
    while reported < 200:
        reported = int(proc.stdout.readline())
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    reader = XmlReader(path)
    scans = list(reader)
    assert reader.truncated
    assert len(scans) >= reported  # every scan on_scan returned from is on disk
    for n, scan in enumerate(scans[:-1]):  # the last one may have lost some APs to the kill
        assert scan.timestamp == pytest.approx(1e9 + n / 10, abs=1e-6)
        assert [r.rssi_dbm for r in scan.readings] == [-40 - n % 50] * 3


@pytest.mark.parametrize(
    ("body", "problem"),
    [
        ('<Measurement timestamp="x"/>', r":3: timestamp 'x' is not a number"),
        ("<Measurement/>", r":3: <Measurement> without timestamp"),
        (
            '<Measurement timestamp="1"><AP ID="zz"><RSSI>1</RSSI></AP></Measurement>',
            r":3: <AP ID='zz'>",
        ),
        ('<Measurement timestamp="1"><AP ID="02:00:00:00:00:01"/></Measurement>', "without <RSSI>"),
        (
            '<Measurement timestamp="1"><AP ID="02:00:00:00:00:01"><RSSI>-1</RSSI><Freq>f</Freq>'
            "</AP></Measurement>",
            "Freq 'f' is not a number",
        ),
        ('<Measurement timestamp="1"><AP></Measurement>' + "<x/>" * 20000, "malformed XML"),
    ],
)
def test_malformed_measurement_names_file_and_line(tmp_path: Path, body: str, problem: str) -> None:
    path = tmp_path / "bad.xml"
    path.write_text(f'<?xml version="1.0" ?>\n<ScanEvent>\n{body}\n</ScanEvent>\n')
    with pytest.raises(RecordingError, match=problem) as caught:
        list(XmlReader(path))
    assert str(caught.value).startswith(str(path))


def test_unknown_frequency_leaves_freq_out(tmp_path: Path) -> None:
    site = tmp_path / "site.xml"
    site.write_text(
        "<AP-config><AP><ID>02:00:00:00:00:01</ID><Name>A</Name><Desc/><X>1</X><Y>2</Y>"
        "<Z>0</Z><AntenneGain>3</AntenneGain><Power>17</Power></AP></AP-config>"
    )
    scans = [
        Scan(1.0, (Reading("02:00:00:00:00:01", -70, 0),)),
        Scan(2.0, (Reading("02:00:00:00:00:01", -71.25, 5180000000),)),
    ]
    with XmlWriter(load_config(site), tmp_path / "f.xml") as writer:
        for scan in scans:
            writer.on_scan(scan)
    root = etree.parse(str(tmp_path / "f.xml")).getroot()
    assert [m.findtext("AP/Freq") for m in root.iter("Measurement")] == [None, "5180000000"]
    assert list(XmlReader(tmp_path / "f.xml")) == scans


def test_the_comment_is_written_into_the_options_and_read_back(tmp_path: Path) -> None:
    path = tmp_path / "c.xml"
    with XmlWriter(load_config(FLOOR8), path, "Moving from 8252\nto 8242 <&>") as writer:
        writer.on_scan(FIRST)
    options = etree.parse(str(path)).getroot().find("ScanOptions")
    assert options is not None
    assert [child.tag for child in options] == ["Time", "FileName", "Comment"]
    assert XmlReader(path).comment == "Moving from 8252 to 8242 <&>"


def test_without_a_comment_the_options_stay_those_of_listing_b2(tmp_path: Path) -> None:
    path = tmp_path / "c.xml"
    with XmlWriter(load_config(FLOOR8), path) as writer:
        writer.on_scan(FIRST)
    assert b"<Comment>" not in path.read_bytes()
