"""Supervised training of the PixNav policies: the epoch loop, the run folder, exact resume,
and multi-process training through torchrun (DDP).

The settings and presets (paper Table 7) are ``pixnav_models.train_settings``, the state file
and the RNG states ``pixnav_models.checkpoint``, the sampler and the datasets
``pixnav_models.train_data``; this module re-exports their public names.

Symbols: B episodes per process and batch, T steps, W processes (world size),
S optimiser steps, E epochs.

Run folder (``--out RUN``), written by rank 0 only::

    RUN/
      model-last.pt    model file (weights + config + registry name, pixnav_models.save)
      model-best.pt    the model of the epoch with the lowest validation total loss
                       (training total loss when the dataset has no validation split;
                       the last model when --max-steps stops before any epoch ends)
      state-last.pt    training state (checkpoint.TrainState): weights, optimiser, scheduler,
                       position (epoch, batch, step), epoch sums so far, CPU seconds, RNG states of every
                       rank (torch, CUDA, numpy, python), sampler state, data manifest SHA-256,
                       the run's settings
      steps.csv        one row per optimiser step: the batch's loss terms and lr
      batches.csv      one row per step and rank: the dataset indices of that rank's batch
      metrics.csv      one row per epoch: train and val loss terms, accuracy, lr, time
                       (a --max-steps stop mid-epoch writes that epoch's partial row,
                       "batches" < steps per epoch; a resume replaces it)
      loss.png         loss curves (matplotlib, Agg)
      tensorboard/     with --tensorboard (or the folder it names): the same rows as TensorBoard
                       scalars (pixnav_models.tensorboard_log)

Exact resume: the batch order of epoch e is a permutation drawn from a torch.Generator
seeded with (seed, e) and dealt out to the ranks, so a position (epoch, batch) fixes
every later batch; the state is saved atomically (temporary file + rename) every
``save_every`` steps, at each epoch's end and at ``max_steps``, together with every
RNG state. A run killed at any moment resumes from its last save, truncates the CSV
rows written after it, and replays the same batches with the same dropout draws, so
its steps.csv equals an uninterrupted run's row for row (same thread count and device
assumed: floating-point reductions depend on both; on CUDA, cuDNN's nondeterministic
kernels make the curve equal only to within rounding). Ctrl-C and SIGTERM (exit 130 / 143) lose
no step: each optimiser step and its log rows run with both signals held
(``pixnav_core.interrupts``), and a signal between two steps saves the state at the last
completed one before the command ends.

CPU budget (``cpu_budget``, issue 24's equal-compute control): the run's process CPU time,
user + system of this process and of its finished DataLoader workers (``cpu_now``), is summed
across resumes in the state file; once it reaches the budget the run stops after that optimiser
step as ``max_steps`` stops it (a partial epoch's metrics row, validation, a resumable save). A
run started from a model file (``init``) takes its registry name, config and weights.
"""

from __future__ import annotations

import csv
import math
import os
import resource
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch
import torch.distributed as dist
from torch.utils.data import DataLoader, Dataset

from pixnav_core.executor import available_cores, set_threads as set_process_threads, threads_per_worker
from pixnav_core.fileio import atomic_path
from pixnav_core.interrupts import deferred_signals
from pixnav_models.errors import TrainError
from pixnav_models.checkpoint import (STATE_FORMAT, RngState, TrainState, load_state,  # noqa: F401 (re-exported)
                                      resume_settings, save_state, seed_everything)
from pixnav_models.loss import DISTANCE_WEIGHT, TRACKING_WEIGHT, LossTerms, mask_tracking_loss, pixnav_loss
from pixnav_models.train_data import (IndexedDataset, MemoryCache, ResumableSampler, collate_indexed,  # noqa: F401
                                      open_datasets, to_device)
from pixnav_models.train_settings import (CPU_SMALL_PRESET, DEFAULT_VAL_SPLIT, DEVICES, HELD_OUT_SPLIT,  # noqa: F401
                                          OPTIMIZERS, PAPER_PRESETS, PRESETS, RESUMABLE_CHANGES, SCHEDULERS, Hyper,
                                          TrainSettings, make_settings, preset_hyper)

#: terms averaged over visible steps (weight n_visible); the others over valid steps (n_valid)
_VISIBLE_TERMS = ("tracking", "mask_tracking")
_TERMS = ("total", "action", "distance", "tracking", "accuracy")


def cpu_now() -> float:
    """CPU seconds (user + system) of this process and of its children that have ended."""
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + kids.ru_utime + kids.ru_stime


class NothingToResume(TrainError):
    """``--resume`` of a run that has already reached its ``max_steps``, its CPU budget or its last epoch."""

    def __init__(self, out: Path, step: int, epochs_done: int, epochs: int, max_steps: int | None,
                 cpu: tuple[float, float | None] = (0.0, None)):
        if cpu[1] is not None and cpu[0] >= cpu[1]:
            why = (f"already at its CPU budget ({cpu[0]:.0f} of --cpu-budget {cpu[1]:g} s); pass a larger "
                   f"--cpu-budget to extend it")
        elif max_steps is not None and step >= max_steps:
            why = (f"already at its step limit (step {step} of --max-steps {max_steps}); "
                   f"pass a larger --max-steps to extend it")
        else:
            why = (f"already finished all {epochs} epochs (step {step}); --epochs is fixed for a run "
                   f"(it shapes the learning-rate schedule): start a new run to train longer")
        super().__init__(f"{out}: nothing to do: the run is {why}")
        self.step, self.epochs_done = step, epochs_done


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
    cpu_seconds: float = 0.0
    """process CPU seconds trained, across resumes"""
    elapsed: float = 0.0
    """wall seconds trained, across resumes"""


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
    torchrun that variable is not read as the user's choice. The counts are the executor's
    (``pixnav_core.executor``), the rule every worker of the toolkit follows."""
    if "LOCAL_WORLD_SIZE" in os.environ:
        set_process_threads(threads_per_worker(env.local_world), env=False)
    elif "OMP_NUM_THREADS" not in os.environ:
        set_process_threads(available_cores(), env=False)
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


# ---------------------------------------------------------------- logs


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
                 data_hash: str, resume: bool, tensorboard: str | Path | None = None):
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
        self.cpu_before = 0.0
        """CPU seconds trained before this process took the run over"""
        self.cpu_t0 = cpu_now()
        self.ddp = None
        self._rng_on_resume: RngState | None = None
        self.resumed = resume
        self.steps_csv = _Csv(self.out / "steps.csv", STEP_COLUMNS)
        self.batches_csv = _Csv(self.out / "batches.csv", BATCH_COLUMNS)
        self.metrics_csv = _Csv(self.out / "metrics.csv", METRIC_COLUMNS)
        if resume:
            self._load()
        self.tb = None
        if tensorboard is not None and env.is_main:
            from pixnav_models.tensorboard_log import TensorBoardLog

            self.tb = TensorBoardLog(tensorboard, self.out, resume)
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
        state = load_state(path)
        state.check_resumes(path, self.s.data, self.data_hash, self.env.world)
        self.model.load_state_dict(state.model_state)
        self.optimizer.load_state_dict(state.optimizer)
        self.scheduler.load_state_dict(state.scheduler)
        self.epoch, self.batch, self.step = state.epoch, state.batch, state.step
        self.epoch_sums.values = state.epoch_sums.clone()
        self.best, self.elapsed = state.best, state.elapsed
        self.cpu_before = state.cpu_seconds
        self._rng_on_resume = state.rng[self.env.rank]
        if self.env.is_main:
            step, epoch = self.step, self.epoch
            self.steps_csv.truncate(lambda r: int(r["step"]) <= step)
            self.batches_csv.truncate(lambda r: int(r["step"]) <= step)
            self.metrics_csv.truncate(lambda r: int(r["epoch"]) < epoch)

    def restore_rng(self) -> None:
        """Last thing before the loop: model building and loading drew random numbers."""
        if self._rng_on_resume is not None:
            self._rng_on_resume.restore()

    def state(self, t0: float, rngs: list[RngState]) -> TrainState:
        """The run's state now (``rngs``: every rank's generators, in rank order)."""
        return TrainState(settings=self.s, model_state=self.model.state_dict(),
                          optimizer=self.optimizer.state_dict(), scheduler=self.scheduler.state_dict(),
                          epoch=self.epoch, batch=self.batch, step=self.step,
                          epoch_sums=self.epoch_sums.values.clone(), best=self.best,
                          elapsed=self.elapsed + time.monotonic() - t0, rng=rngs, world_size=self.env.world,
                          sampler=self.sampler.state_dict(), data_manifest_sha256=self.data_hash,
                          cpu_seconds=self.cpu_seconds)

    def save(self, t0: float) -> None:
        """Write state-last.pt and model-last.pt atomically (rank 0; all ranks give their RNG)."""
        rngs = _all_gather(RngState.capture(), self.env)
        if not self.env.is_main:
            return
        import pixnav_models

        state = self.state(t0, rngs)
        pixnav_models.save(self.model, self.out / "model-last.pt")  # atomic itself
        save_state(state, self.out / "state-last.pt")

    @property
    def cpu_seconds(self) -> float:
        """CPU seconds the run has trained, across resumes (``cpu_now``)."""
        return self.cpu_before + cpu_now() - self.cpu_t0

    @property
    def at_limit(self) -> bool:
        """The run has reached its step limit or its CPU budget."""
        return ((self.s.max_steps is not None and self.step >= self.s.max_steps)
                or (self.s.cpu_budget is not None and self.cpu_seconds >= self.s.cpu_budget))

    @property
    def finished(self) -> bool:
        """The run has reached its last epoch, its step limit or its CPU budget."""
        return self.epoch >= self.s.epochs or self.at_limit

    def epoch_loader(self) -> DataLoader:
        """The loader of the rest of the current epoch (from batch ``self.batch`` on)."""
        self.sampler.set_epoch(self.epoch, start=self.batch * self.s.batch_size)
        return self._loader(self.train_set, self.sampler,
                            torch.Generator().manual_seed(self.s.seed * 1_000_003 + self.epoch))

    def next_epoch(self, score: float) -> bool:
        """Move to the start of the next epoch, keeping ``score`` if it is the best so far;
        returns whether it is."""
        self.epoch, self.batch = self.epoch + 1, 0
        self.epoch_sums = _Sums()
        improved = self.best is None or score < self.best
        if improved:
            self.best = score
        return improved

    # -- steps
    def train_step(self, batch: dict, indices: list[int]) -> _Sums:
        batch = to_device(batch, self.device)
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
            row = {"step": self.step, "epoch": self.epoch, "batch": self.batch, **sums.means(), "lr": self.lr}
            self.steps_csv.append(row)
            if self.tb is not None:
                self.tb.step_row(row)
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
            batch = to_device(batch, self.device)
            out = self.model(batch)  # not the DDP wrapper: ranks may have unequal batch counts
            terms = pixnav_loss(out, batch)
            sums.add(_Sums.of(terms, {"mask_tracking": mask_tracking_loss(out, batch)}, names))
        self.model.train()
        _all_reduce(sums.values, self.env)
        return sums.means()

    def _loader(self, dataset, sampler, generator) -> DataLoader:
        # a generator of our own, so creating an iterator draws nothing from the global RNG
        return DataLoader(IndexedDataset(dataset), batch_size=self.s.batch_size, sampler=sampler,
                          num_workers=self.s.workers, collate_fn=collate_indexed,
                          pin_memory=self.device.type == "cuda", generator=generator)

    def end_epoch(self, t0: float) -> tuple[dict, dict, float]:
        train = self.epoch_sums.means()
        val = self.validate()
        if self.s.scheduler == "plateau" and self.batch == self.steps_per_epoch:
            self.scheduler.step(val.get("total", train["total"]))
        score = val.get("total", train["total"])
        if self.env.is_main:
            row = {"epoch": self.epoch, "step": self.step, "batches": self.batch,
                   **{f"train_{k}": v for k, v in train.items()}, **{f"val_{k}": v for k, v in val.items()},
                   "lr": self.lr, "time_s": round(self.elapsed + time.monotonic() - t0, 3)}
            self.metrics_csv.append(row)
            if self.tb is not None:
                self.tb.epoch_row(row)
            plot_losses(self.out)
            line = (f"epoch {self.epoch + 1}/{self.s.epochs} step {self.step}: train {train['total']:.4f} "
                    f"(acc {train['accuracy']:.3f})")
            if val:
                line += f", val {val['total']:.4f} (acc {val['accuracy']:.3f}, mask {val['mask_tracking']:.4f})"
            print(line + f", lr {self.lr:.3g}", file=sys.stderr, flush=True)
        return train, val, score


def train(settings: TrainSettings, resume: bool = False, model=None, train_set: Dataset | None = None,
          val_set: Dataset | None = None, data_hash: str | None = None,
          tensorboard: str | Path | None = None) -> TrainSummary:
    """Train (or with ``resume`` continue) the run ``settings.out``; returns where it ended.

    Without ``model``/``train_set`` the model comes from ``pixnav_models.build(settings.model,
    preset=settings.preset)`` and the data from ``settings.data``; passing them (with
    ``data_hash`` standing for the manifest's SHA-256) trains on in-memory data. Under
    torchrun (WORLD_SIZE > 1) it joins the process group (nccl on CUDA, gloo on the CPU)
    and trains with DDP; only rank 0 writes files. ``tensorboard``: a folder for TensorBoard
    event files of the CSVs' rows (``pixnav_models.tensorboard_log``).
    """
    env = dist_env_from_environ()
    if env.distributed and settings.cpu_budget is not None:
        raise TrainError("--cpu-budget counts one process's CPU time: train without torchrun to use it")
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
            model = initial_model(settings)
        if train_set is None:
            train_set, val_set, data_hash = open_datasets(settings, model)
        if data_hash is None:
            raise TrainError("train(): data_hash is required with an in-memory train_set")
        run = _Run(settings, env, device, model, train_set, val_set, data_hash, resume, tensorboard)
        try:
            return _loop(run)
        finally:
            if run.tb is not None:
                run.tb.close()
    finally:
        if started_group:
            dist.destroy_process_group()


def steps_note(max_steps: int, steps_per_epoch: int, epochs: int) -> str:
    """What a run whose epochs end before ``--max-steps`` says at its start (it stops with the epochs)."""
    total = steps_per_epoch * epochs
    return (f"--max-steps {max_steps} > the {total} steps of {epochs} epochs: training stops at {total}; "
            f"pass --epochs {math.ceil(max_steps / steps_per_epoch)}")


def initial_model(settings: TrainSettings):
    """The model a new run starts from: ``settings.init``'s weights and config (its registry name must be
    ``settings.model``), else a fresh ``build`` of the preset; ``model_overrides`` applied either way."""
    import dataclasses

    import pixnav_models

    if settings.init is None:
        return pixnav_models.build(settings.model, preset=settings.preset, **settings.model_overrides())
    start = pixnav_models.load(settings.init)
    if start.name != settings.model:
        raise TrainError(f"{settings.init}: holds {start.name!r}, not --model {settings.model!r}")
    model = pixnav_models.build(start.name, **{**dataclasses.asdict(start.config), **settings.model_overrides()})
    model.load_state_dict(start.state_dict())
    return model.train()


def _loop(run: _Run) -> TrainSummary:
    from tqdm import tqdm

    s, env = run.s, run.env
    # different dropout draws per rank, identical initial weights (seeded before building)
    torch.manual_seed(s.seed * 1_000_003 + 7919 * env.rank + 1)
    run.cpu_t0 = cpu_now()
    if run.resumed and run.finished:
        raise NothingToResume(run.out, run.step, run.epoch, s.epochs, s.max_steps, (run.cpu_seconds, s.cpu_budget))
    run.restore_rng()
    if env.is_main and s.max_steps is not None and s.max_steps > run.total_steps:
        print(steps_note(s.max_steps, run.steps_per_epoch, s.epochs), file=sys.stderr, flush=True)
    t0 = time.monotonic()
    train_means, val_means = {}, {}
    stopped = False
    while run.epoch < s.epochs and not stopped:
        if run.at_limit:  # the budget was crossed after the last epoch's save (by its validation): save the
            run.save(t0)  # same position again, so the state records CPU at or past the budget
            break
        loader = run.epoch_loader()
        # a with-block: an error from the loader (a damaged shard) clears the bar before it is printed
        with tqdm(total=run.steps_per_epoch, initial=run.batch, desc=f"epoch {run.epoch + 1}/{s.epochs}",
                  file=sys.stderr, disable=not env.is_main, dynamic_ncols=True, leave=False) as bar:
            try:
                for indices, batch in loader:
                    with deferred_signals():  # a step and its log rows land whole: a resume replays none twice
                        sums = run.train_step(batch, indices)
                    bar.update(1)
                    bar.set_postfix(loss=f"{sums.means()['total']:.4f}", lr=f"{run.lr:.2e}")
                    if run.at_limit:
                        stopped = run.batch < run.steps_per_epoch
                        break
                    if run.step % s.save_every == 0 and run.batch < run.steps_per_epoch:
                        run.save(t0)
            except KeyboardInterrupt:
                # Ctrl-C or SIGTERM between two steps: keep the last completed step (a save like
                # --save-every's); under torchrun the ranks stop apart, so only the last save stands
                if not env.distributed and run.batch < run.steps_per_epoch:
                    with deferred_signals():
                        run.save(t0)
                raise
        train_means, val_means, score = run.end_epoch(t0)
        if stopped:  # max_steps or the CPU budget mid-epoch: metrics row for the partial epoch, resumable position
            run.save(t0)
            break
        improved = run.next_epoch(score)
        run.save(t0)
        if improved and env.is_main:
            import pixnav_models

            pixnav_models.save(run.model, run.out / "model-best.pt")
    if env.is_main and not (run.out / "model-best.pt").exists() and (run.out / "model-last.pt").exists():
        # stopped before any epoch ended: the last model is the best there is
        import shutil

        shutil.copyfile(run.out / "model-last.pt", run.out / "model-best.pt")
    return TrainSummary(out=run.out, step=run.step, epoch=run.epoch, best=run.best,
                        last_train=train_means, last_val=val_means, cpu_seconds=run.cpu_seconds,
                        elapsed=run.elapsed + time.monotonic() - t0)


def read_steps(run: str | Path) -> list[dict[str, str]]:
    """The rows of RUN/steps.csv (strings, as written)."""
    with open(Path(run) / "steps.csv", newline="") as f:
        return list(csv.DictReader(f))
