"""Print study v2's tables (docs/results.md) from its result files: SR per difficulty with 95 %
CIs on all of test-v2 and on its real-scene subset, the paired comparisons (each policy against
forward-stop at its best k and against its own goal controls; SSMs against transformers; depth,
the gate and the sequence block), the twin-goal metrics, and the noise and history sweeps (the
paper's Tables 5 and 6). Every number is recomputed from the stored per-episode records with the
toolkit's own aggregate / paired_difference (pixnav_bench.metrics), so the page can be checked.

    python scripts/study_v2_tables.py [docs/results/study-v2] [manifests/benchmarks/test-v2.json]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from pixnav_bench.metrics import GROUPS, aggregate, paired_difference
from pixnav_bench.results import goal_control_of, load_results

BUILTINS = ("oracle", "random", "forward", "stop", "forward-stop")
#: transformer -> its SSM counterparts of the same inputs, for the architecture comparisons
ARCH_PAIRS = {"rgb-pixnav": ("ssm-rgb-pixnav", "causal-ssm-rgb-pixnav"),
              "rgbd-pixnav": ("ssm-rgbd-pixnav", "causal-ssm-rgbd-pixnav", "causal-ssm-rgbd-pixnav-gate")}
#: (A, B) pairs of what one change of input or block buys: the paper's non-causal SSM against the
#: causal one, depth, the gate, Mamba against an LSTM and against no sequence block
ABLATION_PAIRS = (("ssm-rgb-pixnav", "causal-ssm-rgb-pixnav"), ("ssm-rgbd-pixnav", "causal-ssm-rgbd-pixnav"),
                  ("ssm-rgbd-pixnav", "ssm-rgb-pixnav"),
                  ("rgbd-pixnav", "rgb-pixnav"), ("causal-ssm-rgbd-pixnav", "causal-ssm-rgb-pixnav"),
                  ("causal-ssm-rgbd-pixnav-gate", "causal-ssm-rgb-pixnav"),
                  ("causal-ssm-rgbd-pixnav-gate", "causal-ssm-rgbd-pixnav"),
                  ("causal-ssm-rgb-pixnav", "causal-lstm-rgb-pixnav"),
                  ("causal-ssm-rgb-pixnav", "causal-ssm-rgb-pixnav-nomamba"))


def _ci(g: dict, key: str = "sr") -> str:
    if not g.get("episodes"):
        return "—"
    m = g[key]
    return f"{m['mean']:.3f} [{m['ci95'][0]:.2f}, {m['ci95'][1]:.2f}]"


def _p(p: float) -> str:
    return f"{p:.1e}" if p < 1e-3 else f"{p:.3f}"


def _plain(results: list[dict]) -> dict[tuple[str, str], dict]:
    """(agent, goal control) -> its latest result without noise or a shortened history."""
    out = {}
    for r in sorted(results, key=lambda r: r["created_utc"]):
        s = r["settings"]
        if s.get("noise_std") or s.get("history", 64) not in (64, None):
            continue
        out[(r["model"], goal_control_of(r["settings"]))] = r
    return out


def _label(r: dict) -> str:
    control = goal_control_of(r["settings"])
    return r["model"] + ("" if control == "none" else f" ({control})")


def _real_ids(benchmark: Path) -> set[str]:
    doc = json.loads(benchmark.read_text())
    return {e["id"] for e in doc["episodes"] if not e["scene"].startswith("procedural")}


def main(folder: str = "docs/results/study-v2", benchmark: str = "manifests/benchmarks/test-v2.json") -> int:
    results, problems = load_results(folder)
    for p in problems:
        print(f"skipped {p}", file=sys.stderr)
    runs = _plain([r for r in results if r["benchmark_id"] == "test-v2"])
    real = _real_ids(Path(benchmark))
    policies = sorted({a for a, c in runs if a not in BUILTINS})
    fs = runs.get(("forward-stop", "none"))

    print("### SR on test-v2 (600 episodes) and on its real-scene subset\n")
    print("| agent | goal | easy | medium | hard | overall | real scenes only |")
    print("|---|---|---|---|---|---|---|")
    for (agent, control), r in sorted(runs.items(), key=lambda kv: (kv[0][0] not in BUILTINS, kv[0])):
        sub = aggregate([e for e in r["episodes"] if e["episode_id"] in real])
        name = agent + (f" (k = {r['settings']['k']})" if agent == "forward-stop" else "")
        print(f"| {name} | {control} | " + " | ".join(_ci(r["metrics"][g]) for g in GROUPS[1:])
              + f" | {_ci(r['metrics']['overall'])} | {_ci(sub['overall'])} (n = {sub['overall']['episodes']}) |")

    print("\n### Paired comparisons (A − B, same episodes; McNemar exact p)\n")
    print("| A | B | ΔSR overall [95% CI] | A only / B only | p | ΔSR real subset | p (real) |")
    print("|---|---|---|---|---|---|---|")
    pairs = []
    for m in policies:
        if fs:
            pairs.append((runs[(m, "none")], fs))
        for c in ("same-scene-shuffle", "cross-scene-shuffle"):
            if (m, c) in runs:
                pairs.append((runs[(m, "none")], runs[(m, c)]))
    for t, ssms in ARCH_PAIRS.items():
        for s in ssms:
            if (t, "none") in runs and (s, "none") in runs:
                pairs.append((runs[(s, "none")], runs[(t, "none")]))
    pairs += [(runs[(a, "none")], runs[(b, "none")]) for a, b in ABLATION_PAIRS
              if (a, "none") in runs and (b, "none") in runs]
    for a, b in pairs:
        d = paired_difference(a["episodes"], b["episodes"])["overall"]
        keep = lambda r: [e for e in r["episodes"] if e["episode_id"] in real]  # noqa: E731
        dr = paired_difference(keep(a), keep(b))["overall"]
        la, lb = (_label(r) for r in (a, b))
        print(f"| {la} | {lb} | {d['sr']['mean']:+.3f} [{d['sr']['ci95'][0]:+.2f}, {d['sr']['ci95'][1]:+.2f}] | "
              f"{d['a_only']} / {d['b_only']} | {_p(d['mcnemar_p'])} | {dr['sr']['mean']:+.3f} | {_p(dr['mcnemar_p'])} |")

    print("\n### Twin goals: mask-following rate (pairs solved both ways) and cross-success\n")
    print("| agent | easy | medium | hard | overall | cross-success overall |")
    print("|---|---|---|---|---|---|")
    for (agent, control), r in sorted(runs.items()):
        if control != "none" or not r.get("twins"):
            continue
        t = r["twins"]["metrics"]
        cell = lambda g: (f"{t[g]['mask_following']['mean']:.3f} [{t[g]['mask_following']['ci95'][0]:.2f}, "  # noqa: E731
                          f"{t[g]['mask_following']['ci95'][1]:.2f}] ({t[g]['pairs']})")
        print(f"| {agent} | " + " | ".join(cell(g) for g in GROUPS[1:]) + f" | {cell('overall')} | "
              f"{t['overall']['cross_success']['mean']:.3f} |")
    _sweeps([r for r in results if r["benchmark_id"] == "test-v2"], runs)
    return 0


def _sweeps(results: list[dict], runs: dict) -> None:
    """Tables 5 (noise std on the inputs) and 6 (K history frames): SR per difficulty for each
    value, the plain run as noise 0 and K = the model's own history."""
    latest: dict[tuple[str, str, float], dict] = {}
    for r in sorted(results, key=lambda r: r["created_utc"]):
        s = r["settings"]
        if goal_control_of(s) != "none":
            continue
        if s.get("noise_std"):
            latest[(r["model"], "noise", float(s["noise_std"]))] = r
        elif s.get("history") not in (64, None):
            latest[(r["model"], "history", float(s["history"]))] = r
    for kind, title, label in (("noise", "Table 5: Gaussian noise of std σ on the [0, 1] inputs", "σ"),
                               ("history", "Table 6: K history frames", "K")):
        models = sorted({m for m, k, _ in latest if k == kind})
        if not models:
            continue
        print(f"\n### {title} (test-v2, SR [95% CI])\n")
        print(f"| model | {label} | easy | medium | hard | overall |")
        print("|---|---|---|---|---|---|")
        for m in models:
            rows = sorted((v, r) for (mm, k, v), r in latest.items() if mm == m and k == kind)
            plain = runs.get((m, "none"))
            if plain is not None:
                rows.insert(0 if kind == "noise" else len(rows), (0.0 if kind == "noise" else 64.0, plain))
            for v, r in rows:
                value = f"{v:g}" + (" (plain run)" if r is plain else "")
                print(f"| {m} | {value} | " + " | ".join(_ci(r["metrics"][g]) for g in GROUPS[1:])
                      + f" | {_ci(r['metrics']['overall'])} |")


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:]))
