"""Print the learning study's easy-episode comparison (docs/results.md) from a results folder:
each trained policy's SR on easy episodes with its 95 % CI beside random, forward, the best
forward-stop and its own --shuffle-goals run, and whether the intervals are disjoint.

    python scripts/results_table.py docs/results heldout-300
"""

from __future__ import annotations

import sys

from pixnav_bench.results import load_results

BASELINES = ("random", "forward", "forward-stop")


def label(r: dict) -> str:
    s = r["settings"]
    name = r["model"]
    if name == "forward-stop":
        name += f" (k = {s['k']})"
    return name + (" --shuffle-goals" if s.get("shuffle_goals") else "")


def main(folder: str, bench: str) -> int:
    results, problems = load_results(folder)
    for p in problems:
        print(f"skipped {p}", file=sys.stderr)
    rows = [r for r in results if r["benchmark_id"] == bench and not r["settings"].get("noise_std")]
    by = {label(r): r for r in sorted(rows, key=lambda r: r["created_utc"])}
    easy = {k: r["metrics"]["easy"]["sr"] for k, r in by.items()}
    base = {k: v for k, v in easy.items() if k.split(" ")[0] in BASELINES}
    print("| policy | easy SR [95 % CI] | overall SR | overall SPL | above every baseline and its shuffled run, CIs disjoint |")
    print("|---|---|---|---|---|")
    for k, r in by.items():
        sr, o = easy[k], r["metrics"]["overall"]
        verdict = ""
        if r["checkpoint"] and not r["settings"].get("shuffle_goals"):
            controls = {**base, **{x: v for x, v in easy.items() if x == k + " --shuffle-goals"}}
            ok = all(sr["ci95"][0] > v["ci95"][1] for v in controls.values()) and len(controls) == len(base) + 1
            verdict = "yes" if ok else "no"
        print(f"| {k} | {sr['mean']:.3f} [{sr['ci95'][0]:.3f}, {sr['ci95'][1]:.3f}] | "
              f"{o['sr']['mean']:.3f} | {o['spl']['mean']:.3f} | {verdict} |")
    return 0


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:3]))
