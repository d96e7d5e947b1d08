"""PNG figures like D.7-D.10: (a) the estimated positions over the AP layout, (b) the error over
time, raw and filtered. Agg backend: no display is needed (robots and CI have none)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ..config import SiteConfig
from .evaluate import Combination, RecordingResult, Track


def _mean(errors: np.ndarray) -> float:
    scored = errors[np.isfinite(errors)]
    return float(scored.mean()) if len(scored) else float("nan")


def plot_track(
    config: SiteConfig, result: RecordingResult, track: Track, raw: Track | None, path: Path
) -> None:
    """One figure: positions (blue + raw fixes, yellow + filtered, black truth) and errors."""
    rec = result.recording
    c = track.combination
    fig, (ax_xy, ax_err) = plt.subplots(1, 2, figsize=(12, 5))
    aps = np.array([ap.position for ap in config.aps])
    fixes = raw.positions if raw is not None else track.raw_positions
    ax_xy.plot(
        fixes[:, 0], fixes[:, 1], "+", color="tab:blue", ms=5, alpha=0.5, label=f"{c.method} (raw)"
    )
    if c.filter != "raw":
        ax_xy.plot(
            track.positions[:, 0], track.positions[:, 1], "+", color="gold", ms=5, label=c.filter
        )
    if rec.static:
        ax_xy.plot(*rec.truth[0, :2], "ks", ms=9, label="real position")
    else:
        ax_xy.plot(rec.truth[:, 0], rec.truth[:, 1], "k-", lw=2, label="real path")
    ax_xy.plot(aps[:, 0], aps[:, 1], "s", color="tab:red", ms=9, label="access points")
    for ap in config.aps:
        ax_xy.annotate(ap.name, (ap.x, ap.y), textcoords="offset points", xytext=(4, 4), fontsize=8)
    margin = 5.0
    ax_xy.set_xlim(aps[:, 0].min() - margin, aps[:, 0].max() + margin)
    ax_xy.set_ylim(aps[:, 1].min() - margin, aps[:, 1].max() + margin)
    ax_xy.set_aspect("equal", adjustable="box")
    ax_xy.set_xlabel("x [m]")
    ax_xy.set_ylabel("y [m]")
    failed = int(np.sum(~np.isfinite(fixes[:, 0])))
    ax_xy.set_title(
        f'Path loss "{c.model}" with "{c.method}" trilateration failed '
        f'"{failed}" times out of {len(rec)}',
        fontsize=9,
    )
    ax_xy.legend(fontsize=7, loc="best")
    t = rec.timestamps - rec.timestamps[0]
    raw_errors = raw.errors if raw is not None else np.linalg.norm(fixes - rec.truth[:, :2], axis=1)
    ax_err.plot(t, raw_errors, "-", color="tab:blue", lw=0.8, label="raw")
    title = f"Mean error {_mean(raw_errors):05.2f} m"
    if c.filter != "raw":
        ax_err.plot(t, track.errors, "-", color="goldenrod", lw=1.2, label=c.filter)
        title += f", mean {c.filter} error {_mean(track.errors):05.2f} m"
    ax_err.set_xlabel("time [s]")
    ax_err.set_ylabel("horizontal error [m]")
    ax_err.set_title(title, fontsize=9)
    ax_err.legend(fontsize=7)
    ax_err.grid(alpha=0.3)
    fig.suptitle(f"{rec.name}: {c.label}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _slug(text: str) -> str:
    return "".join(ch if ch.isalnum() else "-" for ch in text).strip("-")


def write_plots(
    config: SiteConfig,
    results: Sequence[RecordingResult],
    combinations: Sequence[Combination],
    directory: str | Path,
) -> list[Path]:
    """One PNG per recording and combination (of those evaluated); returns the paths."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    written = []
    for result in results:
        for c in combinations:
            track = result.track(c)
            if track is None:
                continue
            raw = result.track(Combination(c.model, c.method, "raw"))
            path = (
                directory / f"{_slug(result.recording.name)}_{_slug(c.model)}_"
                f"{_slug(c.method)}_{_slug(c.filter)}.png"
            )
            plot_track(config, result, track, raw, path)
            written.append(path)
    return written
