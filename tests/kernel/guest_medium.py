"""In the guest: a wireless medium for mac80211_hwsim that knows where every radio is.

``guest_medium.py SITE.json OUT_DIR`` creates one radio that can range (HWSIM_CMD_NEW_RADIO with
peer-measurement capabilities, destroyed with this process), registers as the medium
(HWSIM_CMD_REGISTER) and then, until SIGTERM:

- delivers every frame any radio sends to the other radios (HWSIM_CMD_FRAME), each with the
  signal of a log-distance path-loss model at the two radios' true positions, and tells the
  sender it went out (HWSIM_CMD_TX_INFO_FRAME, acknowledged): once a medium is registered the
  kernel delivers nothing itself, so scans, beacons and probe responses depend on this;
- answers each ranging request (HWSIM_CMD_START_PMSR; the AP's side takes no part, hwsim hands
  the whole request to the medium) after a burst's time with a report per peer
  (HWSIM_CMD_REPORT_PMSR): the true distance from the receiver to the AP plus the site's bias,
  Gaussian noise, occasional multipath outliers and some failed bursts, as real FTM gives.

The receiver is the created radio; it stands at the first point of the site's path until the
medium gets SIGUSR1, then walks it (waypoints in seconds after that signal), so a test starts
the walk once its recorder runs, however long that took to start. SITE.json holds the APs (MAC,
position, per-AP range bias and noise), the path-loss model, the failure rates and a seed.
OUT_DIR gets ``ready.json`` (interface, MAC), ``walk.json`` (when the walk started, wall
clock), ``ranges.jsonl`` (each answered peer with the true and the reported distance) and
``stats.json`` (counts, at exit).

Only the standard library and pyroute2 (family resolution, socket), so it starts in seconds.
"""

from __future__ import annotations

import heapq
import json
import math
import os
import random
import select
import signal
import socket
import struct
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import guest_nla as nla

# mac80211_hwsim.h
CMD_REGISTER, CMD_FRAME, CMD_TX_INFO_FRAME, CMD_NEW_RADIO = 1, 2, 3, 4
CMD_START_PMSR, CMD_ABORT_PMSR, CMD_REPORT_PMSR = 9, 10, 11
A_ADDR_RECEIVER, A_ADDR_TRANSMITTER, A_FRAME, A_FLAGS, A_RX_RATE = 1, 2, 3, 4, 5
A_SIGNAL, A_TX_INFO, A_COOKIE = 6, 7, 8
A_DESTROY_RADIO_ON_CLOSE, A_RADIO_NAME, A_FREQ, A_PERM_ADDR = 16, 17, 19, 22
A_PMSR_SUPPORT, A_PMSR_REQUEST, A_PMSR_RESULT = 26, 27, 28
TX_CTL_NO_ACK, TX_STAT_ACK = 0x2, 0x4
# nl80211.h: peer measurement
NL80211_ATTR_TIMEOUT, NL80211_ATTR_PEER_MEASUREMENTS = 272, 273
PMSR_ATTR_MAX_PEERS, PMSR_ATTR_TYPE_CAPA, PMSR_ATTR_PEERS = 1, 4, 5
PMSR_TYPE_FTM = 1
PEER_ADDR, PEER_REQ, PEER_RESP = 1, 3, 4
REQ_DATA = 1
RESP_DATA, RESP_STATUS, RESP_HOST_TIME, RESP_FINAL = 1, 2, 3, 5
STATUS_SUCCESS, STATUS_FAILURE = 0, 3
FTM_CAPA_ASAP, FTM_CAPA_NON_ASAP, FTM_CAPA_PREAMBLES, FTM_CAPA_BANDWIDTHS = 1, 2, 5, 6
FTM_CAPA_MAX_BURSTS_EXP, FTM_CAPA_MAX_FTMS_PER_BURST = 7, 8
FTM_REQ_FTMS_PER_BURST = 6
FTM_FAIL_REASON, FTM_BURST_INDEX, FTM_ATTEMPTS, FTM_SUCCESSES = 1, 2, 3, 4
FTM_NUM_BURSTS_EXP, FTM_BURST_DURATION, FTM_FTMS_PER_BURST, FTM_RSSI_AVG = 6, 7, 8, 9
FTM_RTT_AVG, FTM_RTT_VARIANCE, FTM_DIST_AVG, FTM_DIST_VARIANCE = 13, 14, 16, 17
FAIL_NO_RESPONSE = 1
PREAMBLES = 0b111  # legacy, HT, VHT
BANDWIDTHS = 0b1111  # 20 MHz no-HT, 20, 40, 80
MAX_PEERS = 8
C_M_PER_PS = 299_792_458e-12
RECEIVER_MAC = "02:00:00:00:40:00"
RECEIVER_NAME = "dwftm"
DEFAULT_SIGNAL_DBM = -45  # a link between radios of no known position
FRAME_SEQ = 0x10000  # + the receiver's index: a refused delivery says whose it was
SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)
RCVBUF_BYTES = 8 << 20
DOT11_BURST_S = 0.004  # per FTM frame exchange, 8 per burst by default


def mac_bytes(text: str) -> bytes:
    return bytes.fromhex(text.replace(":", ""))


def mac_text(raw: bytes) -> str:
    return ":".join(f"{b:02X}" for b in raw)


def hwsim_key(perm: bytes, given: bool) -> bytes:
    """hwsim knows each radio by its second address: the permanent one with bit 0x40 set for
    the radios it numbered itself, the permanent one unchanged for a radio created with one."""
    return perm if given else bytes([perm[0] | 0x40]) + perm[1:]


@dataclass
class Site:
    aps: dict[bytes, dict]  # perm MAC -> {"x", "y", "bias_m", "sd_m"}
    path: list[tuple[float, float, float]]  # (t s, x m, y m), t after ready
    p1m_dbm: float
    exponent: float
    rssi_sd_db: float
    fail: float
    outlier: float
    outlier_m: float
    seed: int

    @classmethod
    def load(cls, path: Path) -> Site:
        raw = json.loads(path.read_text())
        return cls(
            aps={mac_bytes(ap["mac"]): ap for ap in raw["aps"]},
            path=[(float(t), float(x), float(y)) for t, x, y in raw["path"]],
            p1m_dbm=float(raw.get("p1m_dbm", -40.0)),
            exponent=float(raw.get("exponent", 2.5)),
            rssi_sd_db=float(raw.get("rssi_sd_db", 2.0)),
            fail=float(raw.get("fail", 0.05)),
            outlier=float(raw.get("outlier", 0.05)),
            outlier_m=float(raw.get("outlier_m", 4.0)),
            seed=int(raw.get("seed", 1)),
        )

    def receiver_at(self, t: float) -> tuple[float, float]:
        """The receiver's true position ``t`` s after the walk started (clamped to the path)."""
        if t <= self.path[0][0]:
            return self.path[0][1:]
        for (t0, x0, y0), (t1, x1, y1) in zip(self.path, self.path[1:], strict=False):
            if t <= t1:
                f = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
                return x0 + f * (x1 - x0), y0 + f * (y1 - y0)
        return self.path[-1][1:]


@dataclass
class Medium:
    site: Site
    out: Path
    sock: socket.socket
    family: int
    receiver: bytes  # perm MAC of the ranging radio
    t0: float | None = None  # wall clock the walk started at; None: standing at the start
    radios: list[bytes] = field(default_factory=list)  # perm MACs
    keys: dict[bytes, bytes] = field(default_factory=dict)  # perm MAC -> hwsim's key
    perms: dict[bytes, bytes] = field(default_factory=dict)  # hwsim's key -> perm MAC
    pending: list[tuple[float, int, bytes]] = field(default_factory=list)  # (due, n, message)
    counts: dict[str, int] = field(default_factory=dict)
    rng: random.Random = field(default_factory=random.Random)

    def count(self, what: str, n: int = 1) -> None:
        self.counts[what] = self.counts.get(what, 0) + n

    def position(self, perm: bytes, now: float) -> tuple[float, float] | None:
        if perm == self.receiver:
            return self.site.receiver_at(0.0 if self.t0 is None else now - self.t0)
        ap = self.site.aps.get(perm)
        return (float(ap["x"]), float(ap["y"])) if ap else None

    def signal(self, a: bytes, b: bytes, now: float) -> int:
        pa, pb = self.position(a, now), self.position(b, now)
        if pa is None or pb is None:
            return DEFAULT_SIGNAL_DBM
        d = max(math.dist(pa, pb), 0.5)
        s = self.site
        return round(s.p1m_dbm - 10 * s.exponent * math.log10(d) + self.rng.gauss(0, s.rssi_sd_db))

    # -- frames ---------------------------------------------------------------------------------

    def on_frame(self, body: bytes, now: float) -> None:
        a = nla.table(body)
        sender_key = a.get(A_ADDR_TRANSMITTER)
        frame = a.get(A_FRAME)
        if sender_key is None or frame is None or A_COOKIE not in a:
            self.count("malformed")
            return
        sender = self.perms.get(sender_key, sender_key)
        flags = struct.unpack("=I", a[A_FLAGS])[0] if A_FLAGS in a else 0
        freq = a.get(A_FREQ)
        tx_info = bytearray(a.get(A_TX_INFO, b"\xff\x00" * 4))
        rate = tx_info[0] if tx_info and tx_info[0] != 0xFF else 0
        dest = frame[4:10] if len(frame) >= 10 else b"\xff" * 6
        unicast = not dest[0] & 1
        targets = [r for r in self.radios if r != sender and (not unicast or r == dest)]
        if unicast and not targets:  # addressed to a secondary address: let the kernel decide
            targets = [r for r in self.radios if r != sender]
        sig = DEFAULT_SIGNAL_DBM
        for perm in targets:
            sig = self.signal(sender, perm, now)
            body_out = (
                nla.attr(A_ADDR_RECEIVER, self.keys[perm])
                + nla.attr(A_FRAME, frame)
                + nla.u32(A_RX_RATE, rate)
                + nla.s32(A_SIGNAL, sig)
                + (nla.attr(A_FREQ, freq) if freq is not None else b"")
            )
            self.send(CMD_FRAME, body_out, seq=FRAME_SEQ + self.radios.index(perm))
        self.count("frames")
        self.count("deliveries", len(targets))
        if tx_info:  # the first rate worked, first try; the rest unused
            tx_info[1] = 1
            for i in range(2, len(tx_info), 2):
                tx_info[i], tx_info[i + 1] = 0xFF, 0
        acked = flags | (TX_STAT_ACK if not flags & TX_CTL_NO_ACK else 0)
        self.send(
            CMD_TX_INFO_FRAME,
            nla.attr(A_ADDR_TRANSMITTER, sender_key)
            + nla.u32(A_FLAGS, acked)
            + nla.s32(A_SIGNAL, sig)
            + nla.attr(A_TX_INFO, bytes(tx_info))
            + nla.attr(A_COOKIE, a[A_COOKIE]),
        )

    # -- ranging --------------------------------------------------------------------------------

    def on_start_pmsr(self, body: bytes, now: float) -> None:
        a = nla.table(body)
        sender_key = a.get(A_ADDR_TRANSMITTER)
        request = nla.table(a.get(A_PMSR_REQUEST, b"")).get(NL80211_ATTR_PEER_MEASUREMENTS, b"")
        if sender_key is None:
            self.count("malformed")
            return
        peers = []
        for kind, peer in nla.attrs(request):
            if kind == PMSR_ATTR_PEERS:
                p = nla.table(peer)
                if PEER_ADDR in p:
                    ftm = nla.table(
                        nla.table(nla.table(p.get(PEER_REQ, b"")).get(REQ_DATA, b"")).get(
                            PMSR_TYPE_FTM, b""
                        )
                    )
                    per_burst = ftm.get(FTM_REQ_FTMS_PER_BURST, b"\0")[0] or 8
                    peers.append((p[PEER_ADDR], per_burst))
        self.count("pmsr_requests")
        sender = self.perms.get(sender_key, sender_key)
        duration = sum(n for _, n in peers) * DOT11_BURST_S
        results = [
            self.result(index, sender, mac, n, now + duration)
            for index, (mac, n) in enumerate(peers, 1)
        ]
        report = nla.attr(A_ADDR_TRANSMITTER, sender_key) + nla.nest(
            A_PMSR_RESULT, nla.nest(PMSR_ATTR_PEERS, *results)
        )
        heapq.heappush(self.pending, (now + duration, self.counts["pmsr_requests"], report))

    def result(self, index: int, sender: bytes, peer: bytes, per_burst: int, at: float) -> bytes:
        """One peer's report (nest ``index`` of PEERS): the true distance, biased and noisy, or
        a failed burst."""
        s = self.site
        ap = s.aps.get(peer)
        here = self.position(sender, at)
        host_ns = time.clock_gettime_ns(time.CLOCK_BOOTTIME)
        head = nla.attr(PEER_ADDR, peer)
        record: dict = {"t": at, "peer": mac_text(peer), "pos": here}
        if ap is None or here is None or self.rng.random() < s.fail:
            record["status"] = "fail"
            self.count("pmsr_failed")
            resp = nla.nest(
                PEER_RESP,
                nla.u32(RESP_STATUS, STATUS_FAILURE),
                nla.u64(RESP_HOST_TIME, host_ns),
                nla.flag(RESP_FINAL),
                nla.nest(
                    RESP_DATA, nla.nest(PMSR_TYPE_FTM, nla.u32(FTM_FAIL_REASON, FAIL_NO_RESPONSE))
                ),
            )
        else:
            true_m = math.dist(here, (float(ap["x"]), float(ap["y"])))
            sd = float(ap.get("sd_m", 0.5))
            got = true_m + float(ap.get("bias_m", 0.0)) + self.rng.gauss(0, sd)
            if self.rng.random() < s.outlier:
                got += self.rng.expovariate(1 / s.outlier_m)
            got = max(got, 0.0)
            rssi = self.signal(sender, peer, at)
            record.update(status="ok", true_m=true_m, range_m=got, rssi=rssi)
            self.count("pmsr_ranged")
            rtt_ps = round(2 * got / C_M_PER_PS)
            resp = nla.nest(
                PEER_RESP,
                nla.u32(RESP_STATUS, STATUS_SUCCESS),
                nla.u64(RESP_HOST_TIME, host_ns),
                nla.flag(RESP_FINAL),
                nla.nest(
                    RESP_DATA,
                    nla.nest(
                        PMSR_TYPE_FTM,
                        nla.u16(FTM_BURST_INDEX, 0),
                        nla.u32(FTM_ATTEMPTS, per_burst),
                        nla.u32(FTM_SUCCESSES, per_burst),
                        nla.u8(FTM_NUM_BURSTS_EXP, 0),
                        nla.u8(FTM_BURST_DURATION, 15),
                        nla.u8(FTM_FTMS_PER_BURST, per_burst),
                        nla.s32(FTM_RSSI_AVG, 2 * rssi),  # 0.5 dBm units
                        nla.s64(FTM_RTT_AVG, rtt_ps),
                        nla.u64(FTM_RTT_VARIANCE, round((2 * sd / C_M_PER_PS) ** 2)),
                        nla.s64(FTM_DIST_AVG, round(got * 1000)),
                        nla.u64(FTM_DIST_VARIANCE, round((sd * 1000) ** 2)),
                    ),
                ),
            )
        self._log.write(json.dumps(record) + "\n")
        return nla.nest(index, head, resp)

    # -- plumbing -------------------------------------------------------------------------------

    def refusal(self, seq: int, errno: int) -> str:
        """What the kernel refused, from the sequence number it was sent with: a delivery to a
        radio (hwsim refuses frames for a radio off that channel, idle or down: most of them,
        as each frame goes to every other radio) or a command."""
        if seq >= FRAME_SEQ:
            return f"frames_refused_by_{mac_text(self.radios[seq - FRAME_SEQ])}"
        return f"cmd{seq}_refused_errno{errno}"

    def send(self, cmd: int, body: bytes, seq: int = 0) -> None:
        try:
            self.sock.send(nla.genl_message(self.family, cmd, body, seq=seq or cmd))
        except OSError:
            self.count("send_errors")

    def run(self, stop: list[bool], go: list[bool]) -> None:
        self._log = open(self.out / "ranges.jsonl", "a", buffering=1)  # noqa: SIM115
        fd = self.sock.fileno()
        while not stop[0]:
            now = time.time()
            if go[0] and self.t0 is None:
                self.t0 = now
                (self.out / "walk.json").write_text(json.dumps({"t0": now}))
            while self.pending and self.pending[0][0] <= now:
                _, _, report = heapq.heappop(self.pending)
                self.send(CMD_REPORT_PMSR, report)
                self.count("pmsr_reports")
            wait = min(1.0, self.pending[0][0] - now) if self.pending else 1.0
            try:
                ready = select.select([fd], [], [], max(wait, 0.0))[0]
            except InterruptedError:
                continue
            if not ready:
                continue
            try:
                buf = self.sock.recv(65536)
            except OSError:
                self.count("recv_errors")
                continue
            now = time.time()
            for kind, seq, cmd, body in nla.messages(buf):
                if kind == nla.NLMSG_ERROR and nla.error_code(body):
                    self.count(self.refusal(seq, -nla.error_code(body)))
                elif cmd == CMD_FRAME:
                    self.on_frame(body, now)
                elif cmd == CMD_START_PMSR:
                    self.on_start_pmsr(body, now)
                elif cmd == CMD_ABORT_PMSR:
                    self.pending.clear()
                    self.count("pmsr_aborted")
        self._log.close()


def pmsr_capabilities() -> bytes:
    ftm = nla.nest(
        PMSR_TYPE_FTM,
        nla.flag(FTM_CAPA_ASAP),
        nla.flag(FTM_CAPA_NON_ASAP),
        nla.u32(FTM_CAPA_PREAMBLES, PREAMBLES),
        nla.u32(FTM_CAPA_BANDWIDTHS, BANDWIDTHS),
        nla.u8(FTM_CAPA_MAX_BURSTS_EXP, 0),
        nla.u8(FTM_CAPA_MAX_FTMS_PER_BURST, 0),  # no limit: a request may leave it to us
    )
    return nla.nest(
        A_PMSR_SUPPORT, nla.u32(PMSR_ATTR_MAX_PEERS, MAX_PEERS), nla.nest(PMSR_ATTR_TYPE_CAPA, ftm)
    )


def request(sock: socket.socket, family: int, cmd: int, body: bytes, seq: int) -> int:
    """Send with an ACK wanted; the kernel's answer code (NEW_RADIO answers the radio id)."""
    sock.send(nla.genl_message(family, cmd, body, nla.NLM_F_REQUEST | nla.NLM_F_ACK, seq))
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        if not select.select([sock], [], [], 1)[0]:
            continue
        for kind, got, _cmd, payload in nla.messages(sock.recv(65536)):
            if kind == nla.NLMSG_ERROR and got == seq:
                return nla.error_code(payload)
    raise TimeoutError(f"hwsim command {cmd}: no answer")


def interface_of(phy: str) -> str:
    for _ in range(50):
        found = sorted(os.listdir(f"/sys/class/ieee80211/{phy}/device/net"))
        if found:
            return found[0]
        time.sleep(0.1)
    raise RuntimeError(f"{phy} has no interface")


def radio_macs() -> list[bytes]:
    root = Path("/sys/class/ieee80211")
    return [mac_bytes((p / "macaddress").read_text().strip()) for p in sorted(root.iterdir())]


def main() -> int:
    site = Site.load(Path(sys.argv[1]))
    out = Path(sys.argv[2])
    out.mkdir(parents=True, exist_ok=True)
    from pyroute2.netlink import genlmsg
    from pyroute2.netlink.generic import GenericNetlinkSocket

    genl = GenericNetlinkSocket()
    genl.bind("MAC80211_HWSIM", genlmsg)
    family = genl.prid
    sock = genl.asyncore.socket  # bound in this thread (pyroute2 keeps one per thread)
    # every frame of every radio queues here while the emulated CPU is busy elsewhere: a full
    # queue drops frames (ENOBUFS), so room for seconds of them (root may exceed rmem_max)
    sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, RCVBUF_BYTES)
    receiver = mac_bytes(RECEIVER_MAC)
    radio_id = request(
        sock,
        family,
        CMD_NEW_RADIO,
        nla.attr(A_RADIO_NAME, RECEIVER_NAME.encode() + b"\0")
        + nla.attr(A_PERM_ADDR, receiver)
        + nla.flag(A_DESTROY_RADIO_ON_CLOSE)
        + pmsr_capabilities(),
        seq=1,
    )
    if radio_id < 0:
        print(f"medium: NEW_RADIO failed: {os.strerror(-radio_id)}", file=sys.stderr)
        return 1
    ifname = interface_of(RECEIVER_NAME)
    code = request(sock, family, CMD_REGISTER, b"", seq=2)
    if code < 0:
        print(f"medium: REGISTER failed: {os.strerror(-code)}", file=sys.stderr)
        return 1
    medium = Medium(site, out, sock, family, receiver, rng=random.Random(site.seed))
    medium.radios = radio_macs()
    medium.keys = {perm: hwsim_key(perm, perm == receiver) for perm in medium.radios}
    medium.perms = {key: perm for perm, key in medium.keys.items()}
    stop, go = [False], [False]

    def on_term(_sig: int, _frame: object) -> None:
        stop[0] = True

    def on_go(_sig: int, _frame: object) -> None:
        go[0] = True

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, on_term)
    signal.signal(signal.SIGUSR1, on_go)
    (out / "ready.json").write_text(
        json.dumps({"ifname": ifname, "mac": RECEIVER_MAC, "radio_id": radio_id})
    )
    print(
        f"medium: ready, {ifname} ranges, {len(medium.radios)} radios", file=sys.stderr, flush=True
    )
    medium.run(stop, go)
    (out / "stats.json").write_text(json.dumps(medium.counts, sort_keys=True))
    genl.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
