"""Netlink attributes as bytes, for the guest's medium and capture tools (stdlib only).

pyroute2 resolves the generic netlink families and opens the sockets; the attributes are built
and read here because the medium handles every frame of every radio on the emulated CPU (a
pyroute2 message object per frame costs more than the frame's whole round trip), and because
hwsim's PMSR messages nest nl80211 attribute numbers inside its own, which one pyroute2 message
class cannot describe.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator

NLA_HDR = struct.Struct("=HH")
NLMSG_HDR = struct.Struct("=IHHII")
GENL_HDR = struct.Struct("=BBH")
NLA_F_NESTED = 0x8000
NLA_TYPE_MASK = 0x3FFF
NLMSG_ERROR = 2
NLMSG_DONE = 3
NLM_F_REQUEST = 0x1
NLM_F_ACK = 0x4
NLM_F_DUMP = 0x300


def _pad(n: int) -> int:
    return (n + 3) & ~3


def attr(kind: int, payload: bytes) -> bytes:
    """One attribute, padded to 4 bytes."""
    size = NLA_HDR.size + len(payload)
    return NLA_HDR.pack(size, kind) + payload + b"\0" * (_pad(size) - size)


def nest(kind: int, *children: bytes) -> bytes:
    return attr(kind | NLA_F_NESTED, b"".join(children))


def u8(kind: int, value: int) -> bytes:
    return attr(kind, struct.pack("=B", value))


def u16(kind: int, value: int) -> bytes:
    return attr(kind, struct.pack("=H", value))


def u32(kind: int, value: int) -> bytes:
    return attr(kind, struct.pack("=I", value & 0xFFFFFFFF))


def s32(kind: int, value: int) -> bytes:
    return attr(kind, struct.pack("=i", value))


def u64(kind: int, value: int) -> bytes:
    return attr(kind, struct.pack("=Q", value & 0xFFFFFFFFFFFFFFFF))


def s64(kind: int, value: int) -> bytes:
    return attr(kind, struct.pack("=q", value))


def flag(kind: int) -> bytes:
    return attr(kind, b"")


def attrs(buf: bytes, start: int = 0, end: int | None = None) -> Iterator[tuple[int, bytes]]:
    """(type, payload) of each attribute in ``buf[start:end]``, the nested bit cleared."""
    end = len(buf) if end is None else end
    off = start
    while off + NLA_HDR.size <= end:
        size, kind = NLA_HDR.unpack_from(buf, off)
        if size < NLA_HDR.size or off + size > end:
            return
        yield kind & NLA_TYPE_MASK, buf[off + NLA_HDR.size : off + size]
        off += _pad(size)


def table(buf: bytes) -> dict[int, bytes]:
    """The attributes of one level by type (the last wins, as the kernel's parser does)."""
    return dict(attrs(buf))


def genl_message(
    family: int, cmd: int, body: bytes, flags: int = NLM_F_REQUEST, seq: int = 0
) -> bytes:
    size = NLMSG_HDR.size + GENL_HDR.size + len(body)
    return NLMSG_HDR.pack(size, family, flags, seq, 0) + GENL_HDR.pack(cmd, 1, 0) + body


def messages(buf: bytes) -> Iterator[tuple[int, int, int, bytes]]:
    """(type, seq, genl cmd, attributes) of each netlink message of one datagram; the cmd of a
    non-genl message (NLMSG_ERROR/DONE) is -1 and its payload the raw body."""
    off = 0
    while off + NLMSG_HDR.size <= len(buf):
        size, kind, _flags, seq, _pid = NLMSG_HDR.unpack_from(buf, off)
        if size < NLMSG_HDR.size or off + size > len(buf):
            return
        body = buf[off + NLMSG_HDR.size : off + size]
        if kind in (NLMSG_ERROR, NLMSG_DONE) or len(body) < GENL_HDR.size:
            yield kind, seq, -1, body
        else:
            yield kind, seq, body[0], body[GENL_HDR.size :]
        off += _pad(size)


def error_code(body: bytes) -> int:
    """The errno of an NLMSG_ERROR body (0 = ACK; some commands return a positive value)."""
    return struct.unpack_from("=i", body)[0] if len(body) >= 4 else 0
