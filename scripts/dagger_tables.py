"""Print the closed-loop section's tables (docs/results.md, issue 24) from stored result files:
test-v2 SR per difficulty with 95 % CIs and on its real-scene subset for BC, DAgger and the two
BC-extended controls, with the CPU seconds each spent beyond BC; the paired comparisons (McNemar)
of DAgger against BC and both controls; and the closed-loop selection on the val scenes. Every
number is recomputed from per-episode records (pixnav_bench.metrics), so the page can be checked.

    python scripts/dagger_tables.py
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from pixnav_bench.metrics import GROUPS, aggregate, paired_difference

REPO = Path(__file__).resolve().parents[1]
D = REPO / "docs/results/dagger"
#: row label -> (folder, CPU seconds beyond the BC checkpoint, how that is known)
ROWS = {"BC (study v2)": ("docs/results/study-v2", 0.0),
        "BC, 1,500 episodes": ("docs/results/data-curve", None),
        "DAgger, 4 rounds (round 1's weights)": ("docs/results/dagger/dagger", "rounds"),
        "BC + 4 epochs (control)": ("docs/results/dagger/control", "control-run"),
        "BC + 13 epochs (equal-compute control)": ("docs/results/dagger/control-eq", "control-eq-run")}
CKPT = {"BC (study v2)": "checkpoints/study-v2/causal-ssm-rgb-pixnav.pt",
        "BC, 1,500 episodes": "causal-ssm-rgb-pixnav-1k5.pt"}


def _plain(folder: Path, ckpt: str | None) -> dict:
    """The first plain (no goal control, no noise) test-v2 result of causal-ssm-rgb-pixnav in ``folder``."""
    for p in sorted(folder.glob("test-v2__causal-ssm-rgb-pixnav__*.json")):
        if p.name.endswith(".trajectories.json.gz"):
            continue
        r = json.loads(p.read_text())
        s = r["settings"]
        if s.get("goal_control") not in (None, "none") or s.get("noise_std"):
            continue
        if ckpt and not str(r.get("checkpoint", "")).endswith(ckpt):
            continue
        return r
    raise SystemExit(f"no plain test-v2 result in {folder}")


def _cpu(how) -> str:
    if how is None:
        return "–"
    if how == "rounds":
        rows = list(csv.DictReader(open(D / "causal-ssm-rgb-pixnav/rounds.csv")))
        return f"{float(rows[-1]['cpu_s_total']):,.0f} (weights at {float(rows[1]['cpu_s_total']):,.0f})"
    if isinstance(how, float):
        return f"{how:,.0f}"
    cpu = json.loads((D / how / "cpu.json").read_text())  # written from the run's state-last.pt
    return f"{cpu['cpu_seconds']:,.0f}"


def _ci(g: dict) -> str:
    return f"{g['sr']['mean']:.3f} [{g['sr']['ci95'][0]:.2f}, {g['sr']['ci95'][1]:.2f}]" if g.get("episodes") else "—"


def main() -> int:
    bench = json.loads((REPO / "manifests/benchmarks/test-v2.json").read_text())
    real = {e["id"] for e in bench["episodes"] if not e["scene"].startswith("procedural")}
    runs = {k: _plain(REPO / f, CKPT.get(k)) for k, (f, _) in ROWS.items()}
    print("| model | easy | medium | hard | overall [95% CI] | real scenes only | mask-following | extra CPU-s |")
    print("|---|---|---|---|---|---|---|---|")
    for k, r in runs.items():
        m = r["metrics"]
        sub = aggregate([e for e in r["episodes"] if e["episode_id"] in real])["overall"]
        mf = r.get("twins", {}).get("metrics", {}).get("overall", {}).get("mask_following", {}).get("mean")
        print(f"| {k} | " + " | ".join(f"{m[g]['sr']['mean']:.3f}" for g in GROUPS[1:]) + f" | {_ci(m['overall'])} | "
              f"{_ci(sub)} (n = {sub['episodes']}) | {mf:.3f} | {_cpu(ROWS[k][1])} |")
    print("\n| A | B | ΔSR overall [95% CI] | A only / B only | p | ΔSR hard (p) | ΔSR real subset (p) |")
    print("|---|---|---|---|---|---|---|")
    dagger = runs["DAgger, 4 rounds (round 1's weights)"]
    keep = lambda r: [e for e in r["episodes"] if e["episode_id"] in real]  # noqa: E731
    for b in ("BC (study v2)", "BC + 4 epochs (control)", "BC + 13 epochs (equal-compute control)"):
        d = paired_difference(dagger["episodes"], runs[b]["episodes"])
        dr = paired_difference(keep(dagger), keep(runs[b]))["overall"]
        o, h = d["overall"], d["hard"]
        print(f"| DAgger | {b} | {o['sr']['mean']:+.3f} [{o['sr']['ci95'][0]:+.2f}, {o['sr']['ci95'][1]:+.2f}] | "
              f"{o['a_only']} / {o['b_only']} | {o['mcnemar_p']:.2f} | {h['sr']['mean']:+.3f} ({h['mcnemar_p']:.2f}) | "
              f"{dr['sr']['mean']:+.3f} ({dr['mcnemar_p']:.2f}) |")
    print("\n| weights | procedural val (90) | real val (150) | both (240) | hard, both |")
    print("|---|---|---|---|---|")
    names = {"policy-r00": "BC checkpoint", "policy-r01": "after round 0", "policy-r02": "after round 1 (model-best)",
             "policy-r03": "after round 2", "model-last": "after round 3"}
    for w, label in names.items():
        eps = {}
        for p in sorted((D / "val-selection" / w).glob("*.json")):
            r = json.loads(p.read_text())
            b = r["benchmark_id"]  # ids repeat across the two benchmarks: pooled under their benchmark's name
            eps[b] = [{**e, "episode_id": f"{b}/{e['episode_id']}"} for e in r["episodes"]]
        both = [e for v in eps.values() for e in v]
        a, hard = aggregate(both), aggregate([e for e in both if e["difficulty"] == "hard"])
        print(f"| {label} | " + " | ".join(f"{aggregate(eps[b])['overall']['sr']['mean']:.3f}"
                                         for b in ("procedural-val-v2-90", "transfer-real-val-150"))
              + f" | {_ci(a['overall'])} | {hard['overall']['sr']['mean']:.3f} ({hard['overall']['episodes']}) |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
