"""The positioning daemon (``driverwom daemon``): scanner, engine and Zenoh publishers in one
supervised process, talking to systemd through sd_notify. Clients live elsewhere
(``driverwom listen``, jiwyd, user scripts), gpsd style: they only ever see the bus.

Nothing is imported here on purpose: importing a submodule must not drag in the positioning
engine (numpy, filterpy) before it is needed. The service is ``driverwom.daemon.service.Daemon``;
what it shares with jiwyd (signals, sd_notify, logging) is in ``driverwom.runtime``.
"""
