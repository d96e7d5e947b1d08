"""The positioning daemon (``driverwom daemon``): scanner, engine and Zenoh publishers in one
supervised process, talking to systemd through sd_notify. Clients live elsewhere
(``driverwom listen``, jiwyd, user scripts), gpsd style: they only ever see the bus."""

from .service import Daemon, DaemonOptions

__all__ = ["Daemon", "DaemonOptions"]
