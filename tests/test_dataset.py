"""PixNavDataset: items are the batch contract of the written episodes, workers give
the same items as the main process, no open handle is pickled, bad arguments raise."""

from __future__ import annotations

import pickle

import pytest
import torch
from torch.utils.data import DataLoader

from pixnav_data.batch import BATCH_KEYS, collate, episode_item
from pixnav_data.dataset import PixNavDataset
from pixnav_data.errors import ManifestError
from pixnav_data.sim.errors import ConfigError
from synthetic_episodes import SMALL, make_dataset


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    path = tmp_path_factory.mktemp("ds")
    m, recs = make_dataset(path, shards=2, per_shard=3)
    make_dataset(path, split="val", shards=1, per_shard=3, seed=7, manifest=m, scene="procedural:1:100000")
    return path, recs


def test_items_are_the_batch_contract_of_what_was_written(root):
    path, recs = root
    ds = PixNavDataset(path, "train", history=16)
    assert len(ds) == 6 and [e["id"] for e in ds.entries] == sorted(recs)
    assert ds.manifest["splits"]["train"]["episodes"] == 6
    for i, row in enumerate(ds.entries):
        item = ds[i]
        want = episode_item(recs[row["id"]].as_arrays(), history=16)
        assert set(item) == set(BATCH_KEYS)
        for k in BATCH_KEYS:
            assert item[k].dtype == want[k].dtype and item[k].shape == want[k].shape, k
            tol = 0.0005 / 10 + 1e-7 if k in ("obs_depth", "goal_depth") else 0.0  # depth stored to 1 mm
            assert torch.allclose(item[k].float(), want[k].float(), atol=tol, rtol=0), k
        assert item["obs_rgb"].shape == (16, 3, SMALL.height, SMALL.width)
        assert int(item["valid"].sum()) == row["length"]


def test_resize_modalities_and_history(root):
    path, recs = root
    ds = PixNavDataset(path, "val", modalities=("rgb",), history=4, image_size=(24, 32))
    item = ds[0]
    assert item["obs_rgb"].shape == (4, 3, 24, 32) and item["goal_mask"].shape == (1, 24, 32)
    assert not item["obs_depth"].any() and not item["goal_depth"].any()
    assert item["obs_rgb"].any() and item["valid"].all()
    assert ds.entries[0]["split"] == "val" and len(ds) == 3


def test_workers_yield_the_same_items_as_the_main_process(root):
    path, _ = root
    ds = PixNavDataset(path, "train", history=12)
    ds[0]  # opens a file in the main process: it must not travel to the workers
    state = pickle.loads(pickle.dumps(ds))
    assert state._readers == {}
    batches = {}
    for workers in (0, 2):
        loader = DataLoader(ds, batch_size=2, num_workers=workers, collate_fn=collate, shuffle=False)
        batches[workers] = list(loader)
    assert len(batches[0]) == len(batches[2]) == 3
    for a, b in zip(batches[0], batches[2]):
        for k in BATCH_KEYS:
            assert torch.equal(a[k], b[k]), k


def test_bad_arguments(root):
    path, _ = root
    with pytest.raises(ManifestError, match="no split 'test'"):
        PixNavDataset(path, "test")
    with pytest.raises(ConfigError, match="modalities"):
        PixNavDataset(path, "train", modalities=("rgb", "lidar"))
    with pytest.raises(ConfigError, match="history"):
        PixNavDataset(path, "train", history=0)
    with pytest.raises(ConfigError, match="image_size"):
        PixNavDataset(path, "train", image_size=(0, 32))
    with pytest.raises(IndexError):
        PixNavDataset(path, "train")[6]
