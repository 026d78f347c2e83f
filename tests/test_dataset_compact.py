"""The compact loader path (PixNavDataset(compact=True) -> collate_compact -> to_float) against
today's float path (PixNavDataset() -> collate), the reference kept beside it: the same batch
tensors, bit for bit, with 0 and 2 workers, resized or not, for every modality set, episodes
cut and padded; the conversion tables hold every value the float form computes."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from pixnav_data.batch import BATCH_KEYS, collate, images_to_tensors
from pixnav_data.dataset import (COMPACT_DTYPES, STEP_KEYS, PixNavDataset, _lut, collate_compact,
                                 compact_item, depth_mm, to_float)
from pixnav_data.sim.errors import ConfigError
from synthetic_episodes import SMALL, make_dataset


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    path = tmp_path_factory.mktemp("ds")
    _, recs = make_dataset(path, shards=2, per_shard=4)
    return path, recs


def _batches(path, compact: bool, workers: int, **kw) -> list[dict]:
    ds = PixNavDataset(path, "train", compact=compact, **kw)
    loader = DataLoader(ds, batch_size=3, num_workers=workers, shuffle=False,
                        collate_fn=collate_compact if compact else collate)
    return [to_float(b) if compact else b for b in loader]


def _assert_same(got: dict, want: dict) -> None:
    assert set(got) == set(want) == set(BATCH_KEYS)
    for k in BATCH_KEYS:
        assert got[k].dtype == want[k].dtype and got[k].shape == want[k].shape, k
        assert torch.equal(got[k], want[k]), k


@pytest.mark.parametrize("kw", [
    dict(history=16),  # every episode padded (SMALL episodes have 3..12 steps)
    dict(history=5, image_size=(24, 32)),  # most cut, resized (area RGB, nearest depth and mask)
    dict(history=12, modalities=("rgb",), image_size=(30, 50)),
    dict(history=12, modalities=("depth",)),
])
def test_compact_batches_equal_todays_batches(root, kw):
    path, _ = root
    want = _batches(path, compact=False, workers=0, **kw)
    for workers in (0, 2):
        got = _batches(path, compact=True, workers=workers, **kw)
        assert len(got) == len(want) == 3
        for g, w in zip(got, want):
            _assert_same(g, w)


def test_compact_items_are_compact(root):
    path, recs = root
    ds = PixNavDataset(path, "train", history=64, compact=True)
    ref = PixNavDataset(path, "train", history=64)
    item, float_item = ds[0], ref[0]
    S = ds.entries[0]["length"]
    for k, dtype in COMPACT_DTYPES.items():
        assert item[k].dtype == dtype, k
    assert item["obs_rgb"].shape == (S, 3, SMALL.height, SMALL.width)
    assert item["obs_depth"].shape == (S, 1, SMALL.height, SMALL.width)
    nbytes = lambda it: sum(v.numel() * v.element_size() for v in it.values())  # noqa: E731
    assert nbytes(item) * 8 < nbytes(float_item)  # 1-2 bytes a pixel instead of 4, S steps instead of 64
    rgb_only = PixNavDataset(path, "train", history=64, modalities=("rgb",), compact=True)[0]
    assert rgb_only["obs_depth"].shape == (0, 1, SMALL.height, SMALL.width) and not rgb_only["goal_depth"].any()
    batch = collate_compact([ds[i] for i in range(3)])
    steps = sum(ds.entries[i]["length"] for i in range(3))
    for k in STEP_KEYS:
        assert batch[k].shape[0] == steps, k  # the kept steps back to back, no padding
    assert batch["goal_rgb"].shape == (3, 3, SMALL.height, SMALL.width) and batch["valid"].shape == (3, 64)


def test_tables_hold_the_float_forms_values():
    # every millimetre value as the shard reader returns it (float32 mm / 1000), through the float
    # form's own preprocessing, against the compact conversion by arithmetic and by lookup
    mm = np.arange(65536, dtype=np.uint16).reshape(256, 256)
    metres = mm.astype(np.float32) / np.float32(1000.0)
    assert np.array_equal(depth_mm(metres), mm)
    rgb = np.tile(np.arange(256, dtype=np.uint8)[None, :, None], (256, 1, 3))  # (256, 256, 3): k in column k
    want = images_to_tensors(rgb[None], metres[None], None, None)
    assert torch.equal(_lut("depth", "cpu").reshape(1, 256, 256), want["depth"][0])
    assert torch.equal(_lut("rgb", "cpu"), want["rgb"][0, 0, 0])
    # (lookup is the path off the CPU, where a division by a scalar may round differently)
    batch = {"valid": torch.ones(1, 1, dtype=torch.bool),
             "goal_rgb": torch.from_numpy(rgb).permute(2, 0, 1)[None],
             "obs_depth": torch.from_numpy(mm)[None, None]}  # one episode of one step: (N=1, 1, H, W)
    for lookup in (False, True):
        got = to_float(batch, lookup=lookup)
        assert torch.equal(got["obs_depth"][0, 0], want["depth"][0]), lookup
        assert torch.equal(got["goal_rgb"][0], want["rgb"][0]), lookup


def test_lookup_path_equals_arithmetic_path(root):
    path, _ = root
    ds = PixNavDataset(path, "train", history=8, image_size=(24, 32), compact=True)
    batch = collate_compact([ds[i] for i in range(len(ds))])
    _assert_same(to_float(batch, lookup=True), to_float(batch, lookup=False))


def test_float_batches_pass_through(root):
    path, _ = root
    ds = PixNavDataset(path, "train", history=8)
    batch = collate([ds[i] for i in range(3)])
    out = to_float(batch)
    for k in BATCH_KEYS:
        assert out[k] is batch[k], k
    # so a training loop can use collate_compact and to_float whichever form its dataset gives
    _assert_same(to_float(collate_compact([ds[i] for i in range(3)])), batch)
    compact = collate_compact([PixNavDataset(path, "train", history=8, compact=True)[i] for i in range(3)])
    once = to_float(compact)
    _assert_same(to_float(once), once)


def test_bad_inputs(root):
    path, recs = root
    with pytest.raises(ConfigError, match="compact"):
        PixNavDataset(path, "train", compact="yes")
    ds = PixNavDataset(path, "train", history=8, compact=True)
    batch = collate_compact([ds[0]])
    batch["obs_rgb"] = batch["obs_rgb"].to(torch.int16)
    with pytest.raises(TypeError, match="obs_rgb: torch.int16"):
        to_float(batch)
    batch = collate_compact([ds[0], ds[1]])
    batch["obs_depth"] = batch["obs_depth"][1:]
    with pytest.raises(ValueError, match="obs_depth: .* steps, but valid counts"):
        to_float(batch)
    with pytest.raises(ValueError, match="history"):
        compact_item(next(iter(recs.values())).as_arrays(), history=0)
