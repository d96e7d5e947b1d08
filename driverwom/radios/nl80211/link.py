"""One nl80211 conversation over pyroute2's ``NL80211`` socket, with deadlines.

pyroute2 resolves the generic netlink family and the ``scan`` multicast group (``bind``,
``add_membership``) and encodes every request from its ``nl80211cmd`` message class. The
replies are read here rather than through pyroute2's request path because that path waits
forever (a lost reply or a SCAN_ABORTED hangs ``IW.scan()``) and fully decodes every BSS: this
class waits with ``select`` and a deadline, routes messages by sequence number, hands GET_SCAN
replies to the raw decoder and keeps the multicast scan events (sequence 0) for the radio.
Peer-measurement results arrive the same way (sequence 0, unicast to this socket) and are kept
beside them, decoded by ``pmsr.py``.

Errors arrive as ``Refused``, a pyroute2 ``NetlinkError(code)`` that also holds what the
extended ack said (on a link with ``enable_ext_ack``); a missing reply as ``LinkTimeout``.

Peer measurements are owned by the socket that started them: net/wireless/pmsr.c has no
command to abort one, but aborts every request of a socket when it closes
(``cfg80211_release_pmsr`` on NETLINK_URELEASE). The radio therefore ranges on a link of its
own, so that giving up on a measurement the kernel never ends (closing that link) costs the
scans nothing.

pyroute2 0.9 keeps its socket per thread: the same ``NL80211`` object used from another thread
silently opens a fresh, unbound socket there, outside the ``scan`` group, so requests still
work but no scan event ever arrives (the daemon opens its radio on the main thread and scans on
another). The link therefore talks through the socket bound in the thread that created it.
"""

from __future__ import annotations

import select
import struct
import time
from typing import Any, NamedTuple

from pyroute2.netlink import NETLINK_EXT_ACK, NLM_F_ACK, NLM_F_DUMP, NLM_F_REQUEST, SOL_NETLINK
from pyroute2.netlink.exceptions import NetlinkError
from pyroute2.netlink.nl80211 import (
    NL80211_NAMES,
    nl80211cmd,
)

from .decode import (
    NL80211_ATTR_IFINDEX,
    NLMSG_DONE,
    NLMSG_ERROR,
    Bss,
    MalformedMessage,
    Message,
    decode_bss_messages,
    ext_ack,
    genl_cmd,
    split_messages,
    status_code,
    u32_attr,
)
from .pmsr import (
    CMD_GET_WIPHY,
    CMD_PEER_MEASUREMENT_COMPLETE,
    CMD_PEER_MEASUREMENT_RESULT,
    CMD_PEER_MEASUREMENT_START,
    FtmPeer,
    FtmSettings,
    MeasurementComplete,
    PeerResult,
    PmsrCapability,
    decode_capability,
    decode_event,
    peer_of_channel,
    pmsr_msg,
    start_attrs,
)

CMD_GET_INTERFACE = NL80211_NAMES["NL80211_CMD_GET_INTERFACE"]
CMD_GET_SCAN = NL80211_NAMES["NL80211_CMD_GET_SCAN"]
CMD_TRIGGER_SCAN = NL80211_NAMES["NL80211_CMD_TRIGGER_SCAN"]
CMD_NEW_SCAN_RESULTS = NL80211_NAMES["NL80211_CMD_NEW_SCAN_RESULTS"]
CMD_SCAN_ABORTED = NL80211_NAMES["NL80211_CMD_SCAN_ABORTED"]
SCAN_EVENTS = frozenset((CMD_TRIGGER_SCAN, CMD_NEW_SCAN_RESULTS, CMD_SCAN_ABORTED))
MEASUREMENT_EVENTS = frozenset((CMD_PEER_MEASUREMENT_RESULT, CMD_PEER_MEASUREMENT_COMPLETE))

RECV_BUFSIZE = 65536  # the kernel sizes dump datagrams to the reader's buffer, up to 32 KiB
REPLY_TIMEOUT_S = 1.0  # the kernel answers in microseconds; a second means it never will
MAX_EVENT_DATAGRAMS = 64  # per poll: an event storm must not stall the scan period
MAX_ENCODINGS = 64  # distinct requests kept encoded (scans: a few; measurements: peer sets)


_NLA_U32 = struct.Struct("=HHI")
_SEQ_PID = struct.Struct("=II")  # nlmsghdr bytes 8..16


class LinkTimeout(Exception):
    """The kernel did not answer a request in time."""


class Refused(NetlinkError):
    """A request the kernel refused: ``code`` (errno), and from the extended ack its words
    (``reason``, "" without) and the offset of the attribute it refused (None without).
    A refused PEER_MEASUREMENT_START says which of its peers' channels that is (``peer``)."""

    def __init__(self, code: int, reason: str = "", offset: int | None = None) -> None:
        super().__init__(code, reason or None)
        self.reason = reason
        self.offset = offset
        self.peer: int | None = None


class ScanEvent(NamedTuple):
    """A ``scan`` multicast event: TRIGGER_SCAN, NEW_SCAN_RESULTS or SCAN_ABORTED."""

    cmd: int
    ifindex: int | None


def nested_u32s(values: list[int]) -> bytes:
    """A nested attribute list of u32s (types 1..n), as the kernel reads SCAN_FREQUENCIES.

    pyroute2 0.9.7 maps NL80211_ATTR_SCAN_FREQUENCIES as an opaque ``hex`` blob, so the nest is
    built here and handed to it as bytes (a subclass with ``*uint32`` would be cleaner, but
    pyroute2 caches compiled attribute maps per class hierarchy and ignores the override).
    """
    return b"".join(_NLA_U32.pack(8, index, value) for index, value in enumerate(values, 1))


class Nl80211Link:
    """Requests and replies on one bound ``NL80211`` socket (joined to the ``scan`` group)."""

    def __init__(self, sock: Any, reply_timeout: float = REPLY_TIMEOUT_S) -> None:
        self.sock = sock
        self._raw = sock.asyncore.socket  # this thread's: bound, in the scan group
        self._epid = sock.epid
        self.family = sock.prid
        self.reply_timeout = reply_timeout
        self.events: list[ScanEvent] = []
        self.measurements: list[PeerResult | MeasurementComplete] = []
        self.malformed_measurements = 0  # measurement events whose bytes did not add up
        self._seq = 0
        self._sent: bytes | bytearray = b""  # the last request sent: refusals point into it
        self._encodings: dict[tuple[int, int, str, str], bytes] = {}

    def close(self) -> None:
        self.sock.close()

    def enable_ext_ack(self) -> None:
        """Ask for extended acks: refusals then say why and which attribute (kernel >= 4.12)."""
        self._raw.setsockopt(SOL_NETLINK, NETLINK_EXT_ACK, 1)

    # -- requests -------------------------------------------------------------------------------

    def interfaces(self) -> dict[str, int]:
        """Wireless interfaces the kernel knows: name -> ifindex (GET_INTERFACE dump)."""
        found = {}
        for buf, messages in self._request(CMD_GET_INTERFACE, [], NLM_F_DUMP):
            for msg in messages:
                reply = nl80211cmd(buf[msg.offset : msg.end])
                reply.decode()
                name = reply.get_attr("NL80211_ATTR_IFNAME")
                index = reply.get_attr("NL80211_ATTR_IFINDEX")
                if name is not None and index is not None:
                    found[name] = index
        return found

    def trigger_scan(self, ifindex: int, freqs_mhz: list[int] | None) -> None:
        """Start an active scan (wildcard SSID) of ``freqs_mhz``, all channels if None.

        Never with NL80211_SCAN_FLAG_FLUSH: a channel-restricted flush would expire the BSSes of
        every other channel.
        """
        attrs: list[list[Any]] = [
            ["NL80211_ATTR_IFINDEX", ifindex],
            ["NL80211_ATTR_SCAN_SSIDS", [""]],
        ]
        if freqs_mhz:
            attrs.append(["NL80211_ATTR_SCAN_FREQUENCIES", nested_u32s(freqs_mhz)])
        self._request(CMD_TRIGGER_SCAN, attrs, NLM_F_ACK)

    def dump_scan(self, ifindex: int, wanted: frozenset[bytes] | None) -> list[Bss]:
        """The kernel's BSS cache for ``ifindex`` (GET_SCAN dump), only ``wanted`` BSSIDs if set."""
        found: list[Bss] = []
        for buf, messages in self._request(
            CMD_GET_SCAN, [["NL80211_ATTR_IFINDEX", ifindex]], NLM_F_DUMP
        ):
            found.extend(decode_bss_messages(buf, messages, wanted))
        return found

    def pmsr_capability(self, ifindex: int) -> PmsrCapability | None:
        """The interface's wiphy's peer-measurement capabilities; None: it has none.

        Only a split GET_WIPHY dump carries them; the interface index filters it to one wiphy.
        """
        attrs = [["NL80211_ATTR_IFINDEX", ifindex], ["NL80211_ATTR_SPLIT_WIPHY_DUMP", True]]
        found = None
        for buf, messages in self._request(CMD_GET_WIPHY, attrs, NLM_F_DUMP, pmsr_msg):
            for msg in messages:
                found = decode_capability(buf, msg) or found
        return found

    def start_ranging(self, ifindex: int, peers: list[FtmPeer], settings: FtmSettings) -> None:
        """PEER_MEASUREMENT_START: the results come later, in ``take_measurements``."""
        attrs = start_attrs(ifindex, peers, settings)
        try:
            self._request(CMD_PEER_MEASUREMENT_START, attrs, NLM_F_ACK, pmsr_msg)
        except Refused as exc:
            if exc.offset is not None:
                exc.peer = peer_of_channel(bytes(self._sent), exc.offset)
            raise

    def wait_readable(self, timeout: float, *others: Nl80211Link) -> bool:
        """Block until the kernel sends something (an event) to this link or ``others``, or
        ``timeout`` s pass."""
        links = (self, *others)
        if any(link.events or link.measurements for link in links):
            return True
        return bool(select.select([link._raw.fileno() for link in links], [], [], timeout)[0])

    def poll_events(self) -> list[ScanEvent]:
        """Scan events received so far, including any waiting in the socket; clears the list."""
        for _ in range(MAX_EVENT_DATAGRAMS):
            if not select.select([self._raw.fileno()], [], [], 0)[0]:
                break
            self._route(self._raw.recv(RECV_BUFSIZE), expect_seq=None)
        events, self.events = self.events, []
        return events

    def take_measurements(self) -> list[PeerResult | MeasurementComplete]:
        """Measurement events received so far (``poll_events`` reads the socket); clears them."""
        taken, self.measurements = self.measurements, []
        return taken

    # -- plumbing -------------------------------------------------------------------------------

    def _encoded(self, cmd: int, attrs: list[list[Any]], flags: int, cls: type) -> bytearray:
        """The request's bytes, encoded by pyroute2 once per distinct request: the radio's
        thread sends the same few again and again, and the encoding is the dearest part of a
        trigger on a slow CPU (of a measurement request, with its nests per peer, more so).
        Sequence number and port id are patched in per send. The oldest encoding goes when
        MAX_ENCODINGS are kept: the peer sets of measurements could otherwise grow it."""
        key = (cmd, flags, cls.__name__, repr(attrs))
        data = self._encodings.get(key)
        if data is None:
            msg = cls()
            msg["cmd"] = cmd
            msg["version"] = 1
            msg["attrs"] = attrs
            msg["header"]["type"] = self.family
            msg["header"]["flags"] = NLM_F_REQUEST | flags
            msg.encode()
            data = bytes(msg.data)
            if len(self._encodings) >= MAX_ENCODINGS:
                del self._encodings[next(iter(self._encodings))]
            self._encodings[key] = data
        return bytearray(data)

    def _request(
        self,
        cmd: int,
        attrs: list[list[Any]],
        flags: int,
        cls: type = nl80211cmd,
    ) -> list[tuple[bytes, list[Message]]]:
        """Send a request; the reply messages, grouped by datagram, until ACK or DONE."""
        self._seq = self._seq % 0xFFFFFFFF + 1  # never 0: sequence 0 marks multicast events
        seq = self._seq
        data = self._encoded(cmd, attrs, flags, cls)
        _SEQ_PID.pack_into(data, 8, seq, self._epid)
        self._sent = data
        self._raw.send(data)
        replies: list[tuple[bytes, list[Message]]] = []
        deadline = time.monotonic() + self.reply_timeout
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0 or not select.select([self._raw.fileno()], [], [], remaining)[0]:
                raise LinkTimeout(f"nl80211 command {cmd}: no reply in time")
            buf = self._raw.recv(RECV_BUFSIZE)
            mine = self._route(buf, expect_seq=seq)
            payload = [m for m in mine if m.type not in (NLMSG_ERROR, NLMSG_DONE)]
            if payload:
                replies.append((buf, payload))
            for m in mine:
                if m.type in (NLMSG_ERROR, NLMSG_DONE):
                    code = status_code(buf, m)
                    if code:
                        raise Refused(code, *ext_ack(buf, m))
                    return replies

    def _route(self, buf: bytes, expect_seq: int | None) -> list[Message]:
        """Messages of ``buf`` answering ``expect_seq``; scan events go to ``self.events``."""
        mine = []
        for msg in split_messages(buf):
            if expect_seq is not None and msg.seq == expect_seq:
                mine.append(msg)
            elif msg.seq == 0 and msg.type == self.family:
                self._note_event(buf, msg)
            # anything else answers a request we gave up on: dropped
        return mine

    def _note_event(self, buf: bytes, msg: Message) -> None:
        # a garbled event must not cost the reply it arrived with; timeouts cover it
        try:
            cmd = genl_cmd(buf, msg)
            if cmd in SCAN_EVENTS:
                self.events.append(ScanEvent(cmd, u32_attr(buf, msg, NL80211_ATTR_IFINDEX)))
                return
        except MalformedMessage:
            return
        if cmd in MEASUREMENT_EVENTS:
            try:
                event = decode_event(buf, msg)
            except MalformedMessage:
                self.malformed_measurements += 1
                return
            if event is not None:
                self.measurements.append(event)
