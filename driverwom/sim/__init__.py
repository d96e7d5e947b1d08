"""The simulated radio world: a site built from the config, a receiver moving through it.

Used live by ``-w sim[:scenario[,key=value...]]`` (``driverwom.radios.sim.SimRadio``) and
offline by evaluation and tests (``simulate``), so a simulated run can be scored exactly like a
real recording with its ``<rec>.truth.csv``.

Device syntax (see ``driverwom.sim.spec``)::

    sim                              static at the config's first <Place>, seed 0
    sim:hallway                      the report's walk from AP-8252 to AP-8242 and back
    sim:walk,seed=3,speed=1.2        random waypoints at 1.2 m/s, seed 3
    sim:static,place=Recharger,shadow_sigma_db=6

Model (see ``params.SimParams`` for every default and its source): eq. 3.1 link budget with
the log-distance path loss of eq. 3.3 (PL(d0) free space at the AP's frequency, N = 3 in an
office), wall losses for every ``<Wall>`` the direct ray crosses, ITU floor losses, Gudmundson
shadowing correlated along the walk, Rician fast fading per scan, integer dBm, a -92 dBm
sensitivity floor and random dropouts that grow as the signal weakens. The APs that answer
fine timing measurement (``<FTM/>``, or all with ``ftm=all``) are ranged as real cards range
them: biased, noisy, with long outliers, not in every scan (``ranging``).
"""

from ..io.rtt import write_rtt_csv
from ..io.truth import TruthWriter, write_truth_csv
from .params import SimParams, SimSpecError
from .scenarios import SCENARIOS
from .simulator import DEFAULT_T0, SimulatedRecording, Simulator, simulate
from .spec import SimSpec, parse_spec

__all__ = [
    "DEFAULT_T0",
    "SCENARIOS",
    "SimParams",
    "SimSpec",
    "SimSpecError",
    "SimulatedRecording",
    "Simulator",
    "TruthWriter",
    "parse_spec",
    "simulate",
    "write_rtt_csv",
    "write_truth_csv",
]
