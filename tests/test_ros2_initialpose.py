"""The one-shot /initialpose: exactly one settled fix on AMCL's topic over real Zenoh sessions,
then the publisher's tokens are gone."""

from __future__ import annotations

import json
import math

import numpy as np
import zenoh
from helpers.zenoh_peers import endpoint, free_port, listener_overrides, wait_for

from driverwom.ros2 import cdr
from driverwom.ros2.initialpose import InitialPoseOnce, initialpose_options
from driverwom.ros2.names import Ros2Options, option_defaults
from driverwom.ros2.rmw_zenoh import RmwZenohPublisher


class Est:
    def __init__(self, t: float, fix: bool, x: float) -> None:
        self.timestamp, self.fix, self.x, self.y, self.z = t, fix, x, 1.0, math.nan
        self.cov = np.eye(2) * 0.25


def config(values: dict) -> zenoh.Config:
    conf = zenoh.Config()
    for key, value in values.items():
        conf.insert_json5(key, json.dumps(value))
    return conf


def test_initialpose_is_sent_once_after_settling_then_withdrawn() -> None:
    port = free_port()
    options = initialpose_options(Ros2Options.for_robot("robot1", domain=3))
    assert options.topic == "/initialpose" and options.frame_id == "map"
    received: list[bytes] = []
    tokens: list[tuple[str, str]] = []
    with zenoh.open(config(listener_overrides(port))) as sub_session:
        key = f"3/initialpose/{cdr.DDS_TYPE}/{cdr.TYPE_HASH}"
        sub_session.declare_subscriber(
            key, lambda s: received.append(s.payload.to_bytes()) if s.attachment else None
        )
        sub_session.liveliness().declare_subscriber(
            "@ros2_lv/3/**", lambda s: tokens.append((str(s.key_expr), str(s.kind))), history=True
        )
        peer = listener_overrides(free_port()) | {"connect/endpoints": [endpoint(port)]}
        with zenoh.open(config(peer)) as pub_session:
            once = InitialPoseOnce(RmwZenohPublisher(pub_session, options), settle=5)
            assert wait_for(lambda: len(tokens) == 2)
            results = [once.publish(Est(100.0 + i, i % 2 == 0, float(i))) for i in range(20)]
            assert results.count(True) == 1 and results.index(True) == 8  # the 5th fix
            assert wait_for(lambda: len(received) == 1)
            assert cdr.decode(received[0]).position == (8.0, 1.0, 0.0)
            assert wait_for(lambda: sum("DELETE" in kind for _, kind in tokens) == 2)
            once.close()  # already closed: harmless


def test_option_defaults_for_a_cli(monkeypatch) -> None:
    monkeypatch.setenv("ROS_DOMAIN_ID", "4")
    assert option_defaults("robot1") == {
        "ros2_domain": 4,
        "ros2_topic": "/robot1/driverwom/pose",
        "ros2_frame_id": "map",
        "ros2_depth": 10,
        "ros2_unmeasured_variance": 1e6,
    }
