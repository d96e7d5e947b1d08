"""jiwyd's 1 kHz loop against cyclictest, idle and under stress-ng load, on this machine.

Runs the real daemon (sim JIWY, Zenoh on loopback, a walking target published at 10 Hz, the
status at 5 Hz) for a fixed time and reads its exit summary (lateness histogram), and
runs ``cyclictest -m -p 80 -i 1000`` on the same CPU for the same time, alternating the two
over several rounds and pooling each one's histograms; then the same again under
``stress-ng --cpu 2``. Headline: our p99.9 lateness over cyclictest's (target <= 1), plus missed
deadlines (< 0.1 %), the loop thread's CPU share (< 25 %) and peak RSS (< 60 MB).

cyclictest and stress-ng come from Debian: ``apt-get install -y rt-tests stress-ng``. Without
them the loop is still measured and the comparison is skipped with a message. Real-time
scheduling needs root or CAP_SYS_NICE; unprivileged, the numbers show what that costs.

    .venv/bin/python bench/bench_jiwy_loop.py [--rounds 4] [--seconds 5]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from pathlib import Path

import numpy as np
from bench_daemon import free_port

from driverwom import bus, payloads
from driverwom.positioning.engine import Estimate

ROOT = Path(__file__).resolve().parent.parent
ROBOT = "bench"
CPU = (os.cpu_count() or 1) - 1  # the loop and cyclictest share the last CPU


def jiwyd_config(tmp: Path, spin_us: float | None = None) -> Path:
    doc = json.loads((ROOT / "etc" / "driverwom" / "jiwy.json").read_text())
    doc["robot"] = ROBOT
    doc["loop"]["cpu"] = CPU
    if spin_us is not None:
        doc["loop"]["spin_us"] = spin_us
    path = tmp / f"jiwy-{spin_us}.json"
    path.write_text(json.dumps(doc))
    return path


@contextmanager
def walking_target() -> Iterator[int]:
    """A positioning daemon stand-in: liveliness token + 10 Hz positions of a walker."""
    port = free_port()
    overrides = {
        "mode": "peer",
        "listen/endpoints": [f"tcp/127.0.0.1:{port}"],
        "scouting/multicast/enabled": False,
        "scouting/gossip/enabled": False,
    }
    stop = threading.Event()
    with bus.open_session(None, overrides) as session:
        token = session.liveliness().declare_token(bus.alive_key(ROBOT))
        pub = bus.declare_json_publisher(session, bus.position_key(ROBOT))

        def walk() -> None:
            t0 = time.time()
            while not stop.wait(0.1):
                t = time.time() - t0
                x = 27.5 + 15.0 * math.sin(t / 8.0)  # up and down the hallway
                pub.put(
                    payloads.encode_position(
                        ROBOT,
                        Estimate(
                            time.time(),
                            True,
                            x,
                            10.0,
                            1.0,
                            np.full((2, 2), np.nan),
                            "bench",
                            (),
                            "Hallway",
                            "",
                        ),
                    )
                )

        thread = threading.Thread(target=walk, daemon=True)
        thread.start()
        try:
            yield port
        finally:
            stop.set()
            thread.join()
            token.undeclare()


def run_jiwyd(config: Path, seconds: float) -> dict:
    with walking_target() as port:
        cmd = [
            sys.executable,
            "-c",
            "from driverwom.jiwy.daemon import main; main()",
            "-c",
            str(config),
            "--duration",
            str(seconds),
            "--connect",
            f"tcp/127.0.0.1:{port}",
            "--listen",
            f"tcp/127.0.0.1:{free_port()}",
        ]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=seconds + 60)
    if done.returncode != 0:
        sys.exit(f"jiwyd failed: {done.stderr.strip()}")
    for line in sorted(set(done.stderr.splitlines())):
        print(f"   {line}")
    s = json.loads(done.stdout.strip().splitlines()[-1])
    loop = s["loop"]
    hist = Counter({float(edge): n for edge, n in loop["lateness_hist_us"].items()})
    return {
        "hist": hist,
        "max": loop["max_us"],
        "missed": loop["missed"],
        "ticks": loop["ticks"],
        "cpu": loop["cpu_share"],
        "rss": s["peak_rss_mb"],
    }


def run_cyclictest(seconds: float) -> dict | None:
    if not shutil.which("cyclictest"):
        return None
    cmd = [
        "cyclictest",
        "-m",
        "-p",
        "80",
        "-i",
        "1000",
        "-D",
        f"{int(seconds)}s",
        "-q",
        "-a",
        str(CPU),
        "-h",
        "20000",
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=seconds + 30)
    # 1 µs bins; a bin's upper edge bounds its samples, as in jiwyd's histogram
    hist = Counter(
        {
            float(int(m.group(1)) + 1): int(m.group(2))
            for m in re.finditer(r"^(\d+)\s+(\d+)\s*$", done.stdout, re.M)
            if int(m.group(2))
        }
    )
    maximum = re.search(r"# Max Latencies:\s*(\d+)", done.stdout)
    overflow = re.search(r"# Histogram Overflows:\s*(\d+)", done.stdout)
    if overflow and int(overflow.group(1)):
        hist[math.inf] += int(overflow.group(1))
    if not hist:
        print(f"   cyclictest gave no histogram: {done.stderr.strip() or done.stdout[:200]}")
        return None
    return {"hist": hist, "max": float(maximum.group(1)) if maximum else math.nan}


def percentile(hist: Counter, q: float) -> float:
    """The upper edge of the bin holding quantile ``q`` of a {upper edge µs: count} histogram."""
    total, running = sum(hist.values()), 0
    for edge in sorted(hist):
        running += hist[edge]
        if running >= q * total:
            return edge
    return math.nan


def pooled(runs: list[dict]) -> dict:
    """One result from several runs: histograms and tick counts summed, maxima and RSS maxed."""
    out: dict = {
        "hist": sum((r["hist"] for r in runs), Counter()),
        "max": max(r["max"] for r in runs),
    }
    if "ticks" in runs[0]:
        ticks, missed = sum(r["ticks"] for r in runs), sum(r["missed"] for r in runs)
        out.update(
            missed_fraction=missed / (ticks + missed) if ticks + missed else 0.0,
            cpu=max(r["cpu"] for r in runs),
            rss=max(r["rss"] for r in runs),
        )
    return out


def measure(config: Path, rounds: int, seconds: float) -> tuple[dict, dict | None, list[float]]:
    """jiwyd and cyclictest in alternating short runs (ABBA: each goes first half the time),
    histograms pooled: the VM's latency drifts by 2x over minutes here, and one long run of
    each would compare two different machines. Also returns each round's p99.9 ratio."""
    ours: list[dict] = []
    theirs: list[dict] = []
    ratios: list[float] = []
    for i in range(rounds):
        order = ("jiwyd", "cyclictest") if i % 2 == 0 else ("cyclictest", "jiwyd")
        mine: dict = {}
        other: dict | None = None
        for name in order:
            if name == "jiwyd":
                mine = run_jiwyd(config, seconds)
            else:
                other = run_cyclictest(seconds)
        ours.append(mine)
        if other is not None:
            theirs.append(other)
            ratios.append(percentile(mine["hist"], 0.999) / percentile(other["hist"], 0.999))
    return pooled(ours), (pooled(theirs) if theirs else None), ratios


@contextmanager
def stress(workers: int = 2) -> Iterator[None]:
    proc = subprocess.Popen(
        ["stress-ng", "--cpu", str(workers), "--quiet"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        time.sleep(1.0)
        yield
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def row(name: str, r: dict | None) -> str:
    if r is None:
        return f"  {name:<22} (not run)"
    p50, p99, p999 = (percentile(r["hist"], q) for q in (0.5, 0.99, 0.999))
    extra = ""
    if "missed_fraction" in r:
        extra = (
            f"  missed {100 * r['missed_fraction']:.3f} %  cpu {100 * r['cpu']:.1f} %  "
            f"rss {r['rss']:.1f} MB"
        )
    return (
        f"  {name:<22} p50 {p50:5.0f}  p99 {p99:5.0f}  p99.9 {p999:5.0f}  "
        f"max {r['max']:6.0f} µs{extra}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=4, help="alternating runs of each, per load")
    ap.add_argument("--seconds", type=float, default=5.0, help="length of one run")
    ap.add_argument(
        "--spin-us",
        type=float,
        default=None,
        help="run jiwyd with this loop.spin_us [default: etc/driverwom/jiwy.json's]",
    )
    ap.add_argument(
        "--compare-sleep",
        action="store_true",
        help="also run with spin_us=0 (plain absolute sleeps, same RT settings)",
    )
    args = ap.parse_args()
    if os.geteuid() != 0:
        print("note: not root; SCHED_FIFO/mlock/dma_latency will be refused (warnings below)")
    have_cyclictest, have_stress = shutil.which("cyclictest"), shutil.which("stress-ng")
    if not have_cyclictest:
        print("cyclictest not found (apt-get install -y rt-tests): comparison skipped")
    if not have_stress:
        print("stress-ng not found (apt-get install -y stress-ng): loaded runs skipped")
    loads = ("idle", "loaded") if have_stress else ("idle",)
    print(
        f"jiwyd loop vs cyclictest on CPU {CPU}: {args.rounds} alternating runs of "
        f"{args.seconds:g} s each per load, histograms pooled; lateness in µs "
        "(percentiles: upper bin edges)"
    )
    with tempfile.TemporaryDirectory() as tmp:
        config = jiwyd_config(Path(tmp), args.spin_us)
        results = {}
        for load in loads:
            with stress() if load == "loaded" else nullcontext():
                results[load] = measure(config, args.rounds, args.seconds)
                if args.compare_sleep:
                    no_spin = jiwyd_config(Path(tmp), spin_us=0.0)
                    results[f"{load}, no spin"] = (
                        pooled([run_jiwyd(no_spin, args.seconds) for _ in range(args.rounds)]),
                        None,
                        [],
                    )
    for load, (ours, ref, _) in results.items():
        print(row(f"jiwyd {load}", ours))
        if ref is not None:
            print(row(f"cyclictest {load}", ref))
    for load in loads:
        ours, ref, ratios = results[load]
        if ref is None:
            continue
        ratio = percentile(ours["hist"], 0.999) / percentile(ref["hist"], 0.999)
        print(
            f"HEADLINE {load}: jiwyd p99.9 / cyclictest p99.9 = "
            f"{percentile(ours['hist'], 0.999):.0f} / {percentile(ref['hist'], 0.999):.0f} = "
            f"{ratio:.2f}  (target <= 1; per round: "
            f"{', '.join(f'{r:.2f}' for r in ratios)}; Orocos/RTAI 2008: "
            f"{'120' if load == 'idle' else '220'} µs)"
        )
    print("note: the machine is shared with other jobs; maxima are set by the VM, not the loop")


if __name__ == "__main__":
    main()
