"""Hostile Zenoh config files: generated JSON5 documents (zenoh's own keys with wrong, huge or
nested values), their truncations and random bytes. ``load_zenoh_config`` gives a
``zenoh.Config`` or a one-line ``ConfigError`` naming the file, nothing else; and the files it
must not read whole (FIFO, device, directory, oversize) are refused at once."""

from __future__ import annotations

import json
import os
import threading
from pathlib import Path
from typing import Any

import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from driverwom import bus
from driverwom.errors import ConfigError

HOSTILE = settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck))

KEYS = [
    "mode",
    "listen",
    "connect",
    "endpoints",
    "scouting",
    "multicast",
    "enabled",
    "gossip",
    "transport",
    "access_control",
    "rules",
    "timeout_ms",
    "id",
    "metadata",
    "x",
]
scalar = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=False, allow_infinity=False),
    st.sampled_from(["peer", "client", "router", "tcp/127.0.0.1:0", "tcp/[::1]:7447", "", "*"]),
    st.text(max_size=20),
)
document = st.recursive(
    scalar,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4), st.dictionaries(st.sampled_from(KEYS), inner, max_size=4)
    ),
    max_leaves=20,
)
json5_extras = st.sampled_from(
    ["", "// comment\n", "/* unclosed", ",", "}", "{", "NaN", "Infinity", "'x'", "\x00", "\ufeff"]
)


def check(path: Path) -> None:
    try:
        config = bus.load_zenoh_config(path)
    except ConfigError as err:
        message = str(err)
        assert message.startswith(f"{path}"), message
        assert "\n" not in message and ".rs:" not in message, message
    else:
        assert isinstance(config, zenoh.Config)


@HOSTILE
@given(doc=st.dictionaries(st.sampled_from(KEYS), document, max_size=5), extra=json5_extras)
def test_generated_zenoh_configs_give_a_config_or_one_line(
    tmp_path_factory: pytest.TempPathFactory, doc: dict[str, Any], extra: str
) -> None:
    path = tmp_path_factory.mktemp("zenoh") / "zenoh.json5"
    path.write_text(json.dumps(doc) + extra, encoding="utf-8", errors="surrogatepass")
    check(path)


@HOSTILE
@given(data=st.binary(max_size=200), cut=st.integers(0, 400))
def test_random_bytes_and_truncations_give_a_config_or_one_line(
    tmp_path_factory: pytest.TempPathFactory, data: bytes, cut: int
) -> None:
    shipped = (Path(__file__).resolve().parents[1] / "etc/driverwom/zenoh.json5").read_bytes()
    path = tmp_path_factory.mktemp("zenoh") / "zenoh.json5"
    path.write_bytes(shipped[:cut] + data)
    check(path)


def test_a_fifo_nobody_writes_is_refused_without_blocking(tmp_path: Path) -> None:
    fifo = tmp_path / "zenoh.json5"
    os.mkfifo(fifo)
    outcome: list[BaseException] = []
    worker = threading.Thread(target=lambda: outcome.append(_refusal(fifo)), daemon=True)
    worker.start()
    worker.join(10)
    assert not worker.is_alive(), "load_zenoh_config blocked on a FIFO"
    assert "not a regular file" in str(outcome[0])


def _refusal(path: Path) -> BaseException:
    try:
        bus.load_zenoh_config(path)
    except ConfigError as err:
        return err
    raise AssertionError(f"{path} was accepted")
