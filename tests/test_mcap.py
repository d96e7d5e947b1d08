"""MCAP recordings read back by the ``mcap`` + ``mcap-ros2-support`` packages (what Foxglove
and rosbag2's storage plugin build on), and a recorder SIGKILLed mid-run stays readable."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

from driverwom.config import load_config
from driverwom.errors import RecordingError
from driverwom.io.mcap import (
    SCAN_SCHEMA,
    SCAN_SCHEMA_NAME,
    McapRecorder,
    McapScanReader,
    read_mcap_scans,
)
from driverwom.payloads import decode_datagram, encode_datagram
from driverwom.positioning.engine import Engine
from driverwom.radios import open_radio
from driverwom.ros2 import cdr
from driverwom.ros2.message import pose_message
from driverwom.ros2.names import Ros2Options

FLOOR8 = Path(__file__).resolve().parents[1] / "etc" / "driverwom" / "floor8.xml"


def record(path: Path, n: int) -> tuple[list, list]:
    site = load_config(FLOOR8)
    engine = Engine(site)
    scans, messages = [], []
    recorder = McapRecorder(path, site, Ros2Options.for_robot("robot1", domain=0))
    with open_radio("sim:hallway,seed=5", site, period=0.01) as radio:
        for scan in radio.scans(threading.Event()):
            recorder.on_scan(scan)
            est = engine.update(scan)
            if recorder.on_estimate(est):
                messages.append(pose_message(est))
            scans.append(scan)
            if len(scans) == n:
                break
    recorder.close()
    recorder.close()  # twice is harmless
    return scans, messages


def test_recording_reads_back_with_mcap_and_mcap_ros2(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    scans, messages = record(path, 60)
    assert messages, "the walk gave no fix"
    site = load_config(FLOOR8)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None
        channels = {c.topic: c for c in summary.channels.values()}
        pose = channels["/robot1/driverwom/pose"]
        assert pose.message_encoding == "cdr"
        assert pose.metadata["topic_type_hash"] == cdr.TYPE_HASH
        assert "reliability: 1" in pose.metadata["offered_qos_profiles"]
        assert summary.schemas[pose.schema_id].name == cdr.ROS_TYPE
        assert channels["/robot1/driverwom/scan"].message_encoding == "json"
        f.seek(0)
        got_poses, got_scans = [], []
        for schema, _channel, _message, decoded in reader.iter_decoded_messages(
            topics=["/robot1/driverwom/pose"]
        ):
            assert schema is not None and schema.encoding == "ros2msg"
            p, o = decoded.pose.pose.position, decoded.pose.pose.orientation
            got_poses.append(
                cdr.PoseWithCovarianceStamped(
                    decoded.header.stamp.sec,
                    decoded.header.stamp.nanosec,
                    decoded.header.frame_id,
                    (p.x, p.y, p.z),
                    (o.x, o.y, o.z, o.w),
                    tuple(decoded.pose.covariance),
                )
            )
        f.seek(0)
        for schema, _channel, message in make_reader(f).iter_messages(
            topics=["/robot1/driverwom/scan"]
        ):
            assert schema is not None and schema.name == SCAN_SCHEMA_NAME
            assert schema.encoding == "jsonschema" and json.loads(schema.data)["type"] == "object"
            got_scans.append(json.loads(message.data))
    assert got_poses == messages
    assert [s["t"] for s in got_scans] == [round(s.timestamp, 6) for s in scans]
    expected = [decode_datagram(encode_datagram(site, s, i)) for i, s in enumerate(scans)]
    replay = McapScanReader(path)
    assert list(replay) == expected and not replay.truncated
    assert list(read_mcap_scans(path)) == expected


# Records scans until killed; after each scan prints how many it has recorded (with flush_s=0
# every scan closes its own chunk, so a printed count is on the OS before it is printed).
KILLED_RECORDER = """
import sys, time
from driverwom.config import load_config
from driverwom.io.mcap import McapRecorder
from driverwom.ros2.names import Ros2Options
from driverwom.scan import Reading, Scan
site = load_config(sys.argv[1])
rec = McapRecorder(sys.argv[2], site, Ros2Options.for_robot("r", domain=0),
                   flush_s=float(sys.argv[3]))
mac = site.aps[0].mac
for i in range(10**6):
    rec.on_scan(Scan(1000.0 + i, (Reading(mac, -40.0 - i % 50, 2437000000),)))
    print(i + 1, flush=True)
    time.sleep(0.002)
"""


@pytest.mark.parametrize("flush_s", [0.0, 0.05])
def test_a_killed_recorder_is_readable_up_to_its_last_complete_chunk(
    tmp_path: Path, flush_s: float
) -> None:
    path = tmp_path / "killed.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-c", KILLED_RECORDER, str(FLOOR8), str(path), str(flush_s)],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout is not None
    written = 0
    deadline = time.monotonic() + 60
    while written < 200 and time.monotonic() < deadline:
        written = int(proc.stdout.readline())
    proc.send_signal(signal.SIGKILL)
    proc.wait(10)
    assert written >= 200

    reader = McapScanReader(path)
    scans = list(reader)
    assert reader.truncated
    assert [s.timestamp for s in scans] == [1000.0 + i for i in range(len(scans))]
    assert scans[-1].readings[0].rssi_dbm == -40.0 - (len(scans) - 1) % 50
    if flush_s == 0.0:
        assert len(scans) >= written
    else:
        assert len(scans) > 0


def test_not_an_mcap_file_is_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "x.mcap"
    bad.write_text("TimeStamp, ...")
    with pytest.raises(RecordingError, match="not an MCAP file"):
        McapScanReader(bad)
    with pytest.raises(RecordingError, match="No such file"):
        McapScanReader(tmp_path / "missing.mcap")


def test_ranges_are_recorded_and_read_back(tmp_path: Path) -> None:
    """The simulated FTM ranges go into the scan messages (keys the schema names) and come
    back with their scans from McapScanReader and from -w replay:."""
    site = load_config(FLOOR8)
    path = tmp_path / "ranged.mcap"
    recorder = McapRecorder(path, site, Ros2Options.for_robot("robot1", domain=0))
    with open_radio("sim:hallway,seed=5,ftm=all", site, period=0.002) as radio:
        scans = [s for s, _ in zip(radio.scans(threading.Event()), range(40), strict=False)]
    for scan in scans:
        recorder.on_scan(scan)
    recorder.close()
    assert sum(len(s.ranges) for s in scans) > 20
    expected = [decode_datagram(encode_datagram(site, s, 0)) for s in scans]
    assert list(McapScanReader(path)) == expected
    schema = SCAN_SCHEMA["properties"]["ranges"]["items"]
    with open(path, "rb") as f:
        for _, _, message in make_reader(f).iter_messages(topics=["/robot1/driverwom/scan"]):
            for entry in json.loads(message.data).get("ranges", []):
                assert set(schema["required"]) <= set(entry) <= set(schema["properties"])
    with open_radio(f"replay:{path}", site, fast=True) as replay:
        assert [s.ranges for s in replay.scans(threading.Event())] == [e.ranges for e in expected]
