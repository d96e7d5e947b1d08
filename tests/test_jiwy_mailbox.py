"""The lock-free hand-off under real concurrent writers: never a torn value, never going back."""

from __future__ import annotations

import sys
import threading

from driverwom.jiwy.mailbox import Mailbox


def test_reader_never_sees_a_torn_or_older_value_under_concurrent_writers():
    box: Mailbox = Mailbox((0, 0.0, 0.0, 0.0))
    stop = threading.Event()
    written = [0, 0]

    def writer(slot: int, sign: int) -> None:
        n = 0
        while not stop.is_set():
            n += 1
            # Every field derives from n, so a mix of two puts is detectable.
            box.put((sign * n, sign * n * 2.0, sign * n * 3.0, sign * n * 0.5))
            written[slot] = n

    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # force thread switches between every few bytecodes
    threads = [threading.Thread(target=writer, args=(0, 1)),
               threading.Thread(target=writer, args=(1, -1))]
    try:
        for t in threads:
            t.start()
        last_seq, reads, changes = 0, 0, 0
        while reads < 200_000:
            seq, (n, a, b, c) = box.get()
            reads += 1
            assert a == n * 2.0 and b == n * 3.0 and c == n * 0.5, (n, a, b, c)
            assert seq >= last_seq
            changes += seq != last_seq
            last_seq = seq
    finally:
        stop.set()
        for t in threads:
            t.join()
        sys.setswitchinterval(old)
    assert changes > 100  # the reader really raced the writers
    assert written[0] > 0 and written[1] > 0
    # Sequence numbers are unique across both writers: the last one equals the number of puts.
    assert box.get()[0] == written[0] + written[1]


def test_initial_value_has_sequence_zero():
    box: Mailbox = Mailbox(None)
    assert box.get() == (0, None)
    box.put((1.0,))
    assert box.get() == (1, (1.0,))
