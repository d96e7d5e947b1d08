"""The lock-free hand-off under real concurrent writers: never a torn value."""

from __future__ import annotations

import sys
import threading
import time

import pytest

from driverwom.jiwy.mailbox import Mailbox


@pytest.mark.parametrize("writers", [1, 2])
def test_reader_never_sees_a_torn_value_under_concurrent_writers(writers):
    box: Mailbox = Mailbox((0, 0.0, 0.0, 0.0))
    stop = threading.Event()
    written = [0] * writers

    def writer(slot: int) -> None:
        sign, n = (1, -1)[slot], 0
        while not stop.is_set():
            n += 1
            # Every field derives from n, so a mix of two puts is detectable.
            box.put((sign * n, sign * n * 2.0, sign * n * 3.0, sign * n * 0.5))
            written[slot] = n

    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-5)  # force frequent thread switches
    threads = [threading.Thread(target=writer, args=(i,)) for i in range(writers)]
    try:
        for t in threads:
            t.start()
        last_seq, reads, changes = 0, 0, 0
        while changes < 500 and reads < 20_000_000:
            seq, (n, a, b, c) = box.get()
            reads += 1
            assert a == n * 2.0 and b == n * 3.0 and c == n * 0.5, (n, a, b, c)
            if writers == 1:  # one writer: the sequence number never goes back
                assert seq >= last_seq and abs(n) == seq
            changes += seq != last_seq
            last_seq = seq
            if reads % 256 == 0:
                time.sleep(0)  # let the writers in more often than the switch interval does
    finally:
        stop.set()
        for t in threads:
            t.join()
        sys.setswitchinterval(old)
    assert changes >= 500  # the reader really raced the writers
    assert all(written)


def test_initial_value_has_sequence_zero():
    box: Mailbox = Mailbox(None)
    assert box.get() == (0, None)
    box.put((1.0,))
    assert box.get() == (1, (1.0,))
