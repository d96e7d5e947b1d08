"""The jiwy config file (JSON): mount pose, axes, controllers, loop and real-time settings.

JSON because every value is a number, a word or a small table, and ``json`` reports the line of
a syntax error. Angles are degrees (what one measures on the mount), controller gains SI
(duty cycle per radian, per rad/s, ...). Every key is optional except the mount's position;
unknown keys are errors (a typo must not silently fall back to a default). Each problem is one
``ConfigError`` line naming the file and the dotted key.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import ConfigError

_REQUIRED = object()


@dataclass(frozen=True, slots=True)
class AxisConfig:
    min_deg: float
    max_deg: float
    margin_deg: float  # setpoints stay this far from the end stops; the sanity guard is half
    home_deg: float
    max_vel_deg_s: float
    max_acc_deg_s2: float
    pwm_max: float
    velocity_limit_deg_s: float
    brake_acc_deg_s2: float
    controller: str
    gains: dict[str, float]


@dataclass(frozen=True, slots=True)
class JiwyConfig:
    path: str
    robot: str
    mount: dict[str, float]  # x_m, y_m, height_m, heading_deg, tilt_zero_deg
    targets: dict[str, Any]  # stale_after_s, on_stale, aim_height_m, use_target_z, min_range_m,
    #                          require_alive
    loop: dict[str, Any]  # rate_hz, spin_us, priority, cpu, lock_memory, dma_latency, ...
    status: dict[str, float]  # rate_hz, watchdog_max_missed_fraction
    sanity: dict[str, float]  # fault_pwm, fault_time_s, fault_min_move_deg
    hardware: dict[str, Any]  # backend, options
    pan: AxisConfig
    tilt: AxisConfig


_MOUNT = {
    "x_m": _REQUIRED,
    "y_m": _REQUIRED,
    "height_m": 2.5,
    "heading_deg": 0.0,
    "tilt_zero_deg": 0.0,
}
_TARGETS = {
    "stale_after_s": 2.0,
    "on_stale": "hold",
    "aim_height_m": 1.2,
    "use_target_z": False,
    "min_range_m": 0.3,
    "require_alive": True,
}
_LOOP = {
    "rate_hz": 1000.0,
    "spin_us": 120.0,
    "priority": 80,
    "cpu": -1,
    "lock_memory": True,
    "dma_latency": True,
    "freeze_gc": True,
    "switch_interval_us": 5.0,
    "helper_priority": 1,
}
_STATUS = {"rate_hz": 5.0, "watchdog_max_missed_fraction": 0.05}
_SANITY = {"fault_pwm": 0.25, "fault_time_s": 0.2, "fault_min_move_deg": 0.05}
_HARDWARE = {"backend": "sim", "options": {}}
_GAINS = {
    "kp": 15.0,
    "ki": 40.0,
    "kd": 0.2,
    "d_filter_s": 0.002,
    "kv_ff": 0.0625,
    "ka_ff": 0.0018,
    "kc_ff": 0.011,
}
_AXIS = {
    "min_deg": _REQUIRED,
    "max_deg": _REQUIRED,
    "margin_deg": 5.0,
    "home_deg": 0.0,
    "max_vel_deg_s": 120.0,
    "max_acc_deg_s2": 600.0,
    "pwm_max": 1.0,
    "velocity_limit_deg_s": 180.0,
    "brake_acc_deg_s2": 12000.0,
    "controller": "pid",
    "gains": _GAINS,
}
_AXIS_DEFAULTS = {
    "pan": {"min_deg": -150.0, "max_deg": 150.0},
    "tilt": {
        "min_deg": -75.0,
        "max_deg": 75.0,
        "max_vel_deg_s": 90.0,
        "velocity_limit_deg_s": 140.0,
    },
}
_TOP = ("robot", "mount", "targets", "loop", "status", "sanity", "hardware", "axes")


def load_jiwy_config(path: str | Path) -> JiwyConfig:
    path = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(path, None, "file", exc.strerror or str(exc)) from exc
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(path, exc.lineno, "JSON", exc.msg) from exc
    return parse_jiwy_config(doc, path)


def parse_jiwy_config(doc: Any, path: str = "<config>") -> JiwyConfig:
    r = _Reader(path)
    top = r.table(doc, "", {k: None for k in _TOP})
    robot = top.get("robot") or "robot1"
    if not isinstance(robot, str) or "/" in robot or not robot.strip():
        r.fail("robot", f"must be a name without '/', got {robot!r}")
    axes = r.table(top.get("axes") or {}, "axes", {"pan": None, "tilt": None})
    pan = _axis(r, axes.get("pan") or {}, "pan")
    tilt = _axis(r, axes.get("tilt") or {}, "tilt")
    targets = r.section(top, "targets", _TARGETS)
    if targets["on_stale"] not in ("hold", "home"):
        r.fail("targets.on_stale", f"must be 'hold' or 'home', got {targets['on_stale']!r}")
    loop = r.section(top, "loop", _LOOP)
    if not 1.0 <= loop["rate_hz"] <= 10_000.0:
        r.fail("loop.rate_hz", "must be between 1 and 10000")
    if not 0.0 <= loop["spin_us"] < 1e6 / loop["rate_hz"]:
        r.fail("loop.spin_us", "must be at least 0 and shorter than the period")
    if not 1 <= loop["priority"] <= 99:
        r.fail("loop.priority", "SCHED_FIFO priorities are 1..99")
    if not 0 <= loop["helper_priority"] < loop["priority"]:
        r.fail("loop.helper_priority", "must be 0 (off) or below loop.priority")
    hardware = r.section(top, "hardware", _HARDWARE)
    if not isinstance(hardware["options"], dict):
        r.fail("hardware.options", "must be a table")
    return JiwyConfig(
        path=path,
        robot=robot,
        mount=r.section(top, "mount", _MOUNT),
        targets=targets,
        loop=loop,
        status=r.section(top, "status", _STATUS),
        sanity=r.section(top, "sanity", _SANITY),
        hardware=hardware,
        pan=pan,
        tilt=tilt,
    )


def _axis(r: _Reader, doc: Any, name: str) -> AxisConfig:
    where = f"axes.{name}"
    spec = {**_AXIS, **_AXIS_DEFAULTS[name]}
    doc = r.table(doc, where, spec)
    custom = doc.get("controller", "pid") != "pid"
    if custom:  # a dropped-in controller defines its own parameters: take them as they are
        gains = r.table(doc.get("gains", {}), f"{where}.gains", None)
        doc = {k: v for k, v in doc.items() if k != "gains"}
    values = r.section({name: doc}, name, spec, prefix="axes.")
    if custom:
        values["gains"] = gains
    if values["max_deg"] - values["min_deg"] <= 2 * values["margin_deg"]:
        r.fail(where, "end stops closer than twice the margin")
    for key in ("max_vel_deg_s", "max_acc_deg_s2", "velocity_limit_deg_s", "brake_acc_deg_s2"):
        if values[key] <= 0:
            r.fail(f"{where}.{key}", "must be positive")
    if not 0.0 < values["pwm_max"] <= 1.0:
        r.fail(f"{where}.pwm_max", "must be in (0, 1]")
    return AxisConfig(**values)


class _Reader:
    """Walks the parsed JSON, checking types against the defaults' types."""

    def __init__(self, path: str) -> None:
        self.path = path

    def fail(self, key: str, problem: str) -> None:
        raise ConfigError(self.path, None, key or "config", problem)

    def table(self, doc: Any, where: str, allowed: dict | None) -> dict:
        if not isinstance(doc, dict):
            self.fail(where, f"must be a table ({{...}}), got {type(doc).__name__}")
        if allowed is not None:
            unknown = sorted(set(doc) - set(allowed))
            if unknown:
                self.fail(
                    f"{where + '.' if where else ''}{unknown[0]}",
                    f"unknown key; expected one of {', '.join(sorted(allowed))}",
                )
        return doc

    def section(self, parent: dict, name: str, spec: dict, prefix: str = "") -> dict:
        """``spec`` maps each key to its default, whose type is the type the value must have
        (a dict default is a nested table of numbers; an empty one a free table)."""
        where = prefix + name
        doc = self.table(parent.get(name) if parent.get(name) is not None else {}, where, spec)
        out = {}
        for key, default in spec.items():
            dotted = f"{where}.{key}"
            if key not in doc:
                if default is _REQUIRED:
                    self.fail(dotted, "missing")
                out[key] = dict(default) if isinstance(default, dict) else default
            elif isinstance(default, dict):
                table = self.table(doc[key], dotted, default or None)
                out[key] = {
                    **default,
                    **{
                        k: self._number(f"{dotted}.{k}", v) if default else v
                        for k, v in table.items()
                    },
                }
            else:
                out[key] = self._value(dotted, doc[key], default)
        return out

    def _value(self, dotted: str, value: Any, default: Any) -> Any:
        if isinstance(default, bool):
            if not isinstance(value, bool):
                self.fail(dotted, f"must be true or false, got {value!r}")
        elif isinstance(default, int):
            if isinstance(value, bool) or not isinstance(value, int):
                self.fail(dotted, f"must be an integer, got {value!r}")
        elif isinstance(default, str):
            if not isinstance(value, str):
                self.fail(dotted, f"must be a string, got {value!r}")
        else:
            return self._number(dotted, value)
        return value

    def _number(self, dotted: str, value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(dotted, f"must be a finite number, got {value!r}")
        if not math.isfinite(value):
            self.fail(dotted, f"must be a finite number, got {value!r}")
        return float(value)
