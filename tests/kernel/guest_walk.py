"""In the guest: play a receiver's walk by setting each AP's transmit power on a schedule.

hwsim without a medium reports -50 dBm + the sender's tx power, so the host turns the path-loss
model at the receiver's true position into one tx power per AP and step. Only stdlib here: the
walk must start at once, not after the seconds an import costs in the emulated guest. Each
step's applied wall time is logged, so the truth at any scan time is the step in force then.

Usage: guest_walk.py SCHEDULE.json LOG.jsonl   (schedule: {"step_s": s, "steps": [{ifname:
dBm}, ...]}); prints nothing, exits non-zero if iw refused a power.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path


def set_power(ifname: str, dbm: int) -> None:
    subprocess.run(["iw", "dev", ifname, "set", "txpower", "fixed", str(dbm * 100)], check=True)


def main() -> None:
    schedule = json.loads(Path(sys.argv[1]).read_text())
    step_s = float(schedule["step_s"])
    now: dict[str, int] = {}
    with Path(sys.argv[2]).open("w") as log:
        start = time.monotonic()
        for k, powers in enumerate(schedule["steps"]):
            delay = start + k * step_s - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            for ifname, dbm in powers.items():
                if now.get(ifname) != dbm:
                    set_power(ifname, dbm)
                    now[ifname] = dbm
            log.write(json.dumps({"step": k, "t": time.time()}) + "\n")
            log.flush()


if __name__ == "__main__":
    main()
