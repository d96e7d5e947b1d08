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


def rate_in(times: list[float], start: float, end: float) -> float:
    """Positions per second received in [start, end)."""
    return sum(start <= t < end for t in times) / (end - start)


def test_a_status_flood_leaves_positions_at_their_rate_and_is_counted(tmp_path) -> None:
    port = free_port()
    sub = Subscriber(port)
    daemon = Daemon(tmp_path, port).start()
    try:
        assert wait_for(lambda: len(sub.times()) >= 10, 30), daemon.output()
        # the rate without a flood, measured just before it on the same (possibly loaded)
        # host: the flood is judged against what this daemon does here, not against 10 Hz
        calm_start = time.time()
        time.sleep(FLOOD_S - 0.5)
        calm_end = time.time()
        before = sub.status()["queries"]
        # a real flood comes over the network from another machine; here its sender shares the
        # daemon's CPUs, so it runs at a lower priority, lest the test measure the CPU it takes
        # on a loaded host rather than what the daemon does with the queries (at the lowest,
        # beside two busy loops, it is starved below the limiter's rate and floods nothing)
        query = [str(FLOODER), endpoint(port), bus.status_selector(), str(FLOOD_S)]
        flooder = subprocess.Popen(
            ["nice", "-n", "10", sys.executable, *query],
            stdout=subprocess.PIPE,
            text=True,
        )
        time.sleep(0.5)  # the flooder's session start
        start = time.time()
        time.sleep(FLOOD_S - 0.5)
        end = time.time()
        out, _ = flooder.communicate(timeout=30)
        flood = json.loads(out)
        after = sub.status()["queries"]
    finally:
        code = daemon.stop(signal.SIGTERM)
        sub.close()
    assert code == 0, daemon.output()
    times = sub.times()
    calm, flooded = rate_in(times, calm_start, calm_end), rate_in(times, start, end)
    refused = after["refused"] - before["refused"]
    answered = after["answered"] - before["answered"]
    capacity = after["burst"] + after["limit_per_s"] * FLOOD_S  # what the limiter lets through
    print(
        f"flood {flood}, positions {calm:.1f} Hz calm, {flooded:.1f} Hz flooded, "
        f"answered {answered}, refused {refused}"
    )
    assert flood["sent"] > 2 * capacity  # it was a flood: most of it had to be refused
    assert calm >= 5.0, calm  # the daemon ran at all on this host
    assert flooded >= 0.8 * calm, (calm, flooded, flood)
    assert refused > 0 and answered + refused <= flood["sent"] + 10
    assert answered <= capacity + 2 * after["limit_per_s"] + 10  # its last replies came later
