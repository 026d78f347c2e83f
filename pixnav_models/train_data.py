"""The data side of training: the resumable epoch order (``ResumableSampler``), the train and
validation splits of a dataset folder (``open_datasets``), the in-memory item cache
(``MemoryCache``) and the indexed loader items the batch log records.

Symbols: B episodes per process and batch, W processes (world size).
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

import torch
from torch.utils.data import Dataset, Sampler

from pixnav_data.dataset import collate_compact, to_float
from pixnav_models.errors import ConfigError, TrainError
from pixnav_models.train_settings import DEFAULT_VAL_SPLIT, TrainSettings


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
    # workers hand over compact items (uint8 images, uint16 depth) and the float conversion happens
    # once per batch in to_device; the in-memory cache re-packs float items and runs without workers
    kwargs = dict(modalities=tuple(cfg.modalities), history=window, image_size=tuple(cfg.image_size),
                  compact=not settings.cache)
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


class IndexedDataset(Dataset):
    """A dataset whose items carry their index, so the log records what was loaded."""

    def __init__(self, dataset: Dataset):
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, i: int) -> tuple[int, dict]:
        return i, self.dataset[i]


def collate_indexed(items: list[tuple[int, dict]]) -> tuple[list[int], dict[str, torch.Tensor]]:
    """(indices, batch of the DESIGN §6 contract)."""
    return [i for i, _ in items], collate_compact([item for _, item in items])


def to_device(batch: dict, device: torch.device) -> dict:
    """The batch on ``device`` as float tensors (compact batches converted once, here)."""
    return to_float(batch, device, non_blocking=True)
