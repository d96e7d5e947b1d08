"""Cost of reading one 60-BSS GET_SCAN dump: pyroute2's full decode vs our raw decoder + filter.

The dump is built from the captured replies in tests/fixtures/nl80211/ (each repeated with its
own BSSID, three of them floor8's access points), as one buffer of NEW_SCAN_RESULTS messages
followed by NLMSG_DONE. Prints microseconds per dump and the ratio; exits 0.

    .venv/bin/python bench/bench_nl80211_parse.py
"""

from __future__ import annotations

import struct
import timeit
from collections.abc import Callable
from pathlib import Path

from pyroute2.common import load_dump
from pyroute2.netlink.nl80211 import MarshalNl80211, nl80211cmd

from driverwom.config import load_config
from driverwom.radios.nl80211.decode import decode_dump, split_messages
from driverwom.radios.nl80211.fresh import FreshnessFilter, boottime_ns
from driverwom.scan import Reading

ROOT = Path(__file__).resolve().parent.parent
FIXTURES = ROOT / "tests" / "fixtures" / "nl80211"
FAMILY = 0x1C
BSS_COUNT = 60
BSSID_ATTR = struct.pack("=HH", 10, 1)


def captured_messages() -> list[bytes]:
    with open(FIXTURES / "iw_scan_rsp.dump") as f:
        buf = load_dump(f)
    messages = [buf[m.offset : m.end] for m in split_messages(buf)]
    hex_text = [
        line.split("#", 1)[0]
        for line in (FIXTURES / "wl_nl80211_get_scan_reply.txt").read_text().splitlines()
    ]
    payload = bytes.fromhex("".join(hex_text).replace(" ", ""))
    messages.append(struct.pack("=IHHII", 16 + len(payload), FAMILY, 2, 1, 1) + payload)
    return messages


def build_dump(wanted: list[bytes]) -> bytes:
    templates = captured_messages()
    parts = []
    for index in range(BSS_COUNT):
        template = templates[index % len(templates)]
        old = template[template.index(BSSID_ATTR) + 4 :][:6]
        new = wanted[index // 20] if index % 20 == 7 else bytes([0x02, 0, 0, 0, 0, index])
        parts.append(template.replace(BSSID_ATTR + old, BSSID_ATTR + new))
    parts.append(struct.pack("=IHHIIi", 20, 3, 2, 1, 1, 0))  # NLMSG_DONE
    return b"".join(parts)


def read_period(
    dump: bytes, wanted: frozenset[bytes], fresh: FreshnessFilter
) -> tuple[Reading, ...]:
    """What the radio does per period after the socket read; every BSS counts as new."""
    now = boottime_ns()
    entries = decode_dump(dump, wanted)
    fresh.reported.clear()  # every period "new", so the Reading path is measured too
    return tuple(
        Reading(b.mac, b.signal_mbm / 100, b.freq_mhz * 1_000_000, "", age / 1e9)
        for b, age in fresh.fresh(entries, now)
        if b.signal_mbm is not None and b.freq_mhz is not None  # as the radio skips them
    )


def per_call_us(func: Callable[[], object], number: int) -> float:
    return min(timeit.repeat(func, number=number, repeat=5)) / number * 1e6


def main() -> None:
    site = load_config(ROOT / "etc" / "driverwom" / "floor8.xml")
    wanted_list = [bytes.fromhex(mac.replace(":", "")) for mac in site.macs()]
    wanted = frozenset(wanted_list)
    dump = build_dump(wanted_list)

    marshal = MarshalNl80211()
    marshal.msg_map[FAMILY] = nl80211cmd
    full = list(marshal.parse(dump))
    assert sum(1 for m in full if m.get_attr("NL80211_ATTR_BSS")) == BSS_COUNT
    assert len(decode_dump(dump)) == BSS_COUNT
    assert sorted(b.mac for b in decode_dump(dump, wanted)) == sorted(site.macs())

    def pyroute2_full() -> None:
        list(marshal.parse(dump))

    def ours_all() -> None:
        decode_dump(dump)

    def ours_filtered() -> None:
        decode_dump(dump, wanted)

    fresh = FreshnessFilter(first_max_age_ns=10**12)

    def ours_scan() -> None:
        assert len(read_period(dump, wanted, fresh)) == 3

    reference = per_call_us(pyroute2_full, 20)
    rows = [
        ("pyroute2 full decode (MarshalNl80211.parse)", reference),
        ("raw decoder, all 60 BSS", per_call_us(ours_all, 100)),
        ("raw decoder + filter to 3 configured APs", per_call_us(ours_filtered, 500)),
        ("  + freshness filter + Reading objects", per_call_us(ours_scan, 500)),
    ]
    print(f"nl80211 GET_SCAN dump: {BSS_COUNT} BSS, {len(dump)} bytes, {len(site)} configured APs")
    for label, us in rows:
        ratio = "" if us is reference else f"  pyroute2/ours = {reference / us:5.1f}"
        print(f"  {label:<46} {us:9.1f} us/dump{ratio}")
    per_scan = rows[-1][1]
    print(
        f"  hot path at 10 Hz: {per_scan * 10 / 1e6 * 100:.3f} % of one core "
        f"(pyroute2: {reference * 10 / 1e6 * 100:.2f} %)"
    )


if __name__ == "__main__":
    main()
