"""A training run's state as a type: ``TrainState`` (what ``RUN/state-last.pt`` holds) and
``RngState`` (one process's random generators), with their file form, saving, loading and
what ``--resume`` reads from them.

On disk (``torch.save`` of a dict, read back with ``weights_only=True``), in this key order::

    format                 STATE_FORMAT (1)
    settings               the run's TrainSettings as a dict
    model_name             settings["model"] (registry name)
    model_state            model.state_dict()
    optimizer, scheduler   their state_dict()
    epoch, batch, step     the position: completed epochs, batches of this epoch, optimiser steps
    epoch_sums             float64 (n_terms + 2,): this epoch's count-weighted loss sums so far
    best                   lowest epoch loss so far (None before the first epoch ends)
    elapsed                seconds trained before this save
    rng                    one dict per rank: torch (CPU) state, python random.getstate(),
                           numpy {key (624,) int64, pos, has_gauss, cached}, cuda (when in use)
    world_size             processes of the run (a resume needs as many)
    sampler                ResumableSampler.state_dict() of rank 0
    data_manifest_sha256   the dataset manifest's own SHA-256 (a resume checks it)
    cpu_seconds            process CPU time (user + system, DataLoader workers included) trained
                           before this save (issue 24; older files lack it: read as 0)

Files written before this module existed have exactly this layout but ``cpu_seconds``, and
``TrainState.to_dict`` writes it unchanged otherwise (the settings added since, ``init`` and
``cpu_budget``, are left out of the settings dict while unset), so a run started by older code
resumes here and the other way round.
The model files beside it (``model-last.pt``, ``model-best.pt``) are ``pixnav_models.save``'s.
"""

from __future__ import annotations

import random
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch

from pixnav_core.fileio import atomic_save
from pixnav_models.errors import ConfigError, TrainError
from pixnav_models.train_settings import RESUMABLE_CHANGES, TrainSettings

STATE_FORMAT = 1
#: settings added after the format was fixed, written only when set (older code reads the rest)
UNSET_OMITTED = ("init", "cpu_budget")
#: the state file of a run folder
STATE_FILE = "state-last.pt"


@dataclass(frozen=True)
class RngState:
    """Every random generator of one process: torch (CPU), python, numpy (legacy global), CUDA."""

    torch: torch.Tensor
    """torch.get_rng_state(), uint8"""
    python: tuple
    """random.getstate()"""
    numpy_key: torch.Tensor
    """(624,) int64: the MT19937 key of np.random.get_state()"""
    numpy_pos: int
    numpy_has_gauss: int
    numpy_cached: float
    cuda: torch.Tensor | None = None
    """torch.cuda.get_rng_state() when CUDA was initialised, else None"""

    @classmethod
    def capture(cls) -> "RngState":
        """This process's generators now."""
        np_state = np.random.get_state()
        cuda = torch.cuda.get_rng_state() if torch.cuda.is_available() and torch.cuda.is_initialized() else None
        return cls(torch=torch.get_rng_state(), python=random.getstate(),
                   numpy_key=torch.from_numpy(np_state[1].astype(np.int64)), numpy_pos=int(np_state[2]),
                   numpy_has_gauss=int(np_state[3]), numpy_cached=float(np_state[4]), cuda=cuda)

    def restore(self) -> None:
        """Set this process's generators to this state (CUDA's only where CUDA is available)."""
        torch.set_rng_state(self.torch)
        random.setstate(self.python)
        np.random.set_state(("MT19937", self.numpy_key.numpy().astype(np.uint32), self.numpy_pos,
                             self.numpy_has_gauss, self.numpy_cached))
        if self.cuda is not None and torch.cuda.is_available():
            torch.cuda.set_rng_state(self.cuda)

    def to_dict(self) -> dict:
        d = {"torch": self.torch, "python": self.python,
             "numpy": {"key": self.numpy_key, "pos": self.numpy_pos, "has_gauss": self.numpy_has_gauss,
                       "cached": self.numpy_cached}}
        if self.cuda is not None:
            d["cuda"] = self.cuda
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "RngState":
        n = d["numpy"]
        return cls(torch=d["torch"], python=d["python"], numpy_key=n["key"], numpy_pos=n["pos"],
                   numpy_has_gauss=n["has_gauss"], numpy_cached=n["cached"], cuda=d.get("cuda"))


@dataclass
class TrainState:
    """Everything a run needs to continue exactly where it was saved (see the module docstring)."""

    settings: TrainSettings
    model_state: dict
    optimizer: dict
    scheduler: dict
    epoch: int
    """completed epochs"""
    batch: int
    """batches of epoch ``epoch`` done"""
    step: int
    """optimiser steps done"""
    epoch_sums: torch.Tensor
    """float64 (n_terms + 2,): the epoch's count-weighted loss sums so far (train._Sums.values)"""
    best: float | None
    """lowest epoch loss so far, the one model-best.pt was saved at"""
    elapsed: float
    """seconds trained up to this save"""
    rng: list[RngState]
    """one per rank, in rank order"""
    world_size: int
    sampler: dict
    """rank 0's ResumableSampler.state_dict()"""
    data_manifest_sha256: str
    cpu_seconds: float = 0.0
    """process CPU seconds (user + system, DataLoader workers included) trained up to this save"""

    def to_dict(self) -> dict:
        """The state file's dict: the keys (and their order) the format has always had, then cpu_seconds."""
        settings = {k: v for k, v in asdict(self.settings).items() if not (k in UNSET_OMITTED and v is None)}
        return {"format": STATE_FORMAT, "settings": settings, "model_name": self.settings.model,
                "model_state": self.model_state, "optimizer": self.optimizer, "scheduler": self.scheduler,
                "epoch": self.epoch, "batch": self.batch, "step": self.step, "epoch_sums": self.epoch_sums,
                "best": self.best, "elapsed": self.elapsed, "rng": [r.to_dict() for r in self.rng],
                "world_size": self.world_size, "sampler": self.sampler,
                "data_manifest_sha256": self.data_manifest_sha256, "cpu_seconds": self.cpu_seconds}

    @classmethod
    def from_dict(cls, d: dict) -> "TrainState":
        return cls(settings=TrainSettings(**d["settings"]), model_state=d["model_state"], optimizer=d["optimizer"],
                   scheduler=d["scheduler"], epoch=d["epoch"], batch=d["batch"], step=d["step"],
                   epoch_sums=d["epoch_sums"], best=d["best"], elapsed=d["elapsed"],
                   rng=[RngState.from_dict(r) for r in d["rng"]], world_size=d["world_size"],
                   sampler=d["sampler"], data_manifest_sha256=d["data_manifest_sha256"],
                   cpu_seconds=float(d.get("cpu_seconds", 0.0)))

    def check_resumes(self, path: Path, data_dir: str, data_hash: str, world: int) -> None:
        """TrainError unless a resume on this dataset (manifest hash) with ``world`` processes may
        continue this state."""
        if self.data_manifest_sha256 != data_hash:
            raise TrainError(f"{path}: data manifest hash {self.data_manifest_sha256[:12]}... differs from "
                             f"{Path(data_dir) / 'manifest.json'} ({data_hash[:12]}...); the dataset changed")
        if self.world_size != world:
            raise TrainError(f"{path}: the run used {self.world_size} processes, this resume has {world}")


def save_state(state: TrainState, path: Path) -> None:
    """Write ``state`` to ``path`` atomically (temporary file + rename)."""
    atomic_torch_save(state.to_dict(), path)


def load_state(path: Path) -> TrainState:
    """The state in ``path``; TrainError (one line naming the file) when there is none, or it is
    unreadable or not a state file of STATE_FORMAT."""
    from pixnav_models.registry import torch_load_problem

    if not path.is_file():
        raise TrainError(f"{path}: no training state to resume (run without --resume to start)")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # a truncated or foreign file: name it in one line
        raise TrainError(f"{path}: not a readable training state: {torch_load_problem(path, exc)}") from exc
    if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
        raise TrainError(f"{path}: not a pixnav-train state file of format {STATE_FORMAT}")
    return TrainState.from_dict(state)


def resume_settings(out: str | Path, **overrides) -> TrainSettings:
    """Settings of the run in ``out`` (from its state file). ``overrides`` (None = keep)
    may change only RESUMABLE_CHANGES; any other value that differs is an error."""
    path = Path(out) / STATE_FILE
    settings = load_state(path).settings
    saved = asdict(settings)
    changes = {}
    for key, value in overrides.items():
        if value is None or key == "out":
            continue
        if key not in saved:
            raise ConfigError(key, "not a training setting")
        if value != saved[key]:
            if key not in RESUMABLE_CHANGES:
                raise TrainError(f"{path}: --{key.replace('_', '-')} {value} differs from "
                                 f"the run's {saved[key]}; a resumed run keeps its settings")
            changes[key] = value
    return replace(settings, out=str(out), **changes)


def seed_everything(seed: int) -> None:
    """Seed python, numpy and torch (all devices) from one integer."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def atomic_torch_save(obj, path: Path) -> None:
    """torch.save to a temporary file renamed onto ``path``: a kill leaves the old file or the new,
    a full disk an OSError naming ``path`` (``atomic_save``)."""
    atomic_save(path, lambda out: torch.save(obj, out))
