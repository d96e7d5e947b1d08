"""``--plots-for``: which combinations get one figure per recording.

Apart from the figures so that the command line is checked without importing matplotlib.
"""

from __future__ import annotations

from ..positioning import evaluate as ev
from ..positioning.evaluate import Combination

DEFAULT_PLOTS_FOR = "default,baseline"
ALIASES: dict[str, tuple[Combination, ...]] = {
    "default": (ev.DEFAULT,),
    "baseline": (ev.BASELINE,),
    "robust-baseline": (ev.ROBUST_BASELINE,),
    "report": ev.REPORT_COMBINATIONS,
}


def parse_plots_for(spec: str) -> list[Combination]:
    """``--plots-for``: comma-separated aliases (``default``, ``baseline``,
    ``robust-baseline``, ``report`` = appendix D's four, ``all``, ``none``) or combination
    labels ``model/method/filter``; ValueError names the first item that is neither."""
    known = ev.combinations()
    by_label = {"".join(c.label.split()): c for c in known}
    chosen: list[Combination] = []
    for raw in spec.split(","):
        item = raw.strip()
        if item in ("", "none"):
            continue
        if item == "all":
            chosen.extend(known)
        elif item in ALIASES:
            chosen.extend(ALIASES[item])
        elif "".join(item.split()) in by_label:
            chosen.append(by_label["".join(item.split())])
        else:
            raise ValueError(
                f"{item!r}: expected {', '.join(ALIASES)}, all, none or a combination "
                f"model/method/filter, e.g. {ev.DEFAULT.label.replace(' ', '')}"
            )
    return list(dict.fromkeys(chosen))
