"""Print docs/results.md's side-by-side table of issue 25: every agent on test-v2 (our sampler and
success rule) beside test-v2-pixnav (PixNav's sampler, scored by PixNav's rule and, recomputed
from the same records, by ours), per difficulty; then how much of the gap is the sampler and how
much the rule. Every number is recomputed from stored per-episode records
(pixnav_bench.metrics), so the page can be checked.

    python scripts/pixnav_protocol_tables.py [docs/results/pixnav-protocol] [docs/results/study-v2]
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from pixnav_bench.metrics import GROUPS, aggregate, episode_metrics
from pixnav_bench.leaderboard import is_control
from pixnav_bench.results import load_results

REPO = Path(__file__).resolve().parents[1]
BUILTINS = ("oracle", "random", "forward", "stop", "forward-stop")


def _plain(folder: Path, benchmark: str, rule: str | None) -> dict[str, dict]:
    """model -> its latest plain result on ``benchmark`` under ``rule`` (None: ours) in ``folder``:
    no control but the rule (``leaderboard.is_control``)."""
    results, problems = load_results(folder)
    if problems:
        raise SystemExit(f"{folder}: damaged results: {problems}")
    out = {}
    for r in sorted(results, key=lambda r: r["created_utc"]):
        s = r["settings"]
        if (r["benchmark_id"] != benchmark or is_control(s, ignore=("success_rule",))
                or s.get("success_rule") not in ((None, "toolkit") if rule is None else (rule,))):
            continue
        out[r["model"]] = r
    return out


def _ours(records: list[dict], distance: float) -> list[dict]:
    """The records rescored by our rule (``episode_metrics``: the geodesic d_T, None for another
    island, within ``distance``; our SPL). Difficulty bins stay the file's."""
    out = []
    for e in records:
        m = episode_metrics(e["l"], e["path_length"], math.inf if e["dtg"] is None else e["dtg"], e["stop_called"],
                            distance)
        out.append({**e, "success": m["success"], "spl": m["spl"]})
    return out


def _sr(g: dict, ci: bool = False) -> str:
    if not g.get("episodes"):
        return "—"
    m = g["sr"]
    return f"{m['mean']:.3f} [{m['ci95'][0]:.2f}, {m['ci95'][1]:.2f}]" if ci else f"{m['mean']:.3f}"


def _order(models) -> list[str]:
    return [m for m in BUILTINS if m in models] + sorted(m for m in models if m not in BUILTINS)


def main(argv: list[str]) -> int:
    proto = Path(argv[0]) if argv else REPO / "docs/results/pixnav-protocol"
    study = Path(argv[1]) if len(argv) > 1 else REPO / "docs/results/study-v2"
    ours = _plain(study, "test-v2", None)
    theirs = _plain(proto, "test-v2-pixnav", "pixnav")
    n = aggregate(next(iter(theirs.values()))["episodes"]) if theirs else {}
    print("| agent | test-v2, ours: easy / medium / hard | overall [95% CI] | test-v2-pixnav, PixNav's rule: "
          f"easy ({n['easy']['episodes']}) / medium ({n['medium']['episodes']}) / hard ({n['hard']['episodes']}) | "
          "overall [95% CI] | SPL (PixNav's) | same records, our rule: overall | Δ PixNav − ours (overall) |")
    print("|---|---|---|---|---|---|---|---|")
    for m in _order(set(ours) | set(theirs)):
        a = ours[m]["metrics"] if m in ours else None
        if m not in theirs:
            print(f"| {m} | " + " / ".join(_sr(a[g]) for g in GROUPS[1:]) + f" | {_sr(a['overall'], True)} | "
                  "not run | | | | |")
            continue
        t = theirs[m]
        b = t["metrics"]
        rescored = aggregate(_ours(t["episodes"], t["settings"]["success_distance"]))["overall"]
        cells = [" / ".join(_sr(a[g]) for g in GROUPS[1:]) if a else "—", _sr(a["overall"], True) if a else "—",
                 " / ".join(_sr(b[g]) for g in GROUPS[1:]), _sr(b["overall"], True),
                 f"{b['overall']['spl']['mean']:.3f}", _sr(rescored),
                 f"{b['overall']['sr']['mean'] - a['overall']['sr']['mean']:+.3f}" if a else "—"]
        label = m + (f" (k = {t['settings']['k']})" if m == "forward-stop" else "")
        print(f"| {label} | " + " | ".join(cells) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
