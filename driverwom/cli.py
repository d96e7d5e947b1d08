"""The ``driverwom`` command: DriverWOM's 2008 command line, plus subcommands beside it.

``driverwom -c floor8.xml -w wlan0 -C 12 -o scan -l 100`` works exactly as listing 3.2 says;
``driverwom evaluate ...``, ``driverwom daemon ...`` etc. are subcommands of the same group,
loaded only when named so the scanner starts fast and a subcommand's heavy imports (matplotlib,
zenoh) never slow it down.
"""

from __future__ import annotations

import logging
import pkgutil
import threading
from pathlib import Path

import click

from . import __version__
from .config import load_config
from .io.base import display_name, refuse_overwrite
from .io.channels import open_writers, output_paths, recording_outputs
from .io.rtt import rtt_path
from .io.udp import UdpWriter
from .radios import DEFAULT_PERIOD_S, open_radio, parse_device
from .runtime import configure_logging, run_command, stop_on_signals
from .runtime.options import FiniteFloatRange
from .scanner import run_scan_loop

# subcommand name -> "module:attribute" of its click command
SUBCOMMANDS: dict[str, str] = {
    "calibrate": "driverwom.commands.calibrate:calibrate",
    "daemon": "driverwom.commands.daemon:daemon",
    "evaluate": "driverwom.commands.evaluate:evaluate",
    "listen": "driverwom.commands.listen:listen",
}

MAX_PERIOD_S = 3600.0  # a scan an hour; beyond it a typo, not a survey
CHANNEL_HELP = "Output channel bit mask: 1 screen, 2 network (UDP), 4 XML file, 8 CSV file."


class DriverWomGroup(click.Group):
    """Subcommands imported only when named."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted([*super().list_commands(ctx), *SUBCOMMANDS])

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in SUBCOMMANDS:
            command: click.Command = pkgutil.resolve_name(SUBCOMMANDS[cmd_name])
            return command
        return super().get_command(ctx, cmd_name)


@click.group(
    cls=DriverWomGroup,
    invoke_without_command=True,
    context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100},
    epilog="Examples:\n\n"
    "\b\n"
    "  driverwom -c etc/driverwom/floor8.xml -w sim -C 1 -l 50\n"
    "  driverwom -c floor8.xml -w wlan0 -C 12 -o walk      # walk.xml + walk.csv\n"
    "  driverwom -c floor8.xml -w sim:hallway -C 2 -a 239.1.2.3 -p 5555\n"
    "  driverwom -c floor8.xml -w replay:walk.csv --fast -C 8 -o again.csv\n",
)
@click.option(
    "-c",
    "--config",
    "config_path",
    metavar="FILE",
    type=click.Path(dir_okay=False),
    help="Site config (AP-config XML, listing 3.1).",
)
@click.option(
    "-w",
    "--device",
    metavar="DEVICE",
    help="WLAN interface (wlan0), 'sim[:scenario[,key=value...]]' or 'replay:FILE'.",
)
@click.option(
    "-C",
    "--channels",
    "mask",
    type=click.IntRange(1, 15),
    default=1,
    show_default=True,
    metavar="MASK",
    help=CHANNEL_HELP,
)
@click.option(
    "-o",
    "--output",
    metavar="FILE",
    help="Output file; with both XML and CSV on, the base name of FILE.xml and FILE.csv.",
)
@click.option(
    "-p",
    "--port",
    type=click.IntRange(1, 65535),
    metavar="PORT",
    help="UDP port for the network channel [default: 5555].",
)
@click.option(
    "-a",
    "--address",
    metavar="ADDR",
    help="UDP address (unicast or multicast) [default: 127.0.0.1].",
)
@click.option(
    "-l",
    "--loops",
    type=click.IntRange(min=0),
    metavar="N",
    help="Number of scans, then exit [default: run until Ctrl-C / SIGTERM].",
)
@click.option(
    "--comment",
    default="",
    metavar="TEXT",
    help="Comment written into the CSV header and XML options.",
)
@click.option(
    "--period",
    type=FiniteFloatRange(min=0.001, max=MAX_PERIOD_S),
    default=DEFAULT_PERIOD_S,
    show_default=True,
    metavar="SECONDS",
    help="Scan period of live radios.",
)
@click.option(
    "--fast", is_flag=True, help="Replay as fast as possible instead of at the recorded pace."
)
@click.option(
    "--loop",
    "replay_loop",
    is_flag=True,
    help="Replay the recording over and over (timestamps keep increasing).",
)
@click.option(
    "--truth",
    "truth_path",
    metavar="FILE",
    type=click.Path(dir_okay=False),
    help="Simulated radio only: write the receiver's true position per scan "
    "(<rec>.truth.csv, for calibrate/evaluate).",
)
@click.option(
    "--mcap",
    "mcap_path",
    metavar="FILE",
    type=click.Path(dir_okay=False),
    help="Also record every scan into FILE (MCAP, for Foxglove and ros2 bag; replay with "
    "-w replay:FILE).",
)
@click.version_option(__version__, "-V", "--version")
@click.pass_context
def cli(
    ctx: click.Context,
    config_path: str | None,
    device: str | None,
    mask: int,
    output: str | None,
    port: int | None,
    address: str | None,
    loops: int | None,
    comment: str,
    period: float,
    fast: bool,
    replay_loop: bool,
    truth_path: str | None,
    mcap_path: str | None,
) -> None:
    """Scan the WLAN access points named in the config and write what is heard.

    DriverWOM-compatible: the options of the 2008 program (listing 3.2) work unchanged;
    subcommands (below) do the positioning work.
    """
    if ctx.invoked_subcommand is not None:
        return
    if config_path is None or device is None:
        if config_path is None and device is None:
            click.echo(ctx.get_help())  # a bare ``driverwom``: show what it takes
        missing = "-c <config file>" if config_path is None else "-w <WLAN device>"
        raise click.UsageError(
            f"missing {missing}, e.g. -c etc/driverwom/floor8.xml -w sim", ctx=ctx
        )
    # the radio's and the screen's warnings, in our format; their INFO lines (the radio's
    # counters on close) are for a daemon's journal: the CLI's own last line sums the run up
    configure_logging("driverwom", level=logging.WARNING)
    config = load_config(config_path)
    backend, arg = parse_device(device)
    if truth_path and backend != "sim":
        raise click.UsageError("--truth needs the simulated radio (-w sim...)", ctx=ctx)
    inputs: list[str | Path] = [config_path]
    if backend == "replay" and arg:
        inputs += [arg, *filter(None, [rtt_path(arg)])]
    if config.radio_map:
        inputs.append(config.radio_map)
    outputs = [*recording_outputs(mask, output), *([truth_path] if truth_path else [])]
    refuse_overwrite(outputs, inputs)
    options = radio_options(backend, fast=fast, loop=replay_loop, truth_path=truth_path)
    stop = threading.Event()
    with open_radio(device, config, period=period, **options) as radio:
        writers = open_writers(
            mask, config, output=output, address=address, port=port, comment=comment
        )
        try:
            if mcap_path:
                from .io.mcap import scan_recorder  # the mcap library only when recording

                writers.append(scan_recorder(mcap_path, config))
            with stop_on_signals(stop):
                stats = run_scan_loop(radio, writers, stop, loops=loops)
        finally:
            for writer in writers:
                writer.close()
    files = ", ".join(
        display_name(p)
        for p in [*output_paths(mask, output).values(), *([mcap_path] if mcap_path else [])]
    )
    udp = "".join(f"; {w.summary()}" for w in writers if isinstance(w, UdpWriter))
    click.echo(
        f"driverwom: {stats.scans} scans in {stats.elapsed:.1f} s, scan timestamps at "
        f"{stats.rate_hz:.1f} Hz{' -> ' + files if files else ''}{udp}",
        err=True,
    )


def radio_options(backend: str, **given: object) -> dict[str, object]:
    """The options each backend takes; the flags of other backends are simply not passed."""
    takes = {"replay": ("fast", "loop"), "sim": ("truth_path",)}.get(backend, ())
    return {k: v for k, v in given.items() if k in takes and v}


def main() -> None:
    """Console-script entry point: one line and the documented exit code on any user error."""
    run_command(cli, "driverwom")
