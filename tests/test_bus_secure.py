"""The secure bus (etc/driverwom/secure/) keeps its promise: only the positioning daemon's
certificate may steer jiwyd, only jiwyd's may speak for the camera.

Everything is real: certificates made by tools/make-test-certs.sh (openssl), the router is
tools/zenoh-router.py in its own process with the shipped router.json5, jiwyd and the daemon
are the real programs with the shipped client configs. Only the certificate directory and the
port differ from a deployment (loopback, a free port).

Rogues send with ``session.put`` rather than a declared publisher: a declared publisher stops
sending once Zenoh told it nobody may hear it, while a bare put always goes to the router, as
a modified client's would. So what stops them below is the router's rule, not their manners.
"""

from __future__ import annotations

import json
import math
import select
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import zenoh
from helpers.daemon import sim_daemon_cmd
from helpers.jiwyd import JIWYD, summary_of, write_config
from helpers.zenoh_peers import driverwom_cmd, free_port, wait_for
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from driverwom import bus

REPO = Path(__file__).resolve().parents[1]
SECURE = REPO / "etc" / "driverwom" / "secure"
MAKE_CERTS = REPO / "tools" / "make-test-certs.sh"
ROUTER = REPO / "tools" / "zenoh-router.py"
DEPLOYED_CERTS = "/etc/driverwom/certs/"
DEPLOYED_PORT = 7450
IDENTITIES = ("driverwom-daemon", "jiwyd", "listen", "rogue")
ROGUE = b'"rogue":true'


@dataclass(frozen=True)
class Deployment:
    """The shipped configs with this test's certificates and port filled in."""

    certs: Path
    foreign: Path  # a second CA's certificates: the right names, the wrong issuer
    configs: dict[str, Path]  # router, daemon, jiwyd, listen
    port: int

    def client(self, role: str, cert: Path | None = None, **overrides: Any) -> zenoh.Session:
        """A session of ``role``'s config, optionally presenting another certificate."""
        values = {key.replace("__", "/"): value for key, value in overrides.items()}
        if cert is not None:
            values["transport/link/tls/connect_certificate"] = str(cert.with_suffix(".pem"))
            values["transport/link/tls/connect_private_key"] = str(cert.with_suffix(".key"))
        return bus.open_session(self.configs[role], values)


def make_certs(directory: Path, *names: str, hosts: tuple[str, ...] = ()) -> None:
    options = [arg for host in hosts for arg in ("-H", host)]
    subprocess.run(
        ["sh", str(MAKE_CERTS), *options, str(directory), *names],
        check=True,
        capture_output=True,
        timeout=60,
    )


def deploy(directory: Path, certs: Path, port: int) -> dict[str, Path]:
    """Copy each shipped config, replacing only the certificate directory and the endpoint
    (the router listens on loopback here, not on every interface)."""
    replacements = {
        DEPLOYED_CERTS: f"{certs}/",
        f"tls/[::]:{DEPLOYED_PORT}": f"tls/127.0.0.1:{port}",
        f"tls/localhost:{DEPLOYED_PORT}": f"tls/localhost:{port}",
    }
    out = {}
    for role in ("router", "daemon", "jiwyd", "listen"):
        text = (SECURE / f"{role}.json5").read_text()
        assert DEPLOYED_CERTS in text and f":{DEPLOYED_PORT}" in text, role
        for old, new in replacements.items():
            text = text.replace(old, new)
        out[role] = directory / f"{role}.json5"
        out[role].write_text(text)
    return out


def start_router(config: Path) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, str(ROUTER), str(config)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    ready, _, _ = select.select([proc.stdout], [], [], 30)
    if not ready or proc.stdout.readline().strip() != "ready":
        proc.kill()
        pytest.fail(f"router did not start: {proc.communicate(timeout=10)[1]}")
    return proc


def stop(proc: subprocess.Popen[str]) -> int:
    proc.send_signal(signal.SIGTERM)
    return proc.wait(timeout=20)


@pytest.fixture(scope="module")
def secure(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Deployment]:
    base = tmp_path_factory.mktemp("secure")
    make_certs(base / "certs", *IDENTITIES)
    make_certs(base / "foreign", "driverwom-daemon")
    port = free_port()
    deployment = Deployment(
        base / "certs", base / "foreign", deploy(base, base / "certs", port), port
    )
    router = start_router(deployment.configs["router"])
    try:
        yield deployment
    finally:
        assert stop(router) == 0, router.stderr.read() if router.stderr else ""


def position(robot: str, x: float, y: float, *extra: str) -> bytes:
    """A valid v1 position; ``extra`` JSON members mark who sent it."""
    body = {
        "v": 1,
        "robot": robot,
        "t": time.time(),
        "fix": True,
        "x": x,
        "y": y,
        "z": 1.0,
        "cov": None,
        "method": "test",
        "aps": [],
        "zone": None,
    }
    text = json.dumps(body, separators=(",", ":"))
    return (text[:-1] + "".join("," + member for member in extra) + "}").encode()


class Observer:
    """A ``listen`` identity watching everything under driverwom/: what actually got through."""

    def __init__(self, session: zenoh.Session, keys: str = "driverwom/**") -> None:
        self.samples: list[tuple[str, bytes]] = []
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(keys, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.samples.append((str(sample.key_expr), sample.payload.to_bytes()))

    def count(self, key: str, marker: bytes) -> int:
        with self._lock:
            return sum(k == key and marker in p for k, p in self.samples)

    def rogue(self) -> list[tuple[str, bytes]]:
        with self._lock:
            return [(k, p) for k, p in self.samples if ROGUE in p]

    def jiwy_status(self, key: str) -> list[dict[str, Any]]:
        with self._lock:
            return [json.loads(p) for k, p in self.samples if k == key and ROGUE not in p]


# ---------------------------------------------------------------------------------------------


def test_each_identity_gets_a_certificate_naming_it_signed_by_the_ca(tmp_path: Path) -> None:
    make_certs(tmp_path, "driverwom-daemon", "jiwyd", hosts=("robot1.lab", "10.1.2.3"))
    make_certs(tmp_path, "listen")  # a second run adds an identity under the same CA
    for name in ("router", "driverwom-daemon", "jiwyd", "listen"):
        pem = tmp_path / f"{name}.pem"
        verify = subprocess.run(
            ["openssl", "verify", "-CAfile", str(tmp_path / "ca.pem"), str(pem)],
            capture_output=True,
            text=True,
            timeout=30,
        )
        assert verify.returncode == 0, verify.stderr
        subject = subprocess.run(
            ["openssl", "x509", "-in", str(pem), "-noout", "-subject"],
            capture_output=True,
            text=True,
            timeout=30,
        ).stdout
        assert subject.strip().endswith(f"CN = {name}"), subject
        assert (tmp_path / f"{name}.key").stat().st_mode & 0o077 == 0  # owner only
    san = subprocess.run(
        [
            "openssl",
            "x509",
            "-in",
            str(tmp_path / "router.pem"),
            "-noout",
            "-ext",
            "subjectAltName",
        ],
        capture_output=True,
        text=True,
        timeout=30,
    ).stdout
    for name in ("DNS:localhost", "IP Address:127.0.0.1", "DNS:robot1.lab", "IP Address:10.1.2.3"):
        assert name in san, san
    bad = subprocess.run(
        ["sh", str(MAKE_CERTS), str(tmp_path), "router"], capture_output=True, text=True
    )
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1


def test_rogue_positions_never_reach_jiwyd_while_the_daemons_do(
    secure: Deployment, tmp_path: Path
) -> None:
    robot = "securejiwy"
    sent = 20
    with (
        secure.client("daemon") as daemon,
        secure.client("listen") as watcher,
        secure.client("daemon", secure.certs / "rogue") as rogue,
        secure.client("daemon", secure.certs / "listen") as stolen,
    ):
        observer = Observer(watcher)
        token = daemon.liveliness().declare_token(bus.alive_key(robot))
        proc = subprocess.Popen(
            [
                *JIWYD,
                "-c",
                str(write_config(tmp_path, robot)),
                "--zenoh",
                str(secure.configs["jiwyd"]),
                "--status-rate",
                "20",
                "--no-realtime",
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        status_key = bus.jiwy_status_key(robot)
        try:
            assert wait_for(lambda: bool(observer.jiwy_status(status_key)), 30)
            key = bus.position_key(robot)
            for _ in range(sent):
                daemon.put(key, position(robot, 40.0, 10.0, '"daemon":true'), encoding=bus.JSON)
                for liar in (rogue, stolen):
                    liar.put(key, position(robot, 0.0, 0.0, ROGUE.decode()), encoding=bus.JSON)
                    liar.put(key, b'{"x": NaN, ' + ROGUE + b"}")
                    liar.put(
                        status_key, b'{"v":1,"robot":"' + robot.encode() + b'",' + ROGUE + b"}"
                    )
                time.sleep(0.05)

            def latest() -> dict[str, Any]:
                return observer.jiwy_status(status_key)[-1]

            assert wait_for(lambda: latest()["positions_received"] >= sent, 20), latest()
            seen = len(observer.jiwy_status(status_key))
            assert wait_for(lambda: len(observer.jiwy_status(status_key)) >= seen + 5, 20)
            last = latest()
        finally:
            token.undeclare()
            summary = summary_of(proc) if stop(proc) == 0 else {"exit": proc.returncode}
        # what jiwyd counted: every daemon position, not one of the 80 rogue samples
        assert last["positions_received"] == sent, last
        # each one aimed at, or skipped for a newer one when several queued up (a loaded host)
        assert last["bad_payloads"] == 0
        assert last["targets_received"] + last["positions_dropped"] == sent, last
        expected = math.degrees(math.atan2(10.0 - 11.9, 40.0 - 27.3)) + 90.0
        assert abs(last["target_bearing_deg"] - expected) < 0.01
        assert summary["positions_received"] == sent, summary
        # what anyone entitled to watch saw
        assert observer.count(key, b'"daemon":true') == sent
        assert observer.rogue() == []
        assert all("loop" in s for s in observer.jiwy_status(status_key))


@pytest.mark.parametrize(
    "how",
    ["certificate of another CA", "no certificate", "plain tcp"],
)
def test_a_client_without_a_certificate_of_the_ca_cannot_join(secure: Deployment, how: str) -> None:
    """Refused at the handshake: such a client cannot even subscribe."""
    overrides: dict[str, Any] = {"connect__timeout_ms": 0}
    cert = None
    if how == "certificate of another CA":
        cert = secure.foreign / "driverwom-daemon"
    elif how == "no certificate":
        overrides.update(
            transport__link__tls__enable_mtls=False,
            transport__link__tls__connect_certificate=None,
            transport__link__tls__connect_private_key=None,
        )
    else:
        overrides.update(
            transport__link__protocols=["tcp"],
            connect__endpoints=[f"tcp/127.0.0.1:{secure.port}"],
        )
    with pytest.raises(bus.BusError, match="Unable to connect"):
        secure.client("daemon", cert, **overrides).close()
    # the same config with the right certificate joins: the refusal was about the certificate
    secure.client("daemon", connect__timeout_ms=0).close()


def test_rogues_reach_nobody_anywhere_under_driverwom(secure: Deployment) -> None:
    with (
        secure.client("daemon") as daemon,
        secure.client("listen") as watcher,
        secure.client("daemon", secure.certs / "rogue") as rogue,
        secure.client("daemon", secure.certs / "listen") as stolen,
    ):
        observer = Observer(watcher)
        liars = {"rogue": rogue, "listen": stolen}
        puts = 0

        @settings(
            max_examples=60,
            deadline=None,
            suppress_health_check=[HealthCheck.function_scoped_fixture],
        )
        @given(
            who=st.sampled_from(sorted(liars)),
            robot=st.from_regex(r"[A-Za-z0-9_\-]{1,12}", fullmatch=True),
            kind=st.sampled_from(
                ["position", "scan", "room", "status", "alive", "jiwy/status", "jiwy/alive", "x"]
            ),
            body=st.binary(max_size=64),
        )
        def rogue_puts(who: str, robot: str, kind: str, body: bytes) -> None:
            nonlocal puts
            liars[who].put(f"driverwom/{robot}/{kind}", body + ROGUE)
            puts += 1

        rogue_puts()
        # a canary sent after them arrives, so the path was open while they were refused
        canary = bus.position_key("canary")

        def canary_arrived() -> bool:
            daemon.put(canary, b"canary")
            return observer.count(canary, b"canary") > 0

        assert wait_for(canary_arrived, step=0.1)
        time.sleep(0.5)
        assert puts == 60 and observer.rogue() == []


def serve(session: zenoh.Session, robot: str) -> None:
    """A status queryable answering as ``robot`` does."""
    key = bus.status_key(robot)
    session.declare_queryable(key, lambda query: query.reply(key, b'{"v":1}'))


def test_rogues_cannot_pretend_to_be_a_daemon(secure: Deployment) -> None:
    """A rogue's liveliness token would make jiwyd track, its queryable would answer status
    queries: neither is visible to anyone; the daemon's are."""
    with (
        secure.client("daemon") as daemon,
        secure.client("listen") as watcher,
        secure.client("daemon", secure.certs / "rogue") as rogue,
        secure.client("daemon", secure.certs / "jiwyd") as camera,
    ):
        # kept: a token that is garbage collected is withdrawn
        tokens = [daemon.liveliness().declare_token(bus.alive_key("real"))]
        serve(daemon, "real")
        for liar in (rogue, camera):
            tokens.append(liar.liveliness().declare_token(bus.alive_key("fake")))
            serve(liar, "fake")

        def alive() -> set[str | None]:
            replies = watcher.liveliness().get("driverwom/*/alive", timeout=1.0)
            return {bus.robot_of(str(r.ok.key_expr)) for r in replies if r.ok}

        def answering() -> set[str | None]:
            replies = watcher.get("driverwom/*/status", timeout=1.0)
            return {bus.robot_of(str(r.ok.key_expr)) for r in replies if r.ok}

        assert wait_for(lambda: alive() == {"real"} and answering() == {"real"}, 15), (
            alive(),
            answering(),
        )
        time.sleep(0.5)
        assert alive() == {"real"} and answering() == {"real"}
        assert len(tokens) == 3
        # a second daemon sees the first one's token: what its duplicate-robot check asks
        with secure.client("daemon") as second:
            replies = second.liveliness().get(bus.alive_key("real"), timeout=2.0)
            assert [str(r.ok.key_expr) for r in replies if r.ok] == [bus.alive_key("real")]


def test_a_status_query_flood_is_cut_at_the_router_and_positions_keep_flowing(
    secure: Deployment,
) -> None:
    robot, limit_hz, positions = "flooded", 5.0, 40
    key = bus.status_key(robot)
    served = Counter[str]()
    arrived: list[float] = []
    with (
        secure.client("daemon") as daemon,
        secure.client("listen") as flooder,
        secure.client("listen") as operator,
        secure.client("jiwyd") as camera,
    ):
        camera.declare_subscriber(bus.position_key(robot), lambda s: arrived.append(time.time()))

        def on_query(query: zenoh.Query) -> None:
            served["all"] += 1
            query.reply(key, b'{"v":1}')

        daemon.declare_queryable(key, on_query)
        assert wait_for(lambda: any(r.ok for r in operator.get(key, timeout=1.0)), 15)
        served.clear()
        stop_flood = threading.Event()
        flood = Counter[str]()

        def send_flood() -> None:
            while not stop_flood.is_set():
                flooder.get(key, lambda reply: None, timeout=0.5)  # returns at once
                flood["sent"] += 1

        thread = threading.Thread(target=send_flood)
        started = time.monotonic()
        thread.start()
        answered = asked = 0
        try:
            for i in range(positions):
                daemon.put(bus.position_key(robot), b"{}", encoding=bus.JSON)
                if i % 10 == 5:
                    asked += 1
                    answered += sum(1 for r in operator.get(key, timeout=2.0) if r.ok)
                time.sleep(0.05)
        finally:
            stop_flood.set()
            thread.join()
        elapsed = time.monotonic() - started
        assert wait_for(lambda: len(arrived) >= positions, 10)
        time.sleep(0.3)
    assert len(arrived) == positions
    assert answered == asked  # another client's queries are not the flooder's budget
    assert flood["sent"] > 10 * limit_hz * elapsed, flood  # it was a flood ...
    assert served["all"] <= limit_hz * elapsed + 1 + asked, (served, elapsed)  # ... cut


def test_the_real_daemon_jiwyd_and_listen_work_through_the_secure_router(
    secure: Deployment, tmp_path: Path
) -> None:
    """The rules cover everything the real programs do: positions, scans, rooms, status
    queries, liveliness; jiwyd tracks the daemon."""
    robot = "securereal"
    daemon = subprocess.Popen(
        sim_daemon_cmd(
            robot,
            "--zenoh",
            str(secure.configs["daemon"]),
        ),
        stderr=subprocess.PIPE,
        text=True,
    )
    jiwyd = subprocess.Popen(
        [
            *JIWYD,
            "-c",
            str(write_config(tmp_path, robot)),
            "--zenoh",
            str(secure.configs["jiwyd"]),
            "--no-realtime",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        with secure.client("listen") as watcher:
            observer = Observer(watcher, bus.jiwy_status_key(robot))

            def tracking() -> bool:
                statuses = observer.jiwy_status(bus.jiwy_status_key(robot))
                return bool(statuses) and statuses[-1]["mode"] == "track"

            assert wait_for(tracking, 60), observer.jiwy_status(bus.jiwy_status_key(robot))[-1:]
            followed = observer.jiwy_status(bus.jiwy_status_key(robot))[-1]
        assert followed["source_alive"] and followed["targets_received"] > 0, followed
        listen = subprocess.run(
            driverwom_cmd(
                "listen",
                "--robot",
                robot,
                "--zenoh",
                str(secure.configs["listen"]),
                "--json",
                "-n",
                "60",
            ),
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert listen.returncode == 0, listen.stderr
        kinds = Counter(json.loads(line)["kind"] for line in listen.stdout.splitlines())
        assert {"alive", "position", "scan", "jiwy/status"} <= set(kinds), kinds
        status = subprocess.run(
            driverwom_cmd(
                "listen", "--robot", robot, "--zenoh", str(secure.configs["listen"]), "--status"
            ),
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert status.returncode == 0 and robot in status.stdout, status.stderr
    finally:
        daemon_code = stop(daemon)
        jiwyd_code = stop(jiwyd)
    assert daemon_code == 0, daemon.stderr.read() if daemon.stderr else ""
    assert jiwyd_code == 0
    summary = json.loads(jiwyd.communicate(timeout=20)[0].strip().splitlines()[-1])
    assert summary["targets_received"] >= followed["targets_received"]
    assert summary["bad_payloads"] == 0 and summary["faults"] == []
