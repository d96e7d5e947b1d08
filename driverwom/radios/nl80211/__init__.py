"""nl80211 backend: a real WLAN interface (``-w wlan0``) scanned at 10 Hz through pyroute2.

``decode``  raw GET_SCAN dump bytes -> the few BSS fields a scan needs (the hot path)
``fresh``   which cached BSS entries are new observations
``link``    requests/replies/events on pyroute2's NL80211 socket, with deadlines
``pmsr``    peer measurement (Wi-Fi RTT) attributes: capabilities, START request, results
``ranging`` which FTM APs to range next, and the back-off of failing ones
``radio``   ``Nl80211Radio``: trigger short channel-restricted scans, read the cache, range the
            FTM APs beside them, count trouble
"""

from .radio import Nl80211Radio, Nl80211Stats

__all__ = ["Nl80211Radio", "Nl80211Stats"]
