"""Run as a script: flood a daemon's status queryable from one zenoh peer for a bounded time.

``python status_flooder.py ENDPOINT SELECTOR SECONDS``; prints how many queries it sent and
how many replies came back, as one JSON line. Loopback only: the endpoint is the test's.
"""

from __future__ import annotations

import json
import sys
import threading
import time

from driverwom import bus


def main() -> None:
    endpoint, selector, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
    assert endpoint.startswith("tcp/127.0.0.1:"), "floods stay on loopback"
    overrides = bus.client_overrides([endpoint])
    overrides["scouting/gossip/enabled"] = False
    replies = 0
    lock = threading.Lock()

    def on_reply(reply: object) -> None:
        nonlocal replies
        with lock:
            replies += 1

    sent = 0
    with bus.open_session(None, overrides) as session:
        time.sleep(0.5)  # let the session learn where the queryable is
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            session.get(selector, on_reply, timeout=1.0)
            sent += 1
        time.sleep(1.0)  # the last replies
    print(json.dumps({"sent": sent, "replies": replies}), flush=True)


if __name__ == "__main__":
    main()
