"""What defines a training run: the presets (paper Table 7 and cpu-small) and ``TrainSettings``,
the one dataclass that gives the command line its options, defaults and per-field validation.

``make_settings`` builds the settings of a new run from a preset; ``resume_settings``
(``pixnav_models.checkpoint``) reads them back from a run's state file. The training loop is
``pixnav_models.train``, which re-exports every public name of this module.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

from pixnav_models.errors import ConfigError

OPTIMIZERS = ("adam", "adamw")
SCHEDULERS = ("linear", "cosine", "plateau")
PRESETS = ("paper", "cpu-small")
DEVICES = ("cpu", "cuda")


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
    init: str | None = None
    """model file whose weights (and config) a new run starts from instead of fresh ones; None = fresh"""
    cpu_budget: float | None = None
    """stop once the run's process CPU time (user + system, this process and its DataLoader workers,
    counted across resumes) reaches this many seconds; None = no limit"""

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
        if self.cpu_budget is not None and not (self.cpu_budget > 0 and math.isfinite(self.cpu_budget)):
            raise ConfigError("cpu_budget", f"must be a positive number of seconds, got {self.cpu_budget}")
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
RESUMABLE_CHANGES = ("workers", "max_steps", "device", "data", "cache", "cpu_budget", "init")


def make_settings(model: str, data: str, out: str, preset: str = "paper", **overrides) -> TrainSettings:
    """Settings of a new run: the preset's Table 7 row, then ``overrides`` (None = keep)."""
    hyper = asdict(preset_hyper(model, preset))
    given = {k: v for k, v in overrides.items() if v is not None}
    unknown = set(given) - {f.name for f in fields(TrainSettings)}
    if unknown:
        raise ConfigError(sorted(unknown)[0], "not a training setting")
    return TrainSettings(model=model, data=str(data), out=str(out), preset=preset, **{**hyper, **given})
