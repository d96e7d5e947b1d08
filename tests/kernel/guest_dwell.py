"""In the guest: how long the kernel takes to scan one channel, and all of them, back to back.

Prints one JSON object: median trigger-to-NEW_SCAN_RESULTS seconds per channel list.
"""

from __future__ import annotations

import json
import socket
import statistics
import sys
import time

from pyroute2.netlink.nl80211 import NL80211

from driverwom.radios.nl80211.link import CMD_NEW_SCAN_RESULTS, CMD_SCAN_ABORTED, Nl80211Link


def durations(link: Nl80211Link, ifindex: int, freqs: list[int], count: int) -> list[float]:
    out: list[float] = []
    while len(out) < count:
        started = time.monotonic()
        link.trigger_scan(ifindex, freqs)
        ended = None
        while ended is None:
            link.wait_readable(2.0)
            for event in link.poll_events():
                if event.ifindex == ifindex and event.cmd == CMD_NEW_SCAN_RESULTS:
                    ended = time.monotonic()
                elif event.ifindex == ifindex and event.cmd == CMD_SCAN_ABORTED:
                    ended = -1.0
            if time.monotonic() - started > 3:
                ended = -1.0
        if ended > 0:
            out.append(ended - started)
    return out


def main() -> None:
    ifname, count = sys.argv[1], int(sys.argv[2])
    sock = NL80211()
    sock.bind()
    sock.add_membership("scan")
    link = Nl80211Link(sock)
    ifindex = socket.if_nametoindex(ifname)
    result = {}
    for label, freqs in (("1", [2437]), ("3", [2412, 2437, 2462])):
        times = durations(link, ifindex, freqs, count)
        result[label] = {"median": statistics.median(times), "min": min(times), "max": max(times)}
    print(json.dumps(result))


if __name__ == "__main__":
    main()
