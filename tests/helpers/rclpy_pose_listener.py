"""Run with the ROS venv's python: a real rclpy node that writes every pose it receives.

``python rclpy_pose_listener.py OUT TOPIC SECONDS``: subscribes to ``TOPIC``
(PoseWithCovarianceStamped, RELIABLE, VOLATILE, depth 10, as our publishers offer), prints
``ready`` once subscribed, and writes one JSON line per message with its arrival time, so the
tests compare what ROS 2's own code decoded with what the daemon published.
"""

import ros_wheels_bootstrapper  # noqa: F401, I001  (must come before rclpy)

import json
import sys
import time

import rclpy
from geometry_msgs.msg import PoseWithCovarianceStamped
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def main(out_path: str, topic: str, seconds: float) -> None:
    until = time.monotonic() + seconds
    rclpy.init()
    node = rclpy.create_node("listener")
    with open(out_path, "w") as out:

        def on_msg(m: PoseWithCovarianceStamped) -> None:
            now = time.time_ns()
            p, o = m.pose.pose.position, m.pose.pose.orientation
            stamp = m.header.stamp
            row = [now, stamp.sec, stamp.nanosec, m.header.frame_id, [p.x, p.y, p.z]]
            out.write(json.dumps([*row, [o.x, o.y, o.z, o.w], list(m.pose.covariance)]) + "\n")
            out.flush()

        qos = QoSProfile(
            depth=10,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE,
            history=HistoryPolicy.KEEP_LAST,
        )
        node.create_subscription(PoseWithCovarianceStamped, topic, on_msg, qos)
        print("ready", flush=True)
        while time.monotonic() < until and rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.1)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], float(sys.argv[3]))
