"""DAgger with the oracle (issue 24; Ross et al. 2011, VLN-CE's DAgger trainer): ``pixnav-train dagger``.

From a checkpoint and a dataset, for rounds r = 0 .. N-1:

1. roll the current policy out (``dagger_rollout``) on E episodes of the dataset's train split
   (their scenes, starts and goals), taking at each step the oracle's action with probability
   beta_r = beta^(r+1) and the policy's otherwise, and record at every visited state the
   generator's labels (``pixnav_data.closed_loop``) as round r's dataset;
2. train on the aggregate, the train split plus every round so far, for ``epochs_per_round``
   epochs from the weights rolled out (``pixnav_models.train``, its preset's optimiser with a
   fresh schedule each round), validating on the dataset's val split; the round's model-best
   (lowest val loss) is the next round's policy.

Why beta^(r+1) and not beta^r: round 0 would then be pure oracle, the states the BC checkpoint
was trained on; from a trained checkpoint the first round already mixes in the policy
(``--beta 0`` is pure policy every round, ``--beta 1`` pure oracle).

Run folder (``--out RUN``)::

    RUN/
      dagger.json          the run's settings (DaggerSettings), fixed at its start; --resume checks them
      rounds.csv           one row per finished round (ROUND_COLUMNS): beta, rollout counts, CPU seconds
                           of the rollouts and of training apart, val loss
      policy-rNN.pt        the policy rolled out in round NN (round 0: --checkpoint; then the previous
                           round's model-best); its SHA-256 is in the round's manifest
      data/dagger-rNN/     round NN as a dataset of its own (``dagger_rollout``): a dataset holds a scene
                           in one split only, and every round replays the train scenes
      data/dagger-rNN.json its rollout numbers (``round_stats``: steps, shares, CPU seconds)
      train/rNN/           round NN's training run folder (pixnav-train's: model-best.pt, state-last.pt, ...)
      model-best.pt        the round model with the lowest val loss so far
      model-last.pt        the last finished round's model-best

Resume (``--resume``): finished rounds (a row in rounds.csv) are kept; in the round where the run
stopped, finished rollout shards are kept and the rest rolled out, and training continues from its
state file (exact, as ``pixnav-train --resume``). ``--rounds`` may grow on resume, so
``--rounds 1`` then ``--rounds 2 --resume`` is one run of two rounds.

Determinism: the draws, the coins and the batches are keyed by (seed, round, shard, position),
and each rollout worker runs ``threads`` torch threads whatever the number of workers, so the
shards are the same bytes for 1 or W workers; training is ``pixnav-train``'s (same thread count
for the same weights).
"""

from __future__ import annotations

import csv
import json
import math
import shutil
import sys
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

from pixnav_core.fileio import atomic_path, atomic_write_bytes
from pixnav_models.errors import ConfigError, TrainError
from pixnav_models.train_settings import PRESETS, make_settings

DAGGER_FILE = "dagger.json"
ROUNDS_FILE = "rounds.csv"
ROUND_COLUMNS = ["round", "beta", "policy_sha256", "episodes", "steps", "policy_share", "agreement", "success",
                 "rollout_cpu_s", "rollout_worker_s", "train_cpu_s", "train_wall_s", "train_steps", "val_total",
                 "val_accuracy", "cpu_s_total"]


@dataclass(frozen=True)
class DaggerSettings:
    """Everything that defines a DAgger run (saved in ``RUN/dagger.json``)."""

    checkpoint: str
    """model file to start from (a BC checkpoint)"""
    data: str
    """dataset folder: its train split is replayed and trained on, its val split selects"""
    out: str
    """run folder"""
    rounds: int = 3
    """rounds of rollouts and training (may grow on --resume)"""
    episodes_per_round: int = 300
    """train-split episodes replayed per round, a third of each difficulty"""
    beta: float = 0.75
    """round r takes the oracle's action with probability beta^(r+1), the policy's otherwise"""
    epochs_per_round: int = 1
    """epochs over the aggregate per round"""
    seed: int = 0
    """seed of the draws, the coins and training"""
    workers: int = 1
    """rollout worker processes (one task per round shard); the output does not depend on it"""
    threads: int = 1
    """torch and ray-casting threads of each rollout worker (fixed so the policy's floats are too)"""
    rollout_batch: int = 8
    """episodes stepped in lock-step in a rollout (one policy call a step)"""
    scenes_root: str | None = None
    """folder of the dataset's mesh files (procedural scenes need none)"""
    preset: str | None = None
    """training setup (lr, optimiser, batch size); None = the preset the checkpoint's config matches"""
    batch_size: int | None = None
    """episodes per training step; None = the preset's"""
    lr: float | None = None
    """peak learning rate of each round; None = the preset's"""
    cache: bool = True
    """keep decoded training items in memory across rounds (pixnav-train --cache)"""

    def __post_init__(self):
        for name in ("rounds", "episodes_per_round", "epochs_per_round", "workers", "threads", "rollout_batch"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(name, f"must be an integer >= 1, got {v!r}")
        if not (isinstance(self.beta, (int, float)) and 0.0 <= self.beta <= 1.0):
            raise ConfigError("beta", f"must be a number in [0, 1], got {self.beta!r}")
        if self.seed < 0:
            raise ConfigError("seed", f"must be >= 0, got {self.seed}")
        if self.preset is not None and self.preset not in PRESETS:
            raise ConfigError("preset", f"{self.preset!r} is not one of {', '.join(PRESETS)}")
        if self.lr is not None and not (self.lr > 0 and math.isfinite(self.lr)):
            raise ConfigError("lr", f"must be a positive number, got {self.lr}")

    def beta_of(self, r: int) -> float:
        """beta_r = beta^(r + 1)."""
        return float(self.beta) ** (r + 1)


#: settings a resumed run may change: they do not change what it computes
RESUMABLE = ("rounds", "workers", "scenes_root")


class DaggerRun:
    """Paths of a run folder."""

    def __init__(self, out: str | Path):
        self.out = Path(out)

    def policy(self, r: int) -> Path:
        return self.out / f"policy-r{r:02d}.pt"

    def data(self, r: int) -> Path:
        from pixnav_models.dagger_rollout import round_split

        return self.out / "data" / round_split(r)

    def stats(self, r: int) -> Path:
        """Round r's rollout numbers (``round_stats``), beside its dataset, not in it."""
        from pixnav_models.dagger_rollout import round_split

        return self.out / "data" / f"{round_split(r)}.json"

    def train(self, r: int) -> Path:
        return self.out / "train" / f"r{r:02d}"


#: rounds.csv columns read back as integers, and as text; the rest are floats
_INT_COLUMNS = ("round", "episodes", "steps", "train_steps")
_TEXT_COLUMNS = ("policy_sha256",)


def read_rounds(out: str | Path) -> list[dict]:
    """The complete rows of RUN/rounds.csv, typed (a torn last line dropped)."""
    path = Path(out) / ROUNDS_FILE
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        rows = [r for r in csv.DictReader(f) if None not in r.values() and all(v != "" for v in r.values())]
    return [{k: int(v) if k in _INT_COLUMNS else v if k in _TEXT_COLUMNS else float(v) for k, v in r.items()}
            for r in rows]


def _write_rounds(out: Path, rows: list[dict]) -> None:
    with atomic_path(out / ROUNDS_FILE) as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, ROUND_COLUMNS)
        w.writeheader()
        for row in rows:
            w.writerow({k: repr(v) if isinstance(v, float) else v for k, v in row.items()})


def _start(settings: DaggerSettings, resume: bool) -> DaggerSettings:
    """Check the run folder against ``resume`` and the saved settings; write them on a new run."""
    out = Path(settings.out)
    saved_file = out / DAGGER_FILE
    if not resume:
        if saved_file.exists():
            raise TrainError(f"{out}: already holds a DAgger run ({DAGGER_FILE}); pass --resume to continue it")
        out.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(saved_file, (json.dumps(asdict(settings), indent=1, sort_keys=True) + "\n").encode())
        return settings
    if not saved_file.is_file():
        raise TrainError(f"{out}: no DAgger run to resume ({DAGGER_FILE} missing)")
    saved = json.loads(saved_file.read_text())
    given = asdict(settings)
    for k in saved:
        if k not in RESUMABLE and k != "out" and given.get(k) != saved[k]:
            raise TrainError(f"{saved_file}: --{k.replace('_', '-')} {given.get(k)} differs from the run's "
                             f"{saved[k]}; a resumed run keeps its settings (it may change {', '.join(RESUMABLE)})")
    atomic_write_bytes(saved_file, (json.dumps(given, indent=1, sort_keys=True) + "\n").encode())
    return settings


def resume_dagger_settings(out: str | Path, **changes) -> DaggerSettings:
    """The settings of the run in ``out`` with ``changes`` (None = keep) applied; ``_start`` checks them."""
    path = Path(out) / DAGGER_FILE
    if not path.is_file():
        raise TrainError(f"{out}: no DAgger run to resume ({DAGGER_FILE} missing)")
    saved = json.loads(path.read_text())
    names = {f.name for f in fields(DaggerSettings)}
    return replace(DaggerSettings(**{k: v for k, v in saved.items() if k in names}), out=str(out),
                   **{k: v for k, v in changes.items() if v is not None})


def run_dagger(settings: DaggerSettings, resume: bool = False, progress: bool = True) -> dict:
    """Run (or continue) the DAgger run of ``settings``; returns its summary (rounds.csv's rows and
    where the models are)."""
    import pixnav_models
    from pixnav_data.manifest import load_manifest
    from pixnav_models.registry import preset_of

    settings = _start(settings, resume)
    run = DaggerRun(settings.out)
    source = load_manifest(settings.data)
    for need in ("train", "val"):
        if need not in source["splits"]:
            raise TrainError(f"{settings.data}: no {need} split (DAgger replays train and selects on val)")
    start = pixnav_models.load(settings.checkpoint)
    preset = settings.preset or preset_of(start) or "paper"
    rows = read_rounds(run.out)
    caches: dict = {}
    for r in range(settings.rounds):
        if r < len(rows):
            continue
        policy = run.policy(r)
        if not policy.is_file():
            previous = Path(settings.checkpoint) if r == 0 else run.train(r - 1) / "model-best.pt"
            with atomic_path(policy) as tmp:
                shutil.copyfile(previous, tmp)
        stats = rollout_round(settings, run, source, r, policy, progress)
        summary = train_round(settings, run, start.name, preset, r, policy, caches)
        row = {"round": r, "beta": settings.beta_of(r), "policy_sha256": stats["policy_sha256"],
               **{k: stats[k] for k in ("episodes", "steps", "policy_share", "agreement", "success",
                                        "rollout_cpu_s", "rollout_worker_s")},
               "train_cpu_s": summary["cpu_seconds"], "train_wall_s": summary["elapsed"],
               "train_steps": summary["step"], "val_total": summary["best"], "val_accuracy": summary["accuracy"]}
        before = float(rows[-1]["cpu_s_total"]) if rows else 0.0
        row["cpu_s_total"] = before + row["rollout_cpu_s"] + row["train_cpu_s"]
        best_before = min((float(x["val_total"]) for x in rows), default=math.inf)
        rows.append(row)
        _write_rounds(run.out, rows)
        best_file = run.train(r) / "model-best.pt"
        if row["val_total"] < best_before or not (run.out / "model-best.pt").exists():
            with atomic_path(run.out / "model-best.pt") as tmp:
                shutil.copyfile(best_file, tmp)
        with atomic_path(run.out / "model-last.pt") as tmp:
            shutil.copyfile(best_file, tmp)
        print(f"dagger round {r}: beta {row['beta']:.3f}, {row['episodes']} episodes ({row['steps']} steps, "
              f"policy took {row['policy_share']:.0%}, rollout SR {row['success']:.3f}), val {row['val_total']:.4f}, "
              f"CPU {row['rollout_cpu_s']:.0f} s rollouts + {row['train_cpu_s']:.0f} s training",
              file=sys.stderr, flush=True)
    rows = read_rounds(run.out)
    return {"out": str(run.out), "rounds": rows, "model_best": str(run.out / "model-best.pt"),
            "model_last": str(run.out / "model-last.pt")}


def rollout_round(settings: DaggerSettings, run: DaggerRun, source: dict, r: int, policy: Path,
                  progress: bool) -> dict:
    """Round r's dataset (made, or finished, or read back when complete); returns ``round_stats`` and
    the policy's SHA-256."""
    from tqdm import tqdm

    from pixnav_core.executor import Executor
    from pixnav_data.manifest import manifest_path
    from pixnav_core.errors import PixNavError
    from pixnav_data.sim.scenes import find_scene
    from pixnav_models.dagger_rollout import (draw_round, finish_round, round_stats, round_tasks, rollout_shard,
                                              shard_done, write_sidecar)

    out_dir = run.data(r)
    train_rows = [e for e in source["episodes"] if e["split"] == "train"]
    drawn = draw_round(train_rows, settings.seed, r, settings.episodes_per_round)
    scenes = {s["id"]: s for s in source["splits"]["train"]["scenes"]}
    refs = {sid: find_scene(sid, scenes[sid]["content_hash"], settings.scenes_root, up=scenes[sid]["up"])
            for sid in sorted({e["scene"] for e in drawn})}
    tasks = round_tasks(Path(settings.data), source, refs, r, drawn, policy, settings.beta_of(r), settings.seed,
                        settings.rollout_batch, out_dir)
    stats_file = run.stats(r)
    if manifest_path(out_dir).is_file() and stats_file.is_file():
        return json.loads(stats_file.read_text())
    results = {t.index: d for t in tasks if (d := shard_done(t)) is not None}
    todo = [t for t in tasks if t.index not in results]
    (out_dir / "shards").mkdir(parents=True, exist_ok=True)
    for stale in (out_dir / "shards").glob(".*.tmp"):
        stale.unlink()
    done_eps = sum(len(t.sources) for t in tasks if t.index in results)
    bar = tqdm(total=len(drawn), initial=done_eps, desc=f"dagger r{r:02d} rollouts", unit="ep", file=sys.stderr,
               disable=not progress, dynamic_ncols=True)
    ex = Executor("local", settings.workers, threads=settings.threads, passthrough=(PixNavError,))
    try:
        for pos, res in ex.map(rollout_shard, [(t,) for t in todo], on_progress=bar.update):
            write_sidecar(todo[pos], res)
            results[todo[pos].index] = res
    finally:
        bar.close()
        ex.close()
    stats = {**round_stats(results), "policy_sha256": tasks[0].policy_sha256}
    atomic_write_bytes(stats_file, (json.dumps(stats, indent=1, sort_keys=True) + "\n").encode())
    finish_round(out_dir, tasks, results, source, Path(settings.data), drawn)  # last: it drops the sidecars
    return stats


def train_round(settings: DaggerSettings, run: DaggerRun, name: str, preset: str, r: int, policy: Path,
                caches: dict) -> dict:
    """Train round r on the aggregate from the weights of ``policy`` (or continue its training);
    returns best (the round's lowest val loss), its accuracy, cpu_seconds, elapsed and step."""
    from pixnav_models.checkpoint import load_state
    from pixnav_models.train import initial_model, train

    out = run.train(r)
    ts = make_settings(name, settings.data, str(out), preset=preset, epochs=settings.epochs_per_round,
                       seed=settings.seed + r, cache=settings.cache, init=str(policy), batch_size=settings.batch_size,
                       lr=settings.lr)
    state_file = out / "state-last.pt"
    state = load_state(state_file) if state_file.is_file() else None
    if state is None or state.epoch < ts.epochs:
        model = initial_model(ts)
        train_set, val_set, data_hash = aggregate(settings, run, model, r, caches)
        train(ts, resume=state is not None, model=model, train_set=train_set, val_set=val_set, data_hash=data_hash)
        state = load_state(state_file)
    return {"best": state.best, "accuracy": _best_accuracy(out), "cpu_seconds": state.cpu_seconds,
            "elapsed": state.elapsed, "step": state.step}


def _best_accuracy(out: Path) -> float:
    """val accuracy of the epoch with the lowest val loss (metrics.csv)."""
    with open(out / "metrics.csv", newline="") as f:
        rows = [x for x in csv.DictReader(f) if x.get("val_total")]
    best = min(rows, key=lambda x: float(x["val_total"]))
    return float(best["val_accuracy"])


def aggregate(settings: DaggerSettings, run: DaggerRun, model, r: int, caches: dict):
    """(train set: the source train split and rounds 0..r, val set: the source val split, data hash).
    ``caches`` keeps each part (with its decoded items when ``settings.cache``) across rounds."""
    from torch.utils.data import ConcatDataset

    from pixnav_data.dataset import PixNavDataset
    from pixnav_models.dagger_rollout import data_hash, round_split
    from pixnav_models.train_data import MemoryCache

    cfg = model.config
    kwargs = dict(modalities=tuple(cfg.modalities), history=int(cfg.max_len), image_size=tuple(cfg.image_size),
                  compact=not settings.cache)

    def part(root: Path, split: str):
        key = (str(root), split)
        if key not in caches:
            ds = PixNavDataset(root, split, **kwargs)
            caches[key] = MemoryCache(ds) if settings.cache else ds
        return caches[key]

    parts = [part(Path(settings.data), "train")] + [part(run.data(k), round_split(k)) for k in range(r + 1)]
    val = part(Path(settings.data), "val")
    return ConcatDataset(parts), val, data_hash([p.manifest["sha256"] for p in parts])
