"""manifest.json: content, self-hash, splits added by later runs, consistency checks,
determinism and atomic writes."""

from __future__ import annotations

import hashlib
import json

import pytest

from pixnav_data import GENERATOR_VERSION
from pixnav_data.errors import ManifestError
from pixnav_data.manifest import (FORMAT_VERSION, add_split, canonical_json, check_manifest, load_manifest, manifest_path,
                                  new_manifest, path_length_histogram, write_manifest)
from pixnav_data.shards import shard_file, write_shard
from synthetic_episodes import SMALL, make_dataset, make_record

EPISODE_FIELDS = {"id", "split", "shard", "index", "log_time_start", "log_time_end", "scene", "difficulty",
                  "geodesic", "length", "oracle_success", "path_length", "messages", "checksum"}


def test_manifest_records_config_scenes_shards_index_and_statistics(tmp_path):
    m, recs = make_dataset(tmp_path, shards=2, per_shard=3)
    loaded = load_manifest(tmp_path)
    on_disk = json.loads(manifest_path(tmp_path).read_text())
    assert {k: v for k, v in loaded.items() if k != "episodes"} == on_disk and "episodes" not in on_disk
    index = (tmp_path / "episodes.parquet").read_bytes()
    assert on_disk["episode_index"] == {"file": "episodes.parquet", "bytes": len(index), "rows": 6,
                                        "sha256": hashlib.sha256(index).hexdigest()}
    assert (loaded["format_version"], loaded["generator_version"]) == (FORMAT_VERSION, GENERATOR_VERSION)
    assert loaded["config"]["sim"] == SMALL.to_dict() and loaded["config"]["rgb_codec"] == "png"
    sp = loaded["splits"]["train"]
    assert (sp["seed"], sp["generation"], sp["episodes"], sp["shards"]) == (0, {"episodes": 6}, 6, 2)
    assert sp["scenes"] == [{"id": "procedural:1:0", "content_hash": "sha256:" + "ab" * 32, "up": "y"}]
    assert sp["difficulty_counts"] == {"easy": 2, "medium": 2, "hard": 2}
    for row in loaded["shards"]:
        data = (tmp_path / "shards" / row["file"]).read_bytes()
        assert (row["bytes"], row["sha256"]) == (len(data), hashlib.sha256(data).hexdigest())
        assert row["episodes"] == 3 and row["difficulty_counts"] == {"easy": 1, "medium": 1, "hard": 1}
    assert [e["id"] for e in loaded["episodes"]] == sorted(recs)
    for e in loaded["episodes"]:
        assert set(e) == EPISODE_FIELDS
        r = recs[e["id"]]
        assert (e["scene"], e["difficulty"], e["geodesic"], e["length"], e["oracle_success"], e["path_length"]) == \
               (r.scene_id, r.difficulty, r.geodesic, r.num_steps, r.oracle_success, r.path_length)
    stats = sp["statistics"]
    for d in ("easy", "medium", "hard"):
        wins = sum(r.oracle_success for r in recs.values() if r.difficulty == d)
        assert stats["oracle_success"][d] == {"episodes": 2, "successes": wins, "rate": wins / 2}
    assert sum(stats["path_length_histogram"]["counts"]) == 6
    assert stats["rejections"] == {"geodesic_out_of_range": 7, "no_candidate_pixel": 2}
    assert check_manifest(loaded) == []


def test_self_hash_is_over_canonical_json_and_catches_an_edit(tmp_path):
    make_dataset(tmp_path, shards=1)
    path = manifest_path(tmp_path)
    m = json.loads(path.read_text())
    body = canonical_json({k: v for k, v in m.items() if k != "sha256"})
    assert m["sha256"] == hashlib.sha256(body).hexdigest()
    m["splits"]["train"]["seed"] += 1
    path.write_text(json.dumps(m, indent=1))
    with pytest.raises(ManifestError, match="sha256"):
        load_manifest(tmp_path)
    path.write_text("{not json")
    with pytest.raises(ManifestError, match="unreadable"):
        load_manifest(tmp_path)
    path.unlink()
    with pytest.raises(ManifestError, match="missing"):
        load_manifest(tmp_path)


def test_a_second_run_adds_a_split_and_a_shared_scene_is_refused(tmp_path):
    m, _ = make_dataset(tmp_path, split="train", shards=1, scene="procedural:1:0")
    m2, _ = make_dataset(tmp_path, split="val", shards=1, seed=5, manifest=m, scene="procedural:1:100000")
    loaded = load_manifest(tmp_path)
    assert sorted(loaded["splits"]) == ["train", "val"] and loaded["splits"]["val"]["seed"] == 5
    assert {e["split"] for e in loaded["episodes"]} == {"train", "val"}
    assert [s["file"] for s in loaded["shards"]] == ["train-00000.mcap", "val-00000.mcap"]
    assert check_manifest(loaded) == []
    with pytest.raises(ManifestError, match="already in split train"):
        make_dataset(tmp_path / "x", split="test", shards=1, manifest=m2, scene="procedural:1:0")
    with pytest.raises(ManifestError, match="split 'val' is already"):
        make_dataset(tmp_path / "y", split="val", shards=1, manifest=m2, scene="procedural:9:9")
    with pytest.raises(ManifestError, match="configuration differs"):
        make_dataset(tmp_path / "z", cfg=SMALL.replace(hfov_deg=90.0), split="test", shards=1,
                     manifest=m2, scene="procedural:9:9")


def test_check_manifest_reports_imbalance_and_wrong_counts(tmp_path):
    (tmp_path / "shards").mkdir()
    recs = [make_record(SMALL, "train", 0, i, d, seed=i) for i, d in enumerate(["easy", "easy", "easy", "hard"])]
    info = write_shard(tmp_path / "shards" / shard_file("train", 0), recs, SMALL)
    m = add_split(new_manifest(SMALL), "train", cfg=SMALL, seed=0,
                  scenes=[{"id": "procedural:1:0", "content_hash": "h", "up": "y"}], shards=[info],
                  difficulties=["easy", "medium", "hard"], generation={}, rejections={})
    problems = check_manifest(m)
    assert len(problems) == 1 and "unbalanced" in problems[0] and "split train" in problems[0]
    m["shards"][0]["episodes"] = 5
    m["splits"]["train"]["statistics"]["oracle_success"]["easy"]["successes"] += 1
    problems = check_manifest(m)
    assert any("train-00000.mcap: says 5 episodes" in p for p in problems)
    assert any("statistics disagree" in p for p in problems)
    with pytest.raises(ManifestError, match="difficulty hard was not requested"):
        add_split(new_manifest(SMALL), "train", cfg=SMALL, seed=0,
                  scenes=[{"id": "procedural:1:0", "content_hash": "h", "up": "y"}], shards=[info],
                  difficulties=["easy"], generation={}, rejections={})


def test_same_records_give_a_byte_identical_manifest(tmp_path):
    make_dataset(tmp_path / "a")
    make_dataset(tmp_path / "b")
    assert manifest_path(tmp_path / "a").read_bytes() == manifest_path(tmp_path / "b").read_bytes()
    assert not list(tmp_path.rglob("*.tmp"))


def test_write_replaces_atomically(tmp_path):
    m, _ = make_dataset(tmp_path, shards=1)
    m["generator_version"] = "other"
    write_manifest(tmp_path, m)
    assert load_manifest(tmp_path)["generator_version"] == "other"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["episodes.parquet", "manifest.json", "shards"]


def test_path_length_histogram_bins():
    h = path_length_histogram([0.0, 0.49, 0.5, 15.9, 99.0], SMALL)
    assert h["edges"][0] == 0 and h["edges"][-1] == 3.0  # 12 steps x 0.25 m
    assert h["counts"][0] == 2 and h["counts"][1] == 1 and h["counts"][-1] == 2 and sum(h["counts"]) == 5
