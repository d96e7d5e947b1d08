"""The jiwy config file (JSON): mount pose, axes, controllers, loop and real-time settings.

JSON because every value is a number, a word or a small table, and ``json`` reports the line of
a syntax error. Angles are degrees (what one measures on the mount), controller gains SI
(duty cycle per radian, per rad/s, ...). Every key is optional except the mount's position;
unknown keys are errors (a typo must not silently fall back to a default). Each problem is one
``ConfigError`` line naming the file and the dotted key.

Each section is a frozen msgspec Struct, so its types, bounds and defaults are declared once
and checked by msgspec; what a Struct cannot say (one value against another, a controller
reference that must import) is checked after. Values that would defeat the safety layer are
refused: negative margins, ``fault_pwm`` above an axis' ``pwm_max`` (the stuck-encoder watch
could never fire), times and rates that are not positive, non-finite numbers anywhere.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

import msgspec
from msgspec import Meta, Struct

from ..errors import ConfigError
from .controller import resolve_controller

Positive = Annotated[float, Meta(gt=0.0)]
NonNegative = Annotated[float, Meta(ge=0.0)]
Duty = Annotated[float, Meta(gt=0.0, le=1.0)]
Fraction = Annotated[float, Meta(ge=0.0, le=1.0)]


class Mount(Struct, frozen=True, forbid_unknown_fields=True):
    x_m: float
    y_m: float
    height_m: float = 2.5
    heading_deg: float = 0.0
    tilt_zero_deg: float = 0.0


class Targets(Struct, frozen=True, forbid_unknown_fields=True):
    stale_after_s: Positive = 2.0
    on_stale: Literal["hold", "home"] = "hold"
    aim_height_m: float = 1.2
    use_target_z: bool = False
    min_range_m: NonNegative = 0.3
    require_alive: bool = True


class Loop(Struct, frozen=True, forbid_unknown_fields=True):
    rate_hz: Annotated[float, Meta(ge=1.0, le=10_000.0)] = 1000.0
    spin_us: NonNegative = 120.0  # below the period, checked after
    priority: Annotated[int, Meta(ge=1, le=99)] = 80  # SCHED_FIFO's range
    cpu: Annotated[int, Meta(ge=-1, le=65_535)] = -1  # -1: not pinned
    lock_memory: bool = True
    dma_latency: bool = True
    freeze_gc: bool = True
    switch_interval_us: Positive = 5.0
    helper_priority: Annotated[int, Meta(ge=0, le=98)] = 1  # 0 = off; below priority


class Status(Struct, frozen=True, forbid_unknown_fields=True):
    rate_hz: Positive = 5.0
    watchdog_max_missed_fraction: Fraction = 0.05


class SanityConfig(Struct, frozen=True, forbid_unknown_fields=True):
    fault_pwm: Duty = 0.25
    fault_time_s: Positive = 0.2
    fault_min_move_deg: Positive = 0.05  # zero: a stuck encoder would never count as stuck


class Hardware(Struct, frozen=True, forbid_unknown_fields=True):
    backend: str = "sim"
    options: dict[str, Any] = {}


class PidGains(Struct, frozen=True, forbid_unknown_fields=True):
    kp: float = 15.0
    ki: float = 40.0
    kd: float = 0.2
    d_filter_s: NonNegative = 0.002  # zero is a valid choice: no derivative filter
    kv_ff: float = 0.0625
    ka_ff: float = 0.0018
    kc_ff: float = 0.011


class AxisConfig(Struct, frozen=True, forbid_unknown_fields=True):
    min_deg: float
    max_deg: float
    margin_deg: NonNegative = 5.0  # setpoints stay this far from the end stops; sanity: half
    home_deg: float = 0.0
    max_vel_deg_s: Positive = 120.0
    max_acc_deg_s2: Positive = 600.0
    pwm_max: Duty = 1.0
    velocity_limit_deg_s: Positive = 180.0
    brake_acc_deg_s2: Positive = 12000.0
    controller: str = "pid"
    gains: dict[str, Any] = {}  # PidGains' fields for "pid"; a dropped-in class takes its own


class JiwyConfig(Struct, frozen=True, forbid_unknown_fields=True):
    path: str
    robot: str
    mount: Mount
    targets: Targets
    loop: Loop
    status: Status
    sanity: SanityConfig
    hardware: Hardware
    pan: AxisConfig
    tilt: AxisConfig


class _Axes(Struct, frozen=True, forbid_unknown_fields=True):
    pan: dict[str, Any] = {}
    tilt: dict[str, Any] = {}


class _Document(Struct, frozen=True, forbid_unknown_fields=True):
    """The file's top level; each section is converted on its own, so an error names it."""

    robot: str = "robot1"
    mount: dict[str, Any] | None = None
    targets: dict[str, Any] = {}
    loop: dict[str, Any] = {}
    status: dict[str, Any] = {}
    sanity: dict[str, Any] = {}
    hardware: dict[str, Any] = {}
    axes: dict[str, Any] = {}


_AXIS_DEFAULTS: dict[str, dict[str, Any]] = {
    "pan": {"min_deg": -150.0, "max_deg": 150.0},
    "tilt": {
        "min_deg": -75.0,
        "max_deg": 75.0,
        "max_vel_deg_s": 90.0,
        "velocity_limit_deg_s": 140.0,
    },
}


def load_jiwy_config(path: str | Path) -> JiwyConfig:
    path = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        problem = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise ConfigError(path, None, "file", problem) from None
    try:
        doc = json.loads(text, parse_constant=_no_constant)
    except json.JSONDecodeError as exc:
        raise ConfigError(path, exc.lineno, "JSON", exc.msg) from None
    except (ValueError, RecursionError) as exc:  # NaN/Infinity, >4300 digits, deep nesting
        raise ConfigError(path, None, "JSON", str(exc) or type(exc).__name__) from None
    return parse_jiwy_config(doc, path)


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a finite number")


def parse_jiwy_config(doc: Any, path: str = "<config>") -> JiwyConfig:
    _check_finite(doc, path)
    top = _convert(doc, _Document, "", path)
    robot = top.robot
    if "/" in robot or not robot.strip():
        raise ConfigError(path, None, "robot", f"must be a name without '/', got {robot!r}")
    if top.mount is None:
        raise ConfigError(path, None, "mount", "missing")
    axes = _convert(top.axes, _Axes, "axes", path)
    pan = _axis(axes.pan, "pan", path)
    tilt = _axis(axes.tilt, "tilt", path)
    loop = _convert(top.loop, Loop, "loop", path)
    if loop.spin_us >= 1e6 / loop.rate_hz:
        raise ConfigError(path, None, "loop.spin_us", "must be shorter than the period")
    if loop.helper_priority >= loop.priority:
        raise ConfigError(path, None, "loop.helper_priority", "must be 0 (off) or below priority")
    sanity = _convert(top.sanity, SanityConfig, "sanity", path)
    for name, axis in (("pan", pan), ("tilt", tilt)):
        if sanity.fault_pwm > axis.pwm_max:
            raise ConfigError(
                path,
                None,
                "sanity.fault_pwm",
                f"above axes.{name}.pwm_max ({axis.pwm_max:g}): the stuck-encoder watch "
                "could never fire",
            )
    return JiwyConfig(
        path=path,
        robot=robot,
        mount=_convert(top.mount, Mount, "mount", path),
        targets=_convert(top.targets, Targets, "targets", path),
        loop=loop,
        status=_convert(top.status, Status, "status", path),
        sanity=sanity,
        hardware=_convert(top.hardware, Hardware, "hardware", path),
        pan=pan,
        tilt=tilt,
    )


def _axis(doc: dict[str, Any], name: str, path: str) -> AxisConfig:
    where = f"axes.{name}"
    axis = _convert({**_AXIS_DEFAULTS[name], **doc}, AxisConfig, where, path)
    if axis.max_deg - axis.min_deg <= 2 * axis.margin_deg:
        raise ConfigError(path, None, where, "end stops closer than twice the margin")
    if axis.controller == "pid":
        gains = _convert(axis.gains, PidGains, f"{where}.gains", path)
        return msgspec.structs.replace(axis, gains=msgspec.structs.asdict(gains))
    try:
        resolve_controller(axis.controller)
    except ValueError as exc:
        raise ConfigError(path, None, f"{where}.controller", _one_line(str(exc))) from None
    return axis


def _check_finite(doc: Any, path: str) -> None:
    """NaN and infinities anywhere, free tables (hardware options, custom gains) included."""
    stack: list[tuple[str, Any]] = [("", doc)]
    while stack:
        where, value = stack.pop()
        if isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(
                path, None, _one_line(where) or "config", f"{value} is not a finite number"
            )
        if isinstance(value, dict):
            stack.extend((f"{where}.{k}" if where else str(k), v) for k, v in value.items())
        elif isinstance(value, list):
            stack.extend((f"{where}[{i}]", v) for i, v in enumerate(value))


_AT = re.compile(r"^(?P<problem>.*?)(?: - at `\$(?P<at>[^`]*)`)?$")
_FIELD = re.compile(r"^Object (?P<what>missing required|contains unknown) field `(?P<name>[^`]*)`")
_TYPES = {
    "float": "a number",
    "int": "an integer",
    "bool": "true or false",
    "str": "a string",
    "object": "a table ({...})",
    "array": "a list",
    "null": "null",
}


S = TypeVar("S", bound=Struct)


def _convert(doc: Any, cls: type[S], where: str, path: str) -> S:
    try:
        return msgspec.convert(doc, cls)
    except msgspec.ValidationError as exc:
        raise _config_error(str(exc), cls, where, path) from None


def _one_line(text: str) -> str:
    """Keys and values come from the file: a newline in one must not break the one line."""
    return text if text.isprintable() else text.encode("unicode_escape").decode("ascii")


def _config_error(message: str, cls: type[Struct], where: str, path: str) -> ConfigError:
    """msgspec's ``Expected `float`, got `str` - at `$.x``` as ours: ``where.x: must be ...``."""
    found = _AT.match(_one_line(message))
    problem, at = (found["problem"], found["at"] or "") if found else (message, "")
    key = where + at if where or not at else at.lstrip(".")
    field = _FIELD.match(problem)
    if field:
        key = f"{key}.{field['name']}" if key else field["name"]
        if field["what"] == "missing required":
            return ConfigError(path, None, key, "missing")
        known = ", ".join(cls.__struct_fields__)
        return ConfigError(path, None, key, f"unknown key; expected one of {known}")
    for name, words in _TYPES.items():
        problem = problem.replace(f"`{name}`", words)
    problem = problem.replace("Expected ", "must be ", 1).replace(
        "Invalid enum value", "not a known value:"
    )
    return ConfigError(path, None, key or "config", problem)
