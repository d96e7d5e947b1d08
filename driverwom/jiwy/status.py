"""The jiwy status message: what the loop did, built outside the loop.

Runs in the non-real-time service thread: it reads the loop's counters and histogram and the
cycle's latest snapshot tuple (both written by the loop without locks) and turns them into the
JSON published on ``driverwom/<robot>/jiwy/status`` and printed as the exit summary.
"""

from __future__ import annotations

import math
import time
from typing import Any

from .build import Jiwy
from .cycle import SNAPSHOT_FIELDS
from .loop import sparse_histogram
from .sanity import fault_names

_MODES = ("track", "hold", "home")
_ANGLES = ("pan", "tilt", "pan_sp", "tilt_sp", "pan_target", "tilt_target")


class Counters:
    """Written and read by the service thread only (and read once more after it stopped)."""

    def __init__(self) -> None:
        self.positions = 0  # position samples received
        self.targets = 0  # ... that became a target (had a fix)
        self.bad_payloads = 0
        self.dropped = 0  # ... left undecoded because newer ones were queued (a flood)
        self.last_error = ""


def status_fields(jiwy: Jiwy, counters: Counters, realtime: dict[str, Any]) -> dict[str, Any]:
    _, snap = jiwy.snapshot.get()
    out: dict[str, Any] = {"t": time.time()}
    if snap is not None:
        s = dict(zip(SNAPSHOT_FIELDS, snap, strict=True))
        for name in _ANGLES:
            out[f"{name}_deg"] = round(math.degrees(s[name]), 3)
        out["pan_error_deg"] = round(out["pan_sp_deg"] - out["pan_deg"], 3)
        out["tilt_error_deg"] = round(out["tilt_sp_deg"] - out["tilt_deg"], 3)
        out["pan_pwm"], out["tilt_pwm"] = round(s["pan_pwm"], 4), round(s["tilt_pwm"], 4)
        out["mode"] = _MODES[s["mode_code"]]
    _, target = jiwy.targets.get()
    if target is not None:
        received, bearing, tilt = target
        out["target_bearing_deg"] = round(math.degrees(bearing), 3)
        out["target_tilt_deg"] = round(math.degrees(tilt), 3)
        out["target_age_s"] = round(jiwy.loop.clock() - received, 3)
    faults = jiwy.cycle.sanity.faults
    out["faults"] = fault_names(faults)
    out["fault_bits"] = faults
    out["source_alive"] = bool(jiwy.source_alive.get()[1])
    out["positions_received"] = counters.positions
    out["targets_received"] = counters.targets
    out["bad_payloads"] = counters.bad_payloads
    out["positions_dropped"] = counters.dropped
    if counters.last_error:
        out["last_bad_payload"] = counters.last_error
    out["sanity_interventions"] = jiwy.cycle.sanity.interventions
    hits = getattr(jiwy.hardware, "end_stop_hits", None)
    if hits is not None:
        out["sim_end_stop_hits"] = hits
    out["loop"] = {**jiwy.loop.stats(), "lateness_hist_us": sparse_histogram(jiwy.loop.hist)}
    out["realtime"] = realtime
    return out


def peak_rss_mb() -> float:
    """VmHWM: the most resident memory the process ever had (the bench's RSS figure)."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return round(int(line.split()[1]) / 1024, 1)
    except OSError:
        pass
    return 0.0
