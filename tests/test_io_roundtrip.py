"""Write -> read gives the same scans (CSV, XML, UDP codec); the readers take the real datasets."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from driverwom.config import load_config
from driverwom.errors import RecordingError
from driverwom.io import CsvReader, CsvWriter, XmlReader, XmlWriter, open_recording, read_scans
from driverwom.io.udp import decode_datagram, encode_datagram
from driverwom.scan import Reading, Scan

ROOT = Path(__file__).resolve().parents[1]
CONFIG = load_config(ROOT / "etc/driverwom/floor8.xml")

readings = st.builds(
    Reading,
    mac=st.just(""),
    rssi_dbm=st.integers(-1200, -50).map(lambda tenths: tenths / 10),
    freq_hz=st.one_of(st.sampled_from([2412000000, 5180000000]), st.integers(1, 7_000_000_000)),
)


@st.composite
def recordings(draw: st.DrawFn) -> list[Scan]:
    """Increasing timestamps (µs steps), each configured AP heard or not, in config order."""
    micros = draw(st.integers(1_000_000_000_000_000, 2_000_000_000_000_000))
    scans = []
    for _ in range(draw(st.integers(0, 12))):
        micros += draw(st.integers(1, 2_000_000))
        heard = tuple(
            Reading(ap.mac, r.rssi_dbm, r.freq_hz)
            for ap in CONFIG.aps
            if (r := draw(st.one_of(st.none(), readings))) is not None
        )
        scans.append(Scan(micros / 1e6, heard))
    return scans


def assert_same(got: list[Scan], want: list[Scan]) -> None:
    assert len(got) == len(want)
    for a, b in zip(got, want, strict=True):
        assert a.timestamp == pytest.approx(b.timestamp, abs=1e-6)
        assert a.readings == b.readings


FILE_SETTINGS = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@FILE_SETTINGS
@given(scans=recordings(), wrap=st.booleans())
def test_csv_round_trip(tmp_path: Path, scans: list[Scan], wrap: bool) -> None:
    path = tmp_path / "rt.csv"
    with CsvWriter(CONFIG, path, "round trip", wrap=wrap) as writer:
        for scan in scans:
            writer.on_scan(scan)
    assert_same(list(CsvReader(path)), scans)
    assert_same(list(read_scans(path)), scans)


@FILE_SETTINGS
@given(scans=recordings())
def test_xml_round_trip(tmp_path: Path, scans: list[Scan]) -> None:
    path = tmp_path / "rt.xml"
    with XmlWriter(CONFIG, path) as writer:
        for scan in scans:
            writer.on_scan(scan)
    assert_same(list(XmlReader(path)), scans)
    assert_same(list(read_scans(path)), scans)


@settings(max_examples=100, deadline=None)
@given(
    scans=recordings(),
    ssid=st.text(max_size=32),
    age_ms=st.integers(0, 100_000),
)
def test_datagram_round_trip(scans: list[Scan], ssid: str, age_ms: int) -> None:
    for seq, scan in enumerate(scans):
        full = Scan(
            scan.timestamp,
            tuple(
                Reading(r.mac, r.rssi_dbm, r.freq_hz, ssid, age_ms / 1000) for r in scan.readings
            ),
        )
        back = decode_datagram(encode_datagram(CONFIG, full, seq))
        assert_same([back], [full])


def test_reader_takes_every_dataset_recording(dataset_recording: Path) -> None:
    path = dataset_recording
    reader = open_recording(path)
    assert isinstance(reader, CsvReader)
    scans = list(reader)
    rows = sum(1 for line in path.read_text().splitlines() if line.rstrip().endswith("#endLine"))
    assert len(scans) == rows - 1  # minus the column header
    assert not reader.truncated
    assert reader.macs == load_config(path.parent / "config.xml").macs()
    assert reader.comment and reader.created
    rssi = [r.rssi_dbm for scan in scans for r in scan.readings]
    assert rssi and min(rssi) >= -120 and max(rssi) <= 0
    stamps = [scan.timestamp for scan in scans]
    assert stamps == sorted(stamps)


def test_read_scans_picks_the_format_by_content(tmp_path: Path) -> None:
    xml_named_csv = tmp_path / "really_xml.csv"
    with XmlWriter(CONFIG, xml_named_csv) as writer:
        writer.on_scan(Scan(5.0, (Reading(CONFIG.aps[0].mac, -50, 2437000000),)))
    assert isinstance(open_recording(xml_named_csv), XmlReader)
    assert [s.timestamp for s in read_scans(xml_named_csv)] == [5.0]
    empty = tmp_path / "empty.xml"
    empty.write_text("  \n")
    with pytest.raises(RecordingError, match="empty recording"):
        read_scans(empty)
