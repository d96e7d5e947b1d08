"""jiwyd's 1 kHz loop against cyclictest, idle and under stress-ng load, on this machine.

Runs the real daemon (sim JIWY, Zenoh on loopback, a walking target published at 10 Hz, the
status thread at 5 Hz) for a fixed time, reads its exit summary, and runs
``cyclictest -m -p 80 -i 1000`` on the same CPU for the same time; then the same again under
``stress-ng --cpu 2``. Headline: our p99.9 lateness over cyclictest's (target <= 1), plus missed
deadlines (< 0.1 %), the loop thread's CPU share (< 25 %) and peak RSS (< 60 MB).

cyclictest and stress-ng come from Debian: ``apt-get install -y rt-tests stress-ng``. Without
them the loop is still measured and the comparison is skipped with a message. Real-time
scheduling needs root or CAP_SYS_NICE; unprivileged, the numbers show what that costs.

    .venv/bin/python bench/bench_jiwy_loop.py [--seconds 10]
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
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from driverwom import bus
from driverwom.jiwy.demo import free_port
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
def walking_target():
    """A positioning daemon stand-in: liveliness token + 10 Hz positions of a walker."""
    port = free_port()
    overrides = {"mode": "peer", "listen/endpoints": [f"tcp/127.0.0.1:{port}"],
                 "scouting/multicast/enabled": False, "scouting/gossip/enabled": False}
    stop = threading.Event()
    with bus.open_session(None, overrides) as session:
        token = session.liveliness().declare_token(bus.alive_key(ROBOT))
        pub = bus.declare_json_publisher(session, bus.position_key(ROBOT))

        def walk() -> None:
            t0 = time.time()
            while not stop.wait(0.1):
                t = time.time() - t0
                x = 27.5 + 15.0 * math.sin(t / 8.0)  # up and down the hallway
                pub.put(bus.encode_position(ROBOT, Estimate(
                    time.time(), True, x, 10.0, 1.0, np.full((2, 2), np.nan), "bench", (),
                    "Hallway", "")))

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
        cmd = [sys.executable, "-c", "from driverwom.jiwy.daemon import main; main()",
               "-c", str(config), "--duration", str(seconds),
               "--connect", f"tcp/127.0.0.1:{port}", "--listen", f"tcp/127.0.0.1:{free_port()}"]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=seconds + 60)
    if done.returncode != 0:
        sys.exit(f"jiwyd failed: {done.stderr.strip()}")
    for line in done.stderr.splitlines():
        print(f"   {line}")
    s = json.loads(done.stdout.strip().splitlines()[-1])
    loop = s["loop"]
    return {"p50": loop["p50_us"], "p99": loop["p99_us"], "p999": loop["p999_us"],
            "max": loop["max_us"], "missed": loop["missed_fraction"],
            "cpu": loop["cpu_share"], "rss": s["peak_rss_mb"], "targets": s["targets_received"],
            "ticks": loop["ticks"]}


def run_cyclictest(seconds: float) -> dict | None:
    if not shutil.which("cyclictest"):
        return None
    cmd = ["cyclictest", "-m", "-p", "80", "-i", "1000", "-D", f"{int(seconds)}s", "-q",
           "-a", str(CPU), "-h", "20000"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=seconds + 30)
    counts = [int(m.group(2)) for m in re.finditer(r"^(\d+)\s+(\d+)\s*$", done.stdout, re.M)]
    maximum = re.search(r"# Max Latencies:\s*(\d+)", done.stdout)
    overflow = re.search(r"# Histogram Overflows:\s*(\d+)", done.stdout)
    total = sum(counts) + (int(overflow.group(1)) if overflow else 0)
    if not total:
        print(f"   cyclictest gave no histogram: {done.stderr.strip() or done.stdout[:200]}")
        return None

    def pct(q: float) -> float:
        running = 0
        for us, n in enumerate(counts):
            running += n
            if running >= q * total:
                return float(us + 1)  # upper edge of the 1 µs bin, like ours
        return float(len(counts))

    return {"p50": pct(0.5), "p99": pct(0.99), "p999": pct(0.999),
            "max": float(maximum.group(1)) if maximum else math.nan}


@contextmanager
def stress(workers: int = 2):
    proc = subprocess.Popen(["stress-ng", "--cpu", str(workers), "--quiet"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(1.0)
        yield
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def row(name: str, r: dict | None) -> str:
    if r is None:
        return f"  {name:<22} (not run)"
    extra = ""
    if "missed" in r:
        extra = (f"  missed {100 * r['missed']:.3f} %  cpu {100 * r['cpu']:.1f} %  "
                 f"rss {r['rss']:.1f} MB")
    return (f"  {name:<22} p50 {r['p50']:7.0f}  p99 {r['p99']:7.0f}  p99.9 {r['p999']:7.0f}  "
            f"max {r['max']:8.0f} µs{extra}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--compare-sleep", action="store_true",
                    help="also run with spin_us=0 (plain absolute sleeps, same RT settings)")
    args = ap.parse_args()
    if os.geteuid() != 0:
        print("note: not root; SCHED_FIFO/mlock/dma_latency will be refused (warnings below)")
    have_cyclictest, have_stress = shutil.which("cyclictest"), shutil.which("stress-ng")
    if not have_cyclictest:
        print("cyclictest not found (apt-get install -y rt-tests): comparison skipped")
    if not have_stress:
        print("stress-ng not found (apt-get install -y stress-ng): loaded runs skipped")
    results: dict[str, dict | None] = {}
    with tempfile.TemporaryDirectory() as tmp:
        config = jiwyd_config(Path(tmp))
        no_spin = jiwyd_config(Path(tmp), spin_us=0.0)
        print(f"jiwyd loop vs cyclictest, {args.seconds:g} s each, CPU {CPU}, lateness in µs "
              "(percentiles: upper bin edges)")
        results["jiwyd idle"] = run_jiwyd(config, args.seconds)
        results["cyclictest idle"] = run_cyclictest(args.seconds)
        if args.compare_sleep:
            results["jiwyd idle, no spin"] = run_jiwyd(no_spin, args.seconds)
        if have_stress:
            with stress():
                results["jiwyd loaded"] = run_jiwyd(config, args.seconds)
                results["cyclictest loaded"] = run_cyclictest(args.seconds)
                if args.compare_sleep:
                    results["jiwyd loaded, no spin"] = run_jiwyd(no_spin, args.seconds)
    for name, r in results.items():
        print(row(name, r))
    for load in ("idle", "loaded"):
        ours, ref = results.get(f"jiwyd {load}"), results.get(f"cyclictest {load}")
        if ours and ref:
            ratio = ours["p999"] / ref["p999"] if ref["p999"] else math.inf
            print(f"HEADLINE {load}: jiwyd p99.9 / cyclictest p99.9 = {ours['p999']:.0f} / "
                  f"{ref['p999']:.0f} = {ratio:.2f}  (target <= 1; Orocos/RTAI 2008: "
                  f"{'120' if load == 'idle' else '220'} µs)")
    print("note: the machine is shared with other jobs; maxima are set by the VM, not the loop")


if __name__ == "__main__":
    main()
