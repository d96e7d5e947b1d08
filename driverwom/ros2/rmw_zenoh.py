"""Publishing on a Zenoh session exactly as an ``rmw_zenoh_cpp`` publisher does.

What a ROS 2 node on ``RMW_IMPLEMENTATION=rmw_zenoh_cpp`` (Jazzy >= 0.2.5, Kilted, Rolling >=
0.6.0) needs, reproduced from rmw_zenoh's design.md and ``liveliness_utils.cpp``:

- the data key ``<domain>/<topic without outer '/'>/<DDS type>/<RIHS01 hash>``: subscribers
  declare exactly this key, so a wrong hash or type name means no delivery;
- a 33-byte attachment on every sample (sequence number from 1, source time in ns, GID):
  rmw_zenoh drops a sample without one;
- liveliness tokens for the node and the publisher under ``@ros2_lv/<domain>/``: ``ros2 topic
  list/info`` and the graph cache see the publisher only through them.

Samples are put with congestion control DROP (what rmw_zenoh does for KEEP_LAST): a slow or
gone subscriber must never block the scan loop.
"""

from __future__ import annotations

import itertools
import struct
import threading
import time
from dataclasses import dataclass

import xxhash
import zenoh

from . import cdr
from .message import EstimateLike, pose_message
from .names import Ros2Options

ADMIN_SPACE = "@ros2_lv"
DEFAULT_ENCLAVE = "/"
NODE, PUBLISHER = "NN", "MP"
GID_SIZE = 16

# rmw_zenoh's QoS defaults: a field equal to its default is left empty in the token
RELIABLE, BEST_EFFORT = 1, 2
TRANSIENT_LOCAL, VOLATILE = 1, 2
KEEP_LAST, KEEP_ALL = 1, 2
_DEFAULT_QOS = (RELIABLE, VOLATILE, KEEP_LAST, 42)

# Entity ids must be unique within a session; one counter for the process guarantees that for
# every session it opens (rmw_zenoh counts per context the same way).
_entity_ids = itertools.count()


@dataclass(frozen=True)
class Qos:
    """The QoS policies a publisher token states; deadline, lifespan and liveliness stay at
    rmw_zenoh's defaults (infinite, automatic), which the token writes as empty fields."""

    reliability: int = RELIABLE
    durability: int = VOLATILE
    history: int = KEEP_LAST
    depth: int = 10

    def token(self) -> str:
        """``<rel>:<dur>:<hist>,<depth>:<deadline>:<lifespan>:<liveliness>`` as
        ``qos_to_keyexpr`` writes it."""
        fields = [
            "" if value == default else str(value)
            for value, default in zip(
                (self.reliability, self.durability, self.history, self.depth),
                _DEFAULT_QOS,
                strict=True,
            )
        ]
        return f"{fields[0]}:{fields[1]}:{fields[2]},{fields[3]}:,:,:,,"


def strip_slashes(name: str) -> str:
    """One leading and one trailing '/' removed, as rmw_zenoh's ``strip_slashes``."""
    if name.startswith("/"):
        name = name[1:]
    if name.endswith("/"):
        name = name[:-1]
    return name


def mangle(name: str) -> str:
    """A name as one key segment: every '/' becomes '%'."""
    return name.replace("/", "%")


def data_key(domain: int, topic: str, dds_type: str, type_hash: str) -> str:
    return f"{domain}/{strip_slashes(topic)}/{dds_type}/{type_hash}"


def node_token(
    domain: int, zid: str, nid: int, namespace: str, node: str, enclave: str = DEFAULT_ENCLAVE
) -> str:
    """``@ros2_lv/<dom>/<zid>/<nid>/<nid>/NN/<enclave>/<namespace>/<node>``."""
    parts = (ADMIN_SPACE, domain, zid, nid, nid, NODE, mangle(enclave), mangle(namespace), node)
    return "/".join(str(p) for p in parts)


def publisher_token(
    domain: int,
    zid: str,
    nid: int,
    eid: int,
    namespace: str,
    node: str,
    topic: str,
    dds_type: str,
    type_hash: str,
    qos: Qos,
    enclave: str = DEFAULT_ENCLAVE,
) -> str:
    """The 13-part ``MP`` token: the node's fields, then topic, type, hash and QoS."""
    parts = (
        ADMIN_SPACE,
        domain,
        zid,
        nid,
        eid,
        PUBLISHER,
        mangle(enclave),
        mangle(namespace),
        node,
        mangle(topic),
        mangle(dds_type),
        mangle(type_hash),
        qos.token(),
    )
    return "/".join(str(p) for p in parts)


def gid(token: str) -> bytes:
    """The entity's GID: XXH3-128 of its liveliness token, low 64 bits then high, each
    little endian (rmw_zenoh memcpy's the two halves of the hash on a little-endian host)."""
    return xxhash.xxh3_128(token.encode()).intdigest().to_bytes(GID_SIZE, "little")


def attachment(seq: int, source_ns: int, gid_bytes: bytes) -> bytes:
    """The attachment rmw_zenoh requires: zenoh-ext serialisation of (int64 sequence, int64
    source timestamp, std::array<uint8_t, 16> GID), i.e. both integers little endian, then the
    array's LEB128 length (16 = one byte) and its bytes."""
    return struct.pack("<qqB", seq, source_ns, GID_SIZE) + gid_bytes


class RmwZenohPublisher:
    """``PoseWithCovarianceStamped`` on ``options.topic`` over ``session``, as node
    ``<namespace>/driverwom``. ``publish(estimate)`` per engine output; ``close()`` withdraws
    the tokens so ``ros2 topic list`` forgets the publisher at once."""

    def __init__(self, session: zenoh.Session, options: Ros2Options, qos: Qos | None = None):
        self.options = options
        self.qos = qos or Qos(depth=options.depth)
        zid = str(session.info.zid())
        nid, eid = next(_entity_ids), next(_entity_ids)
        self.key = data_key(options.domain, options.topic, cdr.DDS_TYPE, cdr.TYPE_HASH)
        self.node_token = node_token(options.domain, zid, nid, options.namespace, options.node)
        self.publisher_token = publisher_token(
            options.domain,
            zid,
            nid,
            eid,
            options.namespace,
            options.node,
            options.topic,
            cdr.DDS_TYPE,
            cdr.TYPE_HASH,
            self.qos,
        )
        self.gid = gid(self.publisher_token)
        reliability = (
            zenoh.Reliability.RELIABLE
            if self.qos.reliability == RELIABLE
            else zenoh.Reliability.BEST_EFFORT
        )
        self._publisher = session.declare_publisher(
            self.key, congestion_control=zenoh.CongestionControl.DROP, reliability=reliability
        )
        liveliness = session.liveliness()
        self._tokens = [
            liveliness.declare_token(self.node_token),
            liveliness.declare_token(self.publisher_token),
        ]
        self._seq = 0
        self._lock = threading.Lock()  # sequence numbers stay gap-free across threads
        self.published = 0
        self._closed = False

    def publish(self, est: EstimateLike) -> bool:
        """Put ``est`` as one sample; False (nothing sent) when it holds no position."""
        msg = pose_message(est, self.options.frame_id, self.options.unmeasured_variance)
        if msg is None or self._closed:
            return False
        self.put(cdr.encode(msg))
        return True

    def put(self, payload: bytes) -> None:
        """One CDR payload with its attachment (the next sequence number, the time now)."""
        with self._lock:
            self._seq += 1
            extra = attachment(self._seq, time.time_ns(), self.gid)
            self._publisher.put(payload, attachment=extra)
        self.published += 1

    def close(self) -> None:
        """Undeclare tokens and publisher; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        for token in self._tokens:
            token.undeclare()
        self._publisher.undeclare()
