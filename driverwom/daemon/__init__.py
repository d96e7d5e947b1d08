"""The positioning daemon (``driverwom daemon``): scanner, engine and Zenoh publishers in one
supervised process, talking to systemd through sd_notify. Clients live elsewhere
(``driverwom listen``, jiwyd, user scripts), gpsd style: they only ever see the bus.

Nothing is imported here on purpose: ``driverwom.daemon.sdnotify`` is used by jiwyd too, and
must not drag in the positioning engine (numpy, filterpy: ~90 MB resident). The service is
``driverwom.daemon.service.Daemon``.
"""
