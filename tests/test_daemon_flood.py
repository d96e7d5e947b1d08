"""A status-query flood from one peer must not hold up positions: the daemon answers a
bounded number of queries per second and counts the rest.

The daemon and the flooder are real subprocesses with their own zenoh sessions on loopback;
the positions are counted by a subscriber in this process, which only receives.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

from helpers.daemon import Daemon, Subscriber
from helpers.zenoh_peers import endpoint, free_port, wait_for

from driverwom import bus

FLOODER = Path(__file__).parent / "helpers" / "status_flooder.py"
FLOOD_S = 3.0


def test_a_status_flood_leaves_positions_at_their_rate_and_is_counted(tmp_path) -> None:
    port = free_port()
    sub = Subscriber(port)
    daemon = Daemon(tmp_path, port).start()
    try:
        assert wait_for(lambda: len(sub.times()) >= 10, 30), daemon.output()
        before = sub.status()["queries"]
        # a real flood comes over the network from another machine; here its sender shares the
        # daemon's CPUs, so it runs at the lowest priority, lest the test measure the CPU it
        # takes on a loaded host rather than what the daemon does with the queries
        query = [str(FLOODER), endpoint(port), bus.status_selector(), str(FLOOD_S)]
        flooder = subprocess.Popen(
            ["nice", "-n", "19", sys.executable, *query],
            stdout=subprocess.PIPE,
            text=True,
        )
        time.sleep(0.5)  # the flooder's session start
        start = time.time()
        time.sleep(FLOOD_S - 0.5)
        received = [t for t in sub.times() if t >= start]
        window = time.time() - start
        out, _ = flooder.communicate(timeout=30)
        flood = json.loads(out)
        after = sub.status()["queries"]
    finally:
        code = daemon.stop(signal.SIGTERM)
        sub.close()
    assert code == 0, daemon.output()
    rate = len(received) / window
    refused = after["refused"] - before["refused"]
    answered = after["answered"] - before["answered"]
    print(f"flood {flood}, positions {rate:.1f} Hz, answered {answered}, refused {refused}")
    assert flood["sent"] > 10 * after["limit_per_s"] * FLOOD_S  # it was a flood
    assert rate >= 8.0, (rate, flood)  # >= 80 % of 10 Hz while it lasted
    assert refused > 0 and answered + refused <= flood["sent"] + 10
    assert answered <= after["burst"] + after["limit_per_s"] * (FLOOD_S + 2) + 10
