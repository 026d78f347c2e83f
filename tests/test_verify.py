"""verify_dataset finds every kind of damage and names it; where the damage is inside
one episode, the loader raises on that episode and still reads the others."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pixnav_data.dataset import PixNavDataset
from pixnav_data.errors import ManifestError, ShardError
from pixnav_data.manifest import load_manifest, manifest_path
from pixnav_data.shards import ShardReader, write_shard
from pixnav_data.verify import verify_dataset, verify_shard
from synthetic_episodes import SMALL, make_dataset, shard_records

SHARD = "train-00001.mcap"
VICTIM = "train-00001-0001"


@pytest.fixture
def dataset(tmp_path):
    m, recs = make_dataset(tmp_path, shards=2, per_shard=3)
    return tmp_path, m, recs


def chunk_of(root, episode: str):
    """(summary, chunk index) of the episode's first chunk."""
    row = next(e for e in load_manifest(root)["episodes"] if e["id"] == episode)
    with ShardReader(root / "shards" / row["shard"]) as r:
        s = r.summary
    return s, next(c for c in s.chunk_indexes if c.message_start_time == row["log_time_start"])


def flip(path, offset: int) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= 0x5A
    path.write_bytes(bytes(data))


def loader_outcome(root):
    """{episode id: None if it read, else the ShardError}."""
    ds = PixNavDataset(root, "train", history=SMALL.max_steps)
    out = {}
    for i, row in enumerate(ds.entries):
        try:
            item = ds[i]
            assert item["valid"].sum() == row["length"]
            out[row["id"]] = None
        except ShardError as e:
            out[row["id"]] = e
    return out


def assert_only_victim_fails(root, match: str):
    outcome = loader_outcome(root)
    err = outcome.pop(VICTIM)
    assert isinstance(err, ShardError) and (err.shard, err.episode) == (SHARD, VICTIM)
    assert match in str(err)
    assert all(v is None for v in outcome.values()) and len(outcome) == 5


def test_a_whole_dataset_verifies(dataset):
    root, _, _ = dataset
    assert verify_dataset(root) == []
    assert all(v is None for v in loader_outcome(root).values())


def test_byte_flipped_in_compressed_chunk_data(dataset):
    root, _, _ = dataset
    _, ci = chunk_of(root, VICTIM)
    header = 9 + 8 + 8 + 8 + 4 + 4 + len("zstd") + 8
    flip(root / "shards" / SHARD, ci.chunk_start_offset + header + ci.compressed_size // 2)
    problems = verify_dataset(root)
    assert f"{SHARD}: file SHA-256 differs from the manifest's" in problems
    assert any(p.startswith(f"{SHARD} episode {VICTIM} offset {ci.chunk_start_offset}: chunk:") for p in problems)
    assert_only_victim_fails(root, "chunk")


@pytest.mark.parametrize("field, at", [("record length", 1), ("start time", 9 + 1), ("uncompressed CRC", 9 + 24 + 2)])
def test_byte_flipped_in_a_chunk_header(dataset, field, at):
    root, _, _ = dataset
    _, ci = chunk_of(root, VICTIM)
    flip(root / "shards" / SHARD, ci.chunk_start_offset + at)
    problems = verify_dataset(root)
    assert any(p.startswith(f"{SHARD} episode {VICTIM} offset {ci.chunk_start_offset}: chunk:") for p in problems), \
        (field, problems)
    assert_only_victim_fails(root, f"offset {ci.chunk_start_offset}")


def test_byte_flipped_in_the_summary(dataset):
    root, _, _ = dataset
    summary, _ = chunk_of(root, VICTIM)
    path = root / "shards" / SHARD
    flip(path, summary.summary_start + (path.stat().st_size - summary.summary_start) // 2)
    problems = verify_dataset(root)
    assert f"{SHARD} offset {summary.summary_start}: summary section fails its CRC" in problems
    # the summary serves the whole shard: its episodes refuse to read, the other shard's still do
    outcome = loader_outcome(root)
    assert all(("summary" in str(v)) if k.startswith("train-00001") else v is None for k, v in outcome.items())


def test_payload_rewritten_with_valid_compression_and_crcs(dataset):
    root, _, recs = dataset
    altered = shard_records(SMALL, "train", 1, 3)
    altered[1].rgb[0, 3, 3] ^= 0xFF
    path = root / "shards" / SHARD
    write_shard(path, altered, SMALL)  # the old manifest stays
    assert verify_shard(path) == [], "the file is internally whole: only the episode checksum can tell"
    problems = verify_dataset(root)
    assert f"{SHARD} episode {VICTIM} offset {chunk_of(root, VICTIM)[1].chunk_start_offset}: " \
           "episode checksum mismatch (content changed)" in problems
    assert not any("train-00001-0000" in p or "train-00001-0002" in p for p in problems)
    shallow = verify_dataset(root, deep=False)  # file-level only: no episode named
    assert f"{SHARD}: file SHA-256 differs from the manifest's" in shallow
    assert all(p.startswith(f"{SHARD}: ") for p in shallow)
    assert_only_victim_fails(root, "checksum mismatch")


def test_truncated_shard(dataset):
    root, m, _ = dataset
    path = root / "shards" / SHARD
    size = path.stat().st_size
    path.write_bytes(path.read_bytes()[: size * 2 // 3])
    problems = verify_dataset(root)
    assert f"{SHARD}: {size * 2 // 3} bytes, the manifest says {size} (truncated)" in problems
    assert any(p.startswith(f"{SHARD} offset") and "truncated" in p for p in problems)
    assert any(p.startswith(f"{SHARD} episode train-00001-0002") for p in problems)
    outcome = loader_outcome(root)
    assert all((v is not None) == k.startswith("train-00001") for k, v in outcome.items())


def test_deleted_shard(dataset):
    root, _, _ = dataset
    (root / "shards" / SHARD).unlink()
    assert verify_dataset(root) == [f"{SHARD}: missing file"]
    outcome = loader_outcome(root)
    assert all(("missing file" in str(v)) == k.startswith("train-00001") for k, v in outcome.items())


def test_edited_manifest(dataset):
    root, _, _ = dataset
    path = manifest_path(root)
    m = json.loads(path.read_text())
    m["splits"]["train"]["episodes"] = 7
    path.write_text(json.dumps(m, indent=1))
    problems = verify_dataset(root)
    assert f"{path}: sha256 does not match its content (edited?)" in problems
    assert any("says 7 episodes" in p for p in problems)
    with pytest.raises(ManifestError, match="sha256"):
        PixNavDataset(root, "train")


def test_unlisted_shard_and_wrong_schema(dataset, monkeypatch):
    root, _, _ = dataset
    from pixnav_data import shards
    monkeypatch.setitem(shards.CHANNELS, "/camera/depth", "foxglove.CompressedImage")
    path = root / "shards" / "train-00009.mcap"
    write_shard(path, shard_records(SMALL, "train", 9, 1), SMALL)
    monkeypatch.undo()
    problems = verify_dataset(root)
    assert problems == ["train-00009.mcap: shard file not listed in the manifest"]
    bad = verify_shard(path)
    assert any("channel /camera/depth: schema 'foxglove.CompressedImage'" in p for p in bad)
    with pytest.raises(ShardError, match="/camera/depth"):
        ShardReader(path).summary


def test_episode_time_range_moved_in_the_manifest(dataset):
    """The manifest (re-hashed) points one episode at a range its chunks do not fill."""
    root, m, _ = dataset
    from pixnav_data.manifest import write_manifest
    row = next(e for e in m["episodes"] if e["id"] == VICTIM)
    row["log_time_end"] -= 1
    write_manifest(root, m)
    problems = verify_dataset(root)
    assert any(p.startswith(f"{SHARD} episode {VICTIM}") for p in problems)
    assert any("disagrees with the manifest" in p for p in problems)
    assert np.sum([p.startswith("train-00000") for p in problems]) == 0
