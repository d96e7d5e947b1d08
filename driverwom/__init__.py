"""driverwom: absolute indoor position from the WLAN access points already in the building.

The modern version of the DriverWOM scanner (Univ. of Twente, 2008). See README.md for the map
of the package: ``config`` (site files), ``scan`` (the data every stage passes on), ``radios``
(where scans come from), ``io`` (where they go), ``scanner`` (the 10 Hz loop), ``cli``.
"""

# The only place the version is written: pyproject.toml reads it from here (dynamic), the
# installed metadata, `driverwom -V` and the daemon's status all follow. CHANGELOG.md says
# what changed in it.
__version__ = "0.1.0"
