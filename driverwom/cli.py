"""The ``driverwom`` command: DriverWOM's 2008 command line, plus subcommands beside it.

``driverwom -c floor8.xml -w wlan0 -C 12 -o scan -l 100`` works exactly as listing 3.2 says;
``driverwom evaluate ...``, ``driverwom daemon ...`` etc. are subcommands of the same group,
loaded only when named so the scanner starts fast and a subcommand's heavy imports (matplotlib,
zenoh) never slow it down.
"""

from __future__ import annotations

import importlib
import sys
import threading

import click

from . import __version__
from .config import load_config
from .errors import DriverWomError
from .io.channels import open_writers, output_paths
from .radios import DEFAULT_PERIOD_S, open_radio, parse_device
from .scanner import run_scan_loop, stop_on_signals

# subcommand name -> "module:attribute" of its click command
SUBCOMMANDS: dict[str, str] = {
    "calibrate": "driverwom.commands.calibrate:calibrate",
    "daemon": "driverwom.commands.daemon:daemon",
    "evaluate": "driverwom.commands.evaluate:evaluate",
    "listen": "driverwom.commands.listen:listen",
}

CHANNEL_HELP = "Output channel bit mask: 1 screen, 2 network (UDP), 4 XML file, 8 CSV file."


class UserError(click.ClickException):
    """A ``DriverWomError`` on its way out: one line on stderr, its own exit code."""

    def __init__(self, error: DriverWomError) -> None:
        super().__init__(str(error))
        self.exit_code = error.exit_code

    def show(self, file: object = None) -> None:
        click.echo(f"driverwom: {self.format_message()}", err=True)


class DriverWomGroup(click.Group):
    """Lazily imported subcommands, and DriverWomError turned into a one-line message."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted([*super().list_commands(ctx), *SUBCOMMANDS])

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        if cmd_name in SUBCOMMANDS:
            module_name, _, attr = SUBCOMMANDS[cmd_name].partition(":")
            return getattr(importlib.import_module(module_name), attr)
        return super().get_command(ctx, cmd_name)

    def invoke(self, ctx: click.Context) -> object:
        try:
            return super().invoke(ctx)
        except DriverWomError as e:
            raise UserError(e) from None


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
    type=click.FloatRange(min=0.001),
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
) -> None:
    """Scan the WLAN access points named in the config and write what is heard.

    DriverWOM-compatible: the options of the 2008 program (listing 3.2) work unchanged;
    subcommands (below) do the positioning work.
    """
    if ctx.invoked_subcommand is not None:
        return
    if config_path is None or device is None:
        click.echo(ctx.get_help())
        missing = "-c <config file>" if config_path is None else "-w <WLAN device>"
        raise click.UsageError(f"missing {missing} (try: -c etc/driverwom/floor8.xml -w sim)")
    config = load_config(config_path)
    backend, _ = parse_device(device)
    if truth_path and backend != "sim":
        raise click.UsageError("--truth needs the simulated radio (-w sim...)")
    options = radio_options(backend, fast=fast, loop=replay_loop, truth_path=truth_path)
    stop = threading.Event()
    with open_radio(device, config, period=period, **options) as radio:
        writers = open_writers(
            mask, config, output=output, address=address, port=port, comment=comment
        )
        try:
            with stop_on_signals(stop):
                stats = run_scan_loop(radio, writers, stop, loops=loops)
        finally:
            for writer in writers:
                writer.close()
    files = ", ".join(output_paths(mask, output).values())
    click.echo(
        f"driverwom: {stats.scans} scans in {stats.elapsed:.1f} s, scan timestamps at "
        f"{stats.rate_hz:.1f} Hz{' -> ' + files if files else ''}",
        err=True,
    )


def radio_options(backend: str, **given: object) -> dict[str, object]:
    """The options each backend takes; the flags of other backends are simply not passed."""
    takes = {"replay": ("fast", "loop"), "sim": ("truth_path",)}.get(backend, ())
    return {k: v for k, v in given.items() if k in takes and v}


def main() -> None:
    """Console-script entry point."""
    try:
        cli.main(prog_name="driverwom")
    except KeyboardInterrupt:
        sys.exit(130)
