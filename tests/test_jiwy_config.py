"""The jiwy config file: the example loads, every mistake is one line naming file and key."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from driverwom.errors import ConfigError
from driverwom.jiwy.config import load_jiwy_config, parse_jiwy_config
from driverwom.jiwy.hardware import HardwareError, open_hardware

EXAMPLE = Path(__file__).resolve().parent.parent / "etc" / "driverwom" / "jiwy.json"
MOUNT = {"x_m": 1.0, "y_m": 2.0}


def test_example_config_describes_the_floor8_hallway_camera():
    cfg = load_jiwy_config(EXAMPLE)
    assert cfg.robot == "demo"
    assert 10.0 < cfg.mount["x_m"] < 45.0 and 8.0 < cfg.mount["y_m"] < 12.0  # in the hallway zone
    assert (cfg.pan.min_deg, cfg.pan.max_deg) == (-150.0, 150.0)  # section 4.3: 300 degrees
    assert cfg.tilt.max_deg - cfg.tilt.min_deg == 150.0
    assert cfg.loop["rate_hz"] == 1000.0 and cfg.hardware["backend"] == "sim"


def test_defaults_fill_everything_but_the_mount_position():
    cfg = parse_jiwy_config({"mount": MOUNT})
    assert cfg.pan.gains["kp"] > 0 and cfg.targets["on_stale"] == "hold"
    assert cfg.loop["spin_us"] == 120.0


@pytest.mark.parametrize(
    ("doc", "message"),
    [
        ({}, "mount.x_m: missing"),
        ({"mount": {**MOUNT, "y_m": "north"}}, "mount.y_m: must be a finite number"),
        ({"mount": MOUNT, "lop": {}}, "lop: unknown key"),
        ({"mount": MOUNT, "axes": {"pan": {"gains": {"kq": 1}}}}, "axes.pan.gains.kq: unknown"),
        ({"mount": MOUNT, "axes": {"tilt": {"margin_deg": 80}}}, "axes.tilt: end stops closer"),
        ({"mount": MOUNT, "loop": {"cpu": 1.5}}, "loop.cpu: must be an integer"),
        ({"mount": MOUNT, "loop": {"spin_us": 1500}}, "loop.spin_us"),
        ({"mount": MOUNT, "loop": {"priority": 100}}, "loop.priority"),
        ({"mount": MOUNT, "targets": {"on_stale": "panic"}}, "targets.on_stale"),
        ({"mount": MOUNT, "targets": {"require_alive": "yes"}}, "must be true or false"),
        ({"mount": MOUNT, "axes": {"pan": {"pwm_max": 2}}}, "axes.pan.pwm_max"),
        ({"mount": MOUNT, "robot": "a/b"}, "robot: must be a name"),
        ([], "must be a table"),
    ],
)
def test_bad_values_are_one_line_errors(doc, message):
    with pytest.raises(ConfigError) as info:
        parse_jiwy_config(doc, "jiwy.json")
    text = str(info.value)
    assert message in text and text.startswith("jiwy.json: ") and "\n" not in text


def test_json_syntax_error_names_the_line(tmp_path):
    path = tmp_path / "jiwy.json"
    path.write_text('{\n  "mount": {"x_m": 1,\n  "y_m": }\n}\n')
    with pytest.raises(ConfigError, match=r"jiwy.json:3: JSON: "):
        load_jiwy_config(path)


def test_unknown_backend_and_bad_sim_options_are_hardware_errors():
    with pytest.raises(HardwareError, match="unknown JIWY backend 'nope'"):
        open_hardware("nope")
    with pytest.raises(HardwareError, match="unknown sim axis parameter"):
        open_hardware("sim", {"pan": {"gearr": 3}})
    with pytest.raises(HardwareError, match="cannot load JIWY backend"):
        open_hardware("no.such.module:Jiwy")


def test_cli_prints_config_errors_as_one_line_without_traceback(tmp_path):
    path = tmp_path / "jiwy.json"
    path.write_text(json.dumps({"mount": {"x_m": 1}}))
    done = subprocess.run(
        [sys.executable, "-c", "from driverwom.jiwy.daemon import main; main()", "-c", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 2
    assert done.stderr.strip() == f"jiwyd: {path}: mount.y_m: missing"


def test_a_dropped_in_controller_gets_its_own_free_form_gains():
    from driverwom.jiwy.build import assemble
    from driverwom.jiwy.controller import PidController

    cfg = parse_jiwy_config(
        {
            "mount": MOUNT,
            "axes": {
                "tilt": {
                    "controller": "driverwom.jiwy.controller:PidController",
                    "gains": {"kp": 3.0, "u_max": 0.5},
                }
            },
        }
    )
    assert cfg.tilt.gains == {"kp": 3.0, "u_max": 0.5}
    jiwy = assemble(cfg)
    assert isinstance(jiwy.cycle.tilt_ctl, PidController)
    assert (jiwy.cycle.tilt_ctl.kp, jiwy.cycle.tilt_ctl.u_max) == (3.0, 0.5)
    assert jiwy.cycle.pan_ctl.kp == 15.0  # the other axis keeps the default PID
