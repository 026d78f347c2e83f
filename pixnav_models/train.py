"""Supervised training of the PixNav policies: presets (paper Table 7), the epoch
loop, the run folder, exact resume, and multi-process training through torchrun (DDP).

Symbols: B episodes per process and batch, T steps, W processes (world size),
S optimiser steps, E epochs.

Run folder (``--out RUN``), written by rank 0 only::

    RUN/
      model-last.pt    model file (weights + config + registry name, pixnav_models.save)
      model-best.pt    the model of the epoch with the lowest validation total loss
                       (training total loss when the dataset has no validation split;
                       the last model when --max-steps stops before any epoch ends)
      state-last.pt    training state: weights, optimiser, scheduler, position
                       (epoch, batch, step), epoch sums so far, RNG states of every rank
                       (torch, CUDA, numpy, python), sampler state, data manifest SHA-256,
                       the run's settings
      steps.csv        one row per optimiser step: the batch's loss terms and lr
      batches.csv      one row per step and rank: the dataset indices of that rank's batch
      metrics.csv      one row per epoch: train and val loss terms, accuracy, lr, time
                       (a --max-steps stop mid-epoch writes that epoch's partial row,
                       "batches" < steps per epoch; a resume replaces it)
      loss.png         loss curves (matplotlib, Agg)

Exact resume: the batch order of epoch e is a permutation drawn from a torch.Generator
seeded with (seed, e) and dealt out to the ranks, so a position (epoch, batch) fixes
every later batch; the state is saved atomically (temporary file + rename) every
``save_every`` steps, at each epoch's end and at ``max_steps``, together with every
RNG state. A run killed at any moment resumes from its last save, truncates the CSV
rows written after it, and replays the same batches with the same dropout draws, so
its steps.csv equals an uninterrupted run's row for row (same thread count and device
assumed: floating-point reductions depend on both; on CUDA, cuDNN's nondeterministic
kernels make the curve equal only to within rounding).
"""

from __future__ import annotations

import csv
import math
import os
import random
import sys
import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Iterator

import numpy as np
import torch
import torch.distributed as dist
from torch.utils.data import DataLoader, Dataset, Sampler

from pixnav_data.batch import collate
from pixnav_data.sim.errors import ConfigError
from pixnav_data.fileio import atomic_path
from pixnav_models.loss import DISTANCE_WEIGHT, TRACKING_WEIGHT, LossTerms, mask_tracking_loss, pixnav_loss

STATE_FORMAT = 1
OPTIMIZERS = ("adam", "adamw")
SCHEDULERS = ("linear", "cosine", "plateau")
PRESETS = ("paper", "cpu-small")
DEVICES = ("cpu", "cuda")
#: terms averaged over visible steps (weight n_visible); the others over valid steps (n_valid)
_VISIBLE_TERMS = ("tracking", "mask_tracking")
_TERMS = ("total", "action", "distance", "tracking", "accuracy")


class TrainError(Exception):
    """A training run that cannot start or continue (missing data, a state that does
    not match the run, no GPU); the message is one line naming the file or setting."""


class NothingToResume(TrainError):
    """``--resume`` of a run that has already reached its ``max_steps`` or its last epoch."""

    def __init__(self, out: Path, step: int, epochs_done: int, epochs: int, max_steps: int | None):
        if max_steps is not None and step >= max_steps:
            why = (f"already at its step limit (step {step} of --max-steps {max_steps}); "
                   f"pass a larger --max-steps to extend it")
        else:
            why = (f"already finished all {epochs} epochs (step {step}); --epochs is fixed for a run "
                   f"(it shapes the learning-rate schedule): start a new run to train longer")
        super().__init__(f"{out}: nothing to do: the run is {why}")
        self.step, self.epochs_done = step, epochs_done


@dataclass(frozen=True)
class Hyper:
    """Optimisation settings of a preset (one row of the paper's Table 7)."""

    optimizer: str
    scheduler: str
    lr: float
    weight_decay: float
    epochs: int
    batch_size: int
    grad_clip: float | None = None


# Paper Table 7 and §A.1 (30 epochs for every model). Table 7 gives no batch size:
# 16 episodes (of 64 steps) per process is our choice. Its "LR Scheduler" for the two
# transformer PixNavs names no schedule; we read it as a linear decay to 0. The two
# ablations have no row; DESIGN §8 says to use the causal SSM-RGB one.
_CAUSAL_SSM_RGB = Hyper("adamw", "plateau", 1e-4, 1e-4, 30, 16)
PAPER_PRESETS: dict[str, Hyper] = {
    "rgb-pixnav": Hyper("adam", "linear", 1e-5, 1e-4, 30, 16),
    "rgbd-pixnav": Hyper("adam", "linear", 1e-5, 1e-4, 30, 16),
    "ssm-rgb-pixnav": Hyper("adam", "cosine", 1e-4, 3e-4, 30, 16),
    "causal-ssm-rgb-pixnav": _CAUSAL_SSM_RGB,
    "ssm-rgbd-pixnav": Hyper("adamw", "cosine", 7e-5, 1e-4, 30, 16),
    "causal-ssm-rgbd-pixnav": Hyper("adamw", "cosine", 7e-5, 1e-4, 30, 16),
    "causal-ssm-rgbd-pixnav-gate": Hyper("adamw", "cosine", 7e-5, 1e-4, 30, 16),
    "causal-ssm-rgb-pixnav-nomamba": _CAUSAL_SSM_RGB,
    "causal-lstm-rgb-pixnav": _CAUSAL_SSM_RGB,
}
#: cpu-small models are a few hundred thousand parameters: a larger lr, few epochs,
#: cosine decay, and clipping against the spikes small batches give
CPU_SMALL_PRESET = Hyper("adamw", "cosine", 3e-4, 1e-4, 5, 8, grad_clip=1.0)


def preset_hyper(model: str, preset: str) -> Hyper:
    """The optimisation settings of ``preset`` for registry name ``model``."""
    if preset == "cpu-small":
        return CPU_SMALL_PRESET
    if preset != "paper":
        raise ConfigError("preset", f"unknown preset {preset!r}; choose from {', '.join(PRESETS)}")
    if model not in PAPER_PRESETS:
        raise ConfigError("model", f"no paper training setup for {model!r}")
    return PAPER_PRESETS[model]


#: the split no training run may select on (study-v2 and later datasets carry one)
HELD_OUT_SPLIT = "test"


@dataclass(frozen=True)
class TrainSettings:
    """Everything that defines a run; saved in the state file and restored by ``--resume``."""

    model: str
    """registry name (pixnav_models.names())"""
    data: str
    """dataset folder (manifest.json + shards/)"""
    out: str
    """run folder"""
    preset: str = "paper"
    """model preset and training setup: paper (Table 7) or cpu-small"""
    optimizer: str = "adamw"
    """adam or adamw"""
    scheduler: str = "cosine"
    """linear (to 0, per step), cosine (per step, to 0 at the last step) or plateau (per epoch, on val total)"""
    lr: float = 1e-4
    """peak learning rate"""
    weight_decay: float = 1e-4
    """weight decay (L2 for adam, decoupled for adamw)"""
    epochs: int = 30
    """number of passes over the train split"""
    batch_size: int = 16
    """episodes per process and step"""
    grad_clip: float | None = None
    """max global gradient norm, or None for no clipping"""
    seed: int = 0
    """seed of weights, batch order and dropout"""
    workers: int = 0
    """DataLoader worker processes per training process"""
    val_split: str = "val"
    """split validated after each epoch, the one model-best.pt is selected on; the default "val" is
    skipped when the dataset has none; never "test" (held out: nothing is selected on it)"""
    device: str = "cpu"
    """cpu or cuda (each process takes cuda:LOCAL_RANK)"""
    max_steps: int | None = None
    """stop after this many optimiser steps in all (the schedule still spans all epochs)"""
    save_every: int = 50
    """save the training state every this many steps (and at each epoch's end)"""
    window: int | None = None
    """T: steps of each episode per training item (later steps dropped); None = the model's max_len"""
    cache: bool = False
    """keep every decoded item in memory (valid steps only, RGB as uint8) so epochs after the first
    skip PNG decoding; exact, and only with workers = 0 (each worker would keep its own copy)"""
    scan: str | None = None
    """Mamba scan of an SSM model (pixnav_models.mamba.SCANS); None = the model's own ("auto")"""

    def __post_init__(self):
        if self.preset not in PRESETS:
            raise ConfigError("preset", f"unknown preset {self.preset!r}; choose from {', '.join(PRESETS)}")
        if self.optimizer not in OPTIMIZERS:
            raise ConfigError("optimizer", f"{self.optimizer!r} is not one of {', '.join(OPTIMIZERS)}")
        if self.scheduler not in SCHEDULERS:
            raise ConfigError("scheduler", f"{self.scheduler!r} is not one of {', '.join(SCHEDULERS)}")
        if self.device not in DEVICES:
            raise ConfigError("device", f"{self.device!r} is not one of {', '.join(DEVICES)}")
        for name in ("epochs", "batch_size", "save_every"):
            if getattr(self, name) <= 0:
                raise ConfigError(name, f"must be positive, got {getattr(self, name)}")
        if self.max_steps is not None and self.max_steps <= 0:
            raise ConfigError("max_steps", f"must be positive, got {self.max_steps}")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            raise ConfigError("lr", f"must be a positive number, got {self.lr}")
        if not (self.weight_decay >= 0 and math.isfinite(self.weight_decay)):
            raise ConfigError("weight_decay", f"must be >= 0, got {self.weight_decay}")
        if self.grad_clip is not None and not (self.grad_clip > 0 and math.isfinite(self.grad_clip)):
            raise ConfigError("grad_clip", f"must be a positive number, got {self.grad_clip}")
        if self.window is not None and self.window <= 0:
            raise ConfigError("window", f"must be positive, got {self.window}")
        if self.workers < 0:
            raise ConfigError("workers", f"must be >= 0, got {self.workers}")
        if self.val_split == HELD_OUT_SPLIT:
            raise ConfigError("val_split", f"{HELD_OUT_SPLIT!r} is held out: model-best.pt is selected on the "
                                           "validation split, never on test")
        if self.cache and self.workers:
            raise ConfigError("cache", "needs workers = 0 (each DataLoader worker would keep its own copy)")
        if self.scan is not None:
            from pixnav_models.mamba import SCANS
            from pixnav_models.registry import MODELS, settings_of

            if self.scan not in SCANS:
                raise ConfigError("scan", f"{self.scan!r} is not one of {', '.join(SCANS)}")
            if self.model in MODELS and "scan" not in settings_of(self.model):
                raise ConfigError("scan", f"{self.model} has no Mamba scan to choose")

    def model_overrides(self) -> dict:
        """Config overrides of ``pixnav_models.build`` that these settings ask for."""
        return {"scan": self.scan} if self.scan is not None else {}


DEFAULT_VAL_SPLIT = "val"
#: settings a resumed run may change: they do not alter the loss curve
RESUMABLE_CHANGES = ("workers", "max_steps", "device", "data", "cache")


def make_settings(model: str, data: str, out: str, preset: str = "paper", **overrides) -> TrainSettings:
    """Settings of a new run: the preset's Table 7 row, then ``overrides`` (None = keep)."""
    hyper = asdict(preset_hyper(model, preset))
    given = {k: v for k, v in overrides.items() if v is not None}
    unknown = set(given) - {f.name for f in fields(TrainSettings)}
    if unknown:
        raise ConfigError(sorted(unknown)[0], "not a training setting")
    return TrainSettings(model=model, data=str(data), out=str(out), preset=preset, **{**hyper, **given})


def resume_settings(out: str | Path, **overrides) -> TrainSettings:
    """Settings of the run in ``out`` (from its state file). ``overrides`` (None = keep)
    may change only RESUMABLE_CHANGES; any other value that differs is an error."""
    saved = _read_state(Path(out) / "state-last.pt")["settings"]
    settings = TrainSettings(**saved)
    changes = {}
    for key, value in overrides.items():
        if value is None or key == "out":
            continue
        if key not in saved:
            raise ConfigError(key, "not a training setting")
        if value != saved[key]:
            if key not in RESUMABLE_CHANGES:
                raise TrainError(f"{Path(out) / 'state-last.pt'}: --{key.replace('_', '-')} {value} differs from "
                                 f"the run's {saved[key]}; a resumed run keeps its settings")
            changes[key] = value
    return replace(settings, out=str(out), **changes)


@dataclass
class TrainSummary:
    """What a finished (or stopped) run reached."""

    out: Path
    step: int
    epoch: int
    """completed epochs"""
    best: float | None
    """lowest epoch loss used to pick model-best.pt"""
    last_train: dict[str, float] = field(default_factory=dict)
    last_val: dict[str, float] = field(default_factory=dict)


# ---------------------------------------------------------------- sampling


class ResumableSampler(Sampler[int]):
    """Seeded epoch order of a map-style dataset, dealt out to W ranks, that can start
    mid-epoch.

    Epoch e's order is ``randperm(n)`` from a torch.Generator seeded with
    seed * 1_000_003 + e (identity order when ``shuffle`` is false); rank r takes
    positions r, r + W, ... . For training (``even=True``) the tail is cut to a
    multiple of W so every rank runs the same number of steps and no episode is seen
    twice in an epoch (DistributedSampler pads by repeating instead). ``start`` skips
    that many of this rank's indices, which is how a resumed run replays the rest of
    an epoch. The generator's state after drawing is kept for the state file, although
    (seed, epoch) alone reproduces it.
    """

    def __init__(self, n: int, seed: int, shuffle: bool = True, rank: int = 0, world: int = 1,
                 even: bool = True):
        self.n, self.seed, self.shuffle = n, seed, shuffle
        self.rank, self.world, self.even = rank, world, even
        self.epoch, self.start = 0, 0
        self.generator = torch.Generator()
        self._order: list[int] = []
        self.set_epoch(0)

    def set_epoch(self, epoch: int, start: int = 0) -> None:
        """Fix the order of ``epoch`` and skip its first ``start`` indices of this rank."""
        self.epoch, self.start = epoch, start
        if self.shuffle:
            self.generator.manual_seed(self.seed * 1_000_003 + epoch)
            order = torch.randperm(self.n, generator=self.generator).tolist()
        else:
            order = list(range(self.n))
        if self.even:
            order = order[: (self.n // self.world) * self.world]
        self._order = order[self.rank:: self.world]

    def __iter__(self) -> Iterator[int]:
        return iter(self._order[self.start:])

    def __len__(self) -> int:
        return len(self._order) - self.start

    def state_dict(self) -> dict:
        return {"seed": self.seed, "epoch": self.epoch, "start": self.start,
                "generator": self.generator.get_state()}


# ---------------------------------------------------------------- processes


@dataclass(frozen=True)
class DistEnv:
    """This process's place among the torchrun processes (rank 0 of 1 without torchrun)."""

    rank: int = 0
    world: int = 1
    local_rank: int = 0
    local_world: int = 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world > 1


def dist_env_from_environ() -> DistEnv:
    """Read torchrun's RANK, WORLD_SIZE, LOCAL_RANK, LOCAL_WORLD_SIZE."""
    env = os.environ
    return DistEnv(rank=int(env.get("RANK", 0)), world=int(env.get("WORLD_SIZE", 1)),
                   local_rank=int(env.get("LOCAL_RANK", 0)), local_world=int(env.get("LOCAL_WORLD_SIZE", 1)))


def set_threads(env: DistEnv) -> int:
    """Torch threads per process: cores / processes on this node under torchrun, else
    OMP_NUM_THREADS when the user set it, else all cores; returns the number in use.
    W processes each running all cores would oversubscribe them W times (DESIGN §10).
    torchrun exports OMP_NUM_THREADS=1 to every process whatever the cores, so under
    torchrun that variable is not read as the user's choice."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    if "LOCAL_WORLD_SIZE" in os.environ:
        torch.set_num_threads(max(1, cores // max(1, env.local_world)))
    elif "OMP_NUM_THREADS" not in os.environ:
        torch.set_num_threads(cores)
    return torch.get_num_threads()


def _device(settings: TrainSettings, env: DistEnv) -> torch.device:
    if settings.device == "cuda":
        if not torch.cuda.is_available():
            raise TrainError("--device cuda: no CUDA device is available (torch.cuda.is_available() is False)")
        torch.cuda.set_device(env.local_rank)
        return torch.device("cuda", env.local_rank)
    return torch.device("cpu")


def _all_reduce(values: torch.Tensor, env: DistEnv) -> torch.Tensor:
    """Sum a float64 vector over ranks (identity without torchrun)."""
    if env.distributed:
        dist.all_reduce(values)
    return values


def _all_gather(obj, env: DistEnv) -> list:
    if not env.distributed:
        return [obj]
    bucket = [None] * env.world
    dist.all_gather_object(bucket, obj)
    return bucket


# ---------------------------------------------------------------- RNG and files


def _rng_state() -> dict:
    np_state = np.random.get_state()
    state = {"torch": torch.get_rng_state(), "python": random.getstate(),
             "numpy": {"key": torch.from_numpy(np_state[1].astype(np.int64)), "pos": int(np_state[2]),
                       "has_gauss": int(np_state[3]), "cached": float(np_state[4])}}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state()
    return state


def _set_rng_state(state: dict) -> None:
    torch.set_rng_state(state["torch"])
    random.setstate(state["python"])
    n = state["numpy"]
    np.random.set_state(("MT19937", n["key"].numpy().astype(np.uint32), n["pos"], n["has_gauss"], n["cached"]))
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state(state["cuda"])


def seed_everything(seed: int) -> None:
    """Seed python, numpy and torch (all devices) from one integer."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def _atomic_torch_save(obj, path: Path) -> None:
    with atomic_path(path) as tmp:
        torch.save(obj, tmp)


def _read_state(path: Path) -> dict:
    from pixnav_models.registry import torch_load_problem

    if not path.is_file():
        raise TrainError(f"{path}: no training state to resume (run without --resume to start)")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # a truncated or foreign file: name it in one line
        raise TrainError(f"{path}: not a readable training state: {torch_load_problem(path, exc)}") from exc
    if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
        raise TrainError(f"{path}: not a pixnav-train state file of format {STATE_FORMAT}")
    return state


class _Csv:
    """A CSV file appended row by row (flushed, so a kill loses at most a partial line)."""

    def __init__(self, path: Path, columns: list[str]):
        self.path, self.columns = path, columns

    def truncate(self, keep) -> None:
        """Keep the header and the rows for which ``keep(row)`` is true (drops torn lines)."""
        if not self.path.exists():
            return
        with open(self.path, newline="") as f:
            rows = [r for r in csv.DictReader(f) if None not in r.values() and keep(r)]
        with atomic_path(self.path) as tmp, open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, self.columns)
            w.writeheader()
            w.writerows(rows)

    def append(self, row: dict) -> None:
        new = not self.path.exists()
        with open(self.path, "a", newline="") as f:
            w = csv.DictWriter(f, self.columns)
            if new:
                w.writeheader()
            w.writerow({k: _fmt(v) for k, v in row.items()})


def _fmt(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)  # shortest round-trip form: the resume test compares exactly
    return str(v)


STEP_COLUMNS = ["step", "epoch", "batch", *_TERMS, "lr"]
BATCH_COLUMNS = ["step", "rank", "indices"]
METRIC_COLUMNS = (["epoch", "step", "batches"] + [f"train_{t}" for t in _TERMS]
                  + [f"val_{t}" for t in (*_TERMS, "mask_tracking")] + ["lr", "time_s"])


def plot_losses(run: Path) -> Path:
    """Draw RUN/loss.png from steps.csv and metrics.csv."""
    # the object-oriented API with the Agg canvas: no pyplot, no global backend switch
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    def read(name):
        p = run / name
        if not p.exists():
            return []
        with open(p, newline="") as f:
            return list(csv.DictReader(f))

    steps, epochs = read("steps.csv"), read("metrics.csv")
    fig = Figure(figsize=(7, 4))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    if steps:
        ax.plot([int(r["step"]) for r in steps], [float(r["total"]) for r in steps],
                lw=0.6, alpha=0.5, label="train (step)")
    if epochs:
        x = [int(r["step"]) for r in epochs]
        ax.plot(x, [float(r["train_total"]) for r in epochs], "o-", label="train (epoch)")
        val = [(s, float(r["val_total"])) for s, r in zip(x, epochs) if r["val_total"]]
        if val:
            ax.plot(*zip(*val), "s-", label="val (epoch)")
    ax.set_xlabel("optimiser step")
    ax.set_ylabel("loss (eq. 6)")
    ax.set_title(run.name)
    ax.legend()
    fig.tight_layout()
    with atomic_path(run / "loss.png") as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    return run / "loss.png"


# ---------------------------------------------------------------- data


def open_datasets(settings: TrainSettings, model) -> tuple[Dataset, Dataset | None, str]:
    """The train split, the validation split (None when the dataset has none) and the
    manifest's own SHA-256 (its ``sha256`` field, checked on load), read at the model's
    image size and modalities."""
    from pixnav_data.dataset import PixNavDataset

    root = Path(settings.data)
    cfg = model.config
    window = settings.window or int(cfg.max_len)
    if window > cfg.max_len:
        raise ConfigError("window", f"must be at most the model's max_len {cfg.max_len}, got {window}")
    kwargs = dict(modalities=tuple(cfg.modalities), history=window, image_size=tuple(cfg.image_size))
    train_set = PixNavDataset(root, "train", **kwargs)
    if len(train_set) == 0:
        raise TrainError(f"{root}: the train split has no episodes")
    val_set = None
    splits = train_set.manifest["splits"]
    data_hash = str(train_set.manifest["sha256"])
    if settings.val_split in splits:
        val_set = PixNavDataset(root, settings.val_split, **kwargs)
    elif settings.val_split != DEFAULT_VAL_SPLIT:  # only the default may be absent
        raise TrainError(f"{root}: no split {settings.val_split!r} to validate on (has {', '.join(sorted(splits))})")
    if settings.cache:
        train_set = MemoryCache(train_set)
        val_set = MemoryCache(val_set) if val_set is not None else None
    return train_set, val_set, data_hash


class MemoryCache(Dataset):
    """Items of ``dataset`` kept in memory after their first read, compactly: the valid steps
    only, RGB and masks as uint8 (they are k / 255 and 0/1, so the round trip is exact).
    An episode of 20 steps at 60 x 80 costs about 0.5 MB instead of a PNG decode per epoch."""

    _BYTES = ("goal_rgb", "obs_rgb")
    _MASKS = ("goal_mask",)

    def __init__(self, dataset: Dataset):
        self.dataset = dataset
        self._items: dict[int, dict] = {}

    def __len__(self) -> int:
        return len(self.dataset)

    def __getattr__(self, name):
        if name in ("dataset", "_items"):
            raise AttributeError(name)
        return getattr(self.dataset, name)

    def __getitem__(self, i: int) -> dict:
        packed = self._items.get(i)
        if packed is None:
            item = self.dataset[i]
            self._items[i] = self._pack(item)
            return item
        return self._unpack(packed)

    def _pack(self, item: dict) -> dict:
        n = int(item["valid"].sum())
        out = {"_n": n, "_T": int(item["valid"].shape[0])}
        for k, v in item.items():
            if k in ("obs_rgb", "obs_depth"):
                v = v[:n]
            if k in self._BYTES:
                v = (v * 255.0).round_().to(torch.uint8)
            elif k in self._MASKS:
                v = v.to(torch.uint8)
            out[k] = v.clone()
        return out

    def _unpack(self, packed: dict) -> dict:
        n, T = packed["_n"], packed["_T"]
        item = {}
        for k, v in packed.items():
            if k.startswith("_"):
                continue
            if k in self._BYTES:
                v = v.float().div_(255.0)
            elif k in self._MASKS:
                v = v.float()
            else:
                v = v.clone()
            if k in ("obs_rgb", "obs_depth"):
                full = torch.zeros((T,) + tuple(v.shape[1:]), dtype=v.dtype)
                full[:n] = v
                v = full
            item[k] = v
        return item


class _Indexed(Dataset):
    """A dataset whose items carry their index, so the log records what was loaded."""

    def __init__(self, dataset: Dataset):
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, i: int) -> tuple[int, dict]:
        return i, self.dataset[i]


def _collate_indexed(items: list[tuple[int, dict]]) -> tuple[list[int], dict[str, torch.Tensor]]:
    """(indices, batch of the DESIGN §6 contract)."""
    return [i for i, _ in items], collate([item for _, item in items])


def _to_device(batch: dict, device: torch.device) -> dict:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


# ---------------------------------------------------------------- the loop


class _Sums:
    """Count-weighted sums of loss terms, pooled exactly over batches and ranks."""

    def __init__(self, names=_TERMS):
        self.names = tuple(names)
        self.values = torch.zeros(len(self.names) + 2, dtype=torch.float64)  # terms..., n_valid, n_visible

    @staticmethod
    def of(terms: LossTerms, extra: dict[str, torch.Tensor] | None = None, names=_TERMS) -> "_Sums":
        s = _Sums(names)
        nv, ng = float(terms.n_valid), float(terms.n_visible)
        vals = {**{t: float(getattr(terms, t).detach()) for t in _TERMS},
                **{k: float(v) for k, v in (extra or {}).items()}}
        for i, name in enumerate(s.names):
            s.values[i] = vals[name] * (ng if name in _VISIBLE_TERMS else nv)
        s.values[-2], s.values[-1] = nv, ng
        return s

    def add(self, other: "_Sums") -> None:
        self.values += other.values

    def means(self) -> dict[str, float]:
        nv, ng = float(self.values[-2]), float(self.values[-1])
        out = {}
        for i, name in enumerate(self.names):
            n = ng if name in _VISIBLE_TERMS else nv
            out[name] = float(self.values[i]) / n if n > 0 else 0.0
        # a count-weighted "total" would mix a visible-step mean into a valid-step one:
        # equation (6) of the pooled parts instead
        out["total"] = out["action"] + DISTANCE_WEIGHT * out["distance"] + TRACKING_WEIGHT * out["tracking"]
        return out


class _Run:
    """One process's view of a run: model, optimiser, loaders, position, files."""

    def __init__(self, settings: TrainSettings, env: DistEnv, device: torch.device, model, train_set, val_set,
                 data_hash: str, resume: bool):
        self.s, self.env = settings, env
        self.out = Path(settings.out)
        self.device = device
        self.model = model.to(self.device)
        self.train_set, self.val_set, self.data_hash = train_set, val_set, data_hash
        self.sampler = ResumableSampler(len(train_set), settings.seed, True, env.rank, env.world, even=True)
        if len(self.sampler) == 0:
            raise TrainError(f"{settings.data}: {len(train_set)} train episodes cannot be shared "
                             f"by {env.world} processes")
        self.steps_per_epoch = math.ceil(len(self.sampler) / settings.batch_size)
        self.total_steps = self.steps_per_epoch * settings.epochs
        self.optimizer = self._optimizer()
        self.scheduler = self._scheduler()
        self.epoch, self.batch, self.step = 0, 0, 0
        self.epoch_sums = _Sums()
        self.best: float | None = None
        self.elapsed = 0.0
        self.ddp = None
        self._rng_on_resume: dict | None = None
        self.resumed = resume
        self.steps_csv = _Csv(self.out / "steps.csv", STEP_COLUMNS)
        self.batches_csv = _Csv(self.out / "batches.csv", BATCH_COLUMNS)
        self.metrics_csv = _Csv(self.out / "metrics.csv", METRIC_COLUMNS)
        if resume:
            self._load()
        if env.distributed:
            from torch.nn.parallel import DistributedDataParallel

            ids = [self.device.index] if self.device.type == "cuda" else None
            # every registry model uses all its parameters in forward: no unused-parameter search
            self.ddp = DistributedDataParallel(self.model, device_ids=ids)
        self.forward = self.ddp if self.ddp is not None else self.model

    # -- construction
    def _optimizer(self) -> torch.optim.Optimizer:
        cls = torch.optim.AdamW if self.s.optimizer == "adamw" else torch.optim.Adam
        return cls(self.model.parameters(), lr=self.s.lr, weight_decay=self.s.weight_decay)

    def _scheduler(self):
        total = self.total_steps
        if self.s.scheduler == "cosine":
            return torch.optim.lr_scheduler.CosineAnnealingLR(self.optimizer, T_max=total)
        if self.s.scheduler == "linear":
            return torch.optim.lr_scheduler.LambdaLR(self.optimizer, lambda k: max(0.0, 1.0 - k / total))
        # Table 7 names ReduceLROnPlateau without its settings: torch's defaults
        return torch.optim.lr_scheduler.ReduceLROnPlateau(self.optimizer, mode="min")

    @property
    def lr(self) -> float:
        return float(self.optimizer.param_groups[0]["lr"])

    # -- state
    def _load(self) -> None:
        path = self.out / "state-last.pt"
        state = _read_state(path)
        if state["data_manifest_sha256"] != self.data_hash:
            raise TrainError(f"{path}: data manifest hash {state['data_manifest_sha256'][:12]}... differs from "
                             f"{Path(self.s.data) / 'manifest.json'} ({self.data_hash[:12]}...); the dataset changed")
        if state["world_size"] != self.env.world:
            raise TrainError(f"{path}: the run used {state['world_size']} processes, this resume has {self.env.world}")
        self.model.load_state_dict(state["model_state"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.scheduler.load_state_dict(state["scheduler"])
        self.epoch, self.batch, self.step = state["epoch"], state["batch"], state["step"]
        self.epoch_sums.values = state["epoch_sums"].clone()
        self.best, self.elapsed = state["best"], state["elapsed"]
        self._rng_on_resume = state["rng"][self.env.rank]
        if self.env.is_main:
            step, epoch = self.step, self.epoch
            self.steps_csv.truncate(lambda r: int(r["step"]) <= step)
            self.batches_csv.truncate(lambda r: int(r["step"]) <= step)
            self.metrics_csv.truncate(lambda r: int(r["epoch"]) < epoch)

    def restore_rng(self) -> None:
        """Last thing before the loop: model building and loading drew random numbers."""
        if self._rng_on_resume is not None:
            _set_rng_state(self._rng_on_resume)

    def save(self, t0: float) -> None:
        """Write state-last.pt and model-last.pt atomically (rank 0; all ranks give their RNG)."""
        rngs = _all_gather(_rng_state(), self.env)
        if not self.env.is_main:
            return
        import pixnav_models

        state = {"format": STATE_FORMAT, "settings": asdict(self.s), "model_name": self.s.model,
                 "model_state": self.model.state_dict(), "optimizer": self.optimizer.state_dict(),
                 "scheduler": self.scheduler.state_dict(), "epoch": self.epoch, "batch": self.batch,
                 "step": self.step, "epoch_sums": self.epoch_sums.values.clone(), "best": self.best,
                 "elapsed": self.elapsed + time.monotonic() - t0, "rng": rngs, "world_size": self.env.world,
                 "sampler": self.sampler.state_dict(), "data_manifest_sha256": self.data_hash}
        pixnav_models.save(self.model, self.out / "model-last.pt")  # atomic itself
        _atomic_torch_save(state, self.out / "state-last.pt")

    # -- steps
    def train_step(self, batch: dict, indices: list[int]) -> _Sums:
        batch = _to_device(batch, self.device)
        out = self.forward(batch)
        terms = pixnav_loss(out, batch)
        self.optimizer.zero_grad(set_to_none=True)
        terms.total.backward()
        if self.s.grad_clip is not None:
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.s.grad_clip)
        self.optimizer.step()
        if self.s.scheduler != "plateau":
            self.scheduler.step()
        sums = _Sums.of(terms)
        gathered = _all_gather(indices, self.env)
        _all_reduce(sums.values, self.env)
        self.step += 1
        self.batch += 1
        self.epoch_sums.add(sums)
        if self.env.is_main:
            self.steps_csv.append({"step": self.step, "epoch": self.epoch, "batch": self.batch,
                                   **sums.means(), "lr": self.lr})
            for r, idx in enumerate(gathered):
                self.batches_csv.append({"step": self.step, "rank": r, "indices": " ".join(map(str, idx))})
        return sums

    @torch.no_grad()
    def validate(self) -> dict[str, float]:
        """Pooled loss terms (and the mask form of tracking) over the whole val split."""
        names = (*_TERMS, "mask_tracking")
        sums = _Sums(names)
        if self.val_set is None:
            return {}
        sampler = ResumableSampler(len(self.val_set), 0, False, self.env.rank, self.env.world, even=False)
        loader = self._loader(self.val_set, sampler, torch.Generator().manual_seed(0))
        self.model.eval()
        for _, batch in loader:
            batch = _to_device(batch, self.device)
            out = self.model(batch)  # not the DDP wrapper: ranks may have unequal batch counts
            terms = pixnav_loss(out, batch)
            sums.add(_Sums.of(terms, {"mask_tracking": mask_tracking_loss(out, batch)}, names))
        self.model.train()
        _all_reduce(sums.values, self.env)
        return sums.means()

    def _loader(self, dataset, sampler, generator) -> DataLoader:
        # a generator of our own, so creating an iterator draws nothing from the global RNG
        return DataLoader(_Indexed(dataset), batch_size=self.s.batch_size, sampler=sampler,
                          num_workers=self.s.workers, collate_fn=_collate_indexed,
                          pin_memory=self.device.type == "cuda", generator=generator)

    def end_epoch(self, t0: float) -> tuple[dict, dict, float]:
        train = self.epoch_sums.means()
        val = self.validate()
        if self.s.scheduler == "plateau" and self.batch == self.steps_per_epoch:
            self.scheduler.step(val.get("total", train["total"]))
        score = val.get("total", train["total"])
        if self.env.is_main:
            self.metrics_csv.append({"epoch": self.epoch, "step": self.step, "batches": self.batch,
                                     **{f"train_{k}": v for k, v in train.items()},
                                     **{f"val_{k}": v for k, v in val.items()}, "lr": self.lr,
                                     "time_s": round(self.elapsed + time.monotonic() - t0, 3)})
            plot_losses(self.out)
            line = (f"epoch {self.epoch + 1}/{self.s.epochs} step {self.step}: train {train['total']:.4f} "
                    f"(acc {train['accuracy']:.3f})")
            if val:
                line += f", val {val['total']:.4f} (acc {val['accuracy']:.3f}, mask {val['mask_tracking']:.4f})"
            print(line + f", lr {self.lr:.3g}", file=sys.stderr, flush=True)
        return train, val, score


def train(settings: TrainSettings, resume: bool = False, model=None, train_set: Dataset | None = None,
          val_set: Dataset | None = None, data_hash: str | None = None) -> TrainSummary:
    """Train (or with ``resume`` continue) the run ``settings.out``; returns where it ended.

    Without ``model``/``train_set`` the model comes from ``pixnav_models.build(settings.model,
    preset=settings.preset)`` and the data from ``settings.data``; passing them (with
    ``data_hash`` standing for the manifest's SHA-256) trains on in-memory data. Under
    torchrun (WORLD_SIZE > 1) it joins the process group (nccl on CUDA, gloo on the CPU)
    and trains with DDP; only rank 0 writes files.
    """
    env = dist_env_from_environ()
    set_threads(env)
    out = Path(settings.out)
    if train_set is None and not (Path(settings.data) / "manifest.json").is_file():
        what = "does not exist" if not Path(settings.data).exists() else "is not a dataset folder (no manifest.json)"
        raise TrainError(f"{settings.data}: {what}")
    if env.is_main:
        if not resume and (out / "state-last.pt").exists():
            raise TrainError(f"{out}: already holds a run (state-last.pt); pass --resume to continue it")
        out.mkdir(parents=True, exist_ok=True)
    device = _device(settings, env)  # before the process group: nccl wants the device set
    started_group = False
    if env.distributed and not dist.is_initialized():
        backend = "nccl" if settings.device == "cuda" else "gloo"
        dist.init_process_group(backend=backend)
        started_group = True
    try:
        seed_everything(settings.seed)
        if model is None:
            import pixnav_models

            model = pixnav_models.build(settings.model, preset=settings.preset, **settings.model_overrides())
        if train_set is None:
            train_set, val_set, data_hash = open_datasets(settings, model)
        if data_hash is None:
            raise TrainError("train(): data_hash is required with an in-memory train_set")
        run = _Run(settings, env, device, model, train_set, val_set, data_hash, resume)
        return _loop(run)
    finally:
        if started_group:
            dist.destroy_process_group()


def _loop(run: _Run) -> TrainSummary:
    from tqdm import tqdm

    s, env = run.s, run.env
    # different dropout draws per rank, identical initial weights (seeded before building)
    torch.manual_seed(s.seed * 1_000_003 + 7919 * env.rank + 1)
    if run.resumed and (run.epoch >= s.epochs or (s.max_steps is not None and run.step >= s.max_steps)):
        raise NothingToResume(run.out, run.step, run.epoch, s.epochs, s.max_steps)
    run.restore_rng()
    t0 = time.monotonic()
    train_means, val_means = {}, {}
    stopped = False
    while run.epoch < s.epochs and not stopped:
        if s.max_steps is not None and run.step >= s.max_steps:
            break  # a resumed run that had already reached its limit
        run.sampler.set_epoch(run.epoch, start=run.batch * s.batch_size)
        loader = run._loader(run.train_set, run.sampler,
                             torch.Generator().manual_seed(s.seed * 1_000_003 + run.epoch))
        bar = tqdm(total=run.steps_per_epoch, initial=run.batch, desc=f"epoch {run.epoch + 1}/{s.epochs}",
                   file=sys.stderr, disable=not env.is_main, dynamic_ncols=True, leave=False)
        for indices, batch in loader:
            sums = run.train_step(batch, indices)
            bar.update(1)
            bar.set_postfix(loss=f"{sums.means()['total']:.4f}", lr=f"{run.lr:.2e}")
            if s.max_steps is not None and run.step >= s.max_steps:
                stopped = run.batch < run.steps_per_epoch
                break
            if run.step % s.save_every == 0 and run.batch < run.steps_per_epoch:
                run.save(t0)
        bar.close()
        train_means, val_means, score = run.end_epoch(t0)
        if stopped:  # max_steps mid-epoch: metrics row for the partial epoch, resumable position
            run.save(t0)
            break
        run.epoch, run.batch = run.epoch + 1, 0
        run.epoch_sums = _Sums()
        improved = run.best is None or score < run.best
        if improved:
            run.best = score
        run.save(t0)
        if improved and env.is_main:
            import pixnav_models

            pixnav_models.save(run.model, run.out / "model-best.pt")
    if env.is_main and not (run.out / "model-best.pt").exists() and (run.out / "model-last.pt").exists():
        # stopped before any epoch ended: the last model is the best there is
        import shutil

        shutil.copyfile(run.out / "model-last.pt", run.out / "model-best.pt")
    return TrainSummary(out=run.out, step=run.step, epoch=run.epoch, best=run.best,
                        last_train=train_means, last_val=val_means)


def read_steps(run: str | Path) -> list[dict[str, str]]:
    """The rows of RUN/steps.csv (strings, as written)."""
    with open(Path(run) / "steps.csv", newline="") as f:
        return list(csv.DictReader(f))
