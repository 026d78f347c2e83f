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
and quotas, and (since issue 14, optional: older datasets lack them) ``rgb_encoding`` (raw rgb8, the PNG
level and row filter, or the JPEG quality), ``projection`` (what the run projected at its start:
bytes with its interval, frames and draws, per difficulty, from which calibration) and
``measured`` (what it wrote), which ``pixnav-gen info`` shows side by side. Only what the seed
fixes is recorded, so the manifest stays the same bytes whatever the workers; the run's summary
prints the projected and measured hours.

``manifest.json`` is pretty-printed for people; its ``sha256`` field is the SHA-256
of its canonical JSON (sorted keys, no whitespace, without that field), so any edit
is caught. A scene may appear in one split of a dataset only.

Format 3 (issue 29) moves the per-episode index out of ``manifest.json`` into
``episodes.parquet`` (``pixnav_data.episode_index``: columnar, read lazily), whose size, row count
and SHA-256 the manifest's ``episode_index`` record holds, so the self-hash still covers every
row. Formats 1-2 keep the rows inline under ``episodes`` and stay readable everywhere; a split
added to an older dataset keeps its layout; new datasets are format 3. ``load_manifest`` hands
back the rows inline whatever the layout (the form ``add_split`` and ``write_manifest`` take);
``load_manifest(root, episodes=False)`` with ``episode_table`` reads only the columns asked for.
"""

from __future__ import annotations

import hashlib
import json
import sys
import math
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from pixnav_core.fileio import atomic_write_bytes

from . import GENERATOR_VERSION
from .sim.config import DIFFICULTIES, Difficulty, SimConfig
from .codecs import DEFAULT_RGB_CODEC
from .episode_index import EpisodeTable, check_record, write_index
from .errors import ManifestError
from .sim.errors import ConfigError
from .records import episode_id
from .shards import SHARDS_DIR, EpisodeEntry, RgbCodec, ShardInfo, difficulty_counts, shard_file

MANIFEST_NAME = "manifest.json"
FORMAT = "pixnav-dataset"
FORMAT_VERSION = 3
#: versions this reader reads; 1 predates exact visibility, Habitat's full turn search,
#: plain-rule goal draws and the one distance field (generator pixnav-gen/0.1.0); 3 moved the
#: episode index to episodes.parquet (same rows, same shards)
READABLE_VERSIONS = (1, 2, 3)
#: versions whose episode index is inline in manifest.json
INLINE_VERSIONS = (1, 2)
#: the last version whose labels are those of today (older ones get a warning)
LABELS_VERSION = 2
#: what the labels of a version-2 dataset are (recorded in its config)
LABELS = {"visibility": "ray cast from the camera centre to the goal point (DESIGN §4 step 6)",
          "oracle_turns": "Habitat's float32 loop: 7 primitives per side at 30 deg (DESIGN §3)",
          "goal_draw": "plain rule: uniform candidate of a uniform view, kept when in the bin (DESIGN §4)",
          "distance": "l, labels, d_T and success from one field from the navigable goal (DESIGN §4 step 4)"}
#: bin width of the path-length histogram, metres
PATH_BIN = 0.5
DEPTH_STORAGE = "foxglove.RawImage 16UC1, millimetres, clipped at 65.535 m"
TOP_KEYS = ("format", "format_version", "generator_version", "config", "splits", "shards", "episodes", "sha256")
#: format 3's top-level fields: the index's record instead of the rows
TOP_KEYS_V3 = tuple("episode_index" if k == "episodes" else k for k in TOP_KEYS)


def top_keys(version) -> tuple[str, ...]:
    """The top-level fields of a manifest of format ``version``."""
    return TOP_KEYS if version in INLINE_VERSIONS else TOP_KEYS_V3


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


def new_manifest(cfg: SimConfig, rgb_codec: str = DEFAULT_RGB_CODEC, generator: str = GENERATOR_VERSION) -> dict:
    """An empty manifest (no splits) for datasets made with ``cfg`` by ``generator`` (the version the
    sampler stream's bytes are: ``sampler_stream.generator_version``)."""
    return {"format": FORMAT, "format_version": FORMAT_VERSION, "generator_version": generator,
            "config": {"sim": cfg.to_dict(), "rgb_codec": RgbCodec.parse(rgb_codec).value, "depth": DEPTH_STORAGE,
                       "labels": dict(LABELS)},
            "splits": {}, "shards": [], "episodes": []}


def path_length_histogram(lengths, cfg: SimConfig) -> dict:
    """Counts in PATH_BIN bins from 0 to the longest possible path (max_steps x forward_step);
    a longer path (sliding can't make one, but a generator bug could) lands in the last bin.
    (PATH_BIN is a power of two, so p // PATH_BIN is exact in numpy as in Python.)"""
    top = max(PATH_BIN, math.ceil(cfg.max_steps * cfg.forward_step / PATH_BIN) * PATH_BIN)
    n = int(round(top / PATH_BIN))
    bins = np.clip(np.floor_divide(np.asarray(lengths, dtype=np.float64), PATH_BIN), 0, n - 1).astype(np.int64)
    counts = [int(c) for c in np.bincount(bins, minlength=n)]
    return {"bin_width": PATH_BIN, "edges": [round(i * PATH_BIN, 6) for i in range(n + 1)], "counts": counts}


def split_statistics(entries: list[dict], cfg: SimConfig, rejections: dict) -> dict:
    """Oracle success per difficulty, path-length histogram, rejections by reason."""
    return statistics_of(np.array([e["difficulty"] for e in entries], dtype=object),
                         np.array([bool(e["oracle_success"]) for e in entries], dtype=bool),
                         [e["path_length"] for e in entries], cfg, rejections)


def statistics_of(difficulty: np.ndarray, success: np.ndarray, path_length, cfg: SimConfig,
                  rejections: dict) -> dict:
    """``split_statistics`` of a split's columns: difficulty (E,) str, oracle success (E,) bool,
    path length (E,) metres."""
    out = {}
    for d in Difficulty:
        mine = difficulty == d.value
        n, k = int(mine.sum()), int(success[mine].sum())
        out[d.value] = {"episodes": n, "successes": k, "rate": k / n if n else None}
    return {"oracle_success": out, "path_length_histogram": path_length_histogram(path_length, cfg),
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
    """Set the self-hash and write ``root/manifest.json`` atomically; returns its path.
    ``manifest`` has its rows inline (``episodes``); format 3 writes them to episodes.parquet
    first and records that file in ``episode_index``."""
    m = {k: v for k, v in manifest.items() if k not in ("sha256", "episode_index")}
    path = manifest_path(root)
    path.parent.mkdir(parents=True, exist_ok=True)
    if m["format_version"] not in INLINE_VERSIONS:
        m["episode_index"] = write_index(root, m.pop("episodes"))
    m["sha256"] = manifest_sha256(m)
    atomic_write_bytes(path, (json.dumps(m, sort_keys=True, indent=1, allow_nan=False) + "\n").encode())
    return path


def load_manifest(root: str | Path, episodes: bool = True) -> dict:
    """Read ``root/manifest.json``; raises ManifestError if it is missing, not JSON, of
    another format, malformed, or edited (self-hash mismatch), or its episode index is.

    ``episodes``: hand back the episode rows inline under ``episodes`` whatever the layout
    (format 3 reads them from episodes.parquet). False leaves a format-3 manifest as it is on
    disk (the rows stay in the file: ``episode_table`` reads them) and skips the per-row check
    of an inline index."""
    path = manifest_path(root)
    try:
        m = json.loads(path.read_bytes())
    except FileNotFoundError:
        raise ManifestError(str(path), "missing") from None
    except (OSError, ValueError) as e:
        raise ManifestError(str(path), f"unreadable ({e})") from None
    if isinstance(m, dict) and m.get("format") == FORMAT and m.get("format_version") not in READABLE_VERSIONS:
        raise ManifestError(str(path), f"format {m['format']!r} version {m.get('format_version')!r}, "
                                       f"this reader reads {FORMAT} versions {', '.join(map(str, READABLE_VERSIONS))}")
    keys = top_keys(m.get("format_version")) if isinstance(m, dict) else TOP_KEYS
    if not isinstance(m, dict) or set(m) != set(keys):
        got = sorted(m) if isinstance(m, dict) else type(m).__name__
        raise ManifestError(str(path), f"fields {got}, expected {sorted(keys)}")
    if m["format"] != FORMAT:
        raise ManifestError(str(path), f"format {m['format']!r} version {m['format_version']!r}, "
                                       f"this reader reads {FORMAT} versions {', '.join(map(str, READABLE_VERSIONS))}")
    if m["sha256"] != manifest_sha256(m):
        raise ManifestError(str(path), "sha256 does not match its content (edited?)")
    if m["format_version"] in INLINE_VERSIONS:
        if episodes:
            for i, row in enumerate(m["episodes"]):
                try:
                    EpisodeEntry.from_dict(row)
                except (KeyError, TypeError, AttributeError) as e:
                    raise ManifestError(str(path), f"episodes[{i}]: {e}") from None
    else:
        table = EpisodeTable.parquet(root, check_record(m["episode_index"], str(path)))
        if episodes:
            m["episodes"] = table.rows()
    if m["format_version"] < LABELS_VERSION:
        _warn_old(path, m)
    return m


def episode_table(root: str | Path, m: dict) -> EpisodeTable:
    """The episode index of the dataset at ``root`` whose manifest is ``m`` (either form of
    ``load_manifest``): the inline rows, or episodes.parquet opened lazily."""
    where = str(manifest_path(root))
    if "episodes" not in m:
        return EpisodeTable.parquet(root, check_record(m["episode_index"], where))
    rows, fields = m["episodes"], set(EpisodeEntry.__dataclass_fields__)
    bad = next((i for i, row in enumerate(rows) if not isinstance(row, dict) or row.keys() != fields), None)
    if bad is not None:
        raise ManifestError(where, f"episodes[{bad}]: not an index row of fields {sorted(fields)}")
    try:
        return EpisodeTable.inline(rows)
    except (TypeError, ValueError) as e:  # pyarrow's ArrowInvalid and ArrowTypeError among them
        raise ManifestError(where, f"episodes: a value of the wrong type ({' '.join(str(e).split())})") from None


_WARNED: set[str] = set()


def _warn_old(path: Path, m: dict) -> None:
    """Say once per dataset and process, on stderr, that a version-1 dataset's labels are the old ones."""
    key = str(path.resolve())
    if key in _WARNED:
        return
    _WARNED.add(key)
    print(f"pixnav: warning: {path.parent}: {FORMAT}/{m['format_version']} ({m['generator_version']}): its "
          f"tracking labels predate exact visibility (and its oracle, goal draws and distances the fixes of "
          f"{FORMAT}/{LABELS_VERSION}); regenerate with {GENERATOR_VERSION} for exact labels", file=sys.stderr)


def _balance_problem(counts: dict[str, int], requested: list[str]) -> str | None:
    vals = [counts.get(d, 0) for d in requested]
    if vals and max(vals) - min(vals) > 1:
        return f"unbalanced: {dict(zip(requested, vals))} differ by more than 1"
    return None


def _codes(column) -> tuple[np.ndarray, list[str]]:
    """A string column -> (the code of each row (E,) int, the values the codes index)."""
    arr = column.combine_chunks() if hasattr(column, "combine_chunks") else column
    if not pa.types.is_dictionary(arr.type):
        arr = arr.dictionary_encode()
    return arr.indices.to_numpy(zero_copy_only=False).astype(np.int64), arr.dictionary.to_pylist()


def _in_bin(difficulty: str, g: np.ndarray) -> np.ndarray:
    """``Difficulty.contains`` over an array of l (E,) -> (E,) bool."""
    lo, hi = Difficulty(difficulty).bounds
    if difficulty == Difficulty.EASY:
        return (lo < g) & (g < hi)
    if difficulty == Difficulty.MEDIUM:
        return (lo <= g) & (g < hi)
    return (lo <= g) & (g <= hi)


#: the columns ``check_manifest`` reads
CHECKED = ("id", "split", "shard", "index", "log_time_start", "log_time_end", "scene", "difficulty", "geodesic",
           "oracle_success", "path_length")


def check_manifest(m: dict, where: str | Path = MANIFEST_NAME, table: EpisodeTable | None = None) -> list[str]:
    """Internal consistency of a loaded manifest and its episode index (``table``; default its
    inline rows): counts, balance, statistics, ids, time ranges, scenes per split. Returns problems
    (empty if none), each naming what is wrong. Column by column, so 300,000 rows take well under
    a second."""
    where = str(where)
    try:
        cfg = SimConfig.from_dict(m["config"]["sim"])
    except (ConfigError, TypeError, KeyError) as e:
        return [f"{where}: config.sim: {e}"]
    cols = _Columns((table if table is not None else EpisodeTable.inline(m["episodes"])).read(CHECKED))
    shards = {s["file"]: s for s in m["shards"]}
    problems = []
    if len(shards) != len(m["shards"]):
        problems.append("a shard is listed twice")
    if len(pc.unique(cols.t["id"])) != len(cols.ids):
        problems.append("an episode id is listed twice")
    problems += _shard_problems(m, cols, shards) + _split_problems(m, cols, shards, cfg)
    return [f"{where}: {text}" for text in problems]


class _Columns:
    """The columns ``check_manifest`` reads, as numpy arrays; strings as codes into their values."""

    def __init__(self, t):
        self.t = t
        self.ids = np.asarray(t["id"].to_numpy(zero_copy_only=False), dtype=object)
        self.split_c, self.split_v = _codes(t["split"])
        self.shard_c, self.shard_v = _codes(t["shard"])
        self.scene_c, self.scene_v = _codes(t["scene"])
        self.diff_c, self.diff_v = _codes(t["difficulty"])
        self.index = t["index"].to_numpy()
        self.start, self.end = t["log_time_start"].to_numpy(), t["log_time_end"].to_numpy()
        self.geodesic = t["geodesic"].to_numpy()
        self.success = t["oracle_success"].to_numpy(zero_copy_only=False).astype(bool)
        self.path_length = t["path_length"].to_numpy()
        self.difficulty = (np.array(self.diff_v, dtype=object)[self.diff_c] if len(self.diff_c)
                           else np.array([], dtype=object))
        self.dcode = {d: self.diff_v.index(d) if d in self.diff_v else -1 for d in DIFFICULTIES}

    def d_counts(self, rows: np.ndarray) -> dict[str, int]:
        return {d: int((self.diff_c[rows] == c).sum()) if c >= 0 else 0 for d, c in self.dcode.items()}


def _shard_problems(m: dict, c: _Columns, shards: dict) -> list[str]:
    """Each listed shard against its rows of the index: name, counts, positions, ids, time ranges."""
    out = []
    listed = np.array([v in shards for v in c.shard_v], dtype=bool)
    for i in np.flatnonzero(~listed[c.shard_c]) if len(c.shard_c) else ():
        out.append(f"episode {c.ids[i]}: shard {c.shard_v[c.shard_c[i]]} is not listed")
    order = np.lexsort((c.index, c.shard_c))  # rows by (shard, index)
    sorted_c = c.shard_c[order]
    code_of = {v: k for k, v in enumerate(c.shard_v)}
    for file, row in shards.items():
        k = code_of.get(file)
        rows = order[np.searchsorted(sorted_c, k):np.searchsorted(sorted_c, k, side="right")] if k is not None \
            else np.array([], dtype=np.int64)
        if row["split"] not in m["splits"]:
            out.append(f"shard {file}: split {row['split']!r} is not in the dataset")
        if file != shard_file(row["split"], row["index"]):
            out.append(f"shard {file}: name is not {shard_file(row['split'], row['index'])}")
        if row["episodes"] != len(rows):
            out.append(f"shard {file}: says {row['episodes']} episodes, the index has {len(rows)}")
        if row["difficulty_counts"] != c.d_counts(rows):
            out.append(f"shard {file}: difficulty counts {row['difficulty_counts']} disagree with the index")
        if not np.array_equal(c.index[rows], np.arange(len(rows))):
            out.append(f"shard {file}: episode positions are not 0..{len(rows) - 1}")
        own_split = c.split_v.index(row["split"]) if row["split"] in c.split_v else -1
        want = np.array([episode_id(row["split"], row["index"], int(j)) for j in c.index[rows]], dtype=object)
        for i in rows[(c.split_c[rows] != own_split) | (c.ids[rows] != want)]:
            out.append(f"episode {c.ids[i]}: id or split does not match shard {file} position {c.index[i]}")
        prev_end = np.concatenate([[-1], c.end[rows][:-1]])
        for i in rows[~((prev_end < c.start[rows]) & (c.start[rows] <= c.end[rows]))]:
            out.append(f"episode {c.ids[i]}: time range [{c.start[i]}, {c.end[i]}] overlaps the previous episode "
                       f"or is reversed")
    return out


def _split_problems(m: dict, c: _Columns, shards: dict, cfg: SimConfig) -> list[str]:
    """Each split against its rows: scenes owned once, asked difficulties in their bins, counts,
    balance and statistics."""
    out = []
    owner: dict[str, str] = {}
    for split, sp in m["splits"].items():
        rows = (np.flatnonzero(c.split_c == c.split_v.index(split)) if split in c.split_v
                else np.array([], dtype=np.int64))
        scene_ids = {s["id"] for s in sp["scenes"]}
        for sid in sorted(scene_ids):
            if sid in owner:
                out.append(f"scene {sid!r} is in splits {owner[sid]} and {split}")
            owner[sid] = split
        known_scene = np.array([v in scene_ids for v in c.scene_v], dtype=bool)
        asked = np.array([v in sp["difficulties"] for v in c.diff_v], dtype=bool)
        in_bin = np.ones(len(rows), dtype=bool)
        for k, d in enumerate(c.diff_v):
            mine = c.diff_c[rows] == k
            if d in DIFFICULTIES:
                in_bin[mine] = _in_bin(d, c.geodesic[rows][mine])
        for i, ok_scene, ok_asked, ok_bin in zip(rows, known_scene[c.scene_c[rows]] if len(rows) else (),
                                                 asked[c.diff_c[rows]] if len(rows) else (), in_bin):
            if ok_scene and ok_asked and ok_bin:
                continue
            e_id, d = c.ids[i], c.diff_v[c.diff_c[i]]
            if not ok_scene:
                out.append(f"episode {e_id}: scene {c.scene_v[c.scene_c[i]]!r} is not in split {split}'s scene list")
            if not ok_asked:
                out.append(f"episode {e_id}: difficulty {d} was not requested")
            if not ok_bin:
                out.append(f"episode {e_id}: geodesic {c.geodesic[i]} m is not {d}")
        counts = c.d_counts(rows)
        n_shards = sum(1 for s in shards.values() if s["split"] == split)
        if (sp["episodes"], sp["shards"], sp["difficulty_counts"]) != (len(rows), n_shards, counts):
            out.append(f"split {split}: says {sp['episodes']} episodes in {sp['shards']} shards "
                       f"{sp['difficulty_counts']}, the index has {len(rows)} in {n_shards} {counts}")
        problem = _balance_problem(counts, sp["difficulties"])
        if problem:
            out.append(f"split {split}: {problem}")
        stats = statistics_of(c.difficulty[rows], c.success[rows], c.path_length[rows], cfg,
                              sp["statistics"]["rejections"])
        if canonical_json(stats) != canonical_json(sp["statistics"]):
            out.append(f"split {split}: statistics disagree with the episode index")
    return out
