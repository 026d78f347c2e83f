"""The damage campaign of issue 26 (``tests/test_damage.py``): random byte flips and truncations
of a real shard and of its manifest, each tried on a copy against the three readers that check
bytes, and counted by where in the file it fell.

Readers, per damaged shard copy:
  verify        ``verify_shard`` with the manifest's row (size, SHA-256, episode index): what
                ``pixnav-gen verify DIR`` runs for that shard
  shard alone   ``verify_shard`` without the manifest (CRCs, structure, the shard's own index):
                ``pixnav-gen verify SHARD.mcap``
  loader        ``PixNavDataset`` reading every episode: each must be refused with a ShardError
                naming the shard and the episode, or come back equal to the undamaged episode

``python tests/damage.py DATASET [FLIPS TRUNCATIONS]`` prints the counts as JSON."""

from __future__ import annotations

import hashlib
import io
import json
import shutil
import struct
import sys
import traceback
from collections import Counter
from pathlib import Path

import numpy as np

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Chunk, Metadata

from pixnav_data.dataset import PixNavDataset
from pixnav_data.episode_index import INDEX_NAME
from pixnav_data.errors import ManifestError, ShardError
from pixnav_data.manifest import load_manifest, manifest_path, shard_path
from pixnav_data.shards import MAGIC, RECORD_HEADER, RECORD_HEADER_FMT, EpisodeEntry
from pixnav_data.verify import verify_dataset, verify_shard

OPCODES = {int(v): k.lower() for k, v in vars(Opcode).items() if isinstance(v, int) and k.isupper()}


def regions(data: bytes) -> list[tuple[int, int, str]]:
    """(start, end, name) of every part of an MCAP file, in order: the magics, each record's
    9-byte header, and its body (a chunk's body split into its header fields, the compression
    name and the zstd data; a metadata record named by its name)."""
    out = [(0, len(MAGIC), "magic")]
    pos = len(MAGIC)
    while pos + RECORD_HEADER <= len(data) - len(MAGIC):
        opcode, length = struct.unpack_from(RECORD_HEADER_FMT, data, pos)
        name = OPCODES.get(opcode, f"opcode {opcode}")
        body, end = pos + RECORD_HEADER, pos + RECORD_HEADER + length
        if opcode == Opcode.METADATA:
            name = f"metadata {Metadata.read(ReadDataStream(io.BytesIO(data[body:end]))).name}"
        out.append((pos, body, f"{name} record header"))
        if opcode == Opcode.CHUNK:
            chunk = Chunk.read(ReadDataStream(io.BytesIO(data[body:end])))
            fields = body + 8 + 8 + 8 + 4  # start and end times, uncompressed size and CRC
            comp = fields + 4 + len(chunk.compression)
            out += [(body, fields, "chunk times, size and CRC"), (fields, comp, "chunk compression name"),
                    (comp, comp + 8, "chunk data length"), (comp + 8, end, "chunk zstd data")]
        else:
            out.append((body, end, f"{name} body"))
        pos = end
        if opcode == Opcode.FOOTER:
            break
    out.append((pos, len(data), "magic"))
    return out


def region_of(parts: list[tuple[int, int, str]], offset: int) -> str:
    return next(name for a, b, name in parts if a <= offset < b)


def fingerprint(rec) -> str:
    """SHA-256 of every field of an EpisodeRecord (arrays by dtype, shape and bytes)."""
    h = hashlib.sha256()
    for k, v in sorted(vars(rec).items()):
        h.update(k.encode())
        if isinstance(v, np.ndarray):
            h.update(f"{v.dtype}{v.shape}".encode() + np.ascontiguousarray(v).tobytes())
        else:
            h.update(repr(v).encode())
    return h.hexdigest()


def loader_outcomes(root: Path, split: str, truth: dict[str, str]) -> Counter:
    """Counter of the loader's outcome per episode: "refused" (ShardError or ManifestError naming
    the shard or manifest and, for a shard, the episode), "intact" (equal to the undamaged
    episode), "DAMAGED" (returned but different), "misnamed" (refused without naming the
    episode), "traceback" (any other exception)."""
    out: Counter = Counter()
    try:
        ds = PixNavDataset(root, split, history=1)
    except ManifestError as e:  # named: the manifest or its episode index (format 3)
        named = str(manifest_path(root)) in str(e) or str(Path(root) / INDEX_NAME) in str(e)
        out["refused" if named else "misnamed"] += len(truth)
        return out
    except Exception:  # noqa: BLE001  (counted: the test requires none)
        out["traceback"] += len(truth)
        return out
    try:
        for i, row in enumerate(ds.entries):
            try:
                rec = ds.read_record(i)
            except ShardError as e:
                out["refused" if (e.shard, e.episode) == (row["shard"], row["id"]) else "misnamed"] += 1
                continue
            except Exception:  # noqa: BLE001
                out["traceback"] += 1
                traceback.print_exc()
                continue
            out["intact" if truth.get(row["id"]) == fingerprint(rec) else "DAMAGED"] += 1
    finally:
        ds.close()
    return out


def _verify(fn, *args, **kw) -> tuple[list[str] | None, bool]:
    """(problems, raised): problems None when ``fn`` raised instead of reporting."""
    try:
        return fn(*args, **kw), False
    except Exception:  # noqa: BLE001  (counted: the test requires none)
        traceback.print_exc()
        return None, True


class Campaign:
    """Damage trials on copies of one shard and the manifest of the dataset at ``root`` (its
    first split); ``work`` is a scratch folder the copies go to."""

    def __init__(self, root: Path, work: Path, shard: str | None = None):
        self.root, self.work = Path(root), Path(work)
        self.manifest = load_manifest(self.root)
        self.split = sorted(self.manifest["splits"])[0]
        row = next(s for s in self.manifest["shards"] if shard in (None, s["file"]))
        self.shard, self.row = row["file"], row
        self.entries = [EpisodeEntry.from_dict(e) for e in self.manifest["episodes"] if e["shard"] == self.shard]
        self.shard_bytes = shard_path(self.root, self.shard).read_bytes()
        self.manifest_bytes = manifest_path(self.root).read_bytes()
        index = self.root / INDEX_NAME  # format 3: the episode rows live here, hashed by the manifest
        self.index_bytes = index.read_bytes() if index.is_file() else None
        self.parts = regions(self.shard_bytes)
        ds = PixNavDataset(self.root, self.split, history=1)
        self.truth = {row["id"]: fingerprint(ds.read_record(i)) for i, row in enumerate(ds.entries)}
        ds.close()
        if self.work.exists():
            shutil.rmtree(self.work)
        shutil.copytree(self.root, self.work)
        self.copy_shard = shard_path(self.work, self.shard)
        self.copy_manifest = manifest_path(self.work)
        self.copy_index = self.work / INDEX_NAME

    def restore(self) -> None:
        self.copy_shard.write_bytes(self.shard_bytes)
        self.copy_manifest.write_bytes(self.manifest_bytes)
        if self.index_bytes is not None:
            self.copy_index.write_bytes(self.index_bytes)

    def index_trial(self, damaged: bytes, where: str) -> dict:
        """One damaged copy of the episode index (episodes.parquet) through verify (shallow) and
        the loader: the manifest's SHA-256 of it must catch every change."""
        self.copy_index.write_bytes(damaged)
        problems, raised = _verify(verify_dataset, self.work, deep=False)
        loader = loader_outcomes(self.work, self.split, self.truth)
        self.restore()
        named = problems is not None and all(p.startswith((str(self.copy_index), str(self.copy_manifest)))
                                             for p in problems)
        return {"where": where or "index bytes", "verify": bool(problems), "verify_named": named,
                "same_content": False, "tracebacks": raised + loader["traceback"], "loader": loader,
                "first": problems[0] if problems else None}

    def shard_trial(self, damaged: bytes, where: str) -> dict:
        """One damaged copy of the shard through verify, verify of the shard alone, and the loader."""
        self.copy_shard.write_bytes(damaged)
        full, raised_full = _verify(verify_shard, self.copy_shard, self.entries, self.row["bytes"],
                                    self.row["sha256"])
        alone, raised_alone = _verify(verify_shard, self.copy_shard)
        loader = loader_outcomes(self.work, self.split, self.truth)
        self.restore()
        named = full is not None and all(p.startswith(self.shard) for p in full)
        return {"where": where, "verify": bool(full), "verify_named": named, "alone": bool(alone),
                "tracebacks": raised_full + raised_alone + loader["traceback"], "loader": loader,
                "first": full[0] if full else None}

    def manifest_trial(self, damaged: bytes, where: str) -> dict:
        """One damaged copy of the manifest through verify (``verify_dataset``, shallow: the shards
        are whole) and the loader; "same_content" when the damaged file still parses to the same
        JSON (a flip's ``where`` then says so, else "content")."""
        self.copy_manifest.write_bytes(damaged)
        try:
            same = json.loads(damaged) == json.loads(self.manifest_bytes)
        except ValueError:
            same = False
        where = where or ("whitespace between tokens: the same JSON" if same else "content")
        problems, raised = _verify(verify_dataset, self.work, deep=False)
        loader = loader_outcomes(self.work, self.split, self.truth)
        self.restore()
        named = problems is not None and all(p.startswith((str(self.copy_manifest), str(self.copy_index))) or
                                             p.split(" ")[0].rstrip(":").endswith(".mcap") for p in problems)
        return {"where": where, "verify": bool(problems), "verify_named": named, "same_content": same,
                "tracebacks": raised + loader["traceback"], "loader": loader,
                "first": problems[0] if problems else None}

    def run(self, flips: int, truncations: int, seed: int = 0, targets=("shard", "manifest", "index")) -> dict:
        """``flips`` random byte flips (a random nonzero XOR at a uniform offset) and ``truncations``
        (to a uniform length) of the shard, and as many of the manifest (each target its own
        random stream); {target: the trials}."""
        trials = {}
        for k, (target, data, trial) in enumerate((("shard", self.shard_bytes, self.shard_trial),
                                                   ("manifest", self.manifest_bytes, self.manifest_trial),
                                                   ("index", self.index_bytes, self.index_trial))):
            if target not in targets or data is None:
                continue
            rng = np.random.default_rng([seed, k])
            trials[target] = []
            for _ in range(flips):
                at, x = int(rng.integers(len(data))), int(rng.integers(1, 256))
                b = bytearray(data)
                b[at] ^= x
                where = region_of(self.parts, at) if target == "shard" else None
                trials[target].append({"kind": "flip", "offset": at, "xor": x, **trial(bytes(b), where)})
            for _ in range(truncations):
                n = int(rng.integers(len(data)))
                trials[target].append({"kind": "truncation", "offset": n, **trial(data[:n], "truncated")})
        return trials


def replay(camp: Campaign, t: dict) -> list[str] | None:
    """The problems verify reports for trial ``t`` again (its lines, for a failing test's message)."""
    data = camp.shard_bytes if "alone" in t else camp.manifest_bytes
    if t["kind"] == "flip":
        b = bytearray(data)
        b[t["offset"]] ^= t["xor"]
        data = bytes(b)
    else:
        data = data[:t["offset"]]
    target = camp.copy_shard if "alone" in t else camp.copy_manifest
    target.write_bytes(data)
    try:
        return _verify(verify_dataset, camp.work, deep=False)[0]
    finally:
        camp.restore()


def summarise(trials: dict) -> dict:
    """Counts by target, kind and region: trials, caught by verify, by the shard alone, loader outcomes."""
    out = {}
    for target, rows in trials.items():
        table: dict = {}
        for t in rows:
            key = f"{t['kind']}: {t['where']}"
            c = table.setdefault(key, Counter())
            c["trials"] += 1
            c["verify caught"] += t["verify"]
            c["verify named it"] += t["verify_named"]
            if "alone" in t:
                c["shard-alone caught"] += t["alone"]
            if t.get("same_content"):
                c["same content"] += 1
            c["tracebacks"] += t["tracebacks"]
            for k, v in t["loader"].items():
                c[f"loader episodes {k}"] += v
        out[target] = {k: dict(v) for k, v in sorted(table.items())}
    return out


if __name__ == "__main__":
    root = Path(sys.argv[1])
    flips, truncs = (int(sys.argv[2]), int(sys.argv[3])) if len(sys.argv) > 3 else (1000, 100)
    camp = Campaign(root, Path("/tmp") / f"pixnav-damage-{root.name}")
    print(json.dumps(summarise(camp.run(flips, truncs)), indent=1))
