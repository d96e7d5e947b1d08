"""``make demo``: a person walks the floor8 hallway, the camera follows, as separate processes.

    simulated radio (sim:hallway) -> driverwom daemon -> Zenoh -> jiwyd on the simulated JIWY
                                                      \\-> this recorder <- jiwyd status (20 Hz)

All on loopback (explicit tcp/127.0.0.1 ports, no scouting). After ``--seconds`` it writes
``demo.csv`` (one row per jiwyd status message) and ``demo.png`` (target bearing, the walker's
true bearing and the camera's pan and tilt over time, with the tracking error), and prints the
mean and max tracking error, missed deadlines and the loop's p99.9 lateness.

The "target" is the position jiwyd was given (the positioning daemon's estimate); the truth is
the hallway scenario's own path, recomputed here from the same config, to show how much of the
camera's error is the WLAN position's (chapter 3: a lot) and how much the servo's (little).

    .venv/bin/python tools/jiwy_demo.py [--seconds 30] [--out demo-out]     (what make demo runs)

It lives beside the package, not in it: it drives the example configs of the checkout's
``etc/``, which an installed driverwom does not carry.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import click
import numpy as np
import zenoh

from driverwom import bus, payloads
from driverwom.config import load_config
from driverwom.jiwy.config import load_jiwy_config
from driverwom.jiwy.setpoints import MountPose, aim
from driverwom.sim.params import SimParams
from driverwom.sim.scenarios import SCENARIOS

ROOT = Path(__file__).resolve().parent.parent
SITE = ROOT / "etc" / "driverwom" / "floor8.xml"
JIWY = ROOT / "etc" / "driverwom" / "jiwy.json"
ROBOT = "demo"
ACQUIRED_DEG = 2.0
COLUMNS = (
    "t",
    "pan",
    "pan_sp",
    "target_bearing",
    "true_bearing",
    "tilt",
    "target_tilt",
    "true_tilt",
    "mode",
    "faults",
)


def free_port() -> int:
    """A loopback TCP port free right now (the kernel picks it)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _zenoh_file(path: Path, listen: int, connect: list[int]) -> Path:
    path.write_text(
        json.dumps(
            {
                "mode": "peer",
                "listen": {"endpoints": [f"tcp/127.0.0.1:{listen}"]},
                "connect": {
                    "endpoints": [f"tcp/127.0.0.1:{p}" for p in connect],
                    "retry": bus.FAST_RETRY,
                },
                "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
            },
            indent=2,
        )
    )
    return path


def _wrap_deg(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


class Recorder:
    """Collects jiwyd status rows and the daemon's first position time (the walk's t = 0)."""

    def __init__(self, pose: MountPose, aim_height: float) -> None:
        site = load_config(SITE)
        params = SimParams()
        self.walk = SCENARIOS["hallway"](site, params, np.random.default_rng(0))
        self.pose, self.aim_height = pose, aim_height
        self.first_scan: float | None = None
        self.rows: list[dict[str, Any]] = []

    def on_position(self, sample: zenoh.Sample) -> None:
        if self.first_scan is None:
            self.first_scan = payloads.decode_position(sample.payload.to_bytes()).t

    def on_status(self, sample: zenoh.Sample) -> None:
        s = json.loads(sample.payload.to_bytes())
        if self.first_scan is None or "pan_deg" not in s or "target_bearing_deg" not in s:
            return
        x, y, _ = self.walk.positions(np.array([s["t"] - self.first_scan]))[0]
        true_pan, true_tilt, _ = aim(self.pose, float(x), float(y), self.aim_height)
        self.rows.append(
            {
                "t": s["t"],
                "pan": s["pan_deg"],
                "pan_sp": s["pan_sp_deg"],
                "target_bearing": s["target_bearing_deg"],
                "true_bearing": math.degrees(true_pan),
                "tilt": s["tilt_deg"],
                "target_tilt": s["target_tilt_deg"],
                "true_tilt": math.degrees(true_tilt),
                "mode": s["mode"],
                "faults": ";".join(s["faults"]),
            }
        )


def _spawn(cmd: list[str], log: Path) -> subprocess.Popen[str]:
    out = log.open("w")
    return subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=out,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def _stop(proc: subprocess.Popen[str]) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def plot(rows: list[dict[str, Any]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t0 = rows[0]["t"]
    t = [r["t"] - t0 for r in rows]
    col = {k: [r[k] for r in rows] for k in COLUMNS[1:8]}
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(11, 9), sharex=True)
    ax1.plot(
        t,
        col["target_bearing"],
        ".",
        ms=3,
        color="tab:orange",
        label="target bearing (WLAN estimate)",
    )
    ax1.plot(t, col["true_bearing"], "--", color="tab:green", label="walker's true bearing")
    ax1.plot(t, col["pan"], color="tab:blue", label="camera pan")
    ax1.set_ylabel("pan (deg)")
    ax1.legend(loc="best", fontsize=8)
    ax2.plot(t, col["target_tilt"], ".", ms=3, color="tab:orange", label="target tilt")
    ax2.plot(t, col["true_tilt"], "--", color="tab:green", label="true tilt")
    ax2.plot(t, col["tilt"], color="tab:blue", label="camera tilt")
    ax2.set_ylabel("tilt (deg)")
    ax2.legend(loc="best", fontsize=8)
    ax3.plot(
        t,
        [_wrap_deg(a - b) for a, b in zip(col["target_bearing"], col["pan"], strict=True)],
        color="tab:orange",
        label="target bearing - pan",
    )
    ax3.plot(
        t,
        [_wrap_deg(a - b) for a, b in zip(col["true_bearing"], col["pan"], strict=True)],
        color="tab:green",
        label="true bearing - pan",
    )
    ax3.set_ylabel("tracking error (deg)")
    ax3.set_xlabel("time (s)")
    ax3.axhline(0.0, color="grey", lw=0.5)
    ax3.legend(loc="best", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


@click.command(context_settings={"show_default": True})
@click.option("--seconds", type=click.FloatRange(min=3.0), default=30.0, help="Recording time.")
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False),
    default="demo-out",
    help="Directory for demo.csv, demo.png, logs and the Zenoh configs.",
)
def demo(seconds: float, out_dir: str) -> None:
    """Run the hallway demo and plot how well the camera followed the walker."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cfg = load_jiwy_config(JIWY)
    m = cfg.mount
    pose = MountPose(
        m.x_m, m.y_m, m.height_m, math.radians(m.heading_deg), math.radians(m.tilt_zero_deg)
    )
    pos_port, jiwy_port = free_port(), free_port()
    pos_cfg = _zenoh_file(out / "zenoh-driverwom.json5", pos_port, [])
    jiwy_cfg = _zenoh_file(out / "zenoh-jiwyd.json5", jiwy_port, [pos_port])
    recorder = Recorder(pose, cfg.targets.aim_height_m)
    overrides = bus.client_overrides([f"tcp/127.0.0.1:{pos_port}", f"tcp/127.0.0.1:{jiwy_port}"])
    overrides["scouting/gossip/enabled"] = False
    procs: list[subprocess.Popen[str]] = []
    with bus.open_session(None, overrides) as session:
        subs = [
            session.declare_subscriber(bus.position_key(ROBOT), recorder.on_position),
            session.declare_subscriber(bus.jiwy_status_key(ROBOT), recorder.on_status),
        ]
        try:
            click.echo(f"starting driverwom daemon (sim:hallway) on tcp/127.0.0.1:{pos_port}")
            daemon = _spawn(
                [
                    sys.executable,
                    "-c",
                    "from driverwom import cli; cli.main()",
                    "daemon",
                    "-c",
                    str(SITE),
                    "-w",
                    "sim:hallway",
                    "--robot",
                    ROBOT,
                    "--zenoh",
                    str(pos_cfg),
                ],
                out / "driverwom-daemon.log",
            )
            procs.append(daemon)
            deadline = time.monotonic() + 60
            while recorder.first_scan is None and time.monotonic() < deadline:
                if daemon.poll() is not None:
                    sys.exit(f"demo: driverwom daemon exited; see {out / 'driverwom-daemon.log'}")
                time.sleep(0.1)
            if recorder.first_scan is None:
                sys.exit("demo: no position from the driverwom daemon within 60 s")
            click.echo(f"first position received; running jiwyd for {seconds:g} s")
            jiwyd = _spawn(
                [
                    sys.executable,
                    "-c",
                    "from driverwom.jiwy.daemon import main; main()",
                    "-c",
                    str(JIWY),
                    "--robot",
                    ROBOT,
                    "--zenoh",
                    str(jiwy_cfg),
                    "--duration",
                    str(seconds),
                    "--status-rate",
                    "20",
                ],
                out / "jiwyd.log",
            )
            procs.append(jiwyd)
            out_text, _ = jiwyd.communicate(timeout=seconds + 60)
        finally:
            for proc in reversed(procs):
                _stop(proc)
            for sub in subs:
                sub.undeclare()
    if jiwyd.returncode != 0:
        sys.exit(f"demo: jiwyd failed (exit {jiwyd.returncode}); see {out / 'jiwyd.log'}")
    summary = json.loads(out_text.strip().splitlines()[-1])
    rows = recorder.rows
    if len(rows) < 10:
        sys.exit(f"demo: only {len(rows)} status rows recorded")
    with (out / "demo.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    err_target = [abs(_wrap_deg(r["target_bearing"] - r["pan"])) for r in rows]
    # Statistics from the first moment the camera is on target: the initial slew from home is
    # acquisition, not tracking (it is in the plot).
    first = next((i for i, e in enumerate(err_target) if e < ACQUIRED_DEG), 0)
    err_target = err_target[first:]
    err_true = [abs(_wrap_deg(r["true_bearing"] - r["pan"])) for r in rows[first:]]
    loop = summary["loop"]
    title = (
        f"jiwyd following the hallway walker ({seconds:g} s): pan error vs target "
        f"mean {np.mean(err_target):.1f} deg, vs truth mean {np.mean(err_true):.1f} deg"
    )
    plot(rows, out / "demo.png", title)
    click.echo(f"recorded {len(rows)} status rows -> {out / 'demo.csv'}, {out / 'demo.png'}")
    click.echo(f"acquired the target after {rows[first]['t'] - rows[0]['t']:.2f} s; from then:")
    click.echo(
        f"pan tracking error vs target bearing: mean {np.mean(err_target):.2f} deg, "
        f"max {np.max(err_target):.2f} deg"
    )
    click.echo(
        f"pan error vs the walker's true bearing: mean {np.mean(err_true):.2f} deg, "
        f"max {np.max(err_true):.2f} deg (WLAN position error included)"
    )
    click.echo(
        f"loop: {loop['ticks']} ticks, {loop['overruns']} overruns, {loop['missed']} "
        f"missed ({100 * loop['missed_fraction']:.3f} %), p99.9 lateness "
        f"{loop['p999_us']:.0f} us, max {loop['max_us']:.0f} us, "
        f"CPU {100 * loop['cpu_share']:.1f} %"
    )
    click.echo(
        f"targets received {summary['targets_received']}, faults: "
        f"{', '.join(summary['faults']) or 'none'}, end-stop hits "
        f"{summary.get('sim_end_stop_hits', 'n/a')}"
    )


if __name__ == "__main__":
    demo()
