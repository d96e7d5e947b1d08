"""ROS naming rules and the defaults: a bad robot name is one line, never a ROS node's surprise."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from driverwom.errors import DriverWomError
from driverwom.ros2.names import (
    UNMEASURED_VARIANCE,
    Ros2Options,
    check_token,
    check_topic,
    domain_from_env,
)


def test_defaults_a_ros_user_expects(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("ROS_DOMAIN_ID", raising=False)
    opts = Ros2Options.for_robot("robot1")
    assert (opts.domain, opts.topic, opts.frame_id, opts.depth) == (
        0,
        "/robot1/driverwom/pose",
        "map",
        10,
    )
    assert (opts.namespace, opts.node) == ("/robot1", "driverwom")
    assert opts.unmeasured_variance == UNMEASURED_VARIANCE > 0


def test_domain_comes_from_ros_domain_id(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ROS_DOMAIN_ID", "42")
    assert Ros2Options.for_robot("r").domain == 42
    assert Ros2Options.for_robot("r", domain=3).domain == 3  # an explicit value wins
    assert domain_from_env({"ROS_DOMAIN_ID": ""}) == 0


@pytest.mark.parametrize("value", ["x", "-1", "233", "1.5"])
def test_a_bad_ros_domain_id_is_one_line(value: str) -> None:
    with pytest.raises(DriverWomError, match="ROS_DOMAIN_ID") as err:
        domain_from_env({"ROS_DOMAIN_ID": value})
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("robot", ["robot-1", "1robot", "", "a b", "r/x", "a__b", "ü"])
def test_invalid_robot_names_are_refused_in_one_line(robot: str) -> None:
    with pytest.raises(DriverWomError, match="not a valid ROS name") as err:
        Ros2Options.for_robot(robot)
    assert "\n" not in str(err.value)


def test_overrides_are_checked_too() -> None:
    opts = Ros2Options.for_robot("r", topic="/pose", frame_id="/odom", depth=5)
    assert (opts.topic, opts.frame_id, opts.depth) == ("/pose", "odom", 5)
    for bad in ("pose", "/a//b", "/a/", "/9a"):
        with pytest.raises(DriverWomError):
            check_topic(bad)
    with pytest.raises(DriverWomError):
        Ros2Options.for_robot("r", frame_id="my frame")
    with pytest.raises(DriverWomError):
        Ros2Options.for_robot("r", unmeasured_variance=0.0)


@given(st.from_regex(r"[A-Za-z_][A-Za-z0-9_]{0,30}", fullmatch=True))
def test_every_valid_token_gives_a_valid_topic(name: str) -> None:
    if "__" in name:
        with pytest.raises(DriverWomError):
            check_token(name)
        return
    assert check_topic(Ros2Options.for_robot(name, domain=0).topic)
