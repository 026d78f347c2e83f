"""``pixnav-bench compare A B``: two results on the same benchmark, episode by episode.

Two policies evaluated on the same episodes share most of their luck (easy starts, hard
scenes), so the difference of their rates is measured far more tightly by pairing the
episodes than by comparing two intervals: a paired bootstrap of the per-episode
differences, and McNemar's exact test on the episodes only one of them solved.
"""

from __future__ import annotations

import os

from .errors import ResultError
from .leaderboard import settings_summary
from .metrics import GROUPS, paired_difference
from .results import load_result


def label(result: dict) -> str:
    """A result's model and its non-default settings, e.g. ``rgb-pixnav (shuffle-goals)``."""
    s = settings_summary(result["settings"])
    return f"{result['model']} ({s})" if s else result["model"]


def compare_results(path_a: str | os.PathLike, path_b: str | os.PathLike) -> dict:
    """{"a", "b": {"run_id", "label"}, "benchmark_id", groups...: paired_difference}; ResultError
    when the two are not results of the same benchmark file."""
    a, b = load_result(path_a), load_result(path_b)
    if a["benchmark_sha256"] != b["benchmark_sha256"]:
        raise ResultError(path_b, f"is a result of benchmark {b['benchmark_id']} ({b['benchmark_sha256'][:12]}), "
                                  f"not of {a['benchmark_id']} ({a['benchmark_sha256'][:12]}) as {path_a} is")
    out = {"a": {"run_id": a["run_id"], "label": label(a)}, "b": {"run_id": b["run_id"], "label": label(b)},
           "benchmark_id": a["benchmark_id"]}
    out.update(paired_difference(a["episodes"], b["episodes"]))
    return out


def _p(p: float) -> str:
    return f"{p:.3f}" if p >= 0.001 else f"{p:.0e}"


def format_comparison(c: dict) -> str:
    """The comparison as a text table, one row per group."""
    lines = [f"A: {c['a']['label']}  [{c['a']['run_id']}]", f"B: {c['b']['label']}  [{c['b']['run_id']}]",
             f"benchmark {c['benchmark_id']}; A - B, paired bootstrap {c['bootstrap']['level']:.0%} intervals, "
             "McNemar exact p on the episodes one of them solved", "",
             f"{'group':8s} {'n':>4s} {'SR A':>6s} {'SR B':>6s} {'dSR [95% CI]':>24s} {'A only':>7s} {'B only':>7s} "
             f"{'p':>6s} {'dSPL [95% CI]':>24s}"]
    for g in (*GROUPS[1:], GROUPS[0]):
        r = c[g]
        if not r["episodes"]:
            lines.append(f"{g:8s} {0:4d}")
            continue
        sr, spl = r["sr"], r["spl"]
        lines.append(f"{g:8s} {r['episodes']:4d} {r['sr_a']:6.3f} {r['sr_b']:6.3f} "
                     f"{sr['mean']:+7.3f} [{sr['ci95'][0]:+.3f}, {sr['ci95'][1]:+.3f}] {r['a_only']:7d} "
                     f"{r['b_only']:7d} {_p(r['mcnemar_p']):>6s} "
                     f"{spl['mean']:+7.3f} [{spl['ci95'][0]:+.3f}, {spl['ci95'][1]:+.3f}]")
    return "\n".join(lines) + "\n"
