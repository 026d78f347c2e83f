"""Damage beyond a single flip (issue 26): on a dataset the generator made, 1,000 random byte flips
and 100 truncations of a shard and as many of its manifest (``tests/damage.py`` runs them on
copies, in-process), a shard swapped for another run's, a shard duplicated or missing, and
manifests edited by hand. Each is caught by ``verify`` and named (shard, episode, what), nothing
raises a traceback, and the loader refuses every damaged episode with a ShardError naming it
(or returns it equal to the undamaged one: damage it does not read); a few runs of
``pixnav-gen verify`` in subprocesses prove the command's lines and exit status."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import damage
from pixnav_data import generate as gen
from pixnav_data.episode_index import INDEX_NAME, write_index
from pixnav_data.manifest import load_manifest, manifest_path, write_manifest
from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.scenes import resolve_scenes
from pixnav_data.verify import verify_dataset

CFG = SimConfig(height=24, width=32)
SHARD, OTHER = "train-00000.mcap", "train-00001.mcap"
FLIPS, TRUNCATIONS = 1000, 100


def _generate(out: Path, seed: int) -> Path:
    gen.generate(out, resolve_scenes(["procedural:1:5"]),
                 gen.GenSettings(episodes=4, episodes_per_shard=2, seed=seed, difficulties=("easy",)), CFG,
                 workers=1, progress=False)
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two datasets of two shards of two episodes each, made by the generator with other seeds."""
    d = tmp_path_factory.mktemp("damage")
    a, b = _generate(d / "a", 3), _generate(d / "b", 4)
    assert verify_dataset(a) == [] and verify_dataset(b) == []
    return a, b


@pytest.fixture(scope="module")
def campaign(runs, tmp_path_factory):
    camp = damage.Campaign(runs[0], tmp_path_factory.mktemp("damage-work") / "copy", SHARD)
    trials = camp.run(FLIPS, TRUNCATIONS, seed=26)
    summary = damage.summarise(trials)
    print(json.dumps(summary, indent=1))  # the counts of the README's reliability table (pytest -s)
    return camp, trials, summary


def test_every_random_flip_and_truncation_of_a_shard_is_caught_and_named(campaign):
    camp, trials, _ = campaign
    rows = trials["shard"]
    assert len(rows) == FLIPS + TRUNCATIONS
    assert sum(t["tracebacks"] for t in rows) == 0
    assert all(t["verify"] and t["verify_named"] for t in rows), \
        [(t, damage.replay(camp, t)) for t in rows if not t["verify_named"]][:3]
    for t in rows:  # the loader never hands out a damaged episode, and names each it refuses
        assert t["loader"]["DAMAGED"] == 0 and t["loader"]["misnamed"] == 0, t
        assert sum(t["loader"].values()) == len(camp.truth)
    # the shard alone (no manifest: CRCs, structure, its own index) catches every flip too
    assert all(t["alone"] for t in rows), [(t["offset"], t["where"]) for t in rows if not t["alone"]][:5]
    # and every part of the file was hit
    hit = {t["where"] for t in rows if t["kind"] == "flip"}
    assert {"chunk zstd data", "chunk times, size and CRC", "metadata pixnav.index body", "footer body",
            "chunk_index body"} <= hit, hit


def test_every_random_flip_and_truncation_of_the_manifest_is_caught_or_changes_nothing(campaign):
    camp, trials, _ = campaign
    rows = trials["manifest"]
    assert len(rows) == FLIPS + TRUNCATIONS
    assert sum(t["tracebacks"] for t in rows) == 0
    for t in rows:
        assert t["loader"]["DAMAGED"] == 0 and t["loader"]["misnamed"] == 0, t
        if t["same_content"]:  # whitespace for whitespace, or the final newline cut: the same JSON
            assert t["loader"]["intact"] == len(camp.truth) and not t["verify"], t
        else:
            assert t["verify"] and t["verify_named"] and t["loader"]["refused"] == len(camp.truth), \
                (t, damage.replay(camp, t))
    assert all(t["where"] in ("whitespace between tokens: the same JSON", "truncated") for t in rows
               if t["same_content"])


# --------------------------------------------------------------------------- whole shards, hand edits


def _copy(runs, tmp_path) -> tuple[Path, dict[str, str]]:
    root = tmp_path / "ds"
    shutil.copytree(runs[0], root)
    return root, damage.Campaign(runs[0], tmp_path / "scratch").truth


def _assert_caught(root: Path, truth: dict, words: str, refused: set[str]) -> list[str]:
    """verify reports ``words`` on named lines; the loader refuses exactly the episodes ``refused``
    (naming each) and returns the others equal to the undamaged dataset's."""
    problems = verify_dataset(root)
    assert any(words in p for p in problems), problems
    assert all(p.split(" ")[0].rstrip(":").endswith(".mcap") or p.startswith(str(manifest_path(root)))
               or p.startswith(str(root / INDEX_NAME))
               for p in problems), problems
    got = damage.loader_outcomes(root, "train", truth)
    assert got["DAMAGED"] == got["misnamed"] == got["traceback"] == 0, got
    assert got["refused"] == len(refused) and got["intact"] == len(truth) - len(refused), got
    return problems


def _episodes_of(root: Path, shard: str) -> set[str]:
    return {e["id"] for e in load_manifest(root)["episodes"] if e["shard"] == shard}


def test_a_shard_swapped_for_another_runs_is_caught(runs, tmp_path):
    root, truth = _copy(runs, tmp_path)
    shutil.copy(runs[1] / "shards" / SHARD, root / "shards" / SHARD)
    problems = _assert_caught(root, truth, "episode checksum mismatch", _episodes_of(root, SHARD))
    assert any(p.startswith(SHARD) and "SHA-256 differs" in p for p in problems)


def test_a_shard_copied_over_another_and_a_duplicate_file_are_caught(runs, tmp_path):
    root, truth = _copy(runs, tmp_path)
    shutil.copy(root / "shards" / SHARD, root / "shards" / OTHER)
    _assert_caught(root, truth, "disagrees with the manifest's episode index", _episodes_of(root, OTHER))
    root, truth = _copy(runs, tmp_path / "dup")
    shutil.copy(root / "shards" / SHARD, root / "shards" / "train-00002.mcap")
    _assert_caught(root, truth, "train-00002.mcap: shard file not listed in the manifest", set())


def test_a_missing_shard_is_caught(runs, tmp_path):
    root, truth = _copy(runs, tmp_path)
    (root / "shards" / OTHER).unlink()
    _assert_caught(root, truth, f"{OTHER}: missing file", _episodes_of(root, OTHER))


def _edit(root: Path, change, rehash: bool = True) -> None:
    """Edit the manifest by hand. With ``rehash`` the editor is thorough: it rewrites the episode
    index (format 3) and the manifest's hashes of it and of itself; without, it edits the JSON only."""
    if rehash:
        m = load_manifest(root)  # the rows inline, whatever the layout
        change(m)
        write_manifest(root, m)
        return
    m = json.loads(manifest_path(root).read_text())
    change(m)
    manifest_path(root).write_text(json.dumps(m, indent=1, sort_keys=True) + "\n")


def _edit_index(root: Path, change) -> None:
    """Rewrite the episode index with edited rows, leaving the manifest's record of it as it was."""
    m = load_manifest(root)
    change(m)
    write_index(root, m["episodes"])


def _set_checksum(m):
    m["episodes"][1]["checksum"] = "0" * 64


def _swap_time_ranges(m):
    a, b = m["episodes"][0], m["episodes"][1]
    for k in ("log_time_start", "log_time_end"):
        a[k], b[k] = b[k], a[k]


def _drop_episode(m):
    del m["episodes"][3]


def _set_shard_hash(m):
    m["shards"][1]["sha256"] = "f" * 64


def _longer(m):
    m["episodes"][2]["length"] += 1


def _bigger_shard(m):
    m["shards"][0]["bytes"] += 1


EDITS = {  # name: (edit, rehash, words verify reports, positions of the episodes the loader refuses)
    "plain edit of a value": (_bigger_shard, False, "sha256 does not match its content (edited?)", {0, 1, 2, 3}),
    "an episode's checksum": (_set_checksum, True, "episode checksum mismatch", {1}),
    "two episodes' time ranges swapped": (_swap_time_ranges, True, "overlaps the previous episode", {0, 1}),
    "an episode's row deleted": (_drop_episode, True, "says 2 episodes, the index has 1", set()),
    "a shard's SHA-256": (_set_shard_hash, True, "file SHA-256 differs from the manifest's", set()),
    "an episode's length": (_longer, True, "length is", set()),
}


@pytest.mark.parametrize("name", EDITS)
def test_a_manifest_edited_by_hand_is_caught(runs, tmp_path, name):
    edit, rehash, words, refused = EDITS[name]
    root, truth = _copy(runs, tmp_path)
    ids = [e["id"] for e in load_manifest(root)["episodes"]]
    _edit(root, edit, rehash)
    if name == "an episode's row deleted":
        truth = {k: v for k, v in truth.items() if k != ids[3]}  # the loader no longer lists it
    _assert_caught(root, truth, words, {ids[i] for i in refused})


def test_the_episode_index_edited_behind_the_manifests_back_is_caught(runs, tmp_path):
    """Format 3: rows rewritten in episodes.parquet (a valid file) without the manifest's record
    of it: its SHA-256 names the file, and the loader takes none of its rows."""
    root, truth = _copy(runs, tmp_path)
    _edit_index(root, _longer)
    _assert_caught(root, truth, "SHA-256 differs from the manifest's episode_index (edited?)", set(truth))


def test_every_random_flip_and_truncation_of_the_episode_index_is_caught(campaign):
    camp, trials, _ = campaign
    rows = trials["index"]
    assert len(rows) == FLIPS + TRUNCATIONS
    assert sum(t["tracebacks"] for t in rows) == 0
    for t in rows:  # the manifest hashes the file: no change to it goes unseen, none reaches the loader
        assert t["verify"] and t["verify_named"] and t["loader"]["refused"] == len(camp.truth), t


# --------------------------------------------------------------------------- the command


def _verify_cli(target: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "pixnav_data.cli", "verify", str(target)], capture_output=True,
                          text=True, env=env, timeout=300)


def test_pixnav_gen_verify_names_each_damage_on_one_line_and_exits_1(runs, tmp_path):
    cases = {}
    root, _ = _copy(runs, tmp_path / "flip")
    data = bytearray((root / "shards" / SHARD).read_bytes())
    data[len(data) // 2] ^= 0x40
    (root / "shards" / SHARD).write_bytes(bytes(data))
    cases["flip"] = (root, SHARD)
    root, _ = _copy(runs, tmp_path / "cut")
    (root / "shards" / OTHER).write_bytes((root / "shards" / OTHER).read_bytes()[:5000])
    cases["truncation"] = (root, f"{OTHER}: ")
    cases["truncation, the shard alone"] = (root / "shards" / OTHER, f"{OTHER} offset")
    root, _ = _copy(runs, tmp_path / "edit")
    _edit(root, _bigger_shard, rehash=False)
    cases["edited manifest"] = (root, "manifest.json: sha256 does not match its content (edited?)")
    for name, (target, words) in cases.items():
        p = _verify_cli(target)
        assert p.returncode == 1 and "Traceback" not in p.stderr, (name, p.stderr[-1500:])
        lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
        assert lines and all(ln.startswith("pixnav-gen verify: ") for ln in lines), (name, lines)
        assert any(words in ln for ln in lines), (name, words, lines)
        assert "problem(s)" in p.stdout, (name, p.stdout)
