"""The data curve of issue 24: test-v2 SR per difficulty of causal-ssm-rgb-pixnav trained by BC on
1,500, 4,500 and 13,500 train episodes, with the DAgger model marked at the episodes it trained on.

    .venv/bin/python scripts/data_curve_plot.py [--out docs/results-data-curve.png] [--json]

Points are read from result files (a size whose result is missing is left out and named on stderr):
BC 1,500 and 13,500 from ``docs/results/data-curve/``, BC 4,500 from study v2's shipped plain run,
DAgger from ``docs/results/dagger/dagger/`` (its x is the original 4,500 plus the episodes of every
round up to the one whose weights it is, the lowest val loss, from the run's ``rounds.csv`` in
``docs/results/dagger/causal-ssm-rgb-pixnav/``)."""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
MODEL = "causal-ssm-rgb-pixnav"
GROUPS = ("easy", "medium", "hard", "overall")
#: train episodes -> (folder, checkpoint file name the result must name)
BC_POINTS = {1500: ("docs/results/data-curve", "causal-ssm-rgb-pixnav-1k5.pt"),
             4500: ("docs/results/study-v2", "checkpoints/study-v2/causal-ssm-rgb-pixnav.pt"),
             13500: ("docs/results/data-curve", "causal-ssm-rgb-pixnav-13k5.pt")}
DAGGER_DIR = "docs/results/dagger/dagger"
DAGGER_ROUNDS = "docs/results/dagger/causal-ssm-rgb-pixnav/rounds.csv"


def plain_result(folder: Path, model: str, checkpoint_suffix: str | None) -> dict | None:
    """The newest plain test-v2 result of ``model`` in ``folder`` (no goal control, noise, other
    history or rule: ``leaderboard.is_control``) whose checkpoint ends with ``checkpoint_suffix``."""
    from pixnav_bench.leaderboard import is_control

    found = []
    for p in sorted(folder.glob(f"test-v2__{model}__*.json")):
        if p.name.endswith(".trajectories.json.gz"):
            continue
        r = json.loads(p.read_text())
        if is_control(r.get("settings", {})):
            continue
        if checkpoint_suffix and not str(r.get("checkpoint", "")).endswith(checkpoint_suffix):
            continue
        found.append(r)
    return found[-1] if found else None


def _row(r: dict) -> dict:
    m = r["metrics"]
    return {g: {"sr": m[g]["sr"]["mean"], "ci95": m[g]["sr"]["ci95"]} for g in GROUPS}


def collect(repo: Path = REPO) -> dict:
    """{"bc": {episodes: row}, "dagger": {"episodes": n, **row} or None, "missing": [...]}"""
    out: dict = {"bc": {}, "dagger": None, "missing": []}
    for n, (folder, ckpt) in BC_POINTS.items():
        r = plain_result(repo / folder, MODEL, ckpt)
        if r is None:
            out["missing"].append(f"BC {n}: no plain test-v2 result in {folder}")
        else:
            out["bc"][n] = _row(r)
    r = plain_result(repo / DAGGER_DIR, MODEL, None)
    if r is None:
        out["missing"].append(f"DAgger: no plain test-v2 result in {DAGGER_DIR}")
    else:
        rounds = repo / DAGGER_ROUNDS
        rows = list(csv.DictReader(rounds.open())) if rounds.is_file() else []
        # the weights are those of the round with the lowest val loss: they saw its rounds' episodes
        best = min(range(len(rows)), key=lambda i: float(rows[i]["val_total"])) if rows else -1
        extra = sum(int(row["episodes"]) for row in rows[:best + 1])
        out["dagger"] = {"episodes": 4500 + extra, **_row(r)}
    return out


def plot(data: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(13, 3.4), sharey=True)
    xs = sorted(data["bc"])
    for ax, g in zip(axes, GROUPS):
        ys = [data["bc"][n][g]["sr"] for n in xs]
        lo = [data["bc"][n][g]["sr"] - data["bc"][n][g]["ci95"][0] for n in xs]
        hi = [data["bc"][n][g]["ci95"][1] - data["bc"][n][g]["sr"] for n in xs]
        ax.errorbar(xs, ys, yerr=[lo, hi], marker="o", capsize=3, label="BC")
        if data["dagger"]:
            d = data["dagger"]
            err = [[d[g]["sr"] - d[g]["ci95"][0]], [d[g]["ci95"][1] - d[g]["sr"]]]
            ax.errorbar([d["episodes"]], [d[g]["sr"]], yerr=err, marker="*", markersize=12, color="C3", capsize=3,
                        linestyle="none", label="DAgger (4,500 + its rounds)")
        ax.set_xscale("log")
        ax.minorticks_off()
        ax.set_xlim(1100, 25000)
        ax.set_xticks([1500, 4500, 13500], ["1.5k", "4.5k", "13.5k"])
        ax.set_title(f"{g} SR")
        ax.set_xlabel("train episodes")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("SR on test-v2 [95% CI]")
    axes[0].legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=REPO / "docs" / "results-data-curve.png", help="PNG to write")
    ap.add_argument("--json", action="store_true", help="print the points as JSON on stdout")
    args = ap.parse_args(argv)
    data = collect()
    for m in data["missing"]:
        print(f"data_curve_plot: {m}", file=sys.stderr)
    if not data["bc"]:
        print("data_curve_plot: error: no BC point found", file=sys.stderr)
        return 1
    plot(data, args.out)
    print(f"wrote {args.out}", file=sys.stderr)
    if args.json:
        print(json.dumps(data, sort_keys=True))
    else:
        for n, row in sorted(data["bc"].items()):
            print(f"BC {n:>6}: " + "  ".join(f"{g} {row[g]['sr']:.3f}" for g in GROUPS))
        if data["dagger"]:
            d = data["dagger"]
            print(f"DAgger {d['episodes']:>6}: " + "  ".join(f"{g} {d[g]['sr']:.3f}" for g in GROUPS))
    return 0


if __name__ == "__main__":
    sys.exit(main())
