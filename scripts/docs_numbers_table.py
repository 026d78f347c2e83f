"""The table of ``scripts/docs_numbers.py``: each documented number, the line it is on and the
stored file behind it. Sizes are MB = 10^6 bytes (the docs say so where they give one)."""

from __future__ import annotations

import glob
import json
from pathlib import Path

from docs_numbers import ROOT, J, Line, calc, dig, size

# ---------------------------------------------------------------- helpers: formats and lookups


def f3(v: float) -> str:
    return f"{v:.3f}"


def f2(v: float) -> str:
    return f"{v:.2f}"


def pct(v: float) -> str:
    """A fraction as a whole percentage (0.724 -> "72")."""
    return f"{100 * v:.0f}"


def thousands(v: int) -> str:
    return f"{v:,}"


def mb(v: int) -> str:
    """Bytes as MB = 10^6 bytes, one decimal."""
    return f"{v / 1e6:.1f}"


def result(folder: str, benchmark: str, model: str, **settings) -> str:
    """The one result file of ``model`` on ``benchmark`` in ``folder`` whose settings match (plain
    run by default: no goal control, no noise, history 64 or unset); an error names the folder."""
    defaults = {"goal_control": ("none", None), "noise_std": (0.0, None), "history": (64, None)}
    want = {k: (v,) for k, v in settings.items()}
    found = []
    for path in sorted(glob.glob(str(ROOT / folder / f"{benchmark}__{model}__*.json"))):
        if path.endswith(".trajectories.json"):
            continue
        s = json.loads(Path(path).read_text())["settings"]
        if all(s.get(k) in want.get(k, ok) for k, ok in {**defaults, **want}.items()):
            found.append(Path(path).relative_to(ROOT).as_posix())
    if len(found) != 1:
        raise LookupError(f"{folder}: {len(found)} result files of {model} on {benchmark} with {settings or 'plain'}")
    return found[0]


def sr_cells(res: str, groups=("easy", "medium", "hard", "overall")) -> tuple:
    """(mean, ci low, ci high) of SR per group, formatted as the tables write them: 0.760 [0.64, 0.88]."""
    out = []
    for g in groups:
        out += [(J(res, f"metrics.{g}.sr.mean"), f3), (J(res, f"metrics.{g}.sr.ci95.0"), f2),
                (J(res, f"metrics.{g}.sr.ci95.1"), f2)]
    return tuple(out)


def best_epoch(csv: str):
    """(1-based epoch, row) of the lowest val loss in a training CSV (the convention of
    docs/results.md: "best val loss (epoch)", epochs counted from 1)."""
    return (calc("1 + epoch of the lowest val_total", lambda rows: 1 + int(_best(rows)["epoch"]), csv),
            calc("lowest val_total", lambda rows: float(_best(rows)["val_total"]), csv))


def _best(rows: list[dict]) -> dict:
    return min(rows, key=lambda r: float(r["val_total"]))


# ---------------------------------------------------------------- docs/results.md: training table

STUDY = "docs/results/study-v2"
STUDY_MODELS = ("causal-ssm-rgb-pixnav", "rgb-pixnav", "rgbd-pixnav", "causal-ssm-rgbd-pixnav-gate",
                "causal-lstm-rgb-pixnav", "ssm-rgb-pixnav", "ssm-rgbd-pixnav", "causal-ssm-rgbd-pixnav",
                "causal-ssm-rgb-pixnav-nomamba")


def _cpu_hours(text: str) -> float:
    f = text.split()
    return (float(f[f.index("user") + 1]) + float(f[f.index("sys") + 1])) / 3600


def training_row(model: str) -> Line:
    train = f"{STUDY}/train/{model}"
    res = result(STUDY, "test-v2", model)
    epoch, loss = best_epoch(f"{train}/metrics.csv")
    return Line("docs/results.md", f"| {model} | {{}} M | {{}} h | {{}} / {{*}} | {{}} ({{}}) | {{}} | {{}} MB, sha256 `{{*}}`",
                ((J(res, "parameters", lambda n: n / 1e6), f3),
                 (calc("(user + sys) / 3600", _cpu_hours, f"{train}/cpu-time.txt"), f2),
                 (calc("epochs in the CSV", len, f"{train}/metrics.csv"), "d"),
                 (loss, f3), (epoch, "d"),
                 (calc("val_accuracy at the lowest val_total", lambda rows: float(_best(rows)["val_accuracy"]),
                       f"{train}/metrics.csv"), f3),
                 (size(f"checkpoints/study-v2/{model}.pt"), mb)))


def _gated_curve(i: int):
    return calc(f"val_total of epoch {i + 1}", lambda rows: float(rows[i]["val_total"]),
                f"{STUDY}/train/causal-ssm-rgbd-pixnav-gate/metrics.csv")


def _ungated_curve(i: int):
    return calc(f"val_total of epoch {i + 1}", lambda rows: float(rows[i]["val_total"]),
                f"{STUDY}/train/causal-ssm-rgbd-pixnav/metrics.csv")


RESULTS_MD = [training_row(m) for m in STUDY_MODELS] + [
    Line("docs/results.md", "all still improving at their fourth and last epoch (e.g. `causal-ssm-rgbd-pixnav` {} → {} →",
         ((_ungated_curve(1), f3), (_ungated_curve(2), f3))),
    Line("docs/results.md", "{}, the gated one {} → {}): the study's RGB-D budget",
         ((_ungated_curve(3), f3), (_gated_curve(2), f3), (_gated_curve(3), f3))),
]

# ---------------------------------------------------------------- docs/results.md: data

SPEC, DATA = "manifests/datasets/study-v2.json", "docs/numbers/study-v2-data.json"


def split_episodes(name: str):
    return calc(f"episodes of split {name}", lambda d: next(s["episodes"] for s in d["splits"] if s["split"] == name),
                SPEC)


def shards(spec: dict, data: dict) -> int:
    per = data["episodes_per_shard"]
    return sum(-(-s["episodes"] // per) for s in spec["splits"])


RESULTS_MD += [
    Line("docs/results.md", "{} + {} + {} episodes in {} shards, {} GB; {} min for the train split, {} min each for val",
         ((split_episodes("train"), thousands), (split_episodes("val"), thousands), (split_episodes("test"), thousands),
          (calc("sum of ceil(episodes / episodes_per_shard) over the splits", shards, SPEC, DATA), "d"),
          (J(DATA, "original.size_gb"), ".1f"), (J(DATA, "original.minutes.train"), "d"),
          (J(DATA, "original.minutes.val"), "d"))),
    Line("docs/results.md", "same spec by today's generator on a quiet machine ({} min for the train split, {} min each for",
         ((J(DATA, "regeneration.minutes.train"), ".1f"), (J(DATA, "regeneration.minutes.val"), ".1f"))),
    Line("docs/results.md", "val and test, 2 workers; manifest sha256 `{*}…`): the same {} episodes in other PNG bytes.",
         ((calc("sum of the splits' episodes", lambda d: sum(s["episodes"] for s in d["splits"]), SPEC), thousands),)),
]

# ---------------------------------------------------------------- docs/procedural.md: transfer

TRANSFER = "docs/results/transfer"
#: the result files of the transfer study by (what was trained or run, benchmark)
TRANSFER_FILES = {
    ("v3", "procedural"): "transfer-procedural-v3-150__causal-ssm-rgb-pixnav__20261224T003137Z__d30cb7fc.json",
    ("v3", "real"): "transfer-real-val-150__causal-ssm-rgb-pixnav__20261224T003225Z__6e7390e6.json",
    ("v2", "procedural"): "transfer-procedural-v2-150__causal-ssm-rgb-pixnav__20261215T205900Z__7b66101e.json",
    ("v2", "real"): "transfer-real-val-150__causal-ssm-rgb-pixnav__20261215T210014Z__d8c27d15.json",
    ("v1", "procedural"): "transfer-procedural-v1-150__causal-ssm-rgb-pixnav__20261215T211908Z__ecbafd04.json",
    ("v1", "real"): "transfer-real-val-150__causal-ssm-rgb-pixnav__20261215T211956Z__10f6ef48.json",
    ("fs-v3", "procedural"): "transfer-procedural-v3-150__forward-stop__20261224T003110Z__7b2fb106.json",
    ("fs-v2", "procedural"): "transfer-procedural-v2-150__forward-stop__20261215T205808Z__e38cbcf4.json",
    ("fs", "real"): "transfer-real-val-150__forward-stop__20261215T205914Z__a3e58ba3.json",
}


def tf(run: str, bench: str) -> str:
    return f"{TRANSFER}/{TRANSFER_FILES[(run, bench)]}"


def transfer_row(label: str, run: str, bench: str, bold_overall: bool = False, k: bool = False) -> Line:
    """A row of the transfer table: ``label`` is its first three cells (``{}`` for forward-stop's k)."""
    res = tf(run, bench)
    values = (((J(res, "settings.k"), "d"),) if k else ()) + sr_cells(res)
    overall = " **{}** [{}, {}] |" if bold_overall else " {} [{}, {}] |"
    return Line("docs/procedural.md", label + " {} [{}, {}] |" * 3 + overall, values)


def transfer_train(version: str) -> tuple:
    """(best epoch, its val loss, seconds of the last epoch) of a transfer run's training CSV."""
    csv = f"{TRANSFER}/train-{version}/metrics.csv"
    epoch, loss = best_epoch(csv)
    return epoch, loss, calc("time_s of the last epoch", lambda rows: float(rows[-1]["time_s"]), csv)


_V3, _V2, _V1 = transfer_train("v3"), transfer_train("v2"), transfer_train("v1")

PROCEDURAL_MD = [
    transfer_row("| procedural v3 only | 16 held-out v3 apartments | causal-ssm-rgb-pixnav |", "v3", "procedural"),
    transfer_row("| — | 16 held-out v3 apartments | forward-stop (best k = {}) |", "fs-v3", "procedural", k=True),
    transfer_row("| procedural v3 only | real val: fireplace room + bookstore | causal-ssm-rgb-pixnav |", "v3", "real",
                 bold_overall=True),
    transfer_row("| procedural v2 only | 16 held-out v2 apartments | causal-ssm-rgb-pixnav |", "v2", "procedural"),
    transfer_row("| — | 16 held-out v2 apartments | forward-stop (best k = {}) |", "fs-v2", "procedural", k=True),
    transfer_row("| procedural v2 only | real val: fireplace room + bookstore | causal-ssm-rgb-pixnav |", "v2", "real"),
    transfer_row("| — | real val | forward-stop (best k = {}) |", "fs", "real", k=True),
    Line("docs/procedural.md", "episodes of `procedural-v3:48:0`, 5 epochs at `cpu-small`, {} s wall on",
         ((_V3[2], lambda v: thousands(round(v))),)),
    Line("docs/procedural.md", "one thread (the other core free most of the time); best val loss at epoch {} ({}). v2:",
         ((_V3[0], "d"), (_V3[1], f3))),
    Line("docs/procedural.md", "{} s on a shared machine, best at epoch {} ({}).",
         ((_V2[2], lambda v: thousands(round(v))), (_V2[0], "d"), (_V2[1], f3))),
    Line("docs/procedural.md", "3,000 episodes, same budget; v1: {} s, best val at epoch {}):",
         ((_V1[2], lambda v: thousands(round(v))), (_V1[0], "d"))),
    Line("docs/procedural.md", "({} MB); the v2 one stays",
         ((size("checkpoints/causal-ssm-rgb-pixnav-procedural.pt"), mb),)),
]


def sr(res: str, group: str = "overall"):
    return J(res, f"metrics.{group}.sr.mean")


def signed(v: float) -> str:
    return f"{v:+.3f}"


def diff(a: str, b: str, group: str = "overall"):
    """SR of result a less SR of result b (the mean of the paired differences: same episodes)."""
    return calc(f"metrics.{group}.sr.mean of the first less the second", lambda x, y:
                dig(x, f"metrics.{group}.sr.mean") - dig(y, f"metrics.{group}.sr.mean"), a, b)


def ratio(a: str, b: str):
    return calc("overall SR of the first over the second", lambda x, y:
                dig(x, "metrics.overall.sr.mean") / dig(y, "metrics.overall.sr.mean"), a, b)


def before_after(version: str, cells: str) -> Line:
    """A row of the before / after table: held-out SR [CI], real val SR [CI], their ratio, the gain
    over forward-stop on the real val scenes."""
    own, real, fs = tf(version, "procedural"), tf(version, "real"), tf("fs", "real")
    return Line("docs/procedural.md", f"| {version} apartments | " + cells,
                ((sr(own), f3), (J(own, "metrics.overall.sr.ci95.0"), f2), (J(own, "metrics.overall.sr.ci95.1"), f2),
                 (sr(real), f3), (J(real, "metrics.overall.sr.ci95.0"), f2), (J(real, "metrics.overall.sr.ci95.1"), f2),
                 (ratio(real, own), f2), (diff(real, fs), signed)))


HOMES_BENCH = "manifests/benchmarks/test-homes-150.json"
HOMES = "docs/results/transfer-test"
HOME_SCENES = ("aws_small_house_nodoors.glb", "tb3_house.glb", "pal_home.glb")


def home_sr(res: str, scene: str):
    def f(result: dict, bench: dict) -> float:
        where = {e["id"]: e["scene"] for e in bench["episodes"]}
        ok = [e["success"] for e in result["episodes"] if where[e["episode_id"]] == scene]
        return sum(ok) / len(ok)
    return calc(f"success rate of the episodes in {scene}", f, res, HOMES_BENCH)


def homes_row(label: str, file: str, bold: bool = False) -> Line:
    res = f"{HOMES}/{file}"
    overall = "**{}** [{}, {}]" if bold else "{} [{}, {}]"
    k = ((J(res, "settings.k"), "d"),) if "{}" in label else ()
    return Line("docs/procedural.md", f"| {label} | {overall} | {{}} | {{}} | {{}} |",
                k + ((sr(res), f3), (J(res, "metrics.overall.sr.ci95.0"), f2), (J(res, "metrics.overall.sr.ci95.1"), f2))
                + tuple((home_sr(res, h), f2) for h in HOME_SCENES))


HOMES_V3 = "test-homes-150__causal-ssm-rgb-pixnav__20261224T003806Z__9afdeaa2.json"
HOMES_V2 = "test-homes-150__causal-ssm-rgb-pixnav__20261215T210304Z__4a8b2d75.json"
HOMES_FS = "test-homes-150__forward-stop__20261215T210323Z__9673fa2c.json"

PROCEDURAL_MD += [
    Line("docs/procedural.md", "- **Real / procedural SR, v3: {} / {} = {}** (v2: {} / {} = {}; the issue asks ≥ 0.7).",
         ((sr(tf("v3", "real")), f3), (sr(tf("v3", "procedural")), f3), (ratio(tf("v3", "real"), tf("v3", "procedural")), f2),
          (sr(tf("v2", "real")), f3), (sr(tf("v2", "procedural")), f3),
          (ratio(tf("v2", "real"), tf("v2", "procedural")), f2))),
    before_after("v1", "{} [{}, {}] | {} [{}, {}] | {} | {}, p = {*} |"),
    before_after("v2", "{} [{}, {}] | {} [{}, {}] | **{}** | {}, p = {*} |"),
    before_after("v3", "{} [{}, {}] | **{}** [{}, {}] | **{}** | **{}, p = {*}** |"),
    Line("docs/procedural.md", "v3's apartments: forward-stop {} on their easy goals against {} in v2's, {} against {}",
         ((sr(tf("fs-v3", "procedural"), "easy"), f2), (sr(tf("fs-v2", "procedural"), "easy"), f2),
          (sr(tf("fs-v3", "procedural"), "medium"), f2), (sr(tf("fs-v2", "procedural"), "medium"), f2))),
    homes_row("causal-ssm-rgb-pixnav, **procedural v3 only** (the final checkpoint, run once)", HOMES_V3, bold=True),
    homes_row("causal-ssm-rgb-pixnav, **procedural v2 only** (the previous final checkpoint)", HOMES_V2, bold=True),
    homes_row("causal-ssm-rgbd-pixnav-gate, shipped (v1 apartments + 2 real scenes)",
              "test-homes-150__causal-ssm-rgbd-pixnav-gate__20261215T210514Z__290a0a6b.json"),
    homes_row("forward-stop (best k = {})", HOMES_FS),
    homes_row("causal-ssm-rgb-pixnav, shipped", "test-homes-150__causal-ssm-rgb-pixnav__20261215T210608Z__314b45f5.json"),
    homes_row("rgb-pixnav, shipped", "test-homes-150__rgb-pixnav__20261215T210817Z__b7e3aa8f.json"),
    homes_row("forward", "test-homes-150__forward__20261215T210343Z__13cdc7e3.json"),
]

README_TRANSFER = [
    Line("README.md", "`benchmarks/appearance.py`) it reaches SR {} [{}, {}] on the real val scenes",
         ((sr(tf("v3", "real")), f3), (J(tf("v3", "real"), "metrics.overall.sr.ci95.0"), f2),
          (J(tf("v3", "real"), "metrics.overall.sr.ci95.1"), f2))),
    Line("README.md", "against {} on held-out apartments, beating forward-stop there by {}",
         ((sr(tf("v3", "procedural")), f3), (diff(tf("v3", "real"), tf("fs", "real")), signed))),
    Line("README.md", "(McNemar p = {*}), and {} [{}, {}] in the three real test homes against",
         ((sr(f"{HOMES}/{HOMES_V3}"), f3), (J(f"{HOMES}/{HOMES_V3}", "metrics.overall.sr.ci95.0"), f2),
          (J(f"{HOMES}/{HOMES_V3}", "metrics.overall.sr.ci95.1"), f2))),
    Line("README.md", "{} for forward-stop's best k (p = {*}); it ships as", ((sr(f"{HOMES}/{HOMES_FS}"), f3),)),
    Line("README.md", "same recipe scored {} and {} (`checkpoints/causal-ssm-rgb-pixnav-procedural-v2.pt`):",
         ((sr(tf("v2", "real")), f3), (sr(f"{HOMES}/{HOMES_V2}"), f3))),
]

# ---------------------------------------------------------------- README: the built-in agents

BUILTIN = "docs/results/builtin"


def builtin_row(agent: str) -> Line:
    res = result(BUILTIN, "procedural-val-v2-90", agent)
    label = "forward-stop (best k = {})" if agent == "forward-stop" else agent
    k = ((J(res, "settings.k"), "d"),) if agent == "forward-stop" else ()
    cells = tuple(v for g in ("easy", "medium", "hard", "overall")
                  for v in ((J(res, f"metrics.{g}.sr.mean"), f3), (J(res, f"metrics.{g}.spl.mean"), f3)))
    return Line("README.md", f"| {label} |" + " {} / {} |" * 4, k + cells)


_ORACLE = result(BUILTIN, "procedural-val-v2-90", "oracle")

README_BUILTIN = [builtin_row(a) for a in ("oracle", "random", "forward", "stop", "forward-stop")] + [
    Line("README.md", "The built-in agents on the default benchmark, `procedural-val-v2-90` ({} episodes per",
         ((J(_ORACLE, "metrics.easy.episodes"), "d"),)),
    Line("README.md", "and its SPL is 1 (Soft SPL {}, mean distance to goal {} m).",
         ((J(_ORACLE, "metrics.overall.soft_spl.mean"), f3), (J(_ORACLE, "metrics.overall.dtg.mean"), f2))),
]

# ---------------------------------------------------------------- README: the quick-start audit

AUDIT = "docs/numbers/quickstart-audit.json"
QS = "splits.train"
DIFFS = ("easy", "medium", "hard")


def audit(path: str, fmt) -> tuple:
    return J(AUDIT, f"{QS}.{path}"), fmt


def surface_range(kind: str) -> tuple:
    """(lowest, highest) share of goals on ``kind`` over the difficulties, as whole percentages."""
    def share(d: dict) -> list[float]:
        return [g["goal_surface"][kind] / g["episodes"] for g in (dig(d, f"{QS}.by_difficulty.{x}") for x in DIFFS)]
    return ((calc(f"min over difficulties of goal_surface.{kind} / episodes", lambda d: min(share(d)), AUDIT), pct),
            (calc(f"max over difficulties of goal_surface.{kind} / episodes", lambda d: max(share(d)), AUDIT), pct))


def visible(i: int) -> tuple:
    return audit(f"all.visibility.fraction.{i}", pct)


def visible_range(bins: range) -> tuple:
    def frac(d, agg):
        return agg(dig(d, f"{QS}.all.visibility.fraction")[i] for i in bins)
    return ((calc("min of visibility.fraction over 2-8 m", lambda d: frac(d, min), AUDIT), pct),
            (calc("max of visibility.fraction over 2-8 m", lambda d: frac(d, max), AUDIT), pct))


def no_collision(d: dict) -> float:
    t = dig(d, QS)
    return t["all"]["collisions"]["histogram"]["0"] / t["episodes"]


README_AUDIT = [
    Line("README.md", "{} episodes ({} per difficulty) in {} apartments of `procedural:64:0`, {} steps,",
         (audit("episodes", "d"), audit("by_difficulty.easy.episodes", "d"), (J(AUDIT, f"{QS}.scenes", len), "d"),
          audit("steps", thousands))),
    Line("README.md", "{} attempts ({} rejected as outside the bins still short: the plain rule's price).",
         (audit("attempts", thousands), audit("rejections.outside_difficulty_bins", thousands))),
    Line("README.md", "Oracle success {} % in every difficulty",
         ((calc("min over difficulties of oracle_success",
                lambda d: min(dig(d, f"{QS}.by_difficulty.{x}.oracle_success") for x in DIFFS), AUDIT), pct),)),
    Line("README.md", "57.14 %); mean l {} / {} / {} m, mean steps {} / {} / {}; goals on walls",
         tuple(audit(f"by_difficulty.{x}.geodesic.mean", f2) for x in DIFFS)
         + tuple(audit(f"by_difficulty.{x}.episode_steps.mean", ".1f") for x in DIFFS)),
    Line("README.md", "{}–{} % of the time (PixNav's rule", surface_range("wall")),
    Line("README.md", "floor), on the floor {}–{} %. Goal visible on {} % of the steps within 1 m",
         surface_range("floor") + (visible(0),)),
    Line("README.md", "below the image as the agent arrives), {} % at 1–2 m, {}–{} % from 2 to 8 m.",
         (visible(1),) + visible_range(range(2, 5))),
    Line("README.md", "{} % forward, {} % left, {} % right, {} % stop; {} % of episodes without a collision.",
         (audit("all.actions.fraction.move_forward", pct), audit("all.actions.fraction.turn_left", pct),
          audit("all.actions.fraction.turn_right", pct), audit("all.actions.fraction.stop", pct),
          (calc("collisions.histogram.0 / episodes", no_collision, AUDIT), pct))),
    Line("README.md", "`--recheck {}`: the independent ray cast agrees on {} of the {} steps.",
         ((J(AUDIT, "recheck.steps"), "d"), (J(AUDIT, "recheck.agree"), thousands),
          (J(AUDIT, "recheck.steps"), thousands))),
]

TABLE = RESULTS_MD + PROCEDURAL_MD + README_AUDIT + README_TRANSFER + README_BUILTIN
