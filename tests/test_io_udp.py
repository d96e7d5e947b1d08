"""UDP channel over real loopback sockets, and the receiver snippet of the README, run."""

from __future__ import annotations

import json
import re
import select
import socket
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from driverwom.config import AccessPoint, SiteConfig, load_config
from driverwom.errors import DriverWomError
from driverwom.io.udp import MAX_PAYLOAD, DatagramError, UdpWriter, decode_datagram, encode_datagram
from driverwom.scan import Range, Reading, Scan

ROOT = Path(__file__).resolve().parents[1]
CONFIG = load_config(ROOT / "etc/driverwom/floor8.xml")
A4_90, A0_00, LAB = CONFIG.macs()
SCAN = Scan(
    1210228150.536509,
    (Reading(A4_90, -54, 2437000000, "CE", 0.012), Reading(LAB, -52.5, 0, "lab")),
)


@pytest.fixture
def receiver():
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(5)
    yield sock
    sock.close()


def test_one_datagram_per_scan_in_the_documented_format(receiver: socket.socket) -> None:
    port = receiver.getsockname()[1]
    with UdpWriter(CONFIG, "127.0.0.1", port) as writer:
        for _ in range(3):
            writer.on_scan(SCAN)
        messages = [json.loads(receiver.recv(65535)) for _ in range(3)]
        assert (writer.sent, writer.errors, writer.multicast) == (3, 0, False)
    assert [m["seq"] for m in messages] == [0, 1, 2]
    assert messages[0] == {
        "v": 1,
        "type": "scan",
        "seq": 0,
        "t": 1210228150.536509,
        "aps": [
            {
                "mac": A4_90,
                "name": "AP-8242",
                "rssi": -54,
                "freq": 2437000000,
                "ssid": "CE",
                "age": 0.012,
            },
            # frequency unknown in the scan: the config's <Freq>
            {
                "mac": LAB,
                "name": "AP-Lab",
                "rssi": -52.5,
                "freq": 2412000000,
                "ssid": "lab",
                "age": 0,
            },
        ],
    }
    assert decode_datagram(json.dumps(messages[0]).encode()) == Scan(
        SCAN.timestamp,
        (Reading(A4_90, -54, 2437000000, "CE", 0.012), Reading(LAB, -52.5, 2412000000, "lab")),
    )


def test_multicast_group_reaches_a_member_on_this_host() -> None:
    group = "239.255.42.42"
    member = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    member.bind(("", 0))
    member.settimeout(5)
    membership = struct.pack("4s4s", socket.inet_aton(group), socket.inet_aton("127.0.0.1"))
    member.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, membership)
    with UdpWriter(CONFIG, group, member.getsockname()[1], interface="127.0.0.1") as writer:
        assert writer.multicast
        ttl = writer._sock.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL)
        loop = writer._sock.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP)
        writer.on_scan(SCAN)
        assert (ttl, loop, writer.sent) == (1, 1, 1)
        assert decode_datagram(member.recv(65535)).timestamp == SCAN.timestamp
    member.close()


def test_send_errors_are_counted_not_raised(receiver: socket.socket) -> None:
    # 3000 APs heard: even the compact form exceeds a UDP datagram's 65507 bytes -> EMSGSIZE.
    aps = tuple(
        AccessPoint(f"02:00:00:00:{i // 256:02X}:{i % 256:02X}", f"ap{i}", "", 0, 0, 0, 2, 20)
        for i in range(3000)
    )
    huge = SiteConfig("big.xml", aps)
    crowded = Scan(1.0, tuple(Reading(ap.mac, -60, 2412000000, "x" * 20) for ap in aps))
    port = receiver.getsockname()[1]
    with UdpWriter(huge, "127.0.0.1", port) as writer:
        writer.on_scan(crowded)
        writer.on_scan(Scan(2.0, crowded.readings[:3]))
        assert (writer.sent, writer.errors, writer.oversize, writer.seq) == (1, 1, 1, 2)
        assert writer.last_error == "Message too long"
    assert decode_datagram(receiver.recv(65535)).timestamp == 2.0  # the scanner went on


def test_big_site_drops_the_optional_names_to_fit() -> None:
    aps = tuple(
        AccessPoint(f"02:00:00:00:00:{i:02X}", f"access-point-{i}", "", 0, 0, 0, 2, 20)
        for i in range(16)
    )
    site = SiteConfig("site.xml", aps)
    scan = Scan(1.0, tuple(Reading(ap.mac, -60, 2412000000, "eduroam") for ap in aps))
    assert len(encode_datagram(site, scan, 0)) > MAX_PAYLOAD
    compact = encode_datagram(site, scan, 0, compact=True)
    assert len(compact) <= MAX_PAYLOAD
    assert [r.ssid for r in decode_datagram(compact).readings] == [""] * 16


@pytest.mark.parametrize(
    ("data", "problem"),
    [
        (b'{"v":2,"type":"scan","seq":0,"t":1,"aps":[]}', "version 2, this reader knows v1"),
        (b'{"type":"scan"}', "version None, this reader knows v1"),
        (b'{"v":1,"type":"status"}', "type 'status' is not 'scan'"),
        (b'{"v":1,"type":"scan","seq":0,"aps":[]}', "missing required field `t`"),
        (b'{"v":1,"type":"scan","t":1,"aps":[{"mac":"nope","rssi":1}]}', "'nope' is not a MAC"),
        (b'{"v":1,"type":"scan","t":1,"aps":[{"mac":"00:07:0E:15:A4:90"}]}', "`rssi`"),
        (b'{"v":1,"type":"scan","t":1e999,"aps":[]}', r"out of range - at `\$.t`"),
        (b'{"v":1,"type":"scan","t":NaN,"aps":[]}', "malformed"),
        (b"\xff\xfe", "malformed"),
        (b"[1, 2]", "Expected `object`, got `array`"),
    ],
)
def test_decode_rejects_what_it_cannot_read(data: bytes, problem: str) -> None:
    with pytest.raises(DatagramError, match=problem):
        decode_datagram(data)


@pytest.mark.parametrize(
    ("address", "port", "problem"),
    [("127.0.0.1", 0, "out of range"), ("no-such-host.invalid", 5555, "cannot resolve")],
)
def test_bad_destination_is_a_one_line_error(address: str, port: int, problem: str) -> None:
    with pytest.raises(DriverWomError, match=problem):
        UdpWriter(CONFIG, address, port)


def receiver_snippet() -> str:
    text = (ROOT / "README.md").read_text()
    match = re.search(r"<!-- receiver -->\n```python\n(.*?)```", text, re.S)
    assert match, "README.md lost its receiver snippet"
    return match[1]


def test_documented_receiver_snippet_works(tmp_path: Path) -> None:
    snippet = receiver_snippet()
    assert len(snippet.strip().splitlines()) <= 12
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    script = tmp_path / "receiver.py"
    script.write_text(snippet.replace("PORT = 5555", f"PORT = {port}"))
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    lines: list[str] = []
    try:
        with UdpWriter(CONFIG, "127.0.0.1", port) as writer:
            # Datagrams sent before the receiver has bound are lost: keep sending until it
            # has printed three lines (a bounded number of attempts, not a clock).
            for _ in range(400):
                writer.on_scan(SCAN)
                if select.select([proc.stdout], [], [], 0.05)[0]:
                    lines.append(proc.stdout.readline())
                if len(lines) == 3:
                    break
    finally:
        proc.kill()
        proc.wait()
    assert len(lines) == 3
    seqs = [int(line.split()[0]) for line in lines]
    assert seqs == sorted(seqs)
    assert lines[0].split(" ", 1)[1] == "1210228150.536509 AP-8242 -54 dBm, AP-Lab -52.5 dBm\n"


def test_ranges_travel_in_the_datagram_after_the_aps(receiver: socket.socket) -> None:
    ranged = Scan(
        SCAN.timestamp,
        SCAN.readings,
        (
            Range(LAB, 3.1, 0.05, 20679.8, -60.0, 8, 8, 0.0204),
            Range(A4_90, 7.836, None, None, None, 8, 5),
            Range("02:DE:AD:BE:EF:00", 1.0),  # not configured: not sent, as its readings
        ),
    )
    with UdpWriter(CONFIG, "127.0.0.1", receiver.getsockname()[1]) as writer:
        writer.on_scan(SCAN)
        writer.on_scan(ranged)
        plain, with_ranges = (receiver.recv(65535) for _ in range(2))
    assert with_ranges.startswith(plain[:-1].replace(b'"seq":0', b'"seq":1'))
    assert json.loads(with_ranges)["ranges"] == [
        {"mac": A4_90, "distance_m": 7.836, "attempts": 8, "successes": 5, "age": 0},
        {"mac": LAB, "distance_m": 3.1, "std_m": 0.05, "rtt_ps": 20680, "rssi": -60,
         "attempts": 8, "successes": 8, "age": 0.02},
    ]  # fmt: skip
    assert decode_datagram(with_ranges).ranges == (
        Range(A4_90, 7.836, None, None, None, 8, 5),
        Range(LAB, 3.1, 0.05, 20680, -60, 8, 8, 0.02),
    )
