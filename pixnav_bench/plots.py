"""Figures of the benchmark, drawn with matplotlib's Agg canvas directly (no
pyplot, so no global backend is set and nothing needs a display).

``plot_leaderboard``: one panel per benchmark table; grouped bars of SR per
difficulty (easy, medium, hard) per row, measured bars with their 95 %
bootstrap intervals as error bars, control runs of a model (shuffled goals,
noise, another history, ...) pale and dotted, reported bars hatched and without
intervals (the paper gives none). A model keeps one colour across panels and
between its measured, control and reported bars.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .errors import BenchConfigError
from .metrics import DIFFICULTIES

def _colours(groups: Sequence[Mapping]) -> dict[str, tuple]:
    """One colour per model (its name without the authors'-weights "*"), the same in
    every panel and for its measured and reported bars; models in name order."""
    from matplotlib import colormaps

    names = sorted({r["model"].rstrip("*") for g in groups for r in g["rows"] + g["reported"]})
    cmap = colormaps["tab10" if len(names) <= 10 else "tab20"]
    return {n: cmap(i % cmap.N) for i, n in enumerate(names)}


def bar_label(r: Mapping) -> str:
    """A row's legend entry: its whole model name and settings (never cut), after its rank ("#3"; a
    control's "c3", as controls rank among themselves), or its source for a reported row."""
    if r["section"] == "reported":
        return f"{r['model']} (reported, {r['source']})"
    rank = f"c{r['rank']}" if r.get("control") else f"#{r['rank']}"
    return f"{rank} {r['model']}" + (f" ({r['settings']})" if r.get("settings") else "")


def _bars(ax, rows: Sequence[Mapping], title: str, colours: Mapping[str, tuple]) -> None:
    n = len(rows)
    width = 0.8 / max(n, 1)
    for i, r in enumerate(rows):
        xs = [k + (i - (n - 1) / 2) * width for k in range(len(DIFFICULTIES))]
        sr = [r[d]["sr"] if r[d]["sr"] is not None else 0.0 for d in DIFFICULTIES]
        reported = r["section"] == "reported"
        label = bar_label(r)
        colour = colours[r["model"].rstrip("*")]
        if reported:
            ax.bar(xs, sr, width, color="white", edgecolor=colour, hatch="///",
                   linewidth=1.0, label=label)
            continue
        lo = [max(0.0, s - r[d]["sr_ci95"][0]) if r[d]["sr_ci95"] else 0.0 for s, d in zip(sr, DIFFICULTIES)]
        hi = [max(0.0, r[d]["sr_ci95"][1] - s) if r[d]["sr_ci95"] else 0.0 for s, d in zip(sr, DIFFICULTIES)]
        control = {"alpha": 0.45, "hatch": "..", "edgecolor": colour} if r.get("control") else {}
        ax.bar(xs, sr, width, color=colour, yerr=[lo, hi], capsize=3,
               error_kw={"elinewidth": 1.0}, label=label, **control)
    ax.set_xticks(range(len(DIFFICULTIES)))
    ax.set_xticklabels(DIFFICULTIES)
    ax.set_ylim(0.0, 1.0)
    ax.set_ylabel("success rate")
    ax.set_title(title, fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), frameon=False)


def plot_leaderboard(groups: Sequence[Mapping], path: str | os.PathLike) -> Path:
    """Write groups of ``build_leaderboard`` as a PNG at path; returns the path."""
    groups = [g for g in groups if g["rows"] or g["reported"]]
    if not groups:
        raise BenchConfigError("plot", "no rows to plot")
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise BenchConfigError("plot", f"{path}: must be a .png file")
    # each panel tall enough for its whole legend (one line of 7-point text per row)
    heights = [max(3.6, 0.8 + 0.14 * len(g["rows"] + g["reported"])) for g in groups]
    fig = Figure(figsize=(11, sum(heights)), dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(groups), 1, squeeze=False, gridspec_kw={"height_ratios": heights})[:, 0]
    colours = _colours(groups)
    for ax, g in zip(axes, groups):
        _bars(ax, g["rows"] + g["reported"], g["title"], colours)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="png")
    return path
