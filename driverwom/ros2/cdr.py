"""``geometry_msgs/msg/PoseWithCovarianceStamped`` as ROS 2 puts it on the wire (XCDR1).

The layout is fixed apart from the frame id, so a ``struct`` pack is all it takes, and it runs
in the scan loop without a ROS installation. rmw_zenoh and the DDS RMWs carry the same bytes:
a 4-byte encapsulation header (``00 01 00 00`` = CDR little endian), then the fields in order,
each aligned to its size counted from after the header::

    int32 sec, uint32 nanosec               header.stamp
    uint32 length (with NUL), bytes, NUL    header.frame_id, then padding to 8
    float64 x 3, float64 x 4                pose.pose.position, pose.pose.orientation (x y z w)
    float64 x 36                            pose.covariance, row-major over x y z roll pitch yaw

The type hash (REP-2016 RIHS01) is fixed by the message definition; the tests check it against
the hash ROS's own ``geometry_msgs`` wheel ships and against ``rosbags``' computation.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

ROS_TYPE = "geometry_msgs/msg/PoseWithCovarianceStamped"
DDS_TYPE = "geometry_msgs::msg::dds_::PoseWithCovarianceStamped_"
TYPE_HASH = "RIHS01_26432f9803e43727d3c8f668d1fdb3c630f548af631e2f4e31382371bfea3b6e"

CDR_LE = b"\x00\x01\x00\x00"
CDR_BE = b"\x00\x00\x00\x00"
_FLOATS = 7 + 36
IDENTITY = (0.0, 0.0, 0.0, 1.0)


class CdrError(ValueError):
    """Bytes that are not a PoseWithCovarianceStamped in CDR."""


@dataclass(frozen=True)
class PoseWithCovarianceStamped:
    sec: int
    nanosec: int
    frame_id: str
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float] = IDENTITY
    covariance: tuple[float, ...] = (0.0,) * 36

    def __post_init__(self) -> None:
        if len(self.covariance) != 36:
            raise ValueError(f"covariance needs 36 values, got {len(self.covariance)}")
        if "\x00" in self.frame_id:
            raise ValueError("frame_id must not contain NUL")


def encode(msg: PoseWithCovarianceStamped) -> bytes:
    """The serialized message, header included: what ``rclpy.serialization.serialize_message``
    gives (padding bytes are zero here; fastcdr leaves them undefined)."""
    frame = msg.frame_id.encode() + b"\x00"
    head = struct.pack("<iII", msg.sec, msg.nanosec, len(frame)) + frame
    pad = -len(head) % 8
    floats = struct.pack(f"<{_FLOATS}d", *msg.position, *msg.orientation, *msg.covariance)
    return CDR_LE + head + b"\x00" * pad + floats


def decode(data: bytes | bytearray | memoryview) -> PoseWithCovarianceStamped:
    """The inverse of ``encode``, for either byte order a ROS 2 writer may use."""
    data = bytes(data)
    if data[:4] == CDR_LE:
        order = "<"
    elif data[:4] == CDR_BE:
        order = ">"
    else:
        raise CdrError(f"not a plain CDR encapsulation header: {data[:4].hex()}")
    body = data[4:]
    try:
        sec, nanosec, length = struct.unpack_from(f"{order}iII", body, 0)
        end = 12 + length
        if length < 1 or end > len(body) or body[end - 1] != 0:
            raise CdrError(f"frame_id length {length} does not fit the message")
        frame = body[12 : end - 1].decode()
        start = end + (-end % 8)
        values = struct.unpack_from(f"{order}{_FLOATS}d", body, start)
    except (struct.error, UnicodeDecodeError) as err:
        raise CdrError(f"truncated or malformed PoseWithCovarianceStamped: {err}") from None
    return PoseWithCovarianceStamped(
        sec,
        nanosec,
        frame,
        (values[0], values[1], values[2]),
        (values[3], values[4], values[5], values[6]),
        tuple(values[7:]),
    )


# The message definition as MCAP's "ros2msg" schema encoding holds it: the type's fields, then
# each type it uses after a line of '=' and "MSG: <type>", names fully qualified, no comments.
MSG_DEFINITION = """\
std_msgs/Header header
geometry_msgs/PoseWithCovariance pose
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
================================================================================
MSG: geometry_msgs/PoseWithCovariance
geometry_msgs/Pose pose
float64[36] covariance
================================================================================
MSG: geometry_msgs/Pose
geometry_msgs/Point position
geometry_msgs/Quaternion orientation
================================================================================
MSG: geometry_msgs/Point
float64 x
float64 y
float64 z
================================================================================
MSG: geometry_msgs/Quaternion
float64 x
float64 y
float64 z
float64 w
"""
