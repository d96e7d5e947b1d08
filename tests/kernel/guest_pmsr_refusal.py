"""In the guest: what the real kernel says when one peer of a PEER_MEASUREMENT_START is on a
channel the wiphy does not have, through driverwom's own ranging link (extended acks on).

``guest_pmsr_refusal.py IFNAME PEER@MHZ...`` prints one JSON object: the errno, the kernel's
words, the offset its extended ack names and the peer driverwom finds there (or that the
START was accepted). The radio blames an AP on exactly that: net/wireless/pmsr.c naming a
peer's channel attribute.
"""

from __future__ import annotations

import json
import socket
import sys

from pyroute2.netlink.nl80211 import NL80211

from driverwom.radios.nl80211.link import Nl80211Link, Refused
from driverwom.radios.nl80211.pmsr import FtmPeer, FtmSettings


def main() -> int:
    ifname = sys.argv[1]
    peers = []
    for arg in sys.argv[2:]:
        mac, mhz = arg.split("@")
        peers.append(FtmPeer(bytes.fromhex(mac.replace(":", "")), int(mhz)))
    sock = NL80211()
    sock.bind()
    link = Nl80211Link(sock, reply_timeout=10.0)  # the emulated CPU is slow
    try:
        link.enable_ext_ack()
        ifindex = socket.if_nametoindex(ifname)
        capability = link.pmsr_capability(ifindex)
        assert capability is not None, "the ranging radio has no peer measurement"
        settings = FtmSettings.for_card(capability)
        assert not isinstance(settings, str), settings
        try:
            link.start_ranging(ifindex, peers, settings)
            out: dict[str, object] = {"accepted": True}
        except Refused as exc:
            out = {"errno": exc.code, "reason": exc.reason, "offset": exc.offset}
            out["peer"] = exc.peer
    finally:
        link.close()  # a request it started is aborted with it
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
