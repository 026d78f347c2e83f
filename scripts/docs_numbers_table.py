"""The table of ``scripts/docs_numbers.py``: each documented number, the line it is on and the
stored file behind it. Sizes are MB = 10^6 bytes (the docs say so where they give one)."""

from __future__ import annotations

import functools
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


@functools.cache
def _settings(path: str) -> dict:
    return json.loads(Path(path).read_text())["settings"]


def result(folder: str, benchmark: str, model: str, **settings) -> str:
    """The one result file of ``model`` on ``benchmark`` in ``folder`` whose settings match (plain
    run by default: no goal control, no noise, history 64 or unset); an error names the folder."""
    defaults = {"goal_control": ("none", None), "noise_std": (0.0, None), "history": (64, None)}
    want = {k: (v,) for k, v in settings.items()}
    found = []
    for path in sorted(glob.glob(str(ROOT / folder / f"{benchmark}__{model}__*.json"))):
        s = _settings(path)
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
    """Sources of (the epoch, counted from 1, and the value) of the lowest val loss in a training
    CSV: the convention of docs/results.md's "best val loss (epoch)" (the CSV counts from 0)."""
    return (calc("1 + epoch of the lowest val_total", lambda rows: 1 + int(_best(rows)["epoch"]), csv),
            calc("lowest val_total", lambda rows: float(_best(rows)["val_total"]), csv))


def _best(rows: list[dict]) -> dict:
    return min(rows, key=lambda r: float(r["val_total"]))


# ---------------------------------------------------------------- docs/results.md: training table

STUDY = "docs/results/study-v2"
TEST_V2 = "manifests/benchmarks/test-v2.json"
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


def _cpu_range(agg):
    files = [f"{STUDY}/train/{m}/cpu-time.txt" for m in STUDY_MODELS]
    return calc(f"{agg.__name__} over the nine of (user + sys) / 3600", lambda *t: agg(map(_cpu_hours, t)), *files), f2


def _val_loss(model: str):
    return best_epoch(f"{STUDY}/train/{model}/metrics.csv")[1], f3


RESULTS_MD = [training_row(m) for m in STUDY_MODELS] + [
    Line("docs/results.md", "Every run is well inside the 2 CPU-hour budget ({}–{} h).", (_cpu_range(min), _cpu_range(max))),
    Line("docs/results.md", "for the causal SSMs with the lowest val loss (`causal-ssm-rgbd-pixnav`, {},",
         (_val_loss("causal-ssm-rgbd-pixnav"),)),
    Line("docs/results.md", "`causal-ssm-rgbd-pixnav` ({}), ahead of the gated one ({}) it replaced",
         (_val_loss("causal-ssm-rgbd-pixnav"), _val_loss("causal-ssm-rgbd-pixnav-gate"))),
    Line("docs/results.md", "loss, `causal-ssm-rgbd-pixnav` ({}) and `causal-ssm-rgbd-pixnav-gate` ({}). Gaussian noise",
         (_val_loss("causal-ssm-rgbd-pixnav"), _val_loss("causal-ssm-rgbd-pixnav-gate"))),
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
    """+0.227, −0.047 (the docs' minus sign)."""
    return f"{v:+.3f}".replace("-", "−")


def signed2(v: float) -> str:
    return f"{v:+.2f}".replace("-", "−")


def discordant(a: str, b: str, which: int):
    """Episodes solved by the first result only (which=0) or by the second only (which=1)."""
    def f(x: dict, y: dict) -> int:
        ok_y = {e["episode_id"]: e["success"] for e in y["episodes"]}
        pairs = [(e["success"], ok_y[e["episode_id"]]) for e in x["episodes"]]
        return sum(1 for p, q in pairs if (p and not q if which == 0 else q and not p))
    return calc(f"episodes solved by {'the first' if which == 0 else 'the second'} only", f, a, b)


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
    Line("docs/procedural.md", "paired (`pixnav-bench compare`): v3 ΔSR {}", ((diff(tf("v3", "real"), tf("fs", "real")), signed),)),
    Line("docs/procedural.md", "[{*}], {} episodes solved by the policy alone against {} by forward-stop alone,",
         ((discordant(tf("v3", "real"), tf("fs", "real"), 0), "d"), (discordant(tf("v3", "real"), tf("fs", "real"), 1), "d"))),
    Line("docs/procedural.md", "strong baseline). v2: {} [{*}],", ((diff(tf("v2", "real"), tf("fs", "real")), signed),)),
    Line("docs/procedural.md", "{} vs {}, p = 4 × 10⁻⁴.",
         ((discordant(tf("v2", "real"), tf("fs", "real"), 0), "d"), (discordant(tf("v2", "real"), tf("fs", "real"), 1), "d"))),
    Line("docs/procedural.md", "on the real val scenes**, paired: ΔSR {} [{*}], {} vs {}",
         ((diff(tf("v3", "real"), tf("v2", "real")), signed),
          (discordant(tf("v3", "real"), tf("v2", "real"), 0), "d"), (discordant(tf("v3", "real"), tf("v2", "real"), 1), "d"))),
    Line("docs/procedural.md", "higher on every difficulty ({} / {} / {})",
         tuple((diff(tf("v3", "real"), tf("v2", "real"), g), signed2) for g in ("easy", "medium", "hard"))),
    Line("docs/procedural.md", "against forward-stop: ΔSR {} [{*}], {} vs {} discordant",
         ((diff(f"{HOMES}/{HOMES_V3}", f"{HOMES}/{HOMES_FS}"), signed),
          (discordant(f"{HOMES}/{HOMES_V3}", f"{HOMES}/{HOMES_FS}", 0), "d"),
          (discordant(f"{HOMES}/{HOMES_V3}", f"{HOMES}/{HOMES_FS}", 1), "d"))),
    Line("docs/procedural.md", "Against the v2 checkpoint: {} [{*}], {} vs {}, p",
         ((diff(f"{HOMES}/{HOMES_V3}", f"{HOMES}/{HOMES_V2}"), signed),
          (discordant(f"{HOMES}/{HOMES_V3}", f"{HOMES}/{HOMES_V2}", 0), "d"),
          (discordant(f"{HOMES}/{HOMES_V3}", f"{HOMES}/{HOMES_V2}", 1), "d"))),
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
    Line("README.md", "exactly {}. These are `pixnav-dataset/2` and `/3` datasets",
         ((J(result(BUILTIN, "procedural-val-v2-90", "stop"), "metrics.overall.soft_spl.mean"), "g"),)),
    Line("README.md", "and its SPL is 1 (Soft SPL {}, mean distance to goal {} m).",
         ((J(_ORACLE, "metrics.overall.soft_spl.mean"), f3), (J(_ORACLE, "metrics.overall.dtg.mean"), f2))),
]

# ---------------------------------------------------------------- docs/results.md: test-v2 tables

GOALS = ("none", "same-scene-shuffle", "cross-scene-shuffle")
BUILTINS = ("oracle", "random", "forward", "stop", "forward-stop")


def _real_ids(bench: dict) -> set:
    return {e["id"] for e in bench["episodes"] if not e["scene"].startswith("procedural")}


def real_sr_of(res: str):
    """SR over the result's episodes in real scenes (test-v2's scene of each episode id)."""
    def f(doc: dict, bench: dict) -> float:
        ok = [e["success"] for e in doc["episodes"] if e["episode_id"] in _real_ids(bench)]
        return sum(ok) / len(ok)
    return calc("success rate of the episodes in real scenes", f, res, TEST_V2)


def _study_file(model: str, goal: str) -> str:
    return result(STUDY, "test-v2", model, goal_control=goal)


def leaderboard_row(model: str, goal: str) -> Line:
    res = _study_file(model, goal)
    settings = {"none": "-"}.get(goal, goal) if model != "forward-stop" else "k {}"
    k = ((J(res, "settings.k"), "d"),) if model == "forward-stop" else ()
    params = (((J(res, "parameters", lambda n: n / 1e6), f3),) if model not in BUILTINS else ())
    tail = " {} M |" if params else " - |"
    cells = ((J(res, "metrics.overall.sr.mean"), f3), (J(res, "metrics.overall.sr.ci95.0"), f3),
             (J(res, "metrics.overall.sr.ci95.1"), f3), (J(res, "metrics.overall.spl.mean"), f3)) + tuple(
        (J(res, f"metrics.{g}.sr.mean"), f3) for g in ("easy", "medium", "hard"))
    return Line("docs/results.md", f"| {{*}} | {model} | {settings} | {{}} [{{}}, {{}}] | {{}} | {{}} | {{}} | {{}} | "
                f"{{*}} |{tail}", k + cells + params)


def sr_table_row(model: str, goal: str) -> Line:
    res = _study_file(model, goal)
    label = "forward-stop (k = {})" if model == "forward-stop" else model
    k = ((J(res, "settings.k"), "d"),) if model == "forward-stop" else ()
    n_real = calc("episodes of test-v2 in real scenes", lambda b: len(_real_ids(b)), TEST_V2)
    return Line("docs/results.md", f"| {label} | {goal} |" + " {} [{}, {}] |" * 4 + " {} [{*}] (n = {}) |",
                k + sr_cells(res) + ((real_sr_of(res), f3), (n_real, "d")))


def sweep_row(model: str, label: str, **settings) -> Line:
    """A row of Table 5 (noise) or 6 (history): SR [CI] per difficulty and overall."""
    res = result(STUDY, "test-v2", model, **settings)
    return Line("docs/results.md", f"| {model} | {label} |" + " {} [{}, {}] |" * 4, sr_cells(res))


SWEPT = ("causal-ssm-rgbd-pixnav", "causal-ssm-rgbd-pixnav-gate", "rgb-pixnav")
SWEEP_ROWS = ([sweep_row(m, "0 (plain run)") for m in SWEPT]
              + [sweep_row(m, f"{s:g}", noise_std=s) for m in SWEPT for s in (0.02, 0.03, 0.04, 0.05)]
              + [sweep_row(m, f"{k}", history=k) for m in SWEPT for k in (4, 8, 16, 32)]
              + [sweep_row(m, "64 (plain run)") for m in SWEPT])

_BOARD = [(m, "none") for m in BUILTINS] + [(m, g) for m in STUDY_MODELS for g in GOALS]
RESULTS_MD += [leaderboard_row(m, g) for m, g in _BOARD] + [sr_table_row(m, g) for m, g in _BOARD] + SWEEP_ROWS

# ---------------------------------------------------------------- docs/procedural.md: appearance

APPEARANCE = "docs/numbers/bench/appearance.json"
APPEARANCE_ROWS = (("rgb (colour histogram)", "rgb"), ("saturation", "saturation"), ("value (brightness)", "value"),
                   ("gradient magnitude", "gradient"), ("edge density", "edges"), ("near-uniform patches", "uniform"),
                   ("depth", "depth"))


def _dist(version: str, stat: str):
    return J(APPEARANCE, f"figures.distance.{version}.{stat}")


def _ratio(version: str, stat: str):
    return calc(f"figures.distance.{version}.{stat} / figures.distance.v1.{stat}",
                lambda d: dig(d, f"figures.distance.{version}.{stat}") / dig(d, f"figures.distance.v1.{stat}"),
                APPEARANCE)


def f4(v: float) -> str:
    return f"{v:.4f}"


PROCEDURAL_MD += [
    Line("docs/procedural.md", f"| {label} | {{}} | {{}} | {{}} | {{}} | **{{}}** | {{}} | {{}} |",
         ((_dist("v1", stat), f4), (_dist("v2", stat), f4), (_dist("v3", stat), f4), (_ratio("v2", stat), f2),
          (_ratio("v3", stat), f2), (J(APPEARANCE, f"figures.floor.real.{stat}"), f4),
          (J(APPEARANCE, f"figures.floor.v3.{stat}"), f4)))
    for label, stat in APPEARANCE_ROWS
] + [
    Line("docs/procedural.md", "Edge density is the exception, and cannot be met as asked: v1's distance ({}) is",
         ((_dist("v1", "edges"), f4),)),
    Line("docs/procedural.md", "at the benchmark's own floor (two draws of the *real* scenes differ by {}), so half",
         ((J(APPEARANCE, "figures.floor.real.edges"), f4),)),
    Line("docs/procedural.md", "of it lies below what {} views can resolve. v3 cuts v2's edge distance by {} × (busy",
         ((J(APPEARANCE, "figures.views"), "d"),
          (calc("figures.distance.v2.edges / figures.distance.v3.edges",
                lambda d: dig(d, "figures.distance.v2.edges") / dig(d, "figures.distance.v3.edges"), APPEARANCE),
           ".1f"))),
    Line("docs/procedural.md", "the stored run (`--out docs/numbers/bench/appearance.json`) took {} s under a load average",
         ((J(APPEARANCE, "machine.seconds", round), "d"),)),
    Line("docs/procedural.md", "of {} on the shared 2-core machine; the distances do not depend on the load)",
         ((J(APPEARANCE, "machine.load_start.0"), ".0f"),)),
]

# ---------------------------------------------------------------- README: the speed table

REC, BENCH = "docs/numbers/speed-recorded.json", "docs/numbers/bench"
GIB = 2**30 / 1e9  # the stand-in's memory was printed in GiB labelled GB before issue 27


def rec(path: str, fmt, fn=lambda v: v) -> tuple:
    return J(REC, path, fn), fmt


def bench(name: str, path: str, fmt, fn=lambda v: v) -> tuple:
    return J(f"{BENCH}/{name}.json", f"figures.{path}", fn), fmt


def bench_calc(name: str, what: str, fn, fmt) -> tuple:
    return calc(what, lambda d: fn(d["figures"]), f"{BENCH}/{name}.json"), fmt


def _row(figs: dict, agent: str, workers: int = 1) -> dict:
    return next(r for r in figs["rows"] if r["agent"] == agent and r["workers"] == workers)


def _hm3d_workers(full: dict, closer: bool) -> float:
    peak, files = full["worker"]["VmHWM"], full["worker"]["RssFile"]
    return 32 * (peak - files) + files if closer else 32 * peak


def _scene_build(figs: dict, scene: str) -> float:
    return next(r["build_s"] for r in figs["scenes"] if r["scene"] == scene)


def _render_range(figs: dict, agg) -> float:
    return agg(r["ratio"] for r in figs["rows"] if r["batch"] == 8)


def _one_decimal(v: float) -> str:
    return f"{v:.1f}"


def _arrow(values: list, fmt) -> str:
    return " → ".join(fmt(v) for v in values)


def _onnx_recorded_ratio(preset: str) -> tuple:
    return calc(f"onnx_latency.{preset}: onnxruntime_ms / torch_ms",
                lambda d: d["onnx_latency"][preset]["onnxruntime_ms"] / d["onnx_latency"][preset]["torch_ms"], REC), f2


BENCH_RUNS = ("render", "generate", "loader", "projection", "models", "navmesh", "rollout", "hm3d_standin",
              "onnx_latency")


def _load_range(agg) -> tuple:
    files = [f"{BENCH}/{n}.json" for n in BENCH_RUNS]
    return calc(f"{agg.__name__} of the 1-minute load average at start and end over the re-runs",
                lambda *docs: agg(d["machine"][k][0] for d in docs for k in ("load_start", "load_end")),
                *files), ".0f"


SSM = "causal-ssm-rgb-pixnav"
NAV_SCENES = ("aws_hospital_partial.glb", "aws_small_house_nodoors.glb", "rendu_fireplace_room.glb")
README_SPEED = [
    Line("README.md", "machine under a load average of about {}–{} (other sessions and two trainings running): their",
         (_load_range(min), _load_range(max))),
    Line("README.md", "| RGB-D frame at 120 × 160 vs bare Open3D `cast_rays` (re-run: batches of 8, every scene) | "
         "{}–{} × | {}–{} × |",
         (rec("render.ratio_min", f2), rec("render.ratio_max", f2),
          bench_calc("render", "min of rows[batch 8].ratio", lambda f: _render_range(f, min), f2),
          bench_calc("render", "max of rows[batch 8].ratio", lambda f: _render_range(f, max), f2))),
    Line("README.md", "| generation vs the rendering it needs, all eight scenes {*} | {} × → {} × → {} ×; {} → {} → {} "
         "frames / s / core, {} → {} → {} episodes / s / core (goal ≤ 1.3 × and ≥ 250 frames / s: not met; ray casting "
         "alone is {} % of a shard, so Open3D's casts by themselves, start views included, bound it at ≈ {} recorded "
         "frames / s / core) | {} ×; {} frames / s / core, {} episodes / s / core; ray casting {} % of a shard "
         "(wall clock) |",
         tuple(rec(f"generate.gen_over_render.{i}", f2) for i in range(3))
         + tuple(rec(f"generate.frames_per_s.{i}", "d") for i in range(3))
         + tuple(rec(f"generate.episodes_per_s.{i}", _one_decimal) for i in range(3))
         + (rec("generate.ray_casting_share_percent", _one_decimal), rec("generate.cast_bound_frames_per_s", "d"),
            bench("generate", "scenes.all scenes.gen_over_render", f2),
            bench("generate", "scenes.all scenes.frames_per_s", ".0f"),
            bench("generate", "scenes.all scenes.episodes_per_s", _one_decimal),
            bench("generate", "stage_shares.all scenes.ray casting", _one_decimal, lambda v: 100 * v))),
    Line("README.md", "| loader: {*} | {} × / {} × ({} vs {} frames / s compact); compact {} × the float loader at 2 "
         "workers | {} × / {} × ({} vs {} frames / s compact); compact {} × the float loader |",
         (rec("loader.compact_2_over_0", f2), rec("loader.float_2_over_0", f2),
          rec("loader.compact_2_workers_frames_per_s", thousands), rec("loader.compact_0_workers_frames_per_s", thousands),
          rec("loader.compact_over_float_2_workers", f2),
          bench("loader", "compact_2_over_0", f2), bench("loader", "float_2_over_0", f2),
          bench("loader", "frames_per_s.compact 2 workers", thousands, round),
          bench("loader", "frames_per_s.compact 0 workers", thousands, round),
          bench("loader", "compact_over_float_2_workers", f2))),
    Line("README.md", "| projection: {*} | {}, {}, {} → {}, {}, {} after the projected hours became the shards' makespan "
         "over the workers; bytes {}, {}, {} (unchanged) | {}, {}, {}; bytes {}, {}, {} |",
         tuple(rec(f"projection.worker_s_ratio_before.{i}", f2) for i in range(3))
         + tuple(rec(f"projection.worker_s_ratio.{i}", f2) for i in range(3))
         + tuple(rec(f"projection.bytes_ratio.{i}", f3) for i in range(3))
         + tuple(bench("projection", f"cases.{i}.worker_s_ratio", f2) for i in range(3))
         + tuple(bench("projection", f"cases.{i}.bytes_ratio", f3) for i in range(3))),
    Line("README.md", "| causal SSM step vs the original's 64-frame re-run (paper size) | {} × faster; {} × faster than "
         "the cached transformer | {} ×; {} × |",
         (rec("models.causal_ssm_vs_rerun", "d"), rec("models.causal_ssm_vs_cached", _one_decimal),
          bench("models", f"runs.0.speedup_vs_rerun.{SSM}", ".0f"),
          bench("models", f"runs.0.speedup_vs_cached.{SSM}", _one_decimal))),
    Line("README.md", "| navmesh build, hospital / small house / fireplace room | {} s / {} s / {} s | {} s / {} s / {} s |",
         tuple(rec(f"navmesh.build_s.{Path(n).stem}", _one_decimal if n == NAV_SCENES[0] else f2) for n in NAV_SCENES)
         + tuple(bench_calc("navmesh", f"scenes[{n}].build_s", lambda f, n=n: _scene_build(f, n), f2)
                 for n in NAV_SCENES)),
    Line("README.md", "| oracle rollouts / rollouts of the trained cpu-small checkpoint {*} | {} / {} episodes / s ({} ×); "
         "rendering {} % of a model rollout | {} / {} episodes / s ({} ×); rendering {} % |",
         (rec("rollout.oracle_episodes_per_s", _one_decimal), rec("rollout.model_episodes_per_s", _one_decimal),
          rec("rollout.model_vs_oracle", f2), rec("rollout.render_share_of_model_rollout_percent", "d"),
          bench_calc("rollout", "rows[oracle, 1 worker].episodes_per_s",
                     lambda f: _row(f, "oracle")["episodes_per_s"], _one_decimal),
          bench_calc("rollout", f"rows[{SSM}, 1 worker].episodes_per_s",
                     lambda f: _row(f, SSM)["episodes_per_s"], _one_decimal),
          bench_calc("rollout", f"rows[{SSM}, 1 worker].vs_oracle", lambda f: _row(f, SSM)["vs_oracle"], f2),
          bench_calc("rollout", f"100 x rows[{SSM}, 1 worker].render_share_of_stepping",
                     lambda f: 100 * _row(f, SSM)["render_share_of_stepping"], ".0f"))),
    Line("README.md", "| HM3D-sized stand-in {*} | {} GB (was {} GB before the shading tables packed textures in place "
         "and workers returned freed memory) / {} s / ≈ {}–{} GB (printed as {}, {} and {}–{} \"GB\" that were GiB) | "
         "{} GB / {} s / ≈ {}–{} GB |",
         (rec("hm3d_standin.peak_rss_gib", f2, lambda v: v * GIB), rec("hm3d_standin.peak_rss_before_gib", f2,
                                                                        lambda v: v * GIB),
          rec("hm3d_standin.scene_load_cpu_s", _one_decimal),
          rec("hm3d_standin.workers_32_gib.0", ".0f", lambda v: v * GIB),
          rec("hm3d_standin.workers_32_gib.1", ".0f", lambda v: v * GIB),
          rec("hm3d_standin.peak_rss_gib", f2), rec("hm3d_standin.peak_rss_before_gib", f2),
          rec("hm3d_standin.workers_32_gib.0", "d"), rec("hm3d_standin.workers_32_gib.1", "d"),
          bench("hm3d_standin", "full.worker.VmHWM", f2),
          bench_calc("hm3d_standin", "full.mesh_cpu_s + full.simulator_cpu_s",
                     lambda f: f["full"]["mesh_cpu_s"] + f["full"]["simulator_cpu_s"], _one_decimal),
          bench_calc("hm3d_standin", "32 x (VmHWM - RssFile) + RssFile", lambda f: _hm3d_workers(f["full"], True),
                     ".0f"),
          bench_calc("hm3d_standin", "32 x VmHWM", lambda f: _hm3d_workers(f["full"], False), ".0f"))),
    Line("README.md", "| causal SSM streaming step, onnxruntime vs PyTorch (paper / cpu-small) | {} × / {} × the time "
         "({} vs {} ms; {} vs {} ms) | {} × / {} × ({} vs {} ms; {} vs {} ms) |",
         (_onnx_recorded_ratio("paper"), _onnx_recorded_ratio("cpu-small"),
          rec("onnx_latency.paper.onnxruntime_ms", _one_decimal), rec("onnx_latency.paper.torch_ms", _one_decimal),
          rec("onnx_latency.cpu-small.onnxruntime_ms", f2), rec("onnx_latency.cpu-small.torch_ms", f2),
          bench("onnx_latency", "rows.0.ratio", f2), bench("onnx_latency", "rows.1.ratio", f2),
          bench("onnx_latency", "rows.0.onnxruntime_median_ms", _one_decimal),
          bench("onnx_latency", "rows.0.torch_median_ms", _one_decimal),
          bench("onnx_latency", "rows.1.onnxruntime_median_ms", f2),
          bench("onnx_latency", "rows.1.torch_median_ms", f2))),
]

#: issue 29's end: the generation runs of this tree with raw RGB and with png (the default), each beside
#: the code before the round in one run
GEN_S11, GEN_S11_PNG = "generate-issue29-s11", "generate-issue29-s11-png"
GEN_S11_SCENES = (("rendu_fireplace_room.glb", "fireplace room"), ("aws_bookstore.glb", "bookstore"),
                  ("aws_small_house_nodoors.glb", "small house"), ("aws_hospital_partial.glb", "hospital"),
                  ("procedural-v2:1:0", "procedural"), ("pal_home.glb", "pal home"),
                  ("willow_garage_office.glb", "willow"), ("tb3_house.glb", "tb3 house"))


def _gen_scene(run: str, scene: str, version: str = "after", key: str = "gen_over_render", fmt=f2) -> tuple:
    """A figure of one scene (or "all scenes") of a --baseline run (scene ids have dots: no dotted path)."""
    return bench_calc(run, f"versions.{version}[{scene}].{key}", lambda f: f["versions"][version][scene][key], fmt)


def _gen_ratio(run: str, scene: str) -> tuple:
    return bench_calc(run, f"after / before frames_per_s of {scene}",
                      lambda f: f["versions"]["after"][scene]["frames_per_s"]
                      / f["versions"]["before"][scene]["frames_per_s"], f2)


def _gen_range(run: str, agg) -> tuple:
    return bench_calc(run, f"{agg.__name__} over scenes of versions.after.*.gen_over_render",
                      lambda f: agg(v["gen_over_render"] for k, v in f["versions"]["after"].items() if k != "all scenes"),
                      f2)


def _gen_row(run: str, lead: str) -> Line:
    """A README speed row of a --baseline run: all scenes before -> after, frames/s, the range and each scene."""
    return Line("README.md", lead + " {*} | {} × → {} ×; {} → {} frames / s / core ({} ×), {} × on tb3 house; per "
                "scene {}–{} × after (" + ", ".join(f"{name} {{}}" for _, name in GEN_S11_SCENES)
                + "). Goal ≤ 1.3 ×: not met (see below) | — |",
                (_gen_scene(run, "all scenes", "before"), _gen_scene(run, "all scenes"),
                 _gen_scene(run, "all scenes", "before", "frames_per_s", ".0f"),
                 _gen_scene(run, "all scenes", "after", "frames_per_s", ".0f"),
                 _gen_ratio(run, "all scenes"), _gen_ratio(run, "tb3_house.glb"), _gen_range(run, min), _gen_range(run, max),
                 *(_gen_scene(run, scene) for scene, _ in GEN_S11_SCENES)))


def _floor_range(agg, key: str) -> tuple:
    """min / max over the floor run's scenes of a codec's (encode + zstd + SHA-256) / rendering."""
    enc = "png_us" if key == "" else "raw_encode_us"
    return bench_calc("generate-floor-issue29-s11", f"{agg.__name__} over rows of ({key or 'png'} codec + zstd + SHA) / render",
                      lambda f: agg((r[enc] + r[f"{key}zstd_us"] + r[f"{key}sha256_us"]) / r["render_us"] for r in f["rows"]),
                      f2)


def _chunk_kb(agg, key: str) -> tuple:
    return bench_calc("generate-floor-issue29-s11", f"{agg.__name__} over rows of {key}chunk_bytes_per_frame / 1000",
                      lambda f: agg(r[f"{key}chunk_bytes_per_frame"] for r in f["rows"]) / 1e3, _one_decimal)


README_SPEED_ISSUE29 = [
    _gen_row(GEN_S11_PNG, "| generation vs the rendering it needs, issue 29's end, png (the default codec):"),
    _gen_row(GEN_S11, "| generation vs the rendering it needs, issue 29's end, raw RGB (`--rgb-codec raw`):"),
    Line("README.md", "| loader, issue 29 item 4 on a quiet machine {*} | {} × on raw shards ({} → {} frames / s), {} × on "
         "png shards ({} → {}) | — |",
         (bench("loader-issue29-quiet", "compact_2_over_0", f2),
          bench("loader-issue29-quiet", "frames_per_s.compact 0 workers", thousands, round),
          bench("loader-issue29-quiet", "frames_per_s.compact 2 workers", thousands, round),
          bench("loader-issue29-quiet-png", "compact_2_over_0", f2),
          bench("loader-issue29-quiet-png", "frames_per_s.compact 0 workers", thousands, round),
          bench("loader-issue29-quiet-png", "frames_per_s.compact 2 workers", thousands, round))),
    Line("README.md", "generation / rendering from {} to {} ×. And one on request: RGB as `foxglove.RawImage` rgb8",
         (_gen_scene(GEN_S11_PNG, "all scenes", "before"), _gen_scene(GEN_S11_PNG, "all scenes"))),
    Line("README.md", "(`benchmarks/generate_floor.py`): {} × with raw. What is left outside the rendering",
         (_gen_scene(GEN_S11, "all scenes"),)),
    Line("README.md", "chunk's zstd compresses to {}–{} KB a frame against PNG's {}–{} KB, so the codec with zstd",
         (_chunk_kb(min, "raw_"), _chunk_kb(max, "raw_"), _chunk_kb(min, ""), _chunk_kb(max, ""))),
    Line("README.md", "and SHA-256 costs {}–{} × the rendering per recorded frame instead of PNG's {}–{} ×",
         (_floor_range(min, "raw_"), _floor_range(max, "raw_"), _floor_range(min, ""), _floor_range(max, ""))),
]

# ---------------------------------------------------------------- README: study v2 in brief

def study(model: str, **settings) -> str:
    return result(STUDY, "test-v2", model, **settings)


def real_sr(model: str):
    """SR of the plain run on test-v2's episodes in real scenes (not procedural apartments)."""
    def f(res: dict, bench: dict) -> float:
        real = {e["id"] for e in bench["episodes"] if not e["scene"].startswith("procedural")}
        ok = [e["success"] for e in res["episodes"] if e["episode_id"] in real]
        return sum(ok) / len(ok)
    return calc("success rate of the episodes in real scenes", f, study(model), TEST_V2)


def shuffled_range(agg):
    files = [study(m, goal_control="same-scene-shuffle") for m in STUDY_MODELS]
    return calc(f"{agg.__name__} over the nine of metrics.overall.sr.mean, same-scene-shuffle",
                lambda *docs: agg(dig(d, "metrics.overall.sr.mean") for d in docs), *files)


README_STUDY = [
    Line("README.md", "`cpu-small` on {} episodes of `manifests/datasets/study-v2.json`, whose train, val and test",
         ((split_episodes("train"), thousands),)),
    Line("README.md", "scenes are disjoint, selected on val only, and scored on `test-v2` ({} episodes in five test",
         ((calc("episodes of the benchmark", lambda d: len(d["episodes"]), TEST_V2), "d"),)),
    Line("README.md", "{} [{}, {}] ({} in the real homes), `causal-ssm-rgbd-pixnav-gate` {} ({} in the",
         ((sr(study("causal-ssm-rgb-pixnav")), f3),
          (J(study("causal-ssm-rgb-pixnav"), "metrics.overall.sr.ci95.0"), f3),
          (J(study("causal-ssm-rgb-pixnav"), "metrics.overall.sr.ci95.1"), f3),
          (real_sr("causal-ssm-rgb-pixnav"), f3), (sr(study("causal-ssm-rgbd-pixnav-gate")), f3),
          (real_sr("causal-ssm-rgbd-pixnav-gate"), f3))),
    Line("README.md", "real homes), `causal-ssm-rgbd-pixnav` {}, the paper's non-causal `ssm-rgb-pixnav` {} and",
         ((sr(study("causal-ssm-rgbd-pixnav")), f3), (sr(study("ssm-rgb-pixnav")), f3))),
    Line("README.md", "`ssm-rgbd-pixnav` {}, `causal-lstm-rgb-pixnav` {}, `rgbd-pixnav` {}, `rgb-pixnav` {}",
         tuple((sr(study(m)), f3) for m in ("ssm-rgbd-pixnav", "causal-lstm-rgb-pixnav", "rgbd-pixnav", "rgb-pixnav"))),
    Line("README.md", "and the model without a sequence block {}, against {} for forward-stop's best k and about",
         ((sr(study("causal-ssm-rgb-pixnav-nomamba")), f3), (sr(study("forward-stop")), f3))),
    Line("README.md", "{}–{} for their own same-scene-shuffled goals", ((shuffled_range(min), f2), (shuffled_range(max), f2))),
    Line("README.md", "the mask scores 0, and beats the transformer of the same inputs by {} (RGB) and {} (RGB-D).",
         ((diff(study("causal-ssm-rgb-pixnav"), study("rgb-pixnav")), signed),
          (diff(study("causal-ssm-rgbd-pixnav"), study("rgbd-pixnav")), signed))),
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

TABLE = (RESULTS_MD + PROCEDURAL_MD + README_AUDIT + README_TRANSFER + README_BUILTIN + README_STUDY
         + README_SPEED + README_SPEED_ISSUE29)
