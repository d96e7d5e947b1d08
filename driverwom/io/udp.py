"""The network channel (-C 2) the 2008 report left unimplemented: one UDP datagram per scan.

Payload, version 1 (UTF-8 JSON, one object, no newline)::

    {"v":1,"type":"scan","seq":12,"t":1210228150.536509,
     "aps":[{"mac":"00:07:0E:15:A4:90","name":"AP-8242","rssi":-54,"freq":2437000000,
             "ssid":"CE","age":0.012}, ...]}

``seq`` counts this sender's scans from 0 (a gap means lost datagrams), ``t`` is the scan's Unix
time, ``aps`` the configured APs heard, in config order. ``name`` and ``ssid`` are optional: a
datagram that would exceed ``MAX_PAYLOAD`` (1400 bytes, under a 1500-byte Ethernet MTU minus
IP/UDP headers and tunnel overhead) is sent without them, and one still too big is sent anyway
(the IP layer fragments it) and counted in ``oversize``.

The socket is non-blocking and send errors are counted, never raised: a network hiccup must not
stop the scanner or the files it writes.
"""

from __future__ import annotations

import ipaddress
import json
import socket
from typing import Any

from ..config import SiteConfig, normalize_mac
from ..errors import DriverWomError
from ..scan import Reading, Scan
from .base import Listener

VERSION = 1
MAX_PAYLOAD = 1400
DEFAULT_ADDRESS = "127.0.0.1"
DEFAULT_PORT = 5555


class DatagramError(DriverWomError):
    """A datagram that is not a driverwom scan this version can read."""


def _number(value: float, digits: int) -> float | int:
    """-54.0 -> -54: integral values as JSON integers keep datagrams short."""
    value = round(float(value), digits)
    return int(value) if value.is_integer() else value


def encode_scan(config: SiteConfig, scan: Scan, seq: int, compact: bool = False) -> bytes:
    heard = scan.by_mac()
    aps: list[dict[str, Any]] = []
    for ap in config.aps:
        reading = heard.get(ap.mac)
        if reading is None:
            continue
        entry: dict[str, Any] = {"mac": ap.mac}
        if not compact:
            entry["name"] = ap.name
        entry["rssi"] = _number(reading.rssi_dbm, 2)
        entry["freq"] = reading.freq_hz or ap.freq_hz or 0
        if not compact:
            entry["ssid"] = reading.ssid
        entry["age"] = _number(reading.age_s, 3)
        aps.append(entry)
    message = {"v": VERSION, "type": "scan", "seq": seq, "t": round(scan.timestamp, 6), "aps": aps}
    return json.dumps(message, separators=(",", ":"), ensure_ascii=False).encode()


def decode_datagram(data: bytes) -> Scan:
    """A received datagram -> the ``Scan`` it carries; anything else is a ``DatagramError``."""
    try:
        message = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise DatagramError(f"datagram is not JSON: {err}") from None
    if not isinstance(message, dict):
        raise DatagramError("datagram is not a JSON object")
    version = message.get("v")
    if version != VERSION:
        raise DatagramError(
            f"datagram version {version!r} is not supported (this driverwom reads v{VERSION})"
        )
    if message.get("type") != "scan":
        raise DatagramError(f"datagram type {message.get('type')!r} is not 'scan'")
    try:
        readings = tuple(_reading(entry) for entry in message["aps"])
        return Scan(float(message["t"]), readings)
    except (KeyError, TypeError, ValueError) as err:
        raise DatagramError(f"malformed v{VERSION} scan datagram: {err!r}") from None


def _reading(entry: dict[str, Any]) -> Reading:
    mac = normalize_mac(entry["mac"])
    if mac is None:
        raise ValueError(f"mac {entry['mac']!r}")
    return Reading(
        mac,
        float(entry["rssi"]),
        int(entry.get("freq") or 0),
        str(entry.get("ssid", "")),
        float(entry.get("age", 0.0)),
    )


class UdpWriter(Listener):
    """Sends each scan to ``address:port``; a multicast group (224.0.0.0/4, ff00::/8) gets
    ``ttl`` hops and loopback on, so receivers on the robot itself see it too. ``interface``
    (an IPv4 address of this host) picks the interface multicast leaves by; default: the route's.
    """

    def __init__(
        self,
        config: SiteConfig,
        address: str = DEFAULT_ADDRESS,
        port: int = DEFAULT_PORT,
        ttl: int = 1,
        interface: str | None = None,
    ) -> None:
        if not 0 < port < 65536:
            raise DriverWomError(f"UDP port {port} is out of range 1..65535")
        try:
            family, _, _, _, self.destination = socket.getaddrinfo(
                address, port, type=socket.SOCK_DGRAM
            )[0]
        except socket.gaierror as err:
            raise DriverWomError(f"cannot resolve UDP address {address!r}: {err.strerror}") from err
        self._config = config
        self.multicast = ipaddress.ip_address(self.destination[0]).is_multicast
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        if family == socket.AF_INET:
            # Lets -a name a subnet broadcast address (e.g. 192.168.1.255) as well.
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
        if self.multicast and family == socket.AF_INET:
            self._sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, ttl)
            self._sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
            if interface is not None:
                self._multicast_interface(interface)
        elif self.multicast:
            self._sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, ttl)
            self._sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_LOOP, 1)
        self.seq = 0
        self.sent = 0
        self.errors = 0
        self.oversize = 0
        self.last_error = ""

    def _multicast_interface(self, interface: str) -> None:
        try:
            packed = socket.inet_aton(interface)
            self._sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, packed)
        except OSError as err:
            self._sock.close()
            raise DriverWomError(f"cannot send multicast via {interface!r}: {err}") from err

    def on_scan(self, scan: Scan) -> None:
        payload = encode_scan(self._config, scan, self.seq)
        if len(payload) > MAX_PAYLOAD:
            payload = encode_scan(self._config, scan, self.seq, compact=True)
            if len(payload) > MAX_PAYLOAD:
                self.oversize += 1
        self.seq += 1
        try:
            self._sock.sendto(payload, self.destination)
        except OSError as err:  # full buffer, no route, ICMP refusal: count, keep scanning
            self.errors += 1
            self.last_error = err.strerror or type(err).__name__
        else:
            self.sent += 1

    def close(self) -> None:
        self._sock.close()
