"""The torch loader (DESIGN §5, §6): a map-style Dataset with one item per episode.

An item is read from its episode's own chunks only (found by its time range in the
shard's chunk index), its SHA-256 is checked, and it is turned into the batch
contract by ``pixnav_data.batch.episode_item``, so training sees exactly what the
benchmark's preprocessing produces. Files open lazily, per process: the Dataset
pickles without open handles and works under a DataLoader with several workers.

Symbols: B episodes, T = history, S <= T the steps an episode keeps, H x W =
image_size or the stored size.

Item keys and shapes: goal_rgb (3, H, W), goal_mask (1, H, W), goal_depth (1, H, W),
obs_rgb (T, 3, H, W), obs_depth (T, 1, H, W), valid (T,), action (T,), distance (T,),
goal_pixel (T, 2), goal_visible (T,); ``pixnav_data.batch.collate`` stacks them to (B, ...).

The compact form (``compact=True``), for loaders with worker processes. Float items
are mostly padding and four bytes a pixel: a 64-step item at 120 x 160 is 20 MB, and a
worker's batch of them costs more to hand to the main process through shared memory
than it took to decode. Compact items carry what was decoded and nothing more:

    key          dtype    shape          converted by ``to_float`` to
    goal_rgb     uint8    (3, H, W)      float32 k / 255
    goal_mask    uint8    (1, H, W)      float32 0/1
    goal_depth   uint16   (1, H, W)      float32 min(mm / 1000 / DEPTH_SCALE, 1) (millimetres, as stored)
    obs_rgb      uint8    (S, 3, H, W)   (T, 3, H, W), steps S.. zero; S = 0 when rgb is not fed
    obs_depth    uint16   (S, 1, H, W)   (T, 1, H, W), likewise; S = 0 when depth is not fed
    valid, action, distance, goal_pixel, goal_visible: as in the float form, (T, ...)

``collate_compact`` batches them in a worker (obs_* the kept steps back to back, (N, C, H, W)
with N the batch's valid steps; the rest stacked) and ``to_float`` turns the batch into the
contract's float batch once, in the main process or on the GPU: equal, element for
element, to ``collate`` of the float items (``tests/test_dataset_compact.py`` holds it to
that reference).
"""

from __future__ import annotations

import mmap
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset, default_collate

from . import DEFAULT_HISTORY
from .batch import BATCH_KEYS, DEPTH_SCALE, episode_item, resize_frame, resize_frames, step_labels
from .errors import ManifestError
from .sim.errors import ConfigError
from .episode_index import entry_at, table_rows
from .manifest import episode_table, load_manifest, manifest_path, shard_path
from .shards import EpisodeEntry, ShardReader

MODALITIES = ("rgb", "depth")
#: image keys of the compact form and their dtypes (the rest keep the float form's)
COMPACT_DTYPES = {"goal_rgb": torch.uint8, "goal_mask": torch.uint8, "goal_depth": torch.uint16,
                  "obs_rgb": torch.uint8, "obs_depth": torch.uint16}
#: compact keys whose first dimension is the kept steps S, padded to T by ``to_float``
STEP_KEYS = ("obs_rgb", "obs_depth")
_RGB_KEYS = ("goal_rgb", "obs_rgb")
_DEPTH_KEYS = ("goal_depth", "obs_depth")


class PixNavDataset(Dataset):
    """Episodes of one split of the dataset at ``root``.

    ``modalities``: which of rgb / depth to feed (the others come back as zeros);
    ``history``: T, steps per item (longer episodes are cut, shorter ones padded);
    ``image_size``: (H, W) to resize to, or None for the stored size;
    ``compact``: items in the compact form (module docstring) for ``collate_compact``
    and ``to_float``, instead of the float batch contract.
    A damaged episode raises ShardError naming its shard and id; the others still read."""

    def __init__(self, root: str | Path, split: str, modalities: tuple[str, ...] = MODALITIES,
                 history: int = DEFAULT_HISTORY, image_size: tuple[int, int] | None = None, compact: bool = False):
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
        if not isinstance(compact, bool):
            raise ConfigError("compact", f"must be True or False, got {compact!r}")
        self.history, self.image_size, self.compact = history, image_size, compact
        manifest = load_manifest(self.root, episodes=False)
        if split not in manifest["splits"]:
            raise ManifestError(str(manifest_path(self.root)),
                                f"no split {split!r} (has {sorted(manifest['splits'])})")
        # the split's index rows as Arrow columns (a few dozen bytes a row, in buffers a forked worker
        # shares), not a dict per row: at 300,000 episodes the dicts alone were hundreds of MB a worker
        self._index = episode_table(self.root, manifest).read(split=split)
        self.manifest = {k: v for k, v in manifest.items() if k != "episodes"}
        """the manifest without its episode rows"""
        self._readers: dict[str, ShardReader] = {}

    def __len__(self) -> int:
        return self._index.num_rows

    @property
    def entries(self) -> list[dict]:
        """The index rows of this split, in item order (made on each call: the Dataset holds columns)."""
        return table_rows(self._index)

    def entry(self, i: int) -> EpisodeEntry:
        """The index entry of item ``i``."""
        return entry_at(self._index, i)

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
        entry = self.entry(i % len(self))
        return self._reader(entry.shard).read_episode(entry, verify_checksum=True)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        rec = self.read_record(i)
        make = compact_item if self.compact else episode_item
        return make(rec.as_arrays(), history=self.history, image_size=self.image_size,
                    modalities=self.modalities)

    def close(self) -> None:
        """Close the open shard files (they reopen on the next read)."""
        for reader in self._readers.values():
            reader.close()
        self._readers = {}


# ---------------------------------------------------------------- the compact form


def depth_mm(depth: np.ndarray) -> np.ndarray:
    """Metres as a shard stores them (whole millimetres, read back as float32 mm / 1000) ->
    uint16 millimetres, exactly (the float32 error is under 0.005 mm at 65.535 m).
    (...) -> (...)."""
    return np.rint(np.asarray(depth, dtype=np.float64) * 1000.0).astype(np.uint16)


def compact_item(episode: dict, history: int = DEFAULT_HISTORY, image_size: tuple[int, int] | None = None,
                 modalities: tuple[str, ...] = MODALITIES) -> dict[str, torch.Tensor]:
    """One episode's raw arrays (as ``pixnav_data.batch.episode_item`` takes them, read from a
    shard) -> the compact item of the module docstring; ``to_float(collate_compact([...]))``
    equals ``collate([episode_item(...)])`` with the same arguments."""
    if history <= 0:
        raise ValueError(f"history must be positive, got {history}")
    H0, W0 = episode["goal_rgb"].shape[:2]
    S = min(int(len(episode["action"])), history)
    use_rgb, use_depth = "rgb" in modalities, "depth" in modalities
    goal_rgb = resize_frame(np.asarray(episode["goal_rgb"], dtype=np.uint8), image_size, cv2.INTER_AREA)
    h, w = goal_rgb.shape[:2]
    goal_mask = resize_frame(np.asarray(episode["goal_mask"], dtype=np.uint8), image_size, cv2.INTER_NEAREST)
    if use_depth:
        goal_depth = resize_frame(depth_mm(episode["goal_depth"]), image_size, cv2.INTER_NEAREST)
        obs_depth = resize_frames(depth_mm(np.asarray(episode["depth"])[:S]), image_size, cv2.INTER_NEAREST)
    else:
        goal_depth = np.zeros((h, w), np.uint16)
        obs_depth = np.zeros((0, h, w), np.uint16)
    if use_rgb:
        obs_rgb = resize_frames(np.asarray(episode["rgb"], dtype=np.uint8)[:S], image_size, cv2.INTER_AREA)
    else:
        obs_rgb = np.zeros((0, h, w, 3), np.uint8)
    item = {
        "goal_rgb": torch.from_numpy(np.ascontiguousarray(goal_rgb)).permute(2, 0, 1),  # (3, H, W)
        "goal_mask": torch.from_numpy(np.ascontiguousarray(goal_mask))[None],  # (1, H, W)
        "goal_depth": torch.from_numpy(np.ascontiguousarray(goal_depth))[None],  # (1, H, W)
        "obs_rgb": torch.from_numpy(np.ascontiguousarray(obs_rgb)).permute(0, 3, 1, 2),  # (S, 3, H, W)
        "obs_depth": torch.from_numpy(np.ascontiguousarray(obs_depth))[:, None],  # (S, 1, H, W)
    }
    item.update(step_labels(episode, S, history, H0, W0))
    return item


def collate_compact(items: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """Compact items -> a compact batch: obs_* are the episodes' kept steps back to back,
    (N, C, H, W) with N = sum of S (in item order; ``valid`` tells where each one ends), the
    other keys stacked to (B, ...). No padding travels: in a DataLoader worker a batch is
    pickled into shared memory, and a padded one would be twice the bytes of its frames.

    Float items pass too (their obs_* are T steps each), so a training loop can use this
    collate and ``to_float`` whichever form its dataset gives."""
    out = {}
    for k in BATCH_KEYS:
        vs = [it[k] for it in items]
        if k in STEP_KEYS and vs[0].dtype != torch.float32:
            out[k] = torch.cat(vs)  # (N, C, H, W)
        else:
            out[k] = default_collate(vs)  # (B, ...), in shared memory inside a worker
    return out


@lru_cache(maxsize=None)
def _lut(kind: str, device: str) -> torch.Tensor:
    """The float of every compact value, computed on the CPU the way the float form computes it
    (so a lookup is exact on any device): "rgb" (256,) k / 255, "depth" (65536,) mm -> model depth."""
    if kind == "rgb":
        table = _rgb_to_float(torch.arange(256, dtype=torch.uint8))
    else:
        table = _depth_to_float(torch.arange(65536, dtype=torch.int32).to(torch.uint16))
    return table.to(device)


def _rgb_to_float(v: torch.Tensor, out: torch.Tensor | None = None) -> torch.Tensor:
    # the float form's own arithmetic (images_to_tensors: .float().div_(255.0)), on the CPU;
    # copy_ then div_ in place: torch.div(v, 255.0, out=...) would first make a float copy of v
    out = v.float() if out is None else out.copy_(v)
    return out.div_(255.0)


def _depth_to_float(v: torch.Tensor, out: torch.Tensor | None = None) -> torch.Tensor:
    # images_to_tensors: float32 mm / 1000 (the reader), then / DEPTH_SCALE and clip, each a
    # correctly rounded float32 operation, as numpy does them
    out = v.float() if out is None else out.copy_(v)
    return out.div_(1000.0).div_(DEPTH_SCALE).clamp_(0.0, 1.0)


def _zeros_cpu(shape: tuple[int, ...]) -> torch.Tensor:
    """A float32 CPU tensor of zeros in memory of its own, mapped from the kernel's zero pages.

    Why not torch.zeros: the float batch is mostly padding (an episode of 21 steps in a window
    of 64), and a fresh 236 MB allocation (paper batch: 16 x 64 x 3 x 120 x 160) costs a page
    fault and a memset per 4 KB page, most of the main process's time in a loader with workers.
    Anonymous memory is zero already: only the pages written (the kept steps) or read (the
    models gather the valid steps only) cost anything. The tensor keeps the mapping alive."""
    n = 1
    for d in shape:
        n *= int(d)
    if n == 0:
        return torch.zeros(shape)
    return torch.frombuffer(mmap.mmap(-1, 4 * n), dtype=torch.float32).view(shape)


def to_float(batch: dict[str, torch.Tensor], device: str | torch.device | None = None,
             non_blocking: bool = False, lookup: bool | None = None) -> dict[str, torch.Tensor]:
    """A compact batch (``collate_compact``) -> the float batch of the DESIGN §6 contract on
    ``device`` (None: where it is): goal images (B, C, H, W) and obs_* (B, T, C, H, W) float32,
    the other keys moved as they are. Keys already in the float form pass through, so one call
    after the DataLoader serves compact and float datasets alike.

    Only each episode's kept steps are converted; the rest of obs_* is zeros. On the CPU the
    conversion is the float form's own arithmetic; elsewhere (``lookup``, the default off the
    CPU) it is a table lookup of values computed that way on the CPU, because a GPU divides by
    a scalar as a multiplication by its reciprocal and can differ in the last bit. Either way
    the result equals the float form exactly."""
    dev = torch.device(device) if device is not None else batch["valid"].device
    lookup = dev.type != "cpu" if lookup is None else lookup
    T = batch["valid"].shape[1]
    kept = [int(n) for n in batch["valid"].sum(1).tolist()]  # S of each episode
    out = {}
    for k, v in batch.items():
        v = v.to(dev, non_blocking=non_blocking)
        if k not in COMPACT_DTYPES or v.dtype == torch.float32:
            out[k] = v
            continue
        if v.dtype != COMPACT_DTYPES[k]:
            raise TypeError(f"{k}: {v.dtype} is neither the compact {COMPACT_DTYPES[k]} nor float32")
        if k == "goal_mask":
            out[k] = v.float()
            continue
        if lookup:
            table = _lut("rgb" if k in _RGB_KEYS else "depth", str(dev))
            convert = lambda src, dst: dst.copy_(table[src.int()])  # noqa: E731
        else:
            convert = _rgb_to_float if k in _RGB_KEYS else _depth_to_float
        if k not in STEP_KEYS:
            out[k] = convert(v, torch.empty(v.shape, dtype=torch.float32, device=dev))
            continue
        B, n_all = len(kept), sum(kept)
        if v.shape[0] not in (0, n_all):
            raise ValueError(f"{k}: {v.shape[0]} steps, but valid counts {n_all}")
        shape = (B, T) + tuple(v.shape[1:])  # (B, T, C, H, W)
        f = _zeros_cpu(shape) if dev.type == "cpu" else torch.zeros(shape, dtype=torch.float32, device=dev)
        at = 0
        for b, n in enumerate(kept if v.shape[0] else ()):  # none where the modality is not fed
            if n:
                convert(v[at:at + n], f[b, :n])
            at += n
        out[k] = f
    return out
