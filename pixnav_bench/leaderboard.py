"""The leaderboard: measured results ranked per benchmark, the paper's reported
numbers beside them (never ranked), and its text, Markdown, CSV and JSON forms.

Rules: one table per benchmark (id and content hash): results of different
benchmarks, or of two versions of one, are never ranked together. Ranking is
by overall SR, then overall SPL, both descending; exact ties share a rank.
Reported rows (``manifests/reported``, entries marked ``leaderboard``) appear
only when asked for, in their own section of every table, marked *reported*,
with no rank: they were measured on HM3D/MP3D in Habitat, not on this benchmark.
A run on a benchmark with twin goals shows its overall mask-following rate (pairs
solved both ways, ``metrics.twin_metrics``) as a column; "-" for runs without twins.

Success rules: "SR" is the run's own rule (by default the paper's, no stop call needed);
"SR stop" is recomputed from the stored records with stop required (Habitat's rule,
``--require-stop``); "SR PixNav" (``--columns sr-pixnav``) PixNav's Euclidean rule, from the records'
``dtg_euclid``; "-" where the records do not tell. A run under PixNav's success rule
(``--success-rule pixnav``) says so in its settings and is a control of its plain run.

Controls (goal shuffles, another success rule, non-streaming) and sweep points (noise,
another history) are ranked among themselves, in their own section after the plain runs,
so the plain board reads alone; ``--no-controls`` and ``--no-sweeps`` leave them out.
Text tables wrap long model and settings names onto further lines rather than cut them.
"""

from __future__ import annotations

import csv
import io
import json
import os
import re
import sys
from collections.abc import Mapping, Sequence
from typing import TextIO

from pixnav_data import DEFAULT_HISTORY
from pixnav_core.cli_run import to_json

from .errors import BenchConfigError
from .metrics import DIFFICULTIES, success_rates_by_rule
from .results import DEFAULT_OUT, DEFAULT_REPORTED, goal_control_of, load_reported, load_results

FORMATS = ("table", "md", "csv", "json")
#: settings worth showing beside a row when they differ from the plain run
_SETTING_LABELS = (("noise_std", lambda v: f"noise {v:g}" if v else None),
                   ("history", lambda v: f"K {v}" if v not in (None, DEFAULT_HISTORY) else None),
                   ("require_stop", lambda v: "require-stop" if v else None),
                   ("success_rule", lambda v: "PixNav success rule" if v == "pixnav" else None),
                   ("k", lambda v: f"k {v}" if v is not None else None),
                   ("streaming", lambda v: "non-streaming" if v is False else None))


#: settings that make a run a control of its plain one (perturbed inputs or rules), not another agent
#: (the goal control, "goal_control" or format 1's "shuffle_goals", is one too)
_CONTROL_SETTINGS = ("noise_std", "history", "require_stop", "success_rule", "streaming")


def is_control(settings: Mapping, ignore: tuple[str, ...] = ()) -> bool:
    """Whether a run is a control of its plain run (a goal control, or a control setting away
    from its default), the settings in ``ignore`` aside (a study of one of them compares those)."""
    return goal_control_of(settings) != "none" or any(
        fmt(settings[k]) for k, fmt in _SETTING_LABELS
        if k in settings and k in _CONTROL_SETTINGS and k not in ignore)


#: settings a sweep varies (the paper's Tables 5 and 6): a run with one of them set is a sweep point
_SWEEP_SETTINGS = ("noise_std", "history")


def is_sweep(settings: Mapping) -> bool:
    """Whether a run is a point of a noise or history sweep (noise on the inputs, or a history
    other than the model's), which ``--no-sweeps`` leaves off the board."""
    return any(fmt(settings[k]) for k, fmt in _SETTING_LABELS if k in settings and k in _SWEEP_SETTINGS)


def settings_summary(settings: Mapping) -> str:
    parts = [fmt(settings[k]) for k, fmt in _SETTING_LABELS if k in settings]
    control = goal_control_of(settings)
    parts.insert(3, control if control != "none" else None)  # where format 1's shuffle-goals label was
    return ", ".join(p for p in parts if p)


def _mask_following(r: Mapping) -> tuple[float | None, list | None]:
    """A result's overall mask-following rate and its interval, or (None, None) without twins."""
    tw = r.get("twins")
    if not tw:
        return None, None
    g = tw["metrics"]["overall"]["mask_following"]
    return g["mean"], g["ci95"]


def run_source(settings: Mapping) -> str | None:
    """Where a measured run's agent came from, when it is not a built-in or a plain registry model:
    a user's agent (its import path's module hash) or the authors' protocol."""
    sha = settings.get("agent_module_sha256")
    if settings.get("agent_import_path"):
        args = settings.get("agent_args") or {}
        given = f" ({', '.join(f'{k}={json.dumps(v)}' for k, v in args.items())})" if args else ""
        return f"agent plugin{given}, module sha256 {sha[:12] if sha else '-'}"
    if settings.get("protocol") == "authors":
        return "authors' rollout protocol (policy_agent.py)"
    return None


def _measured_row(r: Mapping) -> dict:
    m = r["metrics"]
    o = m["overall"]
    lat = r.get("step_latency")
    row = {"section": "measured", "rank": None, "model": r["model"], "run_id": r["run_id"],
           "source": run_source(r["settings"]), "episodes": o["episodes"],
           "sr": o["sr"]["mean"], "sr_ci95": o["sr"]["ci95"], "spl": o["spl"]["mean"],
           "spl_ci95": o["spl"]["ci95"], "soft_spl": o["soft_spl"]["mean"], "dtg": o["dtg"]["mean"],
           "dtg_infinite": o["dtg"]["infinite"], "parameters": r.get("parameters"),
           "step_latency_ms": None if lat is None else 1000.0 * lat["mean_s"],
           "latency_device": None if lat is None else lat["device"],
           "settings": settings_summary(r["settings"]), "control": is_control(r["settings"])}
    row["mask_following"], row["mask_following_ci95"] = _mask_following(r)
    row.update(success_rates_by_rule(r["episodes"], r["settings"].get("success_distance")))
    for d in DIFFICULTIES:
        g = m[d]
        row[d] = {"episodes": g["episodes"], "sr": g["sr"]["mean"], "spl": g["spl"]["mean"],
                  "sr_ci95": g["sr"]["ci95"]}
    return row


def _reported_row(e: Mapping) -> dict:
    p = e.get("parameters_m")
    # the paper marks the PixNav authors' released weights with "*"; so do we
    authors = e.get("weights") == "cai2024"
    row = {"section": "reported", "rank": None, "model": (e["model"] or e["label"]) + ("*" if authors else ""),
           "run_id": None,
           "source": f"Table {e['table']}, {e['dataset']} {e.get('split', '')}".rstrip()
                     + (", *authors' weights (Cai et al. 2024)" if authors else ""),
           "episodes": e.get("episodes"), "sr": None, "sr_ci95": None, "spl": None, "spl_ci95": None,
           "soft_spl": None, "dtg": None, "dtg_infinite": None,
           "parameters": None if p is None else int(round(p * 1e6)),
           "step_latency_ms": None, "latency_device": None, "settings": "", "mask_following": None,
           "mask_following_ci95": None, "sr_any": None, "sr_stop": None, "sr_pixnav": None}
    for d in DIFFICULTIES:
        row[d] = {"episodes": None, "sr": e["metrics"][d]["sr"], "spl": e["metrics"][d]["spl"], "sr_ci95": None}
    return row


def _rank(rows: list[dict]) -> list[dict]:
    """The plain rows, then the controls and sweep points: each part sorted by SR then SPL descending
    (model and run as tie-breaks for a stable order) with competition ranks of its own."""
    return (_rank_part([r for r in rows if not r["control"]])
            + _rank_part([r for r in rows if r["control"]]))


def _rank_part(rows: list[dict]) -> list[dict]:
    rows = sorted(rows, key=lambda r: (-r["sr"], -r["spl"], r["model"], r["run_id"]))
    for i, r in enumerate(rows):
        prev = rows[i - 1] if i else None
        tied = prev is not None and (prev["sr"], prev["spl"]) == (r["sr"], r["spl"])
        r["rank"] = prev["rank"] if tied else i + 1
    return rows


def build_leaderboard(results: Sequence[Mapping], benchmark: str | None = None,
                      reported: Mapping | None = None, sweeps: bool = True, controls: bool = True) -> list[dict]:
    """Loaded results -> one group per benchmark (id, content hash), in id order.

    A group: {"benchmark_id", "benchmark_sha256", "title", "rows": ranked measured
    rows (the plain runs ranked, then the controls and sweep points, ``"control": True``, ranked
    among themselves), "reported": reported rows (empty unless ``reported``, the document of
    ``results.load_reported``)}. With ``benchmark`` only that id's groups; an id
    no result has raises BenchConfigError. With no results but ``reported``, one
    group holds the reported rows alone. ``sweeps=False`` leaves out the points of noise and
    history sweeps (``is_sweep``); ``controls=False`` the other controls (goal controls, another
    success rule, non-streaming).
    """
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in results:
        sweep = is_sweep(r["settings"])
        if not sweeps and sweep or not controls and not sweep and is_control(r["settings"]):
            continue
        groups.setdefault((r["benchmark_id"], r["benchmark_sha256"]), []).append(_measured_row(r))
    if benchmark is not None:
        known = sorted({k[0] for k in groups})
        if benchmark not in known:
            raise BenchConfigError("benchmark", f"no result on benchmark {benchmark!r} "
                                                f"(results hold: {', '.join(known) or 'none'})")
        groups = {k: v for k, v in groups.items() if k[0] == benchmark}
    rep = [_reported_row(e) for e in reported["rollout"] if e["leaderboard"]] if reported else []
    out = [{"benchmark_id": bid, "benchmark_sha256": sha, "title": f"benchmark {bid} (sha256 {sha[:12]})",
            "rows": _rank(rows), "reported": [dict(x) for x in rep]}
           for (bid, sha), rows in sorted(groups.items())]
    if not out and rep:
        out = [{"benchmark_id": None, "benchmark_sha256": None, "title": "no measured results",
                "rows": [], "reported": rep}]
    return out


# ---- formatting ----------------------------------------------------------

def _f(v: float | None, digits: int = 3) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def _ci(ci: Sequence[float] | None) -> str:
    return "-" if ci is None else f"[{ci[0]:.3f}, {ci[1]:.3f}]"


def _params(n: int | None) -> str:
    return "-" if n is None else f"{n / 1e6:.3f} M"


def _rank_cell(row: Mapping, tied: set[int]) -> str:
    """The rank, with "=" when another row shares it (a tie); reported rows are never ranked."""
    if row["section"] == "reported":
        return "*reported*"
    return f"{row['rank']}=" if row["rank"] in tied else str(row["rank"])


def _sr_ci(row: Mapping) -> str:
    return _f(row["sr"]) + ("" if row["sr_ci95"] is None else " " + _ci(row["sr_ci95"]))


def _latency(row: Mapping) -> str:
    return "-" if row["step_latency_ms"] is None else f"{row['step_latency_ms']:.2f} ({row['latency_device']})"


#: every column a table may show: name (for --columns) -> (header, cell of a row); the rank cell is
#: filled in by ``_table_cells`` (it needs the group to show ties)
COLUMNS: dict[str, tuple[str, object]] = {
    "rank": ("rank", None),
    "model": ("model", lambda r: r["model"]),
    "settings": ("settings", lambda r: r["settings"] or "-"),
    "episodes": ("episodes", lambda r: "-" if r["episodes"] is None else str(r["episodes"])),
    "sr": ("SR [95% CI]", _sr_ci),
    "sr-stop": ("SR stop", lambda r: _f(r["sr_stop"])),
    "sr-any": ("SR no stop", lambda r: _f(r["sr_any"])),
    "sr-pixnav": ("SR PixNav", lambda r: _f(r["sr_pixnav"])),
    "spl": ("SPL", lambda r: _f(r["spl"])),
    "spl-ci": ("SPL 95% CI", lambda r: _ci(r["spl_ci95"])),
    "soft-spl": ("Soft SPL", lambda r: _f(r["soft_spl"])),
    "dtg": ("DTG (m)", lambda r: _f(r["dtg"], 2) + (f" ({r['dtg_infinite']} inf)" if r["dtg_infinite"] else "")),
    **{d: (f"{d} SR", (lambda d: lambda r: _f(r[d]["sr"]))(d)) for d in DIFFICULTIES},
    **{f"{d}-spl": (f"{d} SPL", (lambda d: lambda r: _f(r[d]["spl"]))(d)) for d in DIFFICULTIES},
    "mask-following": ("mask-following", lambda r: _f(r["mask_following"])),
    "params": ("params", lambda r: _params(r["parameters"])),
    "latency": ("step ms (device)", _latency),
    "run": ("run / source", lambda r: r["run_id"] if r["section"] == "measured" else r["source"]),
}
#: the default table: fits DEFAULT_WIDTH columns of a terminal
DEFAULT_COLUMNS = ("rank", "model", "settings", "sr", "sr-stop", "spl", *DIFFICULTIES)
#: ``--wide``: every column
WIDE_COLUMNS = ("rank", "model", "episodes", "sr", "sr-stop", "sr-any", "spl", "spl-ci", "soft-spl", "dtg",
                *(c for d in DIFFICULTIES for c in (d, f"{d}-spl")), "mask-following", "params", "latency",
                "settings", "run")
DEFAULT_WIDTH = 100


def parse_columns(text: str) -> tuple[str, ...]:
    """``--columns`` text (comma-separated COLUMNS names) -> the names; BenchConfigError naming unknown ones."""
    names = tuple(c.strip() for c in text.split(",") if c.strip())
    unknown = [c for c in names if c not in COLUMNS]
    if unknown or not names:
        raise BenchConfigError("--columns", f"unknown column(s) {', '.join(unknown) or '(none given)'}; "
                                            f"choose from {', '.join(COLUMNS)}")
    return names


def _table_cells(rows: Sequence[Mapping], columns: Sequence[str]) -> list[list[str]]:
    ranks = [r["rank"] for r in rows if r["section"] == "measured"]
    tied = {k for k in ranks if ranks.count(k) > 1}
    return [[_rank_cell(r, tied) if c == "rank" else COLUMNS[c][1](r) for c in columns] for r in rows]


#: a name's pieces: each ends after a "-", "," or space, where ``_wrap`` may break a line
_BREAKS = re.compile(r"[^-, ]*[-, ]|[^-, ]+$")


def _wrap(text: str, width: int) -> list[str]:
    """text in lines of at most ``width`` characters, broken after a "-", "," or space where one is."""
    lines = []
    while len(text) > width:
        cut = max(text.rfind(c, 0, width) for c in "-, ") + 1 or width
        lines.append(text[:cut].rstrip())
        text = text[cut:].lstrip()
    return lines + [text]


def _fit(header: list[str], rows: list[list[str]], width: int) -> list[list[str]]:
    """Narrow the settings column, then the model column, down to 12 characters (or the longest
    piece between breaks of one of its names, as a name is never broken elsewhere), until a line fits
    ``width``; their cells wrap onto further lines (joined by newlines), never cut, so two names
    that share a prefix still read apart."""
    widths = [max(len(r[i]) for r in [header] + rows) for i in range(len(header))]
    excess = sum(widths) + 2 * (len(widths) - 1) - width
    for name in ("settings", "model"):
        if name in header and excess > 0:
            i = header.index(name)
            floor = max([12] + [len(piece) for r in rows for piece in _BREAKS.findall(r[i])])
            cut = min(excess, max(0, widths[i] - floor))
            widths[i] -= cut
            excess -= cut
    return [[c if len(c) <= w else "\n".join(_wrap(c, w)) for c, w in zip(r, widths)] for r in rows]


def _text_table(header: list[str], rows: list[list[str]]) -> list[str]:
    """Aligned columns; a cell with newlines (``_fit``'s wrapped names) takes further lines."""
    widths = [max(len(ln) for r in [header] + rows for ln in r[i].split("\n")) for i in range(len(header))]
    line = lambda cells: "  ".join(c.ljust(w) for c, w in zip(cells, widths)).rstrip()  # noqa: E731
    out = [line(header), line(["-" * w for w in widths])]
    for r in rows:
        parts = [c.split("\n") for c in r]
        out += [line([p[k] if k < len(p) else "" for p in parts]) for k in range(max(map(len, parts)))]
    return out


def _md_table(header: list[str], rows: list[list[str]]) -> list[str]:
    esc = lambda c: c.replace("|", "\\|")  # noqa: E731
    return (["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
            + ["| " + " | ".join(esc(c) for c in r) + " |" for r in rows])


REPORTED_NOTE = "reported in the paper (Habitat-sim; not ranked, not measured on this benchmark)"
CONTROLS_NOTE = "controls and sweeps (goal shuffles, noise, history, other rules; ranked among themselves)"


def _csv(groups: Sequence[Mapping]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    head = ["benchmark_id", "benchmark_sha256", "section", "rank", "model", "run_id", "source", "episodes",
            "sr", "sr_ci95_lo", "sr_ci95_hi", "spl", "spl_ci95_lo", "spl_ci95_hi", "soft_spl", "dtg",
            "dtg_infinite"]
    for d in DIFFICULTIES:
        head += [f"{d}_episodes", f"{d}_sr", f"{d}_spl"]
    head += ["mask_following", "mask_following_ci95_lo", "mask_following_ci95_hi", "parameters", "step_latency_ms",
             "latency_device", "settings", "control", "sr_any", "sr_stop"]
    w.writerow(head)
    blank = lambda v: "" if v is None else v  # noqa: E731
    for g in groups:
        for r in g["rows"] + g["reported"]:
            ci = r["sr_ci95"] or [None, None]
            sci = r["spl_ci95"] or [None, None]
            cells = [g["benchmark_id"], g["benchmark_sha256"], r["section"], r["rank"], r["model"], r["run_id"],
                     r["source"], r["episodes"], r["sr"], ci[0], ci[1], r["spl"], sci[0], sci[1],
                     r["soft_spl"], r["dtg"], r["dtg_infinite"]]
            for d in DIFFICULTIES:
                cells += [r[d]["episodes"], r[d]["sr"], r[d]["spl"]]
            mci = r["mask_following_ci95"] or [None, None]
            cells += [r["mask_following"], mci[0], mci[1], r["parameters"], r["step_latency_ms"], r["latency_device"],
                      r["settings"], r.get("control", ""), r["sr_any"], r["sr_stop"]]
            w.writerow([blank(c) for c in cells])
    return buf.getvalue()


def format_leaderboard(groups: Sequence[Mapping], fmt: str = "table", columns: Sequence[str] | None = None,
                       width: int | None = DEFAULT_WIDTH) -> str:
    """Groups of ``build_leaderboard`` as text: "table" (aligned columns), "md", "csv" or "json".

    Tables show ``columns`` (names of COLUMNS; default DEFAULT_COLUMNS, whose text table is fitted to
    ``width`` characters by shortening model and settings names; None: never shortened). CSV and JSON
    always hold every field."""
    if fmt not in FORMATS:
        raise BenchConfigError("format", f"{fmt!r} is not one of {', '.join(FORMATS)}")
    if fmt == "json":
        return to_json(list(groups)) + "\n"
    if fmt == "csv":
        return _csv(groups)
    if not groups:
        return "no results\n"
    fit = columns is None and fmt == "table" and width is not None
    columns = DEFAULT_COLUMNS if columns is None else tuple(columns)
    header = [COLUMNS[c][0] for c in columns]
    table = _md_table if fmt == "md" else _text_table

    def cells(rows):
        got = _table_cells(rows, columns)
        return _fit(header, got, width) if fit else got

    lines: list[str] = []
    for g in groups:
        lines += [f"## {g['title']}" if fmt == "md" else g["title"], ""]
        plain = [r for r in g["rows"] if not r["control"]]
        controls = [r for r in g["rows"] if r["control"]]
        if plain:
            lines += table(header, cells(plain))
        elif not controls:
            lines.append("no measured results")
        if controls:
            lines += ["", f"### {CONTROLS_NOTE}" if fmt == "md" else CONTROLS_NOTE, ""]
            lines += table(header, cells(controls))
        if g["reported"]:
            lines += ["", f"### {REPORTED_NOTE}" if fmt == "md" else REPORTED_NOTE, ""]
            lines += table(header, cells(g["reported"]))
        lines.append("")
    return "\n".join(lines)


def run_leaderboard(results_dir: str | os.PathLike = DEFAULT_OUT, *, benchmark: str | None = None,
                    fmt: str = "table", plot: str | os.PathLike | None = None, reported: bool = False,
                    columns: Sequence[str] | None = None, sweeps: bool = True, controls: bool = True,
                    reported_path: str | os.PathLike = DEFAULT_REPORTED, out: TextIO | None = None,
                    err: TextIO | None = None) -> int:
    """The ``pixnav-bench leaderboard`` command: load, rank, print, optionally plot.

    ``columns``: the table's columns (``format_leaderboard``); ``sweeps=False``: without sweep points;
    ``controls=False``: without the other controls. Result files are found in results_dir and its
    subfolders. Damaged result files are named on ``err`` and skipped; the exit code is then 1 (the
    table is still printed), else 0.
    """
    out = sys.stdout if out is None else out
    err = sys.stderr if err is None else err
    results, problems = load_results(results_dir, recursive=True)
    for p in problems:
        print(f"skipped damaged result {p}", file=err)
    groups = build_leaderboard(results, benchmark, load_reported(reported_path) if reported else None, sweeps,
                               controls)
    out.write(format_leaderboard(groups, fmt, columns))
    if plot is not None:
        from .plots import plot_leaderboard
        path = plot_leaderboard(groups, plot)
        print(f"wrote {path}", file=err)
    return 1 if problems else 0
