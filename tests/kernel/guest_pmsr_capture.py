"""In the guest: capture the raw nl80211 bytes of peer measurement, as fixtures for the decoder.

``guest_pmsr_capture.py OUT_DIR IFNAME PEER@MHZ...`` writes, in pyroute2's hex dump format
(``pyroute2.common.load_dump`` reads each file back as one byte string of whole netlink
messages, datagram after datagram):

- ``wiphy_pmsr.dump``: the split GET_WIPHY dump of IFNAME's wiphy, which carries its
  peer-measurement capabilities (NL80211_ATTR_PEER_MEASUREMENTS);
- ``pmsr_events.dump``: everything the kernel sent this socket after one
  PEER_MEASUREMENT_START to the peers (the reply with the cookie, the ACK, one
  PEER_MEASUREMENT_RESULT per peer, PEER_MEASUREMENT_COMPLETE).

It prints a JSON summary (commands seen, cookie) on stdout. The results are unicast to the
socket that started the measurement, so this tool starts it itself rather than listening.
"""

from __future__ import annotations

import json
import select
import socket
import sys
import time
from pathlib import Path

import guest_nla as nla

CMD_GET_WIPHY, CMD_GET_INTERFACE = 1, 5
CMD_PMSR_START, CMD_PMSR_RESULT, CMD_PMSR_COMPLETE = 131, 132, 133
ATTR_WIPHY, ATTR_IFINDEX, ATTR_WIPHY_FREQ, ATTR_COOKIE = 1, 3, 38, 88
ATTR_CHANNEL_WIDTH, ATTR_CENTER_FREQ1, ATTR_SPLIT_WIPHY_DUMP = 159, 160, 174
ATTR_PEER_MEASUREMENTS = 273
PMSR_PEERS, PEER_ADDR, PEER_CHAN, PEER_REQ, REQ_DATA, TYPE_FTM = 5, 1, 2, 3, 1, 1
FTM_ASAP, FTM_PREAMBLE, FTM_FTMS_PER_BURST = 1, 2, 6
CHAN_WIDTH_20, PREAMBLE_HT = 1, 1
WAIT_S = 20.0  # the medium answers within a burst's time; the emulated CPU is slow


def hexdump(datagrams: list[tuple[str, bytes]]) -> str:
    lines = []
    for n, (what, data) in enumerate(datagrams, 1):
        lines.append(f"# datagram {n}: {what}, {len(data)} bytes")
        words = [":".join(f"{b:02x}" for b in data[i : i + 4]) for i in range(0, len(data), 4)]
        lines.extend(" ".join(words[i : i + 8]) for i in range(0, len(words), 8))
        lines.append("")
    return "\n".join(lines)


def describe(data: bytes) -> str:
    """What a datagram holds, e.g. ``190 x NEW_WIPHY``."""
    names = {3: "NEW_WIPHY", CMD_PMSR_RESULT: "PEER_MEASUREMENT_RESULT"}
    names[CMD_PMSR_COMPLETE] = "PEER_MEASUREMENT_COMPLETE"
    parts: list[list] = []
    for kind, _seq, cmd, body in nla.messages(data):
        if kind == nla.NLMSG_DONE:
            name = "NLMSG_DONE"
        elif kind == nla.NLMSG_ERROR:
            name = f"NLMSG_ERROR {nla.error_code(body)}"
        else:
            name = names.get(cmd, f"cmd {cmd}")
        if parts and parts[-1][1] == name:
            parts[-1][0] += 1
        else:
            parts.append([1, name])
    return ", ".join(name if n == 1 else f"{n} x {name}" for n, name in parts)


def receive(sock: socket.socket, until: float) -> bytes | None:
    left = until - time.monotonic()
    if left <= 0 or not select.select([sock], [], [], left)[0]:
        return None
    return sock.recv(65536)


def main() -> int:
    out = Path(sys.argv[1])
    ifname = sys.argv[2]
    peers = [
        (nla.attr(PEER_ADDR, bytes.fromhex(p.split("@")[0].replace(":", ""))), int(p.split("@")[1]))
        for p in sys.argv[3:]
    ]
    from pyroute2.netlink.generic import GenericNetlinkSocket
    from pyroute2.netlink.nl80211 import nl80211cmd

    genl = GenericNetlinkSocket()
    genl.bind("nl80211", nl80211cmd)
    family = genl.prid
    sock = genl.asyncore.socket
    ifindex = socket.if_nametoindex(ifname)

    sock.send(nla.genl_message(family, CMD_GET_INTERFACE, nla.u32(ATTR_IFINDEX, ifindex), seq=1))
    wiphy = None
    while wiphy is None:
        data = receive(sock, time.monotonic() + 5)
        if data is None:
            raise SystemExit("capture: no GET_INTERFACE reply")
        for _kind, seq, _cmd, body in nla.messages(data):
            if seq == 1 and ATTR_WIPHY in nla.table(body):
                wiphy = int.from_bytes(nla.table(body)[ATTR_WIPHY], "little")

    dump = []
    request = nla.u32(ATTR_WIPHY, wiphy) + nla.flag(ATTR_SPLIT_WIPHY_DUMP)
    sock.send(
        nla.genl_message(family, CMD_GET_WIPHY, request, nla.NLM_F_REQUEST | nla.NLM_F_DUMP, seq=2)
    )
    done = False
    while not done:
        data = receive(sock, time.monotonic() + 5)
        if data is None:
            raise SystemExit("capture: GET_WIPHY dump never ended")
        dump.append((describe(data), data))
        done = any(kind == nla.NLMSG_DONE for kind, *_ in nla.messages(data))
    (out / "wiphy_pmsr.dump").write_text(hexdump(dump))

    ftm = nla.nest(
        TYPE_FTM,
        nla.flag(FTM_ASAP),
        nla.u32(FTM_PREAMBLE, PREAMBLE_HT),
        nla.u8(FTM_FTMS_PER_BURST, 8),
    )
    peer_attrs = [
        nla.nest(
            i,
            addr,
            nla.nest(
                PEER_CHAN,
                nla.u32(ATTR_WIPHY_FREQ, mhz),
                nla.u32(ATTR_CHANNEL_WIDTH, CHAN_WIDTH_20),
                nla.u32(ATTR_CENTER_FREQ1, mhz),
            ),
            nla.nest(PEER_REQ, nla.nest(REQ_DATA, ftm)),
        )
        for i, (addr, mhz) in enumerate(peers, 1)
    ]
    start = nla.u32(ATTR_IFINDEX, ifindex) + nla.nest(
        ATTR_PEER_MEASUREMENTS, nla.nest(PMSR_PEERS, *peer_attrs)
    )
    sock.send(
        nla.genl_message(family, CMD_PMSR_START, start, nla.NLM_F_REQUEST | nla.NLM_F_ACK, seq=3)
    )
    events = []
    seen: list[int] = []
    cookie = None
    until = time.monotonic() + WAIT_S
    while CMD_PMSR_COMPLETE not in seen:
        data = receive(sock, until)
        if data is None:
            break
        events.append((describe(data), data))
        for kind, _seq, cmd, body in nla.messages(data):
            if kind == nla.NLMSG_ERROR and nla.error_code(body):
                print(json.dumps({"error": nla.error_code(body)}))
                return 1
            if cmd in (CMD_PMSR_START, CMD_PMSR_RESULT, CMD_PMSR_COMPLETE):
                seen.append(cmd)
                cookie = nla.table(body).get(ATTR_COOKIE, b"") or cookie
    (out / "pmsr_events.dump").write_text(hexdump(events))
    summary = {
        "wiphy": wiphy,
        "family": family,
        "dump_datagrams": len(dump),
        "events": [d for d, _ in events],
        "cookie": int.from_bytes(cookie, "little") if cookie else None,
        "complete": CMD_PMSR_COMPLETE in seen,
    }
    print(json.dumps(summary))
    genl.close()
    return 0 if summary["complete"] else 1


if __name__ == "__main__":
    sys.exit(main())
