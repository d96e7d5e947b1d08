"""In the guest: the driverwom command with the nl80211 radio's channels per trigger from
DW_CHANNELS_PER_TRIGGER, so the harness can compare rotating single channels with all at once."""

import os

from driverwom.cli import main
from driverwom.radios.nl80211 import Nl80211Radio

Nl80211Radio.CHANNELS_PER_TRIGGER = int(os.environ.get("DW_CHANNELS_PER_TRIGGER", "0"))
main()
