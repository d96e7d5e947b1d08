"""jiwyd: the JIWY pan/tilt camera driver (report sections 4.3-4.6) following a Zenoh position.

Layers, each its own module so it can be tested alone: ``hardware`` (read encoders, write PWM),
``controller`` (per-axis PID or a dropped-in generated controller), ``sanity`` (the report's
SanityCheck process), ``setpoints`` (target position -> rate-limited pan/tilt), ``cycle`` (one
read -> update -> write tick), ``loop`` (the 1 kHz absolute-deadline loop), ``realtime`` (what Linux
offers to keep that loop on time) and ``daemon`` (Zenoh, status, systemd).
"""
