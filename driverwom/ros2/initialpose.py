"""A one-shot ``/initialpose`` for AMCL: one settled WLAN fix to start localisation from.

AMCL takes ``/initialpose`` as "the robot is here, reset the particle cloud", so it must be
sent once, never streamed (a stream would keep throwing away what AMCL learnt from the laser).
The pose sent is the ``settle``-th fix, not the first: the filter needs a few scans to converge,
and a first raw fix can be metres off.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Protocol

from .message import EstimateLike
from .names import Ros2Options, check_topic

INITIALPOSE_TOPIC = "/initialpose"
DEFAULT_SETTLE = 10  # fixes to wait for: one second at the scanner's 10 Hz


class PosePublisher(Protocol):
    """What both routes offer (``RmwZenohPublisher``, ``DdsPublisher``)."""

    def publish(self, est: EstimateLike) -> bool: ...
    def close(self) -> None: ...


def initialpose_options(options: Ros2Options, topic: str = INITIALPOSE_TOPIC) -> Ros2Options:
    """The same robot, domain and frame, on AMCL's topic."""
    return replace(options, topic=check_topic(topic))


class InitialPoseOnce:
    """Wraps a publisher on ``/initialpose``: forwards exactly one estimate (the ``settle``-th
    with a fix), then closes it, so the topic disappears from the ROS graph again."""

    def __init__(self, publisher: PosePublisher, settle: int = DEFAULT_SETTLE) -> None:
        if settle < 1:
            raise ValueError(f"settle must be >= 1, got {settle}")
        self.publisher = publisher
        self.settle = settle
        self.fixes = 0
        self.sent = False

    def publish(self, est: EstimateLike) -> bool:
        """True for the one call that sent the initial pose."""
        if self.sent or not est.fix:
            return False
        self.fixes += 1
        if self.fixes < self.settle or not self.publisher.publish(est):
            return False
        self.sent = True
        self.publisher.close()
        return True

    def close(self) -> None:
        self.publisher.close()
