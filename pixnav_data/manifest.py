"""The dataset manifest (DESIGN §5): build it from written shards, write it
atomically, load it with its self-hash checked, and check its consistency.

On-disk layout of a dataset::

    DIR/
      manifest.json             this module: format, generator version, configuration,
                                per split (seed, generation settings, difficulties, scenes,
                                counts, statistics), shard rows, episode index, sha256
      shards/
        train-00000.mcap        one MCAP file per shard (pixnav_data.shards), whole episodes
        train-00001.mcap
        val-00000.mcap          a second run adds a split to the same folder
        .train-00002.mcap.<pid>-<tag>.tmp   only while a shard is being written (renamed when complete)
      .work/                    the generator's own bookkeeping (plans, finished-shard notes);
                                not part of the dataset, ignored by the loader and by verify

Each split's ``generation`` entry records how it was made: the settings, the plan's capacities
and quotas, and (since issue 14, optional: older datasets lack them) ``rgb_encoding`` (the PNG
level and row filter, or the JPEG quality), ``projection`` (what the run projected at its start:
bytes with its interval, frames and draws, per difficulty, from which calibration) and
``measured`` (what it wrote), which ``pixnav-gen info`` shows side by side. Only what the seed
fixes is recorded, so the manifest stays the same bytes whatever the workers; the run's summary
prints the projected and measured hours.

``manifest.json`` is pretty-printed for people; its ``sha256`` field is the SHA-256
of its canonical JSON (sorted keys, no whitespace, without that field), so any edit
is caught. A scene may appear in one split of a dataset only.
"""

from __future__ import annotations

import hashlib
import json
import sys
import math
from pathlib import Path

from pixnav_core.fileio import atomic_write_bytes

from . import GENERATOR_VERSION
from .sim.config import Difficulty, SimConfig
from .errors import ManifestError
from .sim.errors import ConfigError
from .records import episode_id
from .shards import SHARDS_DIR, EpisodeEntry, RgbCodec, ShardInfo, difficulty_counts, shard_file

MANIFEST_NAME = "manifest.json"
FORMAT = "pixnav-dataset"
FORMAT_VERSION = 2
#: versions this reader reads; 1 predates exact visibility, Habitat's full turn search,
#: plain-rule goal draws and the one distance field (generator pixnav-gen/0.1.0)
READABLE_VERSIONS = (1, 2)
#: what the labels of a version-2 dataset are (recorded in its config)
LABELS = {"visibility": "ray cast from the camera centre to the goal point (DESIGN §4 step 6)",
          "oracle_turns": "Habitat's float32 loop: 7 primitives per side at 30 deg (DESIGN §3)",
          "goal_draw": "plain rule: uniform candidate of a uniform view, kept when in the bin (DESIGN §4)",
          "distance": "l, labels, d_T and success from one field from the navigable goal (DESIGN §4 step 4)"}
#: bin width of the path-length histogram, metres
PATH_BIN = 0.5
DEPTH_STORAGE = "foxglove.RawImage 16UC1, millimetres, clipped at 65.535 m"
TOP_KEYS = ("format", "format_version", "generator_version", "config", "splits", "shards", "episodes", "sha256")


def manifest_path(root: str | Path) -> Path:
    return Path(root) / MANIFEST_NAME


def shard_path(root: str | Path, file: str) -> Path:
    """Path of a shard file of the dataset at ``root``."""
    return Path(root) / SHARDS_DIR / file


def canonical_json(obj) -> bytes:
    """Sorted keys, no whitespace, no NaN: the form hashed."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def manifest_sha256(manifest: dict) -> str:
    """SHA-256 of the canonical JSON of ``manifest`` without its ``sha256`` field."""
    return hashlib.sha256(canonical_json({k: v for k, v in manifest.items() if k != "sha256"})).hexdigest()


def new_manifest(cfg: SimConfig, rgb_codec: str = RgbCodec.PNG, generator: str = GENERATOR_VERSION) -> dict:
    """An empty manifest (no splits) for datasets made with ``cfg`` by ``generator`` (the version the
    sampler stream's bytes are: ``sampler_stream.generator_version``)."""
    return {"format": FORMAT, "format_version": FORMAT_VERSION, "generator_version": generator,
            "config": {"sim": cfg.to_dict(), "rgb_codec": RgbCodec.parse(rgb_codec).value, "depth": DEPTH_STORAGE,
                       "labels": dict(LABELS)},
            "splits": {}, "shards": [], "episodes": []}


def path_length_histogram(lengths, cfg: SimConfig) -> dict:
    """Counts in PATH_BIN bins from 0 to the longest possible path (max_steps x forward_step);
    a longer path (sliding can't make one, but a generator bug could) lands in the last bin."""
    top = max(PATH_BIN, math.ceil(cfg.max_steps * cfg.forward_step / PATH_BIN) * PATH_BIN)
    n = int(round(top / PATH_BIN))
    counts = [0] * n
    for p in lengths:
        counts[min(n - 1, max(0, int(p // PATH_BIN)))] += 1
    return {"bin_width": PATH_BIN, "edges": [round(i * PATH_BIN, 6) for i in range(n + 1)], "counts": counts}


def split_statistics(entries: list[dict], cfg: SimConfig, rejections: dict) -> dict:
    """Oracle success per difficulty, path-length histogram, rejections by reason."""
    success = {}
    for d in Difficulty:
        rows = [e for e in entries if e["difficulty"] == d.value]
        k = sum(bool(e["oracle_success"]) for e in rows)
        success[d.value] = {"episodes": len(rows), "successes": k, "rate": k / len(rows) if rows else None}
    return {"oracle_success": success,
            "path_length_histogram": path_length_histogram([e["path_length"] for e in entries], cfg),
            "rejections": dict(sorted(rejections.items()))}


def _check_scenes(scenes: list[dict], split: str) -> list[dict]:
    out = []
    for i, s in enumerate(scenes):
        if not isinstance(s, dict) or set(s) != {"id", "content_hash", "up"}:
            raise ConfigError(f"scenes[{i}]", f"split {split}: needs exactly id, content_hash, up")
        if s["up"] not in ("y", "z"):
            raise ConfigError(f"scenes[{i}].up", f"{s['up']!r} is not y or z")
        out.append({"id": str(s["id"]), "content_hash": str(s["content_hash"]), "up": s["up"]})
    ids = [s["id"] for s in out]
    if len(set(ids)) != len(ids):
        raise ConfigError("scenes", f"split {split}: a scene is listed twice")
    return sorted(out, key=lambda s: s["id"])


def add_split(manifest: dict, split: str, *, cfg: SimConfig, seed: int, scenes: list[dict],
              shards: list[ShardInfo], difficulties, generation: dict, rejections: dict[str, int],
              where: str | Path = MANIFEST_NAME, generator: str = GENERATOR_VERSION) -> dict:
    """A copy of ``manifest`` with one more split, made of ``shards`` (from ``write_shard``).

    ``generation``: the generation settings (JSON-serialisable); ``rejections``: rejected
    attempts by reason. Raises ManifestError for a split already there, a scene already in
    another split, or a configuration that differs from the manifest's."""
    m = json.loads(json.dumps(manifest))
    m.pop("sha256", None)
    where = str(where)
    if m["config"]["sim"] != cfg.to_dict():
        raise ManifestError(where, f"split {split}: simulator configuration differs from the dataset's")
    if m["generator_version"] != generator:
        raise ManifestError(where, f"split {split}: generator {generator} cannot add to a "
                                   f"{m['generator_version']} dataset")
    if split in m["splits"]:
        raise ManifestError(where, f"split {split!r} is already in the dataset")
    scenes = _check_scenes(scenes, split)
    taken = {s["id"]: name for name, sp in m["splits"].items() for s in sp["scenes"]}
    for s in scenes:
        if s["id"] in taken:
            raise ManifestError(where, f"scene {s['id']!r} of split {split} is already in split {taken[s['id']]}")
    difficulties = [Difficulty(d).value for d in difficulties]
    if not shards:
        raise ManifestError(where, f"split {split}: no shards")
    try:
        canonical_json(generation)
    except (TypeError, ValueError) as e:
        raise ConfigError("generation", f"not JSON-serialisable ({e})") from None
    for reason, n in rejections.items():
        if not (isinstance(reason, str) and isinstance(n, int) and n >= 0):
            raise ConfigError("rejections", f"{reason!r}: {n!r} is not a count")
    scene_ids = {s["id"] for s in scenes}
    entries = []
    for info in sorted(shards, key=lambda s: s.index):
        if info.split != split or info.file != shard_file(split, info.index):
            raise ManifestError(where, f"shard {info.file} is not a shard of split {split}")
        for e in info.entries:
            if e.scene not in scene_ids:
                raise ManifestError(where, f"episode {e.id}: scene {e.scene!r} is not in split {split}'s scene list")
            if e.difficulty not in difficulties:
                raise ManifestError(where, f"episode {e.id}: difficulty {e.difficulty} was not requested")
            entries.append(e.to_dict())
        m["shards"].append(info.to_dict())
    if len({s["file"] for s in m["shards"]}) != len(m["shards"]):
        raise ManifestError(where, f"split {split}: a shard is listed twice")
    m["episodes"].extend(entries)
    m["splits"][split] = {
        "seed": int(seed), "generation": generation, "difficulties": difficulties, "scenes": scenes,
        "shards": len(shards), "episodes": len(entries),
        "difficulty_counts": difficulty_counts(e["difficulty"] for e in entries),
        "statistics": split_statistics(entries, cfg, rejections),
    }
    m["shards"].sort(key=lambda s: s["file"])
    m["episodes"].sort(key=lambda e: (e["shard"], e["index"]))
    m["splits"] = dict(sorted(m["splits"].items()))
    return m


def write_manifest(root: str | Path, manifest: dict) -> Path:
    """Set the self-hash and write ``root/manifest.json`` atomically; returns its path."""
    m = {k: v for k, v in manifest.items() if k != "sha256"}
    m["sha256"] = manifest_sha256(m)
    path = manifest_path(root)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, (json.dumps(m, sort_keys=True, indent=1, allow_nan=False) + "\n").encode())
    return path


def load_manifest(root: str | Path) -> dict:
    """Read ``root/manifest.json``; raises ManifestError if it is missing, not JSON, of
    another format, malformed, or edited (self-hash mismatch)."""
    path = manifest_path(root)
    try:
        m = json.loads(path.read_bytes())
    except FileNotFoundError:
        raise ManifestError(str(path), "missing") from None
    except (OSError, ValueError) as e:
        raise ManifestError(str(path), f"unreadable ({e})") from None
    if not isinstance(m, dict) or set(m) != set(TOP_KEYS):
        got = sorted(m) if isinstance(m, dict) else type(m).__name__
        raise ManifestError(str(path), f"fields {got}, expected {sorted(TOP_KEYS)}")
    if m["format"] != FORMAT or m["format_version"] not in READABLE_VERSIONS:
        raise ManifestError(str(path), f"format {m['format']!r} version {m['format_version']!r}, "
                                       f"this reader reads {FORMAT} versions {', '.join(map(str, READABLE_VERSIONS))}")
    if m["sha256"] != manifest_sha256(m):
        raise ManifestError(str(path), "sha256 does not match its content (edited?)")
    for i, row in enumerate(m["episodes"]):
        try:
            EpisodeEntry.from_dict(row)
        except (KeyError, TypeError, AttributeError) as e:
            raise ManifestError(str(path), f"episodes[{i}]: {e}") from None
    if m["format_version"] < FORMAT_VERSION:
        _warn_old(path, m)
    return m


_WARNED: set[str] = set()


def _warn_old(path: Path, m: dict) -> None:
    """Say once per dataset and process, on stderr, that a version-1 dataset's labels are the old ones."""
    key = str(path.resolve())
    if key in _WARNED:
        return
    _WARNED.add(key)
    print(f"pixnav: warning: {path.parent}: {FORMAT}/{m['format_version']} ({m['generator_version']}): its "
          f"tracking labels predate exact visibility (and its oracle, goal draws and distances the fixes of "
          f"{FORMAT}/{FORMAT_VERSION}); regenerate with {GENERATOR_VERSION} for exact labels", file=sys.stderr)


def _balance_problem(counts: dict[str, int], requested: list[str]) -> str | None:
    vals = [counts.get(d, 0) for d in requested]
    if vals and max(vals) - min(vals) > 1:
        return f"unbalanced: {dict(zip(requested, vals))} differ by more than 1"
    return None


def check_manifest(m: dict, where: str | Path = MANIFEST_NAME) -> list[str]:
    """Internal consistency of a loaded manifest: counts, balance, statistics, ids, time
    ranges, scenes per split. Returns problems (empty if none), each naming what is wrong."""
    where = str(where)
    problems = []

    def bad(text: str):
        problems.append(f"{where}: {text}")

    try:
        cfg = SimConfig.from_dict(m["config"]["sim"])
    except (ConfigError, TypeError, KeyError) as e:
        bad(f"config.sim: {e}")
        return problems
    shards = {s["file"]: s for s in m["shards"]}
    if len(shards) != len(m["shards"]):
        bad("a shard is listed twice")
    ids = [e["id"] for e in m["episodes"]]
    if len(set(ids)) != len(ids):
        bad("an episode id is listed twice")
    by_shard: dict[str, list[dict]] = {}
    for e in m["episodes"]:
        by_shard.setdefault(e["shard"], []).append(e)
        if e["shard"] not in shards:
            bad(f"episode {e['id']}: shard {e['shard']} is not listed")
    for file, row in shards.items():
        rows = sorted(by_shard.get(file, []), key=lambda e: e["index"])
        if row["split"] not in m["splits"]:
            bad(f"shard {file}: split {row['split']!r} is not in the dataset")
        if file != shard_file(row["split"], row["index"]):
            bad(f"shard {file}: name is not {shard_file(row['split'], row['index'])}")
        if row["episodes"] != len(rows):
            bad(f"shard {file}: says {row['episodes']} episodes, the index has {len(rows)}")
        if row["difficulty_counts"] != difficulty_counts(e["difficulty"] for e in rows):
            bad(f"shard {file}: difficulty counts {row['difficulty_counts']} disagree with the index")
        if [e["index"] for e in rows] != list(range(len(rows))):
            bad(f"shard {file}: episode positions are not 0..{len(rows) - 1}")
        last_end = -1
        for e in rows:
            if e["split"] != row["split"] or e["id"] != episode_id(row["split"], row["index"], e["index"]):
                bad(f"episode {e['id']}: id or split does not match shard {file} position {e['index']}")
            if not last_end < e["log_time_start"] <= e["log_time_end"]:
                bad(f"episode {e['id']}: time range [{e['log_time_start']}, {e['log_time_end']}] "
                    "overlaps the previous episode or is reversed")
            last_end = e["log_time_end"]
    owner: dict[str, str] = {}
    for split, sp in m["splits"].items():
        entries = [e for e in m["episodes"] if e["split"] == split]
        scene_ids = {s["id"] for s in sp["scenes"]}
        for sid in sorted(scene_ids):
            if sid in owner:
                bad(f"scene {sid!r} is in splits {owner[sid]} and {split}")
            owner[sid] = split
        for e in entries:
            if e["scene"] not in scene_ids:
                bad(f"episode {e['id']}: scene {e['scene']!r} is not in split {split}'s scene list")
            if e["difficulty"] not in sp["difficulties"]:
                bad(f"episode {e['id']}: difficulty {e['difficulty']} was not requested")
            if not Difficulty(e["difficulty"]).contains(e["geodesic"]):
                bad(f"episode {e['id']}: geodesic {e['geodesic']} m is not {e['difficulty']}")
        counts = difficulty_counts(e["difficulty"] for e in entries)
        n_shards = sum(1 for s in shards.values() if s["split"] == split)
        if (sp["episodes"], sp["shards"], sp["difficulty_counts"]) != (len(entries), n_shards, counts):
            bad(f"split {split}: says {sp['episodes']} episodes in {sp['shards']} shards {sp['difficulty_counts']}, "
                f"the index has {len(entries)} in {n_shards} {counts}")
        problem = _balance_problem(counts, sp["difficulties"])
        if problem:
            bad(f"split {split}: {problem}")
        stats = split_statistics(entries, cfg, sp["statistics"]["rejections"])
        if canonical_json(stats) != canonical_json(sp["statistics"]):
            bad(f"split {split}: statistics disagree with the episode index")
    return problems
