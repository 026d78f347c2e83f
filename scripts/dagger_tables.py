"""Print the closed-loop section's tables (docs/results.md, issue 24) from stored result files, for
each model of the DAgger study: its rounds (β, the policy's share of steps, agreement with the
oracle, val loss, CPU seconds); test-v2 SR per difficulty with 95 % CIs and on its real-scene
subset for BC, DAgger and the BC-extended controls (and, for the RGB model, the data curve's BC
points), with the CPU seconds each spent beyond BC; the paired comparisons (McNemar) of DAgger
against BC and the controls; and the closed-loop selection on the val scenes (each round's weights). Every
number is recomputed from per-episode records (pixnav_bench.metrics) and CSVs, so the page can be
checked.

    python scripts/dagger_tables.py
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from pixnav_bench.metrics import GROUPS, aggregate, paired_difference

from data_curve_plot import plain_result  # scripts/, beside this one

REPO = Path(__file__).resolve().parents[1]
D = REPO / "docs/results/dagger"
#: model -> its DAgger run's CSVs, and the rows of its test-v2 table:
#: label -> (result folder, CPU seconds beyond the BC checkpoint or where they are, checkpoint suffix)
#: (label "DAGGER" is filled in from rounds.csv: rounds and the round whose weights were selected)
STUDIES = {
    "causal-ssm-rgb-pixnav": {
        "run": D / "causal-ssm-rgb-pixnav",
        "val": D / "val-selection",
        "rows": {"BC (study v2)": ("docs/results/study-v2", 0.0, "checkpoints/study-v2/causal-ssm-rgb-pixnav.pt"),
                 "BC, 1,500 episodes": ("docs/results/data-curve", None, "causal-ssm-rgb-pixnav-1k5.pt"),
                 "BC, 13,500 episodes": ("docs/results/data-curve", None, "causal-ssm-rgb-pixnav-13k5.pt"),
                 "DAGGER": ("docs/results/dagger/dagger", "rounds", None),
                 "BC + 4 epochs (control)": ("docs/results/dagger/control", "control-run", None),
                 "BC + 13 epochs (equal-compute control)": ("docs/results/dagger/control-eq", "control-eq-run",
                                                            None)},
        "versus": ("BC (study v2)", "BC + 4 epochs (control)", "BC + 13 epochs (equal-compute control)"),
    },
    "causal-ssm-rgbd-pixnav-gate": {
        "run": D / "causal-ssm-rgbd-pixnav-gate",
        "val": D / "val-selection-gate",
        "rows": {"BC (study v2)": ("docs/results/study-v2", 0.0,
                                   "checkpoints/study-v2/causal-ssm-rgbd-pixnav-gate.pt"),
                 "DAGGER": ("docs/results/dagger/dagger-gate", "rounds", None),
                 "BC + equal compute (control)": ("docs/results/dagger/control-gate", "control-gate-run", None)},
        "versus": ("BC (study v2)", "BC + equal compute (control)"),
    },
}


def _rounds(run: Path) -> list[dict]:
    return list(csv.DictReader(open(run / "rounds.csv")))


def _selected(rounds: list[dict]) -> int:
    """The round whose training gave the lowest val loss: its weights are the run's model-best."""
    return min(range(len(rounds)), key=lambda i: float(rounds[i]["val_total"]))


def _dagger_label(rounds: list[dict]) -> str:
    return f"DAgger, {len(rounds)} rounds (round {_selected(rounds)}'s weights)"


def _plain(folder: Path, model: str, ckpt: str | None) -> dict:
    """The plain test-v2 result of ``model`` in ``folder`` (``data_curve_plot.plain_result``)."""
    r = plain_result(folder, model, ckpt)
    if r is None:
        raise SystemExit(f"no plain test-v2 result of {model} in {folder}")
    return r


def _cpu(how, rounds: list[dict]) -> str:
    if how is None:
        return "–"
    if how == "rounds":
        at = float(rounds[_selected(rounds)]["cpu_s_total"])
        return f"{float(rounds[-1]['cpu_s_total']):,.0f} (weights at {at:,.0f})"
    if isinstance(how, float):
        return f"{how:,.0f}"
    cpu = json.loads((D / how / "cpu.json").read_text())  # written from the run's state-last.pt
    return f"{cpu['cpu_seconds']:,.0f}"


def _p(p: float) -> str:
    return f"{p:.1e}" if p < 0.01 else f"{p:.2f}"


def _ci(g: dict) -> str:
    return f"{g['sr']['mean']:.3f} [{g['sr']['ci95'][0]:.2f}, {g['sr']['ci95'][1]:.2f}]" if g.get("episodes") else "—"


def rounds_table(model: str, rounds: list[dict]) -> None:
    bc = list(csv.DictReader(open(REPO / f"docs/results/study-v2/train/{model}/metrics.csv")))
    print(f"\n{model}:\n")
    print("| round | β | policy's share of steps | policy = oracle at visited states | val loss | CPU-s (total) |")
    print("|---|---|---|---|---|---|")
    print(f"| BC checkpoint | – | – | – | {min(float(r['val_total']) for r in bc):.3f} | – |")
    for r in rounds:
        print(f"| {r['round']} | {float(r['beta']):.3f} | {float(r['policy_share']):.3f} | "
              f"{float(r['agreement']):.3f} | {float(r['val_total']):.3f} | {float(r['cpu_s_total']):,.0f} |")


def test_tables(model: str, study: dict, real: set[str]) -> None:
    rounds = _rounds(study["run"])
    label = {k: (_dagger_label(rounds) if k == "DAGGER" else k) for k in study["rows"]}
    runs = {label[k]: _plain(REPO / f, model, ck) for k, (f, _, ck) in study["rows"].items()}
    print(f"\n{model}:\n")
    print("| model | easy | medium | hard | overall [95% CI] | real scenes only | mask-following | extra CPU-s |")
    print("|---|---|---|---|---|---|---|---|")
    for k, (_, how, _) in study["rows"].items():
        r = runs[label[k]]
        m = r["metrics"]
        sub = aggregate([e for e in r["episodes"] if e["episode_id"] in real])["overall"]
        mf = r.get("twins", {}).get("metrics", {}).get("overall", {}).get("mask_following", {}).get("mean")
        print(f"| {label[k]} | " + " | ".join(f"{m[g]['sr']['mean']:.3f}" for g in GROUPS[1:])
              + f" | {_ci(m['overall'])} | {_ci(sub)} (n = {sub['episodes']}) | {mf:.3f} | {_cpu(how, rounds)} |")
    print("\n| A | B | ΔSR overall [95% CI] | A only / B only | p | ΔSR hard (p) | ΔSR real subset (p) |")
    print("|---|---|---|---|---|---|---|")
    dagger = runs[label["DAGGER"]]
    keep = lambda r: [e for e in r["episodes"] if e["episode_id"] in real]  # noqa: E731
    for b in study["versus"]:
        d = paired_difference(dagger["episodes"], runs[b]["episodes"])
        dr = paired_difference(keep(dagger), keep(runs[b]))["overall"]
        o, h = d["overall"], d["hard"]
        print(f"| DAgger | {b} | {o['sr']['mean']:+.3f} [{o['sr']['ci95'][0]:+.2f}, {o['sr']['ci95'][1]:+.2f}] | "
              f"{o['a_only']} / {o['b_only']} | {_p(o['mcnemar_p'])} | {h['sr']['mean']:+.3f} ({_p(h['mcnemar_p'])}) | "
              f"{dr['sr']['mean']:+.3f} ({_p(dr['mcnemar_p'])}) |")


def val_selection_table(model: str, folder: Path, rounds: list[dict]) -> None:
    """SR on the val scenes of the weights before each round and after the last (``folder``/WEIGHTS)."""
    print(f"\n{model}:\n")
    print("| weights | procedural val (90) | real val (150) | both (240) | hard, both |")
    print("|---|---|---|---|---|")
    best = _selected(rounds)
    names = {"policy-r00": "BC checkpoint"}
    for r in range(len(rounds)):
        w = f"policy-r{r + 1:02d}" if r + 1 < len(rounds) else "model-last"
        names[w] = f"after round {r}" + (" (model-best)" if r == best else "")
    for w, label in names.items():
        eps = {}
        for p in sorted((folder / w).glob("*.json")):
            r = json.loads(p.read_text())
            b = r["benchmark_id"]  # ids repeat across the two benchmarks: pooled under their benchmark's name
            eps[b] = [{**e, "episode_id": f"{b}/{e['episode_id']}"} for e in r["episodes"]]
        both = [e for v in eps.values() for e in v]
        a, hard = aggregate(both), aggregate([e for e in both if e["difficulty"] == "hard"])
        print(f"| {label} | " + " | ".join(f"{aggregate(eps[b])['overall']['sr']['mean']:.3f}"
                                         for b in ("procedural-val-v2-90", "transfer-real-val-150"))
              + f" | {_ci(a['overall'])} | {hard['overall']['sr']['mean']:.3f} ({hard['overall']['episodes']}) |")


def main() -> int:
    bench = json.loads((REPO / "manifests/benchmarks/test-v2.json").read_text())
    real = {e["id"] for e in bench["episodes"] if not e["scene"].startswith("procedural")}
    for model, study in STUDIES.items():
        rounds_table(model, _rounds(study["run"]))
    for model, study in STUDIES.items():
        test_tables(model, study, real)
    for model, study in STUDIES.items():
        val_selection_table(model, study["val"], _rounds(study["run"]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
