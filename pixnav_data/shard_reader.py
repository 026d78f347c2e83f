"""Reading MCAP shards (the format: ``shard_format``): the summary and the episode index,
one episode by its time range (only its own chunks are read, CRCs checked), and the
low-level pieces ``verify`` re-uses (``read_summary``, ``parse_chunk``, ``assemble_episode``).

Every problem with the bytes is a ShardError naming the shard, the episode and the
offset where known; ``DECODE_ERRORS`` are the exceptions damaged bytes may raise inside
the decoders, each turned into one.

Symbols: S steps, H x W image rows x columns.
"""

from __future__ import annotations

import io
import json
import os
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import zstandard
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from google.protobuf.message import DecodeError
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, ChunkIndex, Footer, Message, Metadata, MetadataIndex, Schema, Statistics
from mcap.stream_reader import StreamReader, breakup_chunk

from .errors import ShardError
from .records import CameraIntrinsics, EpisodeRecord
from .shard_format import (CHANNELS, CHANNELS_V1, EPISODE_EXTRA, EPISODE_FIELDS, FOOTER_LEN, FOXGLOVE_CHANNELS,
                           INDEX_METADATA, MAGIC, OPTIONAL_STEP_FIELDS, PROTOBUF_TYPES, RAW_SHARD_FORMAT_VERSION,
                           READABLE_SHARD_VERSIONS, RECORD_HEADER, RECORD_HEADER_FMT, SHARD_FORMAT_VERSION, STEP_FIELDS,
                           EpisodeEntry, RgbCodec, channels_of, episode_checksum, expected_schema)

# Errors the decoding of damaged bytes may raise; each becomes a ShardError.
DECODE_ERRORS = (McapError, struct.error, zstandard.ZstdError, DecodeError, ValueError,
                 KeyError, IndexError, TypeError, EOFError, UnicodeDecodeError, cv2.error)


@dataclass
class ShardSummary:
    """The parsed summary section of a shard, checked against its CRC."""

    summary_start: int
    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    chunk_indexes: list[ChunkIndex]
    """sorted by offset"""
    metadata_indexes: list[MetadataIndex]
    statistics: Statistics | None
    topic_of: dict[int, str]
    """channel id -> topic"""


def read_summary(f, size: int, name: str) -> ShardSummary:
    """Parse and CRC-check the footer and summary of an open shard of ``size`` bytes."""
    if size < 2 * len(MAGIC) + FOOTER_LEN:
        raise ShardError(name, f"only {size} bytes: not a complete MCAP file", offset=0)
    f.seek(0)
    if f.read(len(MAGIC)) != MAGIC:
        raise ShardError(name, "no MCAP magic at the start", offset=0)
    f.seek(size - len(MAGIC))
    if f.read(len(MAGIC)) != MAGIC:
        raise ShardError(name, "no MCAP magic at the end (truncated or incomplete)", offset=size - len(MAGIC))
    footer_at = size - len(MAGIC) - FOOTER_LEN
    f.seek(footer_at)
    footer_raw = f.read(FOOTER_LEN)
    opcode, length, summary_start, offsets_start, crc = struct.unpack("<BQQQI", footer_raw)
    if opcode != Opcode.FOOTER or length != FOOTER_LEN - RECORD_HEADER or not 0 < summary_start <= footer_at:
        raise ShardError(name, "damaged footer", offset=footer_at)
    f.seek(summary_start)
    body = f.read(footer_at - summary_start)
    if zlib.crc32(footer_raw[:-4], zlib.crc32(body)) != crc:
        raise ShardError(name, "summary section fails its CRC", offset=summary_start)
    out = ShardSummary(summary_start, {}, {}, [], [], None, {})
    try:
        for rec in StreamReader(io.BytesIO(body + footer_raw), skip_magic=True).records:
            if isinstance(rec, Schema):
                out.schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                out.channels[rec.id] = rec
            elif isinstance(rec, ChunkIndex):
                out.chunk_indexes.append(rec)
            elif isinstance(rec, MetadataIndex):
                out.metadata_indexes.append(rec)
            elif isinstance(rec, Statistics):
                out.statistics = rec
            elif isinstance(rec, Footer):
                break
    except DECODE_ERRORS as e:
        raise ShardError(name, f"unreadable summary section ({e})", offset=summary_start) from None
    out.chunk_indexes.sort(key=lambda c: c.chunk_start_offset)
    out.topic_of = {cid: ch.topic for cid, ch in out.channels.items()}
    return out


def format_channels(summary: ShardSummary) -> tuple[dict[str, str], int]:
    """(topic -> schema name, shard format) a summary's channels claim: format 1 by its topics,
    format 3 (raw RGB) by a RawImage schema on /camera/rgb, format 2 otherwise."""
    topics = {ch.topic: ch for ch in summary.channels.values()}
    if set(topics) == set(CHANNELS_V1):
        return CHANNELS_V1, 1
    rgb = topics.get("/camera/rgb")
    schema = summary.schemas.get(rgb.schema_id) if rgb is not None else None
    if schema is not None and schema.name == RgbCodec.RAW.schema:
        return channels_of(RgbCodec.RAW), RAW_SHARD_FORMAT_VERSION
    return CHANNELS, SHARD_FORMAT_VERSION


def schema_problems(summary: ShardSummary) -> list[str]:
    """Channels whose topic, schema or encodings differ from this format's (empty if none)."""
    problems = []
    topics = {ch.topic: ch for ch in summary.channels.values()}
    channels, version = format_channels(summary)
    if set(topics) != set(channels):
        problems.append(f"channels {sorted(set(topics) ^ set(channels))} missing or unexpected")
    for topic, ch in sorted(topics.items()):
        if topic not in channels:
            continue
        name = channels[topic]
        schema = summary.schemas.get(ch.schema_id)
        encoding, data, msg_encoding = expected_schema(name, version)
        if schema is None:
            problems.append(f"channel {topic}: no schema {ch.schema_id}")
        elif (schema.name, schema.encoding, schema.data) != (name, encoding, data):
            problems.append(f"channel {topic}: schema {schema.name!r} ({schema.encoding}) is not "
                            f"the expected {name!r} ({encoding})")
        if ch.message_encoding != msg_encoding:
            problems.append(f"channel {topic}: message encoding {ch.message_encoding!r}, expected {msg_encoding!r}")
    return problems


def parse_chunk(raw: bytes, name: str, offset: int, episode: str | None = None,
                index: ChunkIndex | None = None) -> tuple[Chunk, list]:
    """A chunk record's bytes (opcode onwards) -> (chunk, its records), CRC checked.

    With ``index`` (the chunk's entry in the summary), the header must agree with it."""
    def fail(problem: str):
        return ShardError(name, f"chunk: {problem}", episode, offset)

    if len(raw) < RECORD_HEADER:
        raise fail("truncated")
    opcode, length = struct.unpack_from(RECORD_HEADER_FMT, raw)
    body = len(raw) - RECORD_HEADER
    if opcode != Opcode.CHUNK or length != body:
        raise fail(f"record header (opcode {opcode}, length {length}) is not a chunk of {body} bytes")
    try:
        chunk = Chunk.read(ReadDataStream(io.BytesIO(raw[RECORD_HEADER:])))
    except DECODE_ERRORS as e:
        raise fail(f"unreadable header ({type(e).__name__})") from None
    if index is not None:
        got = (chunk.message_start_time, chunk.message_end_time, chunk.uncompressed_size,
               chunk.compression, len(chunk.data))
        want = (index.message_start_time, index.message_end_time, index.uncompressed_size,
                index.compression, index.compressed_size)
        if got != want:
            raise fail(f"header (times, size, compression) {got} disagrees with the chunk index {want}")
    if chunk.compression != "zstd":
        raise fail(f"compression {chunk.compression!r}, expected zstd")
    try:
        data = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
    except zstandard.ZstdError as e:
        raise fail(f"zstd data does not decompress ({e})") from None
    if len(data) != chunk.uncompressed_size:
        raise fail(f"decompresses to {len(data)} bytes, header says {chunk.uncompressed_size}")
    if zlib.crc32(data) != chunk.uncompressed_crc:
        raise fail("fails its CRC")
    try:
        records = breakup_chunk(Chunk(compression="", data=data, message_end_time=chunk.message_end_time,
                                      message_start_time=chunk.message_start_time,
                                      uncompressed_crc=chunk.uncompressed_crc, uncompressed_size=len(data)))
    except DECODE_ERRORS as e:
        raise fail(f"unreadable records ({type(e).__name__})") from None
    return chunk, records


def _decode_proto(cls, data: bytes):
    msg = cls()
    msg.ParseFromString(data)
    return msg


def _image_dims(msg, h: int, w: int, what: str) -> None:
    if (msg.height, msg.width) != (h, w):
        raise ValueError(f"{what} is {msg.height} x {msg.width}, calibration says {h} x {w}")


def _raw_pixels(msg: RawImage, encoding: str, dtype: str, channels: int, h: int, w: int, what: str) -> np.ndarray:
    """A RawImage's pixels as a read-only (H, W) or (H, W, channels) view, held to ``encoding`` at the
    calibration's size (rows of ``channels`` values of ``dtype``, no padding)."""
    _image_dims(msg, h, w, what)
    row = w * channels * np.dtype(dtype).itemsize
    if msg.encoding != encoding or msg.step != row or len(msg.data) != h * row:
        raise ValueError(f"{what}: {msg.encoding} (step {msg.step}) with {len(msg.data)} bytes "
                         f"is not {encoding} {h} x {w}")
    return np.frombuffer(msg.data, dtype).reshape((h, w, channels) if channels > 1 else (h, w))


def _rgb(data: bytes, codec: str, h: int, w: int, what: str) -> np.ndarray:
    """One RGB message's payload -> (H, W, 3) uint8: a RawImage rgb8 (codec raw) or a CompressedImage."""
    if codec == RgbCodec.RAW:
        return _raw_pixels(_decode_proto(RawImage, data), "rgb8", "u1", 3, h, w, what).copy()
    msg = _decode_proto(CompressedImage, data)
    img = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR)
    if img is None or img.shape != (h, w, 3):
        raise ValueError(f"{what} ({msg.format}) does not decode to {h} x {w} x 3")
    return np.ascontiguousarray(img[..., ::-1])


def _depth(msg: RawImage, h: int, w: int, what: str) -> np.ndarray:
    return _raw_pixels(msg, "16UC1", "<u2", 1, h, w, what).astype(np.float32) / np.float32(1000.0)


def _mask(msg: RawImage, h: int, w: int, what: str) -> np.ndarray:
    return (_raw_pixels(msg, "mono8", "u1", 1, h, w, what) != 0).astype(np.uint8)


def assemble_episode(messages: list[tuple[str, int, bytes]]) -> EpisodeRecord:
    """Decode one episode's messages (file order) into an EpisodeRecord.

    Every message is decoded (poses included); raises ValueError/KeyError/DecodeError
    on anything missing, extra or malformed."""
    by_topic: dict[str, list[bytes]] = {t: [] for t in CHANNELS}
    for topic, _, data in messages:
        by_topic[topic].append(data)
    if not messages or messages[0][0] != "/episode" or len(by_topic["/episode"]) != 1:
        raise ValueError("an episode must start with its one /episode message")
    meta = json.loads(by_topic["/episode"][0])
    S = int(meta["num_steps"])
    counts = {"/camera/calibration": 1, "/goal/rgb": 1, "/goal/depth": 1, "/goal/mask": 1,
              "/camera/rgb": S, "/camera/depth": S, "/goal/tracked_mask": S, "/step": S, "/tf": 3 + 2 * S}
    for topic, n in counts.items():
        if len(by_topic[topic]) != n:
            raise ValueError(f"{len(by_topic[topic])} messages on {topic}, expected {n} for {S} steps")
    cal = _decode_proto(CameraCalibration, by_topic["/camera/calibration"][0])
    h, w = cal.height, cal.width
    if len(cal.K) != 9:
        raise ValueError("calibration K is not 3 x 3")
    intrinsics = CameraIntrinsics(width=w, height=h, fx=cal.K[0], fy=cal.K[4], cx=cal.K[2], cy=cal.K[5])
    for data in by_topic["/tf"]:
        _decode_proto(FrameTransform, data)
    steps = [json.loads(d) for d in by_topic["/step"]]
    if [st["step"] for st in steps] != list(range(S)):
        raise ValueError("/step messages are not steps 0..S-1 in order")
    optional = {}
    for name in OPTIONAL_STEP_FIELDS:
        has = [name in st for st in steps]
        if any(has) and not all(has):
            raise ValueError(f"/step field {name} on {sum(has)} of {S} steps (all or none)")
        if all(has):
            optional[name] = [st[name] for st in steps]
    if any(by_topic[t] for t in FOXGLOVE_CHANNELS):  # format 2: the Foxglove view, checked and decoded too
        visible = sum(bool(st["tracked_visible"]) for st in steps)
        view = {"/tf_static": 1, "/goal/annotations": 1, "/camera/annotations": visible, "/scene": S + 1}
        for topic, n in view.items():
            if len(by_topic[topic]) != n:
                raise ValueError(f"{len(by_topic[topic])} messages on {topic}, expected {n} for {S} steps")
            for data in by_topic[topic]:
                _decode_proto(PROTOBUF_TYPES[FOXGLOVE_CHANNELS[topic]], data)
    codec = meta["rgb_codec"]  # every format's /episode names it (format 1's frames are PNG)
    rgb = np.stack([_rgb(d, codec, h, w, f"/camera/rgb {s}") for s, d in enumerate(by_topic["/camera/rgb"])])
    depth = np.stack([_depth(_decode_proto(RawImage, d), h, w, f"/camera/depth {s}")
                      for s, d in enumerate(by_topic["/camera/depth"])])
    tracked_mask = np.stack([_mask(_decode_proto(RawImage, d), h, w, f"/goal/tracked_mask {s}")
                             for s, d in enumerate(by_topic["/goal/tracked_mask"])])
    return EpisodeRecord(
        **{name: meta[name] for name in EPISODE_FIELDS if name not in EPISODE_EXTRA},
        **{name: [st[name] for st in steps] for name in STEP_FIELDS if name != "step"},
        goal_rgb=_rgb(by_topic["/goal/rgb"][0], codec, h, w, "/goal/rgb"),
        goal_depth=_depth(_decode_proto(RawImage, by_topic["/goal/depth"][0]), h, w, "/goal/depth"),
        goal_mask=_mask(_decode_proto(RawImage, by_topic["/goal/mask"][0]), h, w, "/goal/mask"),
        rgb=rgb, depth=depth, tracked_mask=tracked_mask, intrinsics=intrinsics, **optional)


def decode_episode(entry: EpisodeEntry, messages: list[tuple[str, int, bytes]],
                   verify_checksum: bool = True) -> tuple[EpisodeRecord | None, list[str]]:
    """Hold one episode's messages (file order) to its index entry and decode them: (the record, None
    when it does not decode; the problems in the order found: message count, checksum, decoding).
    The reader raises the first problem, ``verify`` reports them all."""
    problems = []
    if len(messages) != entry.messages:
        problems.append(f"{len(messages)} messages, the index says {entry.messages}")
    if verify_checksum and episode_checksum(messages) != entry.checksum:
        problems.append("episode checksum mismatch (content changed)")
    try:
        return assemble_episode(messages), problems
    except DECODE_ERRORS as e:
        return None, problems + [f"undecodable episode ({e})"]


def read_index(f, summary: ShardSummary, name: str) -> list[EpisodeEntry]:
    """The shard's own episode index, from the ``pixnav.index`` metadata record."""
    found = [m for m in summary.metadata_indexes if m.name == INDEX_METADATA]
    if len(found) != 1:
        raise ShardError(name, f"{len(found)} {INDEX_METADATA} metadata records, expected 1")
    at = found[0].offset
    f.seek(at)
    raw = f.read(found[0].length)
    try:
        opcode, length = struct.unpack_from(RECORD_HEADER_FMT, raw)
        if opcode != Opcode.METADATA or length != len(raw) - RECORD_HEADER:
            raise ValueError("not a metadata record")
        meta = Metadata.read(ReadDataStream(io.BytesIO(raw[RECORD_HEADER:]))).metadata
        if meta.get("format_version") not in [str(v) for v in READABLE_SHARD_VERSIONS]:
            raise ValueError(f"shard format {meta.get('format_version')!r}, this reader reads "
                             f"{', '.join(map(str, READABLE_SHARD_VERSIONS))}")
        return [EpisodeEntry.from_dict(d) for d in json.loads(meta["episodes"])]
    except DECODE_ERRORS as e:
        raise ShardError(name, f"unreadable episode index ({e})", offset=at) from None


class ShardReader:
    """Reads episodes out of one shard by their index entries.

    Opens the file lazily and again after a fork (the handle is never pickled), so
    one reader per shard can live in a Dataset used by DataLoader workers."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.name = self.path.name
        self._f = None
        self._pid = None
        self._summary: ShardSummary | None = None

    def __getstate__(self):
        return {"path": self.path, "name": self.name, "_f": None, "_pid": None, "_summary": None}

    def close(self) -> None:
        if self._f is not None and self._pid == os.getpid():
            self._f.close()
        self._f, self._pid, self._summary = None, None, None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _file(self):
        if self._f is None or self._pid != os.getpid():
            self._f, self._summary = None, None
            try:
                self._f = open(self.path, "rb")
            except FileNotFoundError:
                raise ShardError(self.name, "missing file") from None
            except OSError as e:
                raise ShardError(self.name, f"cannot open ({e.strerror})") from None
            self._pid = os.getpid()
        return self._f

    @property
    def summary(self) -> ShardSummary:
        """The shard's summary (read once, CRC and schemas checked)."""
        f = self._file()
        if self._summary is None:
            size = os.fstat(f.fileno()).st_size
            summary = read_summary(f, size, self.name)
            problems = schema_problems(summary)
            if problems:
                raise ShardError(self.name, problems[0], offset=summary.summary_start)
            self._summary = summary
        return self._summary

    def index(self) -> list[EpisodeEntry]:
        """The shard's own episode index (its ``pixnav.index`` metadata record)."""
        return read_index(self._file(), self.summary, self.name)

    def episode_messages(self, entry: EpisodeEntry) -> list[tuple[str, int, bytes]]:
        """The raw messages of one episode, (topic, log_time, payload) in file order, read
        from the chunks inside its time range only; chunk headers and CRCs checked."""
        summary, f = self.summary, self._file()
        lo, hi = entry.log_time_start, entry.log_time_end
        chunks = [c for c in summary.chunk_indexes if c.message_end_time >= lo and c.message_start_time <= hi]
        if not chunks:
            raise ShardError(self.name, f"no chunk in the time range [{lo}, {hi}]", entry.id)
        messages = []
        for ci in chunks:
            if ci.message_start_time < lo or ci.message_end_time > hi:
                raise ShardError(self.name, f"chunk times [{ci.message_start_time}, {ci.message_end_time}] "
                                            f"cross the episode's range [{lo}, {hi}]", entry.id, ci.chunk_start_offset)
            f.seek(ci.chunk_start_offset)
            raw = f.read(ci.chunk_length)
            _, records = parse_chunk(raw, self.name, ci.chunk_start_offset, entry.id, ci)
            for r in records:
                if isinstance(r, Message):
                    topic = summary.topic_of.get(r.channel_id)
                    if topic is None or not ci.message_start_time <= r.log_time <= ci.message_end_time:
                        raise ShardError(self.name, f"message on channel {r.channel_id} at {r.log_time} "
                                                    "does not fit its chunk", entry.id, ci.chunk_start_offset)
                    messages.append((topic, r.log_time, r.data))
        return messages

    def read_episode(self, entry: EpisodeEntry | dict, verify_checksum: bool = True) -> EpisodeRecord:
        """Read and decode one episode; with ``verify_checksum`` its SHA-256 must match the entry's."""
        entry = entry if isinstance(entry, EpisodeEntry) else EpisodeEntry.from_dict(entry)
        try:
            messages = self.episode_messages(entry)
        except ShardError as e:
            raise e.of_episode(entry.id) from None
        at = next(c.chunk_start_offset for c in self.summary.chunk_indexes
                  if c.message_end_time >= entry.log_time_start)
        rec, problems = decode_episode(entry, messages, verify_checksum)
        if problems:
            raise ShardError(self.name, problems[0], entry.id, at)
        if rec.episode_id != entry.id:
            raise ShardError(self.name, f"holds episode {rec.episode_id!r} where the index says {entry.id!r}",
                             entry.id, at)
        return rec


def read_episode(path: str | Path, entry: EpisodeEntry | dict, verify_checksum: bool = True) -> EpisodeRecord:
    """Read one episode of the shard at ``path`` (see ``ShardReader.read_episode``)."""
    with ShardReader(path) as reader:
        return reader.read_episode(entry, verify_checksum)


def iter_shard(path: str | Path, verify_checksum: bool = True) -> Iterator[EpisodeRecord]:
    """Every episode of a shard, in order, by the shard's own index."""
    with ShardReader(path) as reader:
        for entry in reader.index():
            yield reader.read_episode(entry, verify_checksum)
