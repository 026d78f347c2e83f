"""The torch loader (DESIGN §5, §6): a map-style Dataset with one item per episode.

An item is read from its episode's own chunks only (found by its time range in the
shard's chunk index), its SHA-256 is checked, and it is turned into the batch
contract by ``pixnav_data.batch.episode_item``, so training sees exactly what the
benchmark's preprocessing produces. Files open lazily, per process: the Dataset
pickles without open handles and works under a DataLoader with several workers.

Item keys and shapes (T = history, H x W = image_size or the stored size):
goal_rgb (3, H, W), goal_mask (1, H, W), goal_depth (1, H, W), obs_rgb (T, 3, H, W),
obs_depth (T, 1, H, W), valid (T,), action (T,), distance (T,), goal_pixel (T, 2),
goal_visible (T,); ``pixnav_data.batch.collate`` stacks them to (B, ...).
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch.utils.data import Dataset

from .batch import episode_item
from .errors import ManifestError
from .sim.errors import ConfigError
from .manifest import load_manifest, manifest_path, shard_path
from .shards import EpisodeEntry, ShardReader

MODALITIES = ("rgb", "depth")


class PixNavDataset(Dataset):
    """Episodes of one split of the dataset at ``root``.

    ``modalities``: which of rgb / depth to feed (the others come back as zeros);
    ``history``: T, steps per item (longer episodes are cut, shorter ones padded);
    ``image_size``: (H, W) to resize to, or None for the stored size.
    A damaged episode raises ShardError naming its shard and id; the others still read."""

    def __init__(self, root: str | Path, split: str, modalities: tuple[str, ...] = MODALITIES,
                 history: int = 64, image_size: tuple[int, int] | None = None):
        self.root = Path(root)
        self.split = split
        self.modalities = tuple(modalities)
        unknown = [m for m in self.modalities if m not in MODALITIES]
        if unknown or not self.modalities:
            raise ConfigError("modalities", f"{self.modalities!r}: choose from {MODALITIES}")
        if not isinstance(history, int) or history <= 0:
            raise ConfigError("history", f"must be a positive integer, got {history!r}")
        if image_size is not None:
            if len(image_size) != 2 or not all(isinstance(v, int) and v > 0 for v in image_size):
                raise ConfigError("image_size", f"must be (H, W) positive integers, got {image_size!r}")
            image_size = (int(image_size[0]), int(image_size[1]))
        self.history, self.image_size = history, image_size
        self.manifest = load_manifest(self.root)
        if split not in self.manifest["splits"]:
            raise ManifestError(str(manifest_path(self.root)),
                                f"no split {split!r} (has {sorted(self.manifest['splits'])})")
        self.entries: list[dict] = [row for row in self.manifest["episodes"] if row["split"] == split]
        """the manifest's index rows of this split, in item order"""
        self._index = [EpisodeEntry.from_dict(row) for row in self.entries]
        self._readers: dict[str, ShardReader] = {}

    def __len__(self) -> int:
        return len(self._index)

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_readers"] = {}
        return state

    def _reader(self, file: str) -> ShardReader:
        reader = self._readers.get(file)
        if reader is None:
            reader = self._readers[file] = ShardReader(shard_path(self.root, file))
        return reader

    def read_record(self, i: int):
        """The i-th episode as an EpisodeRecord (checksum checked)."""
        if not -len(self) <= i < len(self):
            raise IndexError(f"episode {i} of {len(self)} in split {self.split}")
        entry = self._index[i]
        return self._reader(entry.shard).read_episode(entry, verify_checksum=True)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        rec = self.read_record(i)
        return episode_item(rec.as_arrays(), history=self.history, image_size=self.image_size,
                            modalities=self.modalities)

    def close(self) -> None:
        """Close the open shard files (they reopen on the next read)."""
        for reader in self._readers.values():
            reader.close()
        self._readers = {}
