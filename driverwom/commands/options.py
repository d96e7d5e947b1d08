"""Options several subcommands share, declared once so they read and check alike."""

from __future__ import annotations

import click

# -c/--config as evaluate and calibrate take it: a required site config file
site_config_option = click.option(
    "-c",
    "--config",
    "config_path",
    required=True,
    metavar="FILE",
    type=click.Path(dir_okay=False),
    help="Site config (AP-config XML).",
)
