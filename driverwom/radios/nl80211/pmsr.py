"""nl80211 peer measurement (Wi-Fi RTT, 802.11mc fine timing measurement): its nested attributes.

pyroute2 maps NL80211_ATTR_PEER_MEASUREMENTS as an opaque blob, so the nests are declared here
as pyroute2 ``nla`` classes, numbered as the kernel's uapi ``nl80211.h`` enums
(``nl80211_peer_measurement_*``): the numbering is the whole contract with the kernel, and
tests/test_nl80211_pmsr.py checks it against the header's enums written out once more.
pyroute2's own encoder builds the START request and its parser reads the capabilities and the
results.

pyroute2's parser is lenient where the kernel is exact: it clamps a length that overruns its
parent and reads a fixed-size value wherever the attribute starts, even from a payload too
short for it. Every nest is therefore first checked against the same maps (each length inside
its parent, each integer exactly its size) and only then decoded, so bad bytes raise
``MalformedMessage`` and nothing else.

Results are unicast to the socket that started the measurement (``net/wireless/pmsr.c``), with
sequence number 0 like the multicast events, one PEER_MEASUREMENT_RESULT per peer and burst,
then one PEER_MEASUREMENT_COMPLETE; they stop when that socket closes.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, NamedTuple

from pyroute2.netlink import genlmsg, nla

from ...scan import Range
from .decode import (
    GENL_HDRLEN,
    NLMSG_HDRLEN,
    MalformedMessage,
    Message,
    attributes,
    genl_cmd,
    split_messages,
)

# enum nl80211_commands
CMD_GET_WIPHY = 1
CMD_PEER_MEASUREMENT_START = 131
CMD_PEER_MEASUREMENT_RESULT = 132
CMD_PEER_MEASUREMENT_COMPLETE = 133

# enum nl80211_attrs (top level, and inside NL80211_PMSR_PEER_ATTR_CHAN)
ATTR_WIPHY = 1
ATTR_IFINDEX = 3
ATTR_WIPHY_FREQ = 38
ATTR_COOKIE = 88
ATTR_WDEV = 153
ATTR_CHANNEL_WIDTH = 159
ATTR_CENTER_FREQ1 = 160
ATTR_SPLIT_WIPHY_DUMP = 174
ATTR_TIMEOUT = 272
ATTR_PEER_MEASUREMENTS = 273

# enum nl80211_preamble
PREAMBLE_LEGACY, PREAMBLE_HT, PREAMBLE_VHT, PREAMBLE_DMG, PREAMBLE_HE = range(5)
# enum nl80211_chan_width (the two 20 MHz ones)
CHAN_WIDTH_20_NOHT, CHAN_WIDTH_20 = 0, 1

# enum nl80211_peer_measurement_status
STATUS_SUCCESS, STATUS_REFUSED, STATUS_TIMEOUT, STATUS_FAILURE = range(4)
STATUS_NAMES = {
    STATUS_SUCCESS: "success",
    STATUS_REFUSED: "refused",
    STATUS_TIMEOUT: "timeout",
    STATUS_FAILURE: "failure",
}
# enum nl80211_peer_measurement_ftm_failure_reasons
FAILURE_PEER_BUSY = 6
FAILURE_NAMES = (
    "unspecified",
    "no response",
    "rejected",
    "wrong channel",
    "peer not capable",
    "invalid timestamp",
    "peer busy",
    "bad changed params",
)

SPEED_OF_LIGHT_M_S = 299_792_458.0
_PS_TO_M = SPEED_OF_LIGHT_M_S * 1e-12 / 2  # one way: half the round trip


# -- the attribute classes (pyroute2 resolves a nest's class by name on the class using it) ---


class pmsr_chan(nla):
    """NL80211_PMSR_PEER_ATTR_CHAN: a channel definition in top-level attribute numbers."""

    nla_map = (
        (ATTR_WIPHY_FREQ, "NL80211_ATTR_WIPHY_FREQ", "uint32"),
        (ATTR_CHANNEL_WIDTH, "NL80211_ATTR_CHANNEL_WIDTH", "uint32"),
        (ATTR_CENTER_FREQ1, "NL80211_ATTR_CENTER_FREQ1", "uint32"),
    )


class pmsr_ftm_req(nla):
    """enum nl80211_peer_measurement_ftm_req (the kernel's policy gives the integer sizes)."""

    nla_map = (
        (1, "NL80211_PMSR_FTM_REQ_ATTR_ASAP", "flag"),
        (2, "NL80211_PMSR_FTM_REQ_ATTR_PREAMBLE", "uint32"),
        (3, "NL80211_PMSR_FTM_REQ_ATTR_NUM_BURSTS_EXP", "uint8"),
        (4, "NL80211_PMSR_FTM_REQ_ATTR_BURST_PERIOD", "uint16"),
        (5, "NL80211_PMSR_FTM_REQ_ATTR_BURST_DURATION", "uint8"),
        (6, "NL80211_PMSR_FTM_REQ_ATTR_FTMS_PER_BURST", "uint8"),
        (7, "NL80211_PMSR_FTM_REQ_ATTR_NUM_FTMR_RETRIES", "uint8"),
        (8, "NL80211_PMSR_FTM_REQ_ATTR_REQUEST_LCI", "flag"),
        (9, "NL80211_PMSR_FTM_REQ_ATTR_REQUEST_CIVICLOC", "flag"),
        (10, "NL80211_PMSR_FTM_REQ_ATTR_TRIGGER_BASED", "flag"),
        (11, "NL80211_PMSR_FTM_REQ_ATTR_NON_TRIGGER_BASED", "flag"),
    )


class pmsr_req_data(nla):
    """NL80211_PMSR_REQ_ATTR_DATA: indexed by measurement type."""

    nla_map = ((1, "NL80211_PMSR_TYPE_FTM", "pmsr_ftm_req"),)
    pmsr_ftm_req = pmsr_ftm_req


class pmsr_req(nla):
    """enum nl80211_peer_measurement_req"""

    nla_map = (
        (1, "NL80211_PMSR_REQ_ATTR_DATA", "pmsr_req_data"),
        (2, "NL80211_PMSR_REQ_ATTR_GET_AP_TSF", "flag"),
    )
    pmsr_req_data = pmsr_req_data


class pmsr_ftm_resp(nla):
    """enum nl80211_peer_measurement_ftm_resp"""

    nla_map = (
        (1, "NL80211_PMSR_FTM_RESP_ATTR_FAIL_REASON", "uint32"),
        (2, "NL80211_PMSR_FTM_RESP_ATTR_BURST_INDEX", "uint32"),
        (3, "NL80211_PMSR_FTM_RESP_ATTR_NUM_FTMR_ATTEMPTS", "uint32"),
        (4, "NL80211_PMSR_FTM_RESP_ATTR_NUM_FTMR_SUCCESSES", "uint32"),
        (5, "NL80211_PMSR_FTM_RESP_ATTR_BUSY_RETRY_TIME", "uint32"),
        (6, "NL80211_PMSR_FTM_RESP_ATTR_NUM_BURSTS_EXP", "uint8"),
        (7, "NL80211_PMSR_FTM_RESP_ATTR_BURST_DURATION", "uint8"),
        (8, "NL80211_PMSR_FTM_RESP_ATTR_FTMS_PER_BURST", "uint8"),
        (9, "NL80211_PMSR_FTM_RESP_ATTR_RSSI_AVG", "int32"),
        (10, "NL80211_PMSR_FTM_RESP_ATTR_RSSI_SPREAD", "int32"),
        (11, "NL80211_PMSR_FTM_RESP_ATTR_TX_RATE", "hex"),
        (12, "NL80211_PMSR_FTM_RESP_ATTR_RX_RATE", "hex"),
        (13, "NL80211_PMSR_FTM_RESP_ATTR_RTT_AVG", "int64"),
        (14, "NL80211_PMSR_FTM_RESP_ATTR_RTT_VARIANCE", "uint64"),
        (15, "NL80211_PMSR_FTM_RESP_ATTR_RTT_SPREAD", "uint64"),
        (16, "NL80211_PMSR_FTM_RESP_ATTR_DIST_AVG", "int64"),
        (17, "NL80211_PMSR_FTM_RESP_ATTR_DIST_VARIANCE", "uint64"),
        (18, "NL80211_PMSR_FTM_RESP_ATTR_DIST_SPREAD", "uint64"),
        (19, "NL80211_PMSR_FTM_RESP_ATTR_LCI", "hex"),
        (20, "NL80211_PMSR_FTM_RESP_ATTR_CIVICLOC", "hex"),
        (21, "NL80211_PMSR_FTM_RESP_ATTR_PAD", "hex"),
    )


class pmsr_resp_data(nla):
    """NL80211_PMSR_RESP_ATTR_DATA: indexed by measurement type."""

    nla_map = ((1, "NL80211_PMSR_TYPE_FTM", "pmsr_ftm_resp"),)
    pmsr_ftm_resp = pmsr_ftm_resp


class pmsr_resp(nla):
    """enum nl80211_peer_measurement_resp"""

    nla_map = (
        (1, "NL80211_PMSR_RESP_ATTR_DATA", "pmsr_resp_data"),
        (2, "NL80211_PMSR_RESP_ATTR_STATUS", "uint32"),
        (3, "NL80211_PMSR_RESP_ATTR_HOST_TIME", "uint64"),
        (4, "NL80211_PMSR_RESP_ATTR_AP_TSF", "uint64"),
        (5, "NL80211_PMSR_RESP_ATTR_FINAL", "flag"),
        (6, "NL80211_PMSR_RESP_ATTR_PAD", "hex"),
    )
    pmsr_resp_data = pmsr_resp_data


class pmsr_peer(nla):
    """enum nl80211_peer_measurement_peer_attrs"""

    nla_map = (
        (1, "NL80211_PMSR_PEER_ATTR_ADDR", "l2addr"),
        (2, "NL80211_PMSR_PEER_ATTR_CHAN", "pmsr_chan"),
        (3, "NL80211_PMSR_PEER_ATTR_REQ", "pmsr_req"),
        (4, "NL80211_PMSR_PEER_ATTR_RESP", "pmsr_resp"),
    )
    pmsr_chan = pmsr_chan
    pmsr_req = pmsr_req
    pmsr_resp = pmsr_resp


class pmsr_ftm_capa(nla):
    """enum nl80211_peer_measurement_ftm_capa"""

    nla_map = (
        (1, "NL80211_PMSR_FTM_CAPA_ATTR_ASAP", "flag"),
        (2, "NL80211_PMSR_FTM_CAPA_ATTR_NON_ASAP", "flag"),
        (3, "NL80211_PMSR_FTM_CAPA_ATTR_REQ_LCI", "flag"),
        (4, "NL80211_PMSR_FTM_CAPA_ATTR_REQ_CIVICLOC", "flag"),
        (5, "NL80211_PMSR_FTM_CAPA_ATTR_PREAMBLES", "uint32"),
        (6, "NL80211_PMSR_FTM_CAPA_ATTR_BANDWIDTHS", "uint32"),
        (7, "NL80211_PMSR_FTM_CAPA_ATTR_MAX_BURSTS_EXPONENT", "uint32"),
        (8, "NL80211_PMSR_FTM_CAPA_ATTR_MAX_FTMS_PER_BURST", "uint32"),
        (9, "NL80211_PMSR_FTM_CAPA_ATTR_TRIGGER_BASED", "flag"),
        (10, "NL80211_PMSR_FTM_CAPA_ATTR_NON_TRIGGER_BASED", "flag"),
    )


class pmsr_type_capa(nla):
    """NL80211_PMSR_ATTR_TYPE_CAPA: indexed by measurement type."""

    nla_map = ((1, "NL80211_PMSR_TYPE_FTM", "pmsr_ftm_capa"),)
    pmsr_ftm_capa = pmsr_ftm_capa


class pmsr_attrs(nla):
    """enum nl80211_peer_measurement_attrs: NL80211_ATTR_PEER_MEASUREMENTS' contents.

    PEERS is a list whose nesting index means nothing (requests number them 1..n; a result
    carries its one peer as 1), which is pyroute2's ``*`` array.
    """

    nla_map = (
        (1, "NL80211_PMSR_ATTR_MAX_PEERS", "uint32"),
        (2, "NL80211_PMSR_ATTR_REPORT_AP_TSF", "flag"),
        (3, "NL80211_PMSR_ATTR_RANDOMIZE_MAC_ADDR", "flag"),
        (4, "NL80211_PMSR_ATTR_TYPE_CAPA", "pmsr_type_capa"),
        (5, "NL80211_PMSR_ATTR_PEERS", "*pmsr_peer"),
    )
    pmsr_type_capa = pmsr_type_capa
    pmsr_peer = pmsr_peer


class pmsr_msg(genlmsg):
    """The nl80211 messages of peer measurement, with only the top-level attributes they use."""

    nla_map = (
        (ATTR_WIPHY, "NL80211_ATTR_WIPHY", "uint32"),
        (ATTR_IFINDEX, "NL80211_ATTR_IFINDEX", "uint32"),
        (ATTR_COOKIE, "NL80211_ATTR_COOKIE", "uint64"),
        (ATTR_WDEV, "NL80211_ATTR_WDEV", "uint64"),
        (ATTR_SPLIT_WIPHY_DUMP, "NL80211_ATTR_SPLIT_WIPHY_DUMP", "flag"),
        (ATTR_TIMEOUT, "NL80211_ATTR_TIMEOUT", "uint32"),
        (ATTR_PEER_MEASUREMENTS, "NL80211_ATTR_PEER_MEASUREMENTS", "pmsr_attrs"),
    )
    pmsr_attrs = pmsr_attrs


# -- checking bytes against the maps before pyroute2 reads them --------------------------------

_FIXED_SIZE = {
    "flag": 0,
    "uint8": 1,
    "uint16": 2,
    "uint32": 4,
    "int32": 4,
    "uint64": 8,
    "int64": 8,
    "l2addr": 6,
}


_Layout = dict[int, tuple[int | None, "type[nla] | None", bool]]
_LAYOUTS: dict[type[nla], _Layout] = {}


def _layout(cls: type[nla]) -> _Layout:
    """type -> (fixed size or None, nested class or None, is an array) from ``cls.nla_map``."""
    known = _LAYOUTS.get(cls)
    if known is not None:
        return known
    out: _Layout = {}
    for number, _name, kind in cls.nla_map:
        array = kind.startswith("*")
        kind = kind.lstrip("*")
        nested = getattr(cls, kind, None) if kind not in _FIXED_SIZE else None
        if isinstance(nested, type) and getattr(nested, "nla_map", None):  # one of the above
            out[number] = (None, nested, array)
        else:
            out[number] = (_FIXED_SIZE.get(kind), None, array)
    _LAYOUTS[cls] = out
    return out


def check_nest(buf: bytes, start: int, end: int, cls: type[nla]) -> None:
    """Raise MalformedMessage unless [start, end) is a well-formed attribute list of ``cls``."""
    layout = _layout(cls)
    for atype, begin, stop in attributes(buf, start, end):
        if atype not in layout:
            continue  # newer kernels add attributes: skipped, as the kernel's parsers do
        size, nested, array = layout[atype]
        if array:
            for _index, sub_begin, sub_stop in attributes(buf, begin, stop):
                if nested is not None:
                    check_nest(buf, sub_begin, sub_stop, nested)
        elif nested is not None:
            check_nest(buf, begin, stop, nested)
        elif size is not None and stop - begin != size:
            raise MalformedMessage(
                f"{cls.__name__} attribute {atype} has {stop - begin} bytes, not {size}"
            )


def _decoded(cls: type[nla], buf: bytes, begin: int, stop: int) -> Any:
    """The nest whose payload is [begin, stop) of ``buf``, checked, then parsed by pyroute2."""
    check_nest(buf, begin, stop, cls)
    nest = cls(data=buf, offset=begin - 4, length=stop - begin + 4)
    nest.decode()
    return nest


def _top_level(buf: bytes, msg: Message, wanted: int) -> tuple[int, int] | None:
    genl_cmd(buf, msg)
    for atype, begin, stop in attributes(buf, msg.offset + NLMSG_HDRLEN + GENL_HDRLEN, msg.end):
        if atype == wanted:
            return begin, stop
    return None


# -- capabilities ------------------------------------------------------------------------------


@dataclass(frozen=True)
class FtmCapability:
    """What the card's FTM initiator can do (NL80211_PMSR_FTM_CAPA_ATTR_*)."""

    asap: bool = False
    non_asap: bool = False
    request_lci: bool = False
    request_civicloc: bool = False
    preambles: int = 0  # bit per enum nl80211_preamble
    bandwidths: int = 0  # bit per enum nl80211_chan_width
    max_bursts_exponent: int | None = None  # None: any
    max_ftms_per_burst: int | None = None  # None: any
    trigger_based: bool = False
    non_trigger_based: bool = False


@dataclass(frozen=True)
class PmsrCapability:
    """The wiphy's NL80211_ATTR_PEER_MEASUREMENTS; ``ftm`` None: it measures, but not FTM."""

    max_peers: int
    report_ap_tsf: bool = False
    randomize_mac_addr: bool = False
    ftm: FtmCapability | None = None


def decode_capability(buf: bytes, msg: Message) -> PmsrCapability | None:
    """The peer-measurement capabilities in one GET_WIPHY reply, None if it holds none.

    A split dump spreads a wiphy over many messages; one of them carries these.
    """
    span = _top_level(buf, msg, ATTR_PEER_MEASUREMENTS)
    if span is None:
        return None
    attrs = _decoded(pmsr_attrs, buf, *span)
    ftm = attrs.get_nested("NL80211_PMSR_ATTR_TYPE_CAPA", "NL80211_PMSR_TYPE_FTM")
    return PmsrCapability(
        max_peers=attrs.get("NL80211_PMSR_ATTR_MAX_PEERS") or 0,
        report_ap_tsf=bool(attrs.get("NL80211_PMSR_ATTR_REPORT_AP_TSF")),
        randomize_mac_addr=bool(attrs.get("NL80211_PMSR_ATTR_RANDOMIZE_MAC_ADDR")),
        ftm=None if ftm is None else _ftm_capability(ftm),
    )


def _ftm_capability(ftm: Any) -> FtmCapability:
    def flag(name: str) -> bool:
        return bool(ftm.get(f"NL80211_PMSR_FTM_CAPA_ATTR_{name}"))

    return FtmCapability(
        asap=flag("ASAP"),
        non_asap=flag("NON_ASAP"),
        request_lci=flag("REQ_LCI"),
        request_civicloc=flag("REQ_CIVICLOC"),
        preambles=ftm.get("NL80211_PMSR_FTM_CAPA_ATTR_PREAMBLES") or 0,
        bandwidths=ftm.get("NL80211_PMSR_FTM_CAPA_ATTR_BANDWIDTHS") or 0,
        max_bursts_exponent=ftm.get("NL80211_PMSR_FTM_CAPA_ATTR_MAX_BURSTS_EXPONENT"),
        max_ftms_per_burst=ftm.get("NL80211_PMSR_FTM_CAPA_ATTR_MAX_FTMS_PER_BURST"),
        trigger_based=flag("TRIGGER_BASED"),
        non_trigger_based=flag("NON_TRIGGER_BASED"),
    )


# -- the request -------------------------------------------------------------------------------


class FtmPeer(NamedTuple):
    bssid: bytes  # 6 raw bytes
    freq_mhz: int


@dataclass(frozen=True)
class FtmSettings:
    """How every peer of a request is measured: one ASAP burst on the AP's 20 MHz channel.

    20 MHz because the configured channel is all that is known of an AP; the preamble is the
    plainest the card offers for it (legacy OFDM, else HT, VHT, HE).
    """

    width: int  # CHAN_WIDTH_20_NOHT or CHAN_WIDTH_20
    preamble: int
    ftms_per_burst: int
    burst_duration: int = 15  # 802.11 Table 9-257: 15 = no preference
    timeout_ms: int = 1000  # NL80211_ATTR_TIMEOUT: the driver ends the request by then

    FTMS_PER_BURST = 8  # the usual choice of Android and iw users: enough to average over

    @classmethod
    def for_card(cls, capa: PmsrCapability) -> FtmSettings | str:
        """Settings the card accepts, or why it cannot range here."""
        ftm = capa.ftm
        if ftm is None:
            return "its peer measurement has no FTM"
        if capa.max_peers < 1:
            return "it ranges to no peers at once"
        if not ftm.asap:
            return "its FTM initiator has no ASAP mode"
        if ftm.bandwidths & (1 << CHAN_WIDTH_20_NOHT):
            width = CHAN_WIDTH_20_NOHT
        elif ftm.bandwidths & (1 << CHAN_WIDTH_20):
            width = CHAN_WIDTH_20
        else:
            return "its FTM initiator has no 20 MHz channels"
        for preamble in (PREAMBLE_LEGACY, PREAMBLE_HT, PREAMBLE_VHT, PREAMBLE_HE):
            if ftm.preambles & (1 << preamble):
                break
        else:
            return "its FTM initiator has no 2.4/5 GHz preamble"
        per_burst = cls.FTMS_PER_BURST
        if ftm.max_ftms_per_burst:
            per_burst = min(per_burst, ftm.max_ftms_per_burst)
        return cls(width=width, preamble=preamble, ftms_per_burst=per_burst)


def start_attrs(ifindex: int, peers: Iterable[FtmPeer], settings: FtmSettings) -> list[Any]:
    """PEER_MEASUREMENT_START's attributes for ``pmsr_msg``: one ASAP burst to each peer."""
    ftm = [
        ["NL80211_PMSR_FTM_REQ_ATTR_ASAP", True],
        ["NL80211_PMSR_FTM_REQ_ATTR_PREAMBLE", settings.preamble],
        ["NL80211_PMSR_FTM_REQ_ATTR_NUM_BURSTS_EXP", 0],  # 2**0 = one burst
        ["NL80211_PMSR_FTM_REQ_ATTR_BURST_PERIOD", 0],
        ["NL80211_PMSR_FTM_REQ_ATTR_BURST_DURATION", settings.burst_duration],
        ["NL80211_PMSR_FTM_REQ_ATTR_FTMS_PER_BURST", settings.ftms_per_burst],
    ]
    data = {"attrs": [["NL80211_PMSR_TYPE_FTM", {"attrs": ftm}]]}
    request = {"attrs": [["NL80211_PMSR_REQ_ATTR_DATA", data]]}
    peer_list = []
    for peer in peers:
        chan = [["NL80211_ATTR_WIPHY_FREQ", peer.freq_mhz]]
        if settings.width != CHAN_WIDTH_20_NOHT:  # 20_NOHT is what a bare frequency means
            chan.append(["NL80211_ATTR_CHANNEL_WIDTH", settings.width])
            chan.append(["NL80211_ATTR_CENTER_FREQ1", peer.freq_mhz])
        peer_list.append(
            {
                "attrs": [
                    ["NL80211_PMSR_PEER_ATTR_ADDR", peer.bssid.hex(":")],
                    ["NL80211_PMSR_PEER_ATTR_CHAN", {"attrs": chan}],
                    ["NL80211_PMSR_PEER_ATTR_REQ", request],
                ]
            }
        )
    return [
        ["NL80211_ATTR_IFINDEX", ifindex],
        ["NL80211_ATTR_TIMEOUT", settings.timeout_ms],
        ["NL80211_ATTR_PEER_MEASUREMENTS", {"attrs": [["NL80211_PMSR_ATTR_PEERS", peer_list]]}],
    ]


PMSR_ATTR_PEERS = 5
PMSR_PEER_ATTR_CHAN = 2


def peer_of_channel(request: bytes, offset: int) -> int | None:
    """Which peer (0-based, in request order) a START's refusal points into the channel of.

    net/wireless/pmsr.c parses each peer's NL80211_PMSR_PEER_ATTR_CHAN with
    nl80211_parse_chandef, whose refusals of the frequency ("Unknown channel", "Channel is
    disabled") name that peer's attribute in the extended ack: that AP's channel is the
    trouble, not the card. An offset anywhere else (the FTM settings every peer shares, the
    peer count) or None names no peer's channel."""
    msg = split_messages(request)[0]
    top = _top_level(request, msg, ATTR_PEER_MEASUREMENTS)
    if top is None:
        return None
    for atype, begin, stop in attributes(request, *top):
        if atype != PMSR_ATTR_PEERS:
            continue
        for index, (_number, peer_begin, peer_stop) in enumerate(attributes(request, begin, stop)):
            for kind, chan_begin, chan_stop in attributes(request, peer_begin, peer_stop):
                if kind == PMSR_PEER_ATTR_CHAN and chan_begin - 4 <= offset < chan_stop:
                    return index
    return None


# -- results -----------------------------------------------------------------------------------


class PeerResult(NamedTuple):
    """One PEER_MEASUREMENT_RESULT: one peer's burst (or why there is none)."""

    bssid: bytes
    status: int  # STATUS_*
    final: bool  # the peer's last result of this request, if the driver says (iwlwifi does not)
    host_time_ns: int | None  # CLOCK_BOOTTIME of the measurement
    cookie: int | None
    range: Range | None  # SUCCESS with a distance or RTT
    fail_reason: int | None = None  # FAILURE: NL80211_PMSR_FTM_FAILURE_*
    busy_retry_s: int | None = None  # FAILURE peer busy: when the peer said to retry

    @property
    def why(self) -> str:
        """The status (and the FTM failure reason) in words, for logs and stats."""
        text = STATUS_NAMES.get(self.status, f"status {self.status}")
        if self.fail_reason is not None:
            reason = self.fail_reason
            name = FAILURE_NAMES[reason] if reason < len(FAILURE_NAMES) else f"reason {reason}"
            text = f"{text}: {name}"
        if self.status == STATUS_SUCCESS and self.range is None:
            text = "success without distance or RTT"
        return text


class MeasurementComplete(NamedTuple):
    cookie: int | None


def decode_event(buf: bytes, msg: Message) -> PeerResult | MeasurementComplete | None:
    """A PEER_MEASUREMENT_RESULT or _COMPLETE message; None for any other command."""
    cmd = genl_cmd(buf, msg)
    if cmd not in (CMD_PEER_MEASUREMENT_RESULT, CMD_PEER_MEASUREMENT_COMPLETE):
        return None
    cookie_span = _top_level(buf, msg, ATTR_COOKIE)
    cookie = None
    if cookie_span is not None:
        if cookie_span[1] - cookie_span[0] != 8:
            raise MalformedMessage("cookie is not 8 bytes")
        cookie = int.from_bytes(buf[cookie_span[0] : cookie_span[1]], "little")
    if cmd == CMD_PEER_MEASUREMENT_COMPLETE:
        return MeasurementComplete(cookie)
    span = _top_level(buf, msg, ATTR_PEER_MEASUREMENTS)
    if span is None:
        raise MalformedMessage("measurement result without NL80211_ATTR_PEER_MEASUREMENTS")
    peers = _decoded(pmsr_attrs, buf, *span).get("NL80211_PMSR_ATTR_PEERS")
    if not peers:
        raise MalformedMessage("measurement result without a peer")
    return _peer_result(peers[0], cookie)


def _peer_result(peer: Any, cookie: int | None) -> PeerResult:
    addr = peer.get("NL80211_PMSR_PEER_ATTR_ADDR")
    resp = peer.get("NL80211_PMSR_PEER_ATTR_RESP")
    if addr is None or resp is None:
        raise MalformedMessage("measurement result without the peer's address or response")
    status = resp.get("NL80211_PMSR_RESP_ATTR_STATUS")
    if status is None:
        raise MalformedMessage("measurement result without a status")
    bssid = bytes.fromhex(addr.replace(":", ""))
    ftm = resp.get_nested("NL80211_PMSR_RESP_ATTR_DATA", "NL80211_PMSR_TYPE_FTM")

    def value(name: str) -> Any:
        return None if ftm is None else ftm.get(f"NL80211_PMSR_FTM_RESP_ATTR_{name}")

    measured = _range(bssid, value) if status == STATUS_SUCCESS else None
    return PeerResult(
        bssid=bssid,
        status=status,
        final=bool(resp.get("NL80211_PMSR_RESP_ATTR_FINAL")),
        host_time_ns=resp.get("NL80211_PMSR_RESP_ATTR_HOST_TIME") or None,
        cookie=cookie,
        range=measured,
        fail_reason=value("FAIL_REASON") if status == STATUS_FAILURE else None,
        busy_retry_s=value("BUSY_RETRY_TIME"),
    )


def _range(bssid: bytes, value: Any) -> Range | None:
    """The burst as a Range: distance in mm (else RTT in ps), variance as std, RSSI in 1/2 dBm."""
    dist_mm, rtt_ps = value("DIST_AVG"), value("RTT_AVG")
    if dist_mm is not None:
        distance = dist_mm / 1000
    elif rtt_ps is not None:
        distance = rtt_ps * _PS_TO_M
    else:
        return None
    dist_var, rtt_var = value("DIST_VARIANCE"), value("RTT_VARIANCE")
    if dist_var is not None:
        std: float | None = math.sqrt(dist_var) / 1000
    elif rtt_var is not None:
        std = math.sqrt(rtt_var) * _PS_TO_M
    else:
        std = None
    rssi = value("RSSI_AVG")
    return Range(
        mac=bssid.hex(":").upper(),
        distance_m=distance,
        std_m=std,
        rtt_ps=None if rtt_ps is None else float(rtt_ps),
        rssi_dbm=None if rssi is None else rssi / 2,
        attempts=value("NUM_FTMR_ATTEMPTS") or 0,
        successes=value("NUM_FTMR_SUCCESSES") or 0,
    )
