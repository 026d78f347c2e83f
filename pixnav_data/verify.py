"""Full verification of a dataset (DESIGN §5): everything that can be checked is,
and every problem is reported (a list of one-line strings naming the shard, the
episode and the byte offset where known), instead of stopping at the first.

Per shard: file present, byte size and SHA-256 as in the manifest; MCAP structure
walked record by record (magic, header, data-section CRC, summary CRC, footer);
every chunk's header against the summary's chunk index, its zstd data and CRC;
every message decoded (Foxglove protobuf, JSON labels) and every episode rebuilt;
channel schemas as this format defines them; log times monotonic; each episode's
time range disjoint from the others, made of its own chunks only, its message
count and SHA-256 as indexed; the shard's own index equal to the manifest's rows.
Per dataset: the manifest's self-hash, its episode index (format 3: episodes.parquet's size,
schema, rows and SHA-256 as the manifest records them), counts, balance, statistics and scene
split (``manifest.check_manifest``), and no shard file the manifest does not list.
``shards=False`` checks the manifest and its episode index alone (no shard is opened).
"""

from __future__ import annotations

import io
import json
import struct
import zlib
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Message, Metadata, Schema

from pixnav_core.fileio import file_sha256

from .errors import ManifestError, ShardError
from .manifest import check_manifest, episode_table, load_manifest, manifest_path, shard_path, top_keys
from .shards import (CHANNELS, DECODE_ERRORS, INDEX_METADATA, MAGIC, RECORD_HEADER, RECORD_HEADER_FMT, SHARDS_DIR,
                     EpisodeEntry, ShardSummary, decode_episode, parse_chunk, read_index, read_summary,
                     schema_problems)

class _Report:
    """Collects problems about one shard as ShardError-formatted lines."""

    def __init__(self, name: str):
        self.name, self.lines = name, []

    def __call__(self, problem: str, episode: str | None = None, offset: int | None = None) -> None:
        self.lines.append(str(ShardError(self.name, problem, episode, offset)))

    def error(self, e: ShardError) -> None:
        self.lines.append(str(e))


def _owner(entries: list[EpisodeEntry], t0: int, t1: int) -> str | None:
    for e in entries:
        if e.log_time_start <= t1 and t0 <= e.log_time_end:
            return e.id
    return None


def _walk(f, size: int, summary: ShardSummary | None, entries: list[EpisodeEntry], report: _Report):
    """Walk the data section record by record. Returns ([(offset, t0, t1, records)] for the
    chunks that decode, [offsets of all chunks seen])."""
    index_at = {c.chunk_start_offset: c for c in summary.chunk_indexes} if summary else {}
    chunks, seen = [], []
    crc = zlib.crc32(MAGIC)
    f.seek(len(MAGIC))
    pos = len(MAGIC)
    first = True
    while True:
        head = f.read(RECORD_HEADER)
        if len(head) < RECORD_HEADER:
            report("truncated: the data section ends without its DataEnd record", offset=pos)
            return chunks, seen
        opcode, length = struct.unpack(RECORD_HEADER_FMT, head)
        ci = index_at.get(pos)
        if ci is not None and (opcode != Opcode.CHUNK or length != ci.chunk_length - RECORD_HEADER):
            # A damaged chunk header: trust the (CRC-checked) index to find the next record.
            length = ci.chunk_length - RECORD_HEADER
        end = pos + RECORD_HEADER + length
        if end > size:
            report(f"truncated: record (opcode {opcode}) of {length} bytes runs past the end of the file", offset=pos)
            return chunks, seen
        body = f.read(length)
        if first and opcode != Opcode.HEADER:
            report(f"first record has opcode {opcode}, not a header", offset=pos)
        first = False
        if opcode == Opcode.DATA_END:
            if len(body) < 4 or struct.unpack_from("<I", body)[0] != crc:
                report("data section fails its CRC", offset=pos)
            if summary is not None and summary.summary_start != end:
                report(f"summary starts at {summary.summary_start}, the data section ends at {end}",
                       offset=pos)
            return chunks, seen
        crc = zlib.crc32(body, zlib.crc32(head, crc))
        if ci is not None or opcode == Opcode.CHUNK:
            seen.append(pos)
            if summary is not None and ci is None:
                report("chunk not in the summary's chunk index", offset=pos)
            t = (ci.message_start_time, ci.message_end_time) if ci else _chunk_times(body)
            episode = _owner(entries, *t) if t else None
            try:
                chunk, records = parse_chunk(head + body, report.name, pos, episode, ci)
                chunks.append((pos, chunk.message_start_time, chunk.message_end_time, records))
            except ShardError as e:
                report.error(e)
        elif opcode == Opcode.METADATA:
            try:
                Metadata.read(ReadDataStream(io.BytesIO(body)))
            except DECODE_ERRORS as e:
                report(f"unreadable metadata record ({type(e).__name__})", offset=pos)
        elif opcode not in (Opcode.HEADER, Opcode.MESSAGE_INDEX):
            report(f"unexpected record (opcode {opcode}) in the data section", offset=pos)
        pos = end


def _chunk_times(body: bytes) -> tuple[int, int] | None:
    return struct.unpack_from("<QQ", body) if len(body) >= 16 else None


def _check_episode(entry: EpisodeEntry, messages: list, report: _Report, at: int | None) -> None:
    rec, problems = decode_episode(entry, messages)
    for problem in problems:
        report(problem, entry.id, at)
    if rec is None:
        return
    got = {"id": rec.episode_id, "split": rec.split, "index": rec.index_in_shard, "scene": rec.scene_id,
           "difficulty": rec.difficulty, "geodesic": rec.geodesic, "length": rec.num_steps,
           "oracle_success": rec.oracle_success, "path_length": rec.path_length}
    for k, v in got.items():
        if getattr(entry, k) != v:
            report(f"{k} is {v!r} in the shard, {getattr(entry, k)!r} in the index", entry.id, at)


def verify_shard(path: str | Path, entries: list[EpisodeEntry] | None = None, size: int | None = None,
                 sha256: str | None = None, deep: bool = True, stats: dict | None = None) -> list[str]:
    """Problems of one shard (empty if none). ``entries``, ``size`` and ``sha256`` are what
    the manifest says; without ``entries`` the shard's own index is checked against itself.
    ``deep=False`` stops after size, SHA-256, summary, schemas and index (no chunk is read).
    ``stats``, when given, is added to: "shards", "episodes" (indexed), "messages" (decoded),
    "bytes" (of the files read)."""
    path = Path(path)
    report = _Report(path.name)
    stats = {} if stats is None else stats
    for k in ("shards", "episodes", "messages", "bytes"):
        stats.setdefault(k, 0)
    if not path.is_file():
        report("missing file")
        return report.lines
    actual = path.stat().st_size
    stats["shards"] += 1
    stats["bytes"] += actual
    if size is not None and actual != size:
        report(f"{actual} bytes, the manifest says {size}" + (" (truncated)" if actual < size else ""))
    if sha256 is not None and file_sha256(path) != sha256:
        report("file SHA-256 differs from the manifest's")
    with open(path, "rb") as f:
        summary = None
        try:
            summary = read_summary(f, actual, path.name)
            for p in schema_problems(summary):
                report(p, offset=summary.summary_start)
        except ShardError as e:
            report.error(e)
        own = None
        if summary is not None:
            try:
                own = read_index(f, summary, path.name)
            except ShardError as e:
                report.error(e)
        if entries is None:
            if own is None:
                return report.lines
            entries = own
        elif own is not None and [e.to_dict() for e in own] != [e.to_dict() for e in entries]:
            report(f"the shard's own {INDEX_METADATA} disagrees with the manifest's episode index")
        stats["episodes"] += len(entries)
        if not deep:
            return report.lines
        entries = sorted(entries, key=lambda e: e.index)
        chunks, seen = _walk(f, actual, summary, entries, report)
    if summary is not None:
        missing = sorted({c.chunk_start_offset for c in summary.chunk_indexes} - set(seen))
        for off in missing:
            report("the chunk index points at no chunk", offset=off)
    stats["messages"] += _check_messages(chunks, summary, entries, report)
    return report.lines


def _check_messages(chunks: list, summary: ShardSummary | None, entries: list[EpisodeEntry],
                    report: _Report) -> int:
    """Check the decoded chunks' messages (order, channels, schemas, episodes); returns how many there were."""
    topic_of = summary.topic_of if summary else {}
    schemas_seen, channels_seen = {}, {}
    last_t = -1
    per_episode: dict[str, list] = {e.id: [] for e in entries}
    chunk_times: dict[str, list] = {e.id: [] for e in entries}
    first_chunk: dict[str, int] = {}
    n_messages = 0
    for pos, t0, t1, records in chunks:
        owners = [e for e in entries if e.log_time_start <= t1 and t0 <= e.log_time_end]
        if len(owners) != 1 or not owners[0].log_time_start <= t0 <= t1 <= owners[0].log_time_end:
            report(f"chunk times [{t0}, {t1}] are not inside exactly one episode's range "
                   f"({[e.id for e in owners]})", offset=pos)
            continue
        owner = owners[0]
        chunk_times[owner.id].append((t0, t1))
        first_chunk.setdefault(owner.id, pos)
        for r in records:
            if isinstance(r, Schema):
                schemas_seen[r.id] = r
            elif isinstance(r, Channel):
                channels_seen[r.id] = r
            elif isinstance(r, Message):
                n_messages += 1
                topic = topic_of.get(r.channel_id) or (channels_seen[r.channel_id].topic
                                                       if r.channel_id in channels_seen else None)
                if topic not in CHANNELS:
                    report(f"message on unknown channel {r.channel_id}", owner.id, pos)
                    continue
                if r.log_time < last_t or not t0 <= r.log_time <= t1:
                    report(f"message log_time {r.log_time} out of order or outside its chunk [{t0}, {t1}]",
                           owner.id, pos)
                last_t = max(last_t, r.log_time)
                per_episode[owner.id].append((topic, r.log_time, r.data))
    if summary is not None:
        for cid, ch in channels_seen.items():
            s = summary.channels.get(cid)
            if s is None or (s.topic, s.schema_id, s.message_encoding) != (ch.topic, ch.schema_id, ch.message_encoding):
                report(f"channel {cid} ({ch.topic}) in the data differs from the summary's")
        for sid, sc in schemas_seen.items():
            s = summary.schemas.get(sid)
            if s is None or (s.name, s.encoding, s.data) != (sc.name, sc.encoding, sc.data):
                report(f"schema {sid} ({sc.name}) in the data differs from the summary's")
        st = summary.statistics
        if st is not None and len(chunks) == len(summary.chunk_indexes) and \
                (st.message_count, st.chunk_count) != (n_messages, len(chunks)):
            report(f"statistics say {st.message_count} messages in {st.chunk_count} chunks, "
                   f"found {n_messages} in {len(chunks)}", offset=summary.summary_start)
    last_end = -1
    for e in entries:
        if not last_end < e.log_time_start <= e.log_time_end:
            report(f"time range [{e.log_time_start}, {e.log_time_end}] overlaps the previous episode or is reversed",
                   e.id)
        last_end = max(last_end, e.log_time_end)
        times = chunk_times[e.id]
        if not times:
            report(f"no readable chunk in its time range [{e.log_time_start}, {e.log_time_end}]", e.id)
            continue
        if (min(t for t, _ in times), max(t for _, t in times)) != (e.log_time_start, e.log_time_end):
            report(f"its chunks span [{min(t for t, _ in times)}, {max(t for _, t in times)}], "
                   f"the index says [{e.log_time_start}, {e.log_time_end}]", e.id, first_chunk[e.id])
        _check_episode(e, per_episode[e.id], report, first_chunk[e.id])
    return n_messages


def _lenient_manifest(path: Path) -> dict | None:
    """The manifest's content even when its self-hash fails, so the shards can still be checked."""
    try:
        m = json.loads(path.read_bytes())
    except (OSError, ValueError):
        return None
    return m if isinstance(m, dict) and set(m) == set(top_keys(m.get("format_version"))) else None


def verify_dataset(root: str | Path, deep: bool = True, stats: dict | None = None, shards: bool = True) -> list[str]:
    """Every problem of the dataset at ``root`` (empty if it is whole); ``deep=False``
    skips reading the chunks (see ``verify_shard``, which adds to ``stats``); ``shards=False``
    checks the manifest and its episode index only ("episodes" and "shards_listed" in ``stats``)."""
    root = Path(root)
    mpath = manifest_path(root)
    stats = {} if stats is None else stats
    problems: list[str] = []
    try:
        m = load_manifest(root, episodes=False)
    except ManifestError as e:
        problems.append(str(e))
        m = _lenient_manifest(mpath)
        if m is None:
            return problems
    try:
        table = episode_table(root, m)
    except ManifestError as e:
        return problems + [str(e)] if str(e) not in problems else problems
    try:
        problems += check_manifest(m, mpath, table)
        rows = {s["file"]: (s["bytes"], s["sha256"]) for s in m["shards"]}  # a renamed key: KeyError here
    except ManifestError as e:
        return problems + [str(e)]
    except (KeyError, TypeError, AttributeError, ValueError) as e:
        problems.append(str(ManifestError(str(mpath), f"malformed ({type(e).__name__}: {e})")))
        return problems
    if not shards:
        stats["episodes"], stats["shards_listed"] = len(table), len(rows)
        return problems
    entries = {f: [] for f in rows}
    for row in table.rows():
        entries.setdefault(row["shard"], []).append(EpisodeEntry.from_dict(row))
    for file, (size, sha256) in sorted(rows.items()):
        problems += verify_shard(shard_path(root, file), entries.get(file, []), size, sha256, deep, stats)
    shards_dir = root / SHARDS_DIR
    if shards_dir.is_dir():
        for p in sorted(shards_dir.glob("*.mcap")):
            if p.name not in rows:
                problems.append(str(ShardError(p.name, "shard file not listed in the manifest")))
    return problems
