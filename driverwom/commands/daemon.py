"""``driverwom daemon``: the positioning service (see driverwom/daemon/service.py).

Every option can also come from the environment (``DRIVERWOM_CONFIG``, ``DRIVERWOM_DEVICE``,
``DRIVERWOM_ROBOT``, ``DRIVERWOM_ZENOH``, ...), which is how systemd's
``EnvironmentFile=/etc/default/driverwom`` configures the unit without editing it.
"""

from __future__ import annotations

import math
import threading

import click

from ..bus import default_robot_name
from ..daemon.ros2 import DDS_LOOPBACK, Ros2Settings
from ..daemon.service import DEFAULT_GIVE_UP_S, Daemon, DaemonOptions
from ..positioning import (
    DEFAULT_FILTER,
    DEFAULT_METHOD,
    DEFAULT_MODEL,
    FILTERS,
    FUSED_GRID_METHOD,
    METHODS,
    MODELS,
)
from ..radios.base import DEFAULT_PERIOD_S
from ..ros2.names import DEFAULT_FRAME_ID, MAX_DOMAIN_ID
from ..runtime import configure_logging, stop_on_signals

CHANNEL_HELP = "Extra outputs, as the scanner's -C: 1 screen, 2 UDP, 4 XML, 8 CSV [default: 0]."


def _env(name: str) -> str:
    return f"DRIVERWOM_{name}"


def _finite(ctx: click.Context, param: click.Parameter, value: float) -> float:
    """click's FloatRange lets NaN through (every comparison with it is false)."""
    if not math.isfinite(value):
        raise click.BadParameter(f"{value} is not a finite number", ctx, param)
    return value


@click.command(
    "daemon",
    context_settings={"show_default": True, "max_content_width": 100},
    epilog="Examples:\n\n"
    "\b\n"
    "  driverwom daemon -c etc/driverwom/floor8.xml -w sim --robot r1\n"
    "  driverwom daemon -c /etc/driverwom/site.xml -w wlan0 --zenoh /etc/driverwom/zenoh.json5\n"
    "  driverwom daemon -c site.xml -w wlan0 --connect tcp/10.0.0.2:7447 -C 8 -o /var/log/r1\n"
    "  driverwom daemon -c site.xml -w wlan0 --positions /var/log/r1-positions.jsonl\n"
    "  driverwom daemon -c site.xml -w wlan0 --robot r1 --ros2 "
    "--zenoh /etc/driverwom/zenoh-ros2.json5\n"
    "  driverwom daemon -c site.xml -w wlan0 --robot r1 --ros2-dds --mcap /var/log/r1.mcap\n",
)
@click.option(
    "-c",
    "--config",
    "config_path",
    required=True,
    envvar=_env("CONFIG"),
    type=click.Path(dir_okay=False),
    metavar="FILE",
    help="Site config (AP-config XML).",
)
@click.option(
    "-w",
    "--device",
    required=True,
    envvar=_env("DEVICE"),
    metavar="DEVICE",
    help="WLAN interface (wlan0), 'sim[:scenario]' or 'replay:FILE'.",
)
@click.option(
    "--robot",
    envvar=_env("ROBOT"),
    default=default_robot_name,
    metavar="NAME",
    help="Robot name, the <robot> in driverwom/<robot>/... [default: host name].",
    show_default=False,
)
@click.option(
    "--zenoh",
    "zenoh_config",
    envvar=_env("ZENOH"),
    type=click.Path(dir_okay=False),
    metavar="FILE",
    help="Zenoh JSON5 config [default: peer on tcp/127.0.0.1:7447].",
)
@click.option(
    "--listen",
    multiple=True,
    envvar=_env("LISTEN"),
    metavar="ENDPOINT",
    help="Listen here instead of the config's endpoints (repeatable).",
)
@click.option(
    "--connect",
    multiple=True,
    envvar=_env("CONNECT"),
    metavar="ENDPOINT",
    help="Connect here (a router, another peer) instead of the config's (repeatable).",
)
@click.option(
    "--period",
    type=click.FloatRange(min=0.001),
    default=DEFAULT_PERIOD_S,
    envvar=_env("PERIOD"),
    metavar="SECONDS",
    help="Scan period of live radios.",
)
@click.option(
    "--model",
    type=click.Choice(sorted(MODELS)),
    default=DEFAULT_MODEL,
    envvar=_env("MODEL"),
    help="Path-loss model.",
)
@click.option(
    "--method",
    type=click.Choice(sorted(METHODS)),
    default=None,
    envvar=_env("METHOD"),
    help=f"Position method [default: {FUSED_GRID_METHOD} where the site's APs answer FTM, else "
    f"{DEFAULT_METHOD}].",
)
@click.option(
    "--filter",
    "filter_",
    type=click.Choice(sorted(FILTERS)),
    default=DEFAULT_FILTER,
    envvar=_env("FILTER"),
    help="Position filter.",
)
@click.option(
    "-C",
    "--channels",
    "mask",
    type=click.IntRange(0, 15),
    default=0,
    envvar=_env("CHANNELS"),
    metavar="MASK",
    help=CHANNEL_HELP,
    show_default=False,
)
@click.option(
    "-o",
    "--output",
    envvar=_env("OUTPUT"),
    metavar="FILE",
    help="Output file (base name when both XML and CSV are on).",
)
@click.option(
    "--positions",
    envvar=_env("POSITIONS"),
    type=click.Path(dir_okay=False),
    metavar="FILE",
    help="Also append every position payload to FILE, one JSON line each, exactly as "
    "published on the bus (flushed per line).",
)
@click.option(
    "-p",
    "--port",
    type=click.IntRange(1, 65535),
    metavar="PORT",
    help="UDP port of the network channel [default: 5555].",
    show_default=False,
)
@click.option(
    "-a",
    "--address",
    metavar="ADDR",
    help="UDP address of the network channel [default: 127.0.0.1].",
    show_default=False,
)
@click.option("--comment", default="", metavar="TEXT", help="Comment for CSV/XML outputs.")
@click.option(
    "--take-over",
    is_flag=True,
    envvar=_env("TAKE_OVER"),
    help="Start even when another daemon already publishes as this robot (it is not "
    "stopped: stop it yourself, or both publish) [default: refuse, exit 5].",
)
@click.option(
    "--give-up-after",
    "give_up_after",
    type=click.FloatRange(min=0.1, max=86400),
    default=DEFAULT_GIVE_UP_S,
    callback=_finite,
    envvar=_env("GIVE_UP_AFTER"),
    metavar="SECONDS",
    help="Exit (with the input's exit code) when the radio or recording has failed for this "
    "long without a working stretch; keep it below systemd's WatchdogSec.",
)
@click.option(
    "--ros2",
    "ros2_zenoh",
    is_flag=True,
    envvar=_env("ROS2"),
    help="Also publish every fix as geometry_msgs/msg/PoseWithCovarianceStamped for ROS 2 "
    "nodes on rmw_zenoh, on this daemon's Zenoh session (extra 'ros2'; join rmw_zenohd with "
    "--zenoh etc/driverwom/zenoh-ros2.json5). The robot name must be a ROS name.",
)
@click.option(
    "--ros2-dds",
    is_flag=True,
    envvar=_env("ROS2_DDS"),
    help="Also publish every fix over DDS, for ROS 2 on its default middleware (extra 'dds').",
)
@click.option(
    "--ros2-domain",
    type=click.IntRange(0, MAX_DOMAIN_ID),
    envvar=_env("ROS2_DOMAIN"),
    metavar="ID",
    help="ROS 2 domain [default: ROS_DOMAIN_ID, else 0].",
    show_default=False,
)
@click.option(
    "--ros2-topic",
    envvar=_env("ROS2_TOPIC"),
    metavar="TOPIC",
    help="ROS 2 topic of the poses [default: /<robot>/driverwom/pose].",
    show_default=False,
)
@click.option(
    "--ros2-frame",
    default=DEFAULT_FRAME_ID,
    envvar=_env("ROS2_FRAME"),
    metavar="FRAME",
    help="header.frame_id of the poses (the site config's world-fixed frame).",
)
@click.option(
    "--ros2-initialpose",
    is_flag=True,
    envvar=_env("ROS2_INITIALPOSE"),
    help="Also send one settled fix on /initialpose for AMCL, once (never streamed).",
)
@click.option(
    "--ros2-dds-interface",
    default=DDS_LOOPBACK,
    envvar=_env("ROS2_DDS_INTERFACE"),
    metavar="ADDR",
    help="Address of the one interface DDS discovery and data use (loopback: this host only).",
)
@click.option(
    "--ros2-dds-peer",
    "ros2_dds_peers",
    multiple=True,
    envvar=_env("ROS2_DDS_PEER"),
    metavar="ADDR",
    help="Unicast DDS discovery peer (repeatable) [default: the --ros2-dds-interface address].",
)
@click.option(
    "--mcap",
    envvar=_env("MCAP"),
    type=click.Path(dir_okay=False),
    metavar="FILE",
    help="Also record scans and poses into FILE (MCAP, for Foxglove and ros2 bag; replay "
    "with -w replay:FILE). The robot name must be a ROS name.",
)
@click.option(
    "-l",
    "--loops",
    type=click.IntRange(min=1),
    metavar="N",
    help="Stop after N scans [default: run until SIGTERM].",
    show_default=False,
)
def daemon(
    config_path: str,
    device: str,
    robot: str,
    zenoh_config: str | None,
    listen: tuple[str, ...],
    connect: tuple[str, ...],
    period: float,
    model: str,
    method: str | None,
    filter_: str,
    mask: int,
    output: str | None,
    positions: str | None,
    port: int | None,
    address: str | None,
    comment: str,
    take_over: bool,
    give_up_after: float,
    ros2_zenoh: bool,
    ros2_dds: bool,
    ros2_domain: int | None,
    ros2_topic: str | None,
    ros2_frame: str,
    ros2_initialpose: bool,
    ros2_dds_interface: str,
    ros2_dds_peers: tuple[str, ...],
    mcap: str | None,
    loops: int | None,
) -> None:
    """Scan, estimate the position and publish it on Zenoh, until SIGTERM.

    Publishes driverwom/<robot>/position, /scan and /room (JSON v1), answers queries on
    driverwom/<robot>/status and holds the liveliness token driverwom/<robot>/alive;
    with --ros2 / --ros2-dds also /<robot>/driverwom/pose for ROS 2 nodes (docs/ros2.md).
    Under systemd (Type=notify) it reports READY, STATUS and WATCHDOG.
    """
    configure_logging("driverwom daemon")
    options = DaemonOptions(
        config_path=config_path,
        device=device,
        robot=robot,
        zenoh_config=zenoh_config,
        listen=listen,
        connect=connect,
        period=period,
        mask=mask,
        output=output,
        positions=positions,
        address=address,
        port=port,
        comment=comment,
        loops=loops,
        take_over=take_over,
        give_up_after_s=give_up_after,
        engine={"model": model, "method": method, "filter": filter_},
        ros2=Ros2Settings(
            zenoh=ros2_zenoh,
            dds=ros2_dds,
            domain=ros2_domain,
            topic=ros2_topic,
            frame_id=ros2_frame,
            initialpose=ros2_initialpose,
            dds_interface=ros2_dds_interface,
            dds_peers=ros2_dds_peers,
            mcap=mcap,
        ),
    )
    stop = threading.Event()
    with stop_on_signals(stop):  # before anything opens, so SIGTERM always closes cleanly
        code = Daemon(options, stop=stop).run()
    click.get_current_context().exit(code)
