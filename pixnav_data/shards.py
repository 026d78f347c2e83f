"""MCAP shards (DESIGN §5): write whole episodes, read one episode back by its time
range, and the low-level pieces ``verify`` re-uses.

One shard is one MCAP file with zstd chunks (level 3: the ``mcap`` writer's fixed
``zstandard.compress`` default) and CRCs on chunks, data section and summary.
Every episode owns a disjoint ``log_time`` range and its own chunks (the writer
closes the chunk at the end of each episode), so one episode is read by seeking
to its chunks through the summary's chunk index, and damage to one chunk harms
one episode only. Times are synthetic and deterministic: an episode starting at
t0 logs its goal at t0 and step s at t0 + (s + 1) * STEP_NS; the next episode
starts STEP_NS after the last step. The first episode of a shard starts at EPOCH_NS
(2024-01-01T00:00:00Z), so Foxglove's timeline shows real dates while the bytes stay
a function of the records alone (format 1 started at 0).

Topics, per episode (Foxglove well-known schemas, protobuf; labels JSON):

  at t0      /episode            pixnav.Episode (JSON)       identity, start, goal, l, outcome
             /camera/calibration foxglove.CameraCalibration  K, P from SimConfig
             /tf                 foxglove.FrameTransform     world->base_link, base_link->camera,
                                                             camera->camera_optical
             /goal/rgb           foxglove.CompressedImage    PNG (lossless) or JPEG
             /goal/depth         foxglove.RawImage           16UC1, millimetres
             /goal/mask          foxglove.RawImage           mono8, 0/255
             /tf_static          foxglove.FrameTransform     map->world (format 2)
             /goal/annotations   foxglove.ImageAnnotations   the goal pixel and mask square (format 2)
             /scene              foxglove.SceneUpdate        clears the last episode; goal point and
                                                             navigable goal as spheres (format 2)
  each step  /camera/rgb, /camera/depth, /goal/tracked_mask  as above
             /tf                 world->base_link, base_link->camera
             /step               pixnav.Step (JSON)          action, distance, pose, tracked goal
             /camera/annotations foxglove.ImageAnnotations   tracked goal: a circle at the tracked
                                                             pixel and the mask's square; logged only
                                                             on steps where it is visible (format 2)
             /scene              foxglove.SceneUpdate        the agent's path so far, a line strip
                                                             in ``world`` (format 2)

Frames: ``world`` is Habitat's (Y up, -Z forward). ``map`` is a Z-up root (REP-103,
so Foxglove's 3-D panel shows the floor flat): map->world is +90 degrees about X,
(x, y, z)_world -> (x, -z, y)_map. Format 1 shards (no map frame, no annotations or
scene, times from 0) stay readable; the writer writes format 2.

Depth is stored as RawImage ``16UC1`` in millimetres (rounded, so within 0.5 mm;
beyond 65.535 m clipped): zstd on the chunk compresses it about as well as a
16-bit PNG would, at a fraction of the encode cost, and Foxglove shows it as is.
Masks are stored as 0/255 so they are visible in Foxglove, and read back as 0/1.

The shard also holds an MCAP metadata record ``pixnav.index``: its own episode
index (the rows of the manifest for this shard), so a shard can be checked
without the manifest. Each entry carries a SHA-256 over the episode's message
payloads in file order (topic, log_time, data of each), which the reader checks.

Symbols: S steps, H x W image rows x columns.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass, field
from enum import Enum
from pathlib import Path

import cv2
import numpy as np
import zstandard
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.SceneEntityDeletion_pb2 import SceneEntityDeletion
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from google.protobuf.message import DecodeError
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, ChunkIndex, Footer, Message, Metadata, MetadataIndex, Schema, Statistics
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from . import GENERATOR_VERSION
from .sim.config import Difficulty, SimConfig
from .errors import ShardError
from .sim.errors import ConfigError
from .fileio import AtomicFile
from .records import CameraIntrinsics, EpisodeRecord

#: synthetic step period of log_time, nanoseconds (a nominal 10 Hz)
STEP_NS = 100_000_000
#: the writer closes a chunk past this many uncompressed bytes (and always at an episode's end)
CHUNK_SIZE = 8 * 1024 * 1024
#: folder of the shards inside a dataset
SHARDS_DIR = "shards"
#: name of the MCAP metadata record holding the shard's own episode index
INDEX_METADATA = "pixnav.index"
#: format written; 2 added the map frame, annotations, the scene and EPOCH_NS times
SHARD_FORMAT_VERSION = 2
#: formats the reader and ``verify`` read
READABLE_SHARD_VERSIONS = (1, 2)
#: log_time of a format-2 shard's first message: 2024-01-01T00:00:00Z in ns since the Unix epoch
EPOCH_NS = 1_704_067_200 * 1_000_000_000
#: zlib level of PNG frames: on 120 x 160 frames level 1 is within 3 % of level 3's size at
#: about 60 % of its encode time, and encoding is most of the writer's cost
PNG_LEVEL = 1
JPEG_QUALITY = 95
MAX_DEPTH_MM = 65535
MAP, WORLD, BASE, CAMERA, OPTICAL = "map", "world", "base_link", "camera", "camera_optical"
#: map <- world: +90 degrees about X takes Habitat's Y-up world to a Z-up map, as [x, y, z, w]
MAP_FROM_WORLD = (math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))
MAGIC = b"\x89MCAP0\r\n"
FOOTER_LEN = 1 + 8 + 20

# Errors the decoding of damaged bytes may raise; each becomes a ShardError.
DECODE_ERRORS = (McapError, struct.error, zstandard.ZstdError, DecodeError, ValueError,
                 KeyError, IndexError, TypeError, EOFError, UnicodeDecodeError, cv2.error)


class RgbCodec(str, Enum):
    """How RGB frames are compressed inside ``foxglove.CompressedImage``."""

    PNG = "png"
    JPEG = "jpeg"

    @classmethod
    def parse(cls, value: "str | RgbCodec") -> "RgbCodec":
        try:
            return cls(value)
        except ValueError:
            raise ConfigError("rgb_codec", f"{value!r} is not one of {[c.value for c in cls]}") from None


def _canonical(obj) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def _json_schema(title: str, properties: dict) -> bytes:
    return _canonical({"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title,
                       "type": "object", "properties": properties, "required": sorted(properties)})


_NUM, _INT, _STR, _BOOL = {"type": "number"}, {"type": "integer"}, {"type": "string"}, {"type": "boolean"}
_VEC3 = {"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3}
_PIX = {"type": "array", "items": _INT, "minItems": 2, "maxItems": 2}

EPISODE_SCHEMA = _json_schema("pixnav.Episode", {
    "episode_id": _STR, "split": _STR, "shard": _INT, "index_in_shard": _INT, "scene_id": _STR,
    "scene_hash": _STR, "difficulty": {"enum": [d.value for d in Difficulty]}, "attempt": _INT,
    "start_position": _VEC3, "start_yaw": _NUM, "goal_pixel": _PIX, "goal_point": _VEC3, "nav_goal": _VEC3,
    "geodesic": _NUM, "oracle_success": _BOOL, "path_length": _NUM, "num_steps": _INT,
    "rgb_codec": {"enum": [c.value for c in RgbCodec]}, "generator_version": _STR})
STEP_SCHEMA = _json_schema("pixnav.Step", {
    "step": _INT, "action": _INT, "distance": _NUM, "position": _VEC3, "yaw": _NUM, "pitch": _NUM,
    "tracked_pixel": _PIX, "tracked_visible": _BOOL})

_PROTO = {cls.DESCRIPTOR.full_name: cls for cls in (CompressedImage, RawImage, CameraCalibration, FrameTransform,
                                                    ImageAnnotations, SceneUpdate)}
_JSON_SCHEMAS = {"pixnav.Episode": EPISODE_SCHEMA, "pixnav.Step": STEP_SCHEMA}

#: format 1's topics -> schema names, in channel registration order; schema encoding follows from the name
CHANNELS_V1: dict[str, str] = {
    "/episode": "pixnav.Episode",
    "/camera/calibration": "foxglove.CameraCalibration",
    "/tf": "foxglove.FrameTransform",
    "/goal/rgb": "foxglove.CompressedImage",
    "/goal/depth": "foxglove.RawImage",
    "/goal/mask": "foxglove.RawImage",
    "/camera/rgb": "foxglove.CompressedImage",
    "/camera/depth": "foxglove.RawImage",
    "/goal/tracked_mask": "foxglove.RawImage",
    "/step": "pixnav.Step",
}
#: the topics format 2 adds (the Foxglove view), registered after format 1's
FOXGLOVE_CHANNELS: dict[str, str] = {
    "/tf_static": "foxglove.FrameTransform",
    "/goal/annotations": "foxglove.ImageAnnotations",
    "/camera/annotations": "foxglove.ImageAnnotations",
    "/scene": "foxglove.SceneUpdate",
}
#: topic -> schema name of the format written
CHANNELS: dict[str, str] = {**CHANNELS_V1, **FOXGLOVE_CHANNELS}


def expected_schema(name: str) -> tuple[str, bytes, str]:
    """(schema encoding, schema data, message encoding) this format uses for a schema name."""
    if name in _PROTO:
        return "protobuf", build_file_descriptor_set(_PROTO[name]).SerializeToString(), "protobuf"
    return "jsonschema", _JSON_SCHEMAS[name], "json"


def shard_file(split: str, index: int) -> str:
    """File name of a shard, e.g. ``train-00003.mcap``."""
    return f"{split}-{index:05d}.mcap"


@dataclass(frozen=True)
class EpisodeEntry:
    """One row of the episode index (manifest and in-shard): where an episode lives and what it is."""

    id: str
    split: str
    shard: str
    """shard file name"""
    index: int
    """position in the shard"""
    log_time_start: int
    """first log_time of the episode, ns (inclusive)"""
    log_time_end: int
    """last log_time of the episode, ns (inclusive)"""
    scene: str
    difficulty: str
    geodesic: float
    length: int
    """S, steps recorded"""
    oracle_success: bool
    path_length: float
    messages: int
    """number of MCAP messages of the episode"""
    checksum: str
    """SHA-256 (hex) over the episode's message payloads, see ``episode_checksum``"""

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "EpisodeEntry":
        """Strict: every field, nothing else (KeyError/TypeError otherwise)."""
        names = set(cls.__dataclass_fields__)
        if set(d) != names:
            raise KeyError(f"index row fields {sorted(set(d) ^ names)} missing or unknown")
        return cls(**d)


@dataclass(frozen=True)
class ShardInfo:
    """What ``write_shard`` wrote: the manifest's shard row plus the shard's episode index."""

    file: str
    split: str
    index: int
    bytes: int
    sha256: str
    episodes: int
    difficulty_counts: dict[str, int]
    entries: list[EpisodeEntry] = field(repr=False)

    def to_dict(self) -> dict:
        """The manifest's shard row (without the episode index)."""
        return {"file": self.file, "split": self.split, "index": self.index, "bytes": self.bytes,
                "sha256": self.sha256, "episodes": self.episodes,
                "difficulty_counts": dict(self.difficulty_counts)}


def difficulty_counts(difficulties) -> dict[str, int]:
    """Episodes per difficulty, every difficulty present (0 when none)."""
    counts = {d.value: 0 for d in Difficulty}
    for d in difficulties:
        counts[d] += 1
    return counts


# ---------------------------------------------------------------- atomic files

# ---------------------------------------------------------------- writing

def _stamp(msg, t: int):
    msg.timestamp.seconds, msg.timestamp.nanos = divmod(t, 1_000_000_000)
    return msg


def _encode_rgb(img: np.ndarray, codec: RgbCodec) -> bytes:
    bgr = np.ascontiguousarray(img[..., ::-1])
    if codec is RgbCodec.PNG:
        ok, buf = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, PNG_LEVEL])
    else:
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise ShardError("<encoder>", f"OpenCV could not encode a {img.shape} image as {codec.value}")
    return buf.tobytes()


def _rgb_msg(t: int, img: np.ndarray, codec: RgbCodec) -> bytes:
    return _stamp(CompressedImage(frame_id=OPTICAL, format=codec.value, data=_encode_rgb(img, codec)),
                  t).SerializeToString(deterministic=True)


def _depth_msg(t: int, depth: np.ndarray) -> bytes:
    mm = np.rint(np.minimum(depth, MAX_DEPTH_MM / 1000.0) * 1000.0).astype("<u2")
    h, w = depth.shape
    return _stamp(RawImage(frame_id=OPTICAL, width=w, height=h, encoding="16UC1", step=2 * w,
                           data=mm.tobytes()), t).SerializeToString(deterministic=True)


def _mask_msg(t: int, mask: np.ndarray) -> bytes:
    h, w = mask.shape
    return _stamp(RawImage(frame_id=OPTICAL, width=w, height=h, encoding="mono8", step=w,
                           data=(mask.astype(np.uint8) * 255).tobytes()), t).SerializeToString(deterministic=True)


def _tf_msg(t: int, parent: str, child: str, xyz, quat_xyzw) -> bytes:
    m = _stamp(FrameTransform(parent_frame_id=parent, child_frame_id=child), t)
    m.translation.x, m.translation.y, m.translation.z = (float(v) for v in xyz)
    m.rotation.x, m.rotation.y, m.rotation.z, m.rotation.w = (float(v) for v in quat_xyzw)
    return m.SerializeToString(deterministic=True)


def _pose_msgs(t: int, position, yaw: float, pitch: float, camera_height: float) -> list[tuple[str, int, bytes]]:
    """world -> base_link (yaw about +Y), base_link -> camera (camera height, pitch about +X)."""
    return [("/tf", t, _tf_msg(t, WORLD, BASE, position, (0.0, math.sin(yaw / 2), 0.0, math.cos(yaw / 2)))),
            ("/tf", t, _tf_msg(t, BASE, CAMERA, (0.0, camera_height, 0.0),
                               (math.sin(pitch / 2), 0.0, 0.0, math.cos(pitch / 2))))]


def _calibration_msg(t: int, k: CameraIntrinsics) -> bytes:
    return _stamp(CameraCalibration(frame_id=OPTICAL, width=k.width, height=k.height,
                                    distortion_model="plumb_bob", D=[0.0] * 5, K=k.K,
                                    R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0], P=k.P),
                  t).SerializeToString(deterministic=True)


def _floats(a) -> list[float]:
    return [float(v) for v in a]


def _color(c, rgba) -> None:
    c.r, c.g, c.b, c.a = rgba


GOAL_RGBA = (1.0, 0.2, 0.8, 1.0)
PATH_RGBA = (0.1, 0.8, 1.0, 1.0)
NAV_GOAL_RGBA = (0.2, 1.0, 0.3, 0.8)


def _annotation_msg(t: int, pixel, height: int, width: int) -> bytes:
    """The goal at pixel (r, c): a circle at the pixel's centre and the 8 x 8 mask window's square
    (rows r-4 .. r+3, columns c-4 .. c+3, clipped; ``episodes.goal_mask``) in image coordinates."""
    from .episodes import MASK_HALF

    r, c = int(pixel[0]), int(pixel[1])
    m = ImageAnnotations()
    circle = m.circles.add()
    _stamp(circle, t)
    circle.position.x, circle.position.y = c + 0.5, r + 0.5
    circle.diameter, circle.thickness = 2.0 * MASK_HALF + 4.0, 2.0
    _color(circle.outline_color, GOAL_RGBA)
    x0, x1 = max(c - MASK_HALF, 0), min(c + MASK_HALF, width)
    y0, y1 = max(r - MASK_HALF, 0), min(r + MASK_HALF, height)
    sq = m.points.add()
    _stamp(sq, t)
    sq.type = PointsAnnotation.LINE_LOOP
    for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1)):
        p = sq.points.add()
        p.x, p.y = float(x), float(y)
    sq.thickness = 1.0
    _color(sq.outline_color, GOAL_RGBA)
    return m.SerializeToString(deterministic=True)


def _scene_start_msg(t: int, rec: EpisodeRecord) -> bytes:
    """Clear the previous episode's entities; the goal point and the navigable goal as spheres."""
    m = SceneUpdate()
    d = m.deletions.add()
    _stamp(d, t)
    d.type = SceneEntityDeletion.ALL
    e = m.entities.add()
    _stamp(e, t)
    e.frame_id, e.id = WORLD, "goal"
    for xyz, size, rgba in ((rec.goal_point, 0.25, GOAL_RGBA), (rec.nav_goal, 0.35, NAV_GOAL_RGBA)):
        sp = e.spheres.add()
        sp.pose.position.x, sp.pose.position.y, sp.pose.position.z = _floats(xyz)
        sp.pose.orientation.w = 1.0
        sp.size.x = sp.size.y = sp.size.z = size
        _color(sp.color, rgba)
    return m.SerializeToString(deterministic=True)


def _path_msg(t: int, positions: np.ndarray) -> bytes:
    """The agent's path so far (feet positions, (n, 3) in ``world``) as one line strip entity."""
    m = SceneUpdate()
    e = m.entities.add()
    _stamp(e, t)
    e.frame_id, e.id = WORLD, "path"
    line = e.lines.add()
    line.type = LinePrimitive.LINE_STRIP
    line.pose.orientation.w = 1.0
    line.thickness, line.scale_invariant = 3.0, True
    _color(line.color, PATH_RGBA)
    for xyz in positions:
        p = line.points.add()
        p.x, p.y, p.z = (float(v) for v in xyz)
    return m.SerializeToString(deterministic=True)


def episode_messages(rec: EpisodeRecord, codec: RgbCodec, t0: int,
                     camera_height: float) -> list[tuple[str, int, bytes]]:
    """The episode's MCAP messages, in file order: (topic, log_time, payload)."""
    meta = {
        "episode_id": rec.episode_id, "split": rec.split, "shard": rec.shard, "index_in_shard": rec.index_in_shard,
        "scene_id": rec.scene_id, "scene_hash": rec.scene_hash, "difficulty": rec.difficulty,
        "attempt": rec.attempt, "start_position": _floats(rec.start_position), "start_yaw": rec.start_yaw,
        "goal_pixel": list(rec.goal_pixel), "goal_point": _floats(rec.goal_point),
        "nav_goal": _floats(rec.nav_goal), "geodesic": rec.geodesic, "oracle_success": rec.oracle_success,
        "path_length": rec.path_length, "num_steps": rec.num_steps, "rgb_codec": codec.value,
        "generator_version": GENERATOR_VERSION,
    }
    msgs = [("/episode", t0, _canonical(meta)), ("/camera/calibration", t0, _calibration_msg(t0, rec.intrinsics))]
    msgs += _pose_msgs(t0, rec.start_position, rec.start_yaw, float(rec.pitch[0]), camera_height)
    # Optical frame (X right, Y down, Z forward) from the Habitat camera frame (X right, Y up, -Z forward).
    msgs.append(("/tf", t0, _tf_msg(t0, CAMERA, OPTICAL, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))))
    msgs += [("/goal/rgb", t0, _rgb_msg(t0, rec.goal_rgb, codec)),
             ("/goal/depth", t0, _depth_msg(t0, rec.goal_depth)),
             ("/goal/mask", t0, _mask_msg(t0, rec.goal_mask))]
    h, w = rec.goal_mask.shape
    msgs += [("/tf_static", t0, _tf_msg(t0, MAP, WORLD, (0.0, 0.0, 0.0), MAP_FROM_WORLD)),
             ("/goal/annotations", t0, _annotation_msg(t0, rec.goal_pixel, h, w)),
             ("/scene", t0, _scene_start_msg(t0, rec))]
    for s in range(rec.num_steps):
        t = t0 + (s + 1) * STEP_NS
        label = {"step": s, "action": int(rec.action[s]), "distance": float(rec.distance[s]),
                 "position": _floats(rec.position[s]), "yaw": float(rec.yaw[s]), "pitch": float(rec.pitch[s]),
                 "tracked_pixel": [int(v) for v in rec.tracked_pixel[s]],
                 "tracked_visible": bool(rec.tracked_visible[s])}
        msgs += [("/camera/rgb", t, _rgb_msg(t, rec.rgb[s], codec)),
                 ("/camera/depth", t, _depth_msg(t, rec.depth[s])),
                 ("/goal/tracked_mask", t, _mask_msg(t, rec.tracked_mask[s]))]
        msgs += _pose_msgs(t, rec.position[s], float(rec.yaw[s]), float(rec.pitch[s]), camera_height)
        msgs.append(("/step", t, _canonical(label)))
        if rec.tracked_visible[s]:
            msgs.append(("/camera/annotations", t, _annotation_msg(t, rec.tracked_pixel[s], h, w)))
        msgs.append(("/scene", t, _path_msg(t, rec.position[:s + 1])))  # where frames 0..s were seen
    return msgs


def episode_checksum(messages) -> str:
    """SHA-256 (hex) over (topic, log_time, payload) of each message, in file order."""
    h = hashlib.sha256()
    for topic, t, data in messages:
        h.update(struct.pack("<H", len(topic)))
        h.update(topic.encode())
        h.update(struct.pack("<QQ", t, len(data)))
        h.update(data)
    return h.hexdigest()


class ShardWriter:
    """Streams one shard's episodes, in order, into ``path`` (atomically: nothing has the
    final name until ``close``). Use as a context manager; an exception aborts the shard.

    The same records, config and codec always give the same bytes. ``add`` raises
    ShardError (naming the episode) for a record that does not fit ``cfg`` or its place."""

    def __init__(self, path: str | Path, cfg: SimConfig, rgb_codec: str | RgbCodec = "png"):
        self.path, self.cfg = Path(path), cfg
        self.codec = RgbCodec.parse(rgb_codec)
        self.entries: list[EpisodeEntry] = []
        self.info: ShardInfo | None = None
        self._intrinsics = CameraIntrinsics.from_config(cfg)
        self._t0 = EPOCH_NS
        self._split, self._shard = "", -1
        self._file = AtomicFile(self.path)
        self._w = Writer(self._file.out, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD,
                         enable_crcs=True, enable_data_crcs=True)
        self._w.start(profile="", library=f"{GENERATOR_VERSION} {LIBRARY_IDENTIFIER}")
        schema_ids: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        for topic, schema_name in CHANNELS.items():
            encoding, data, msg_encoding = expected_schema(schema_name)
            if schema_name not in schema_ids:
                schema_ids[schema_name] = self._w.register_schema(schema_name, encoding, data)
            self._channels[topic] = self._w.register_channel(topic, msg_encoding, schema_ids[schema_name])

    def _check(self, rec: EpisodeRecord) -> None:
        name = self.path.name
        if not self.entries:
            self._split, self._shard = rec.split, rec.shard
            if name != shard_file(rec.split, rec.shard):
                raise ShardError(name, f"episodes of {rec.split} shard {rec.shard} belong in "
                                       f"{shard_file(rec.split, rec.shard)}", rec.episode_id)
        if (rec.split, rec.shard, rec.index_in_shard) != (self._split, self._shard, len(self.entries)):
            raise ShardError(name, f"is record {len(self.entries)} of the shard but says split {rec.split!r} "
                                   f"shard {rec.shard} index {rec.index_in_shard}", rec.episode_id)
        problems = rec.check(self.cfg)
        k, want = rec.intrinsics, self._intrinsics
        if not all(math.isclose(getattr(k, f), getattr(want, f), rel_tol=1e-9) for f in ("fx", "fy", "cx", "cy")):
            problems.append(f"intrinsics {k} differ from the configuration's {want}")
        if problems:
            raise ShardError(name, "; ".join(problems), rec.episode_id)

    def add(self, rec: EpisodeRecord) -> EpisodeEntry:
        """Append one episode (its own chunks, the next time range); returns its index entry."""
        if self.info is not None:
            raise ShardError(self.path.name, "already closed")
        self._check(rec)
        msgs = episode_messages(rec, self.codec, self._t0, self.cfg.camera_height)
        for seq, (topic, t, data) in enumerate(msgs):
            self._w.add_message(self._channels[topic], log_time=t, data=data, publish_time=t, sequence=seq)
        self._w.flush()  # closes the chunk: a chunk never holds two episodes
        t_end = msgs[-1][1]
        entry = EpisodeEntry(
            id=rec.episode_id, split=rec.split, shard=self.path.name, index=rec.index_in_shard,
            log_time_start=self._t0, log_time_end=t_end, scene=rec.scene_id, difficulty=rec.difficulty,
            geodesic=rec.geodesic, length=rec.num_steps, oracle_success=rec.oracle_success,
            path_length=rec.path_length, messages=len(msgs), checksum=episode_checksum(msgs))
        self.entries.append(entry)
        self._t0 = t_end + STEP_NS
        return entry

    def close(self) -> ShardInfo:
        """Write the index and summary, fsync, and give the file its final name."""
        if self.info is not None:
            return self.info
        if not self.entries:
            self.abort()
            raise ShardError(self.path.name, "no episodes to write")
        self._w.add_metadata(INDEX_METADATA, {"format_version": str(SHARD_FORMAT_VERSION),
                                              "episodes": _canonical([e.to_dict() for e in self.entries]).decode()})
        self._w.finish()
        self._file.commit()
        self.info = ShardInfo(file=self.path.name, split=self._split, index=self._shard,
                              bytes=self._file.out.size, sha256=self._file.out.hexdigest(), episodes=len(self.entries),
                              difficulty_counts=difficulty_counts(e.difficulty for e in self.entries),
                              entries=list(self.entries))
        return self.info

    def abort(self) -> None:
        """Drop the partial shard (only its temporary file existed)."""
        self._file.abort()

    def __enter__(self) -> "ShardWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        elif self.info is None:
            self.abort()


def write_shard(path: str | Path, records: Iterable[EpisodeRecord], cfg: SimConfig,
                rgb_codec: str | RgbCodec = "png") -> ShardInfo:
    """Write one shard's episodes, in order, to ``path`` atomically (see ShardWriter)."""
    with ShardWriter(path, cfg, rgb_codec) as w:
        for rec in records:
            w.add(rec)
    return w.info


# ---------------------------------------------------------------- reading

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
    if opcode != Opcode.FOOTER or length != 20 or not 0 < summary_start <= footer_at:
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


def schema_problems(summary: ShardSummary) -> list[str]:
    """Channels whose topic, schema or encodings differ from this format's (empty if none)."""
    problems = []
    topics = {ch.topic: ch for ch in summary.channels.values()}
    channels = CHANNELS_V1 if set(topics) == set(CHANNELS_V1) else CHANNELS  # format 1 or format 2
    if set(topics) != set(channels):
        problems.append(f"channels {sorted(set(topics) ^ set(channels))} missing or unexpected")
    for topic, ch in sorted(topics.items()):
        if topic not in channels:
            continue
        name = channels[topic]
        schema = summary.schemas.get(ch.schema_id)
        encoding, data, msg_encoding = expected_schema(name)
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

    if len(raw) < 9:
        raise fail("truncated")
    opcode, length = struct.unpack_from("<BQ", raw)
    if opcode != Opcode.CHUNK or length != len(raw) - 9:
        raise fail(f"record header (opcode {opcode}, length {length}) is not a chunk of {len(raw) - 9} bytes")
    try:
        chunk = Chunk.read(ReadDataStream(io.BytesIO(raw[9:])))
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


def _rgb(msg: CompressedImage, h: int, w: int, what: str) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR)
    if img is None or img.shape != (h, w, 3):
        raise ValueError(f"{what} ({msg.format}) does not decode to {h} x {w} x 3")
    return np.ascontiguousarray(img[..., ::-1])


def _depth(msg: RawImage, h: int, w: int, what: str) -> np.ndarray:
    _image_dims(msg, h, w, what)
    if msg.encoding != "16UC1" or len(msg.data) != 2 * h * w:
        raise ValueError(f"{what}: {msg.encoding} with {len(msg.data)} bytes is not 16UC1 {h} x {w}")
    return np.frombuffer(msg.data, "<u2").reshape(h, w).astype(np.float32) / np.float32(1000.0)


def _mask(msg: RawImage, h: int, w: int, what: str) -> np.ndarray:
    _image_dims(msg, h, w, what)
    if msg.encoding != "mono8" or len(msg.data) != h * w:
        raise ValueError(f"{what}: {msg.encoding} with {len(msg.data)} bytes is not mono8 {h} x {w}")
    return (np.frombuffer(msg.data, np.uint8).reshape(h, w) != 0).astype(np.uint8)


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
    if any(by_topic[t] for t in FOXGLOVE_CHANNELS):  # format 2: the Foxglove view, checked and decoded too
        visible = sum(bool(st["tracked_visible"]) for st in steps)
        view = {"/tf_static": 1, "/goal/annotations": 1, "/camera/annotations": visible, "/scene": S + 1}
        for topic, n in view.items():
            if len(by_topic[topic]) != n:
                raise ValueError(f"{len(by_topic[topic])} messages on {topic}, expected {n} for {S} steps")
            for data in by_topic[topic]:
                _decode_proto(_PROTO[CHANNELS[topic]], data)
    rgb = np.stack([_rgb(_decode_proto(CompressedImage, d), h, w, f"/camera/rgb {s}")
                    for s, d in enumerate(by_topic["/camera/rgb"])])
    depth = np.stack([_depth(_decode_proto(RawImage, d), h, w, f"/camera/depth {s}")
                      for s, d in enumerate(by_topic["/camera/depth"])])
    tracked_mask = np.stack([_mask(_decode_proto(RawImage, d), h, w, f"/goal/tracked_mask {s}")
                             for s, d in enumerate(by_topic["/goal/tracked_mask"])])
    return EpisodeRecord(
        episode_id=meta["episode_id"], split=meta["split"], shard=meta["shard"],
        index_in_shard=meta["index_in_shard"], scene_id=meta["scene_id"], scene_hash=meta["scene_hash"],
        difficulty=meta["difficulty"], attempt=meta["attempt"], start_position=meta["start_position"],
        start_yaw=meta["start_yaw"], goal_pixel=tuple(meta["goal_pixel"]), goal_point=meta["goal_point"],
        nav_goal=meta["nav_goal"], geodesic=meta["geodesic"],
        goal_rgb=_rgb(_decode_proto(CompressedImage, by_topic["/goal/rgb"][0]), h, w, "/goal/rgb"),
        goal_depth=_depth(_decode_proto(RawImage, by_topic["/goal/depth"][0]), h, w, "/goal/depth"),
        goal_mask=_mask(_decode_proto(RawImage, by_topic["/goal/mask"][0]), h, w, "/goal/mask"),
        rgb=rgb, depth=depth,
        action=[st["action"] for st in steps], distance=[st["distance"] for st in steps],
        position=[st["position"] for st in steps], yaw=[st["yaw"] for st in steps],
        pitch=[st["pitch"] for st in steps], tracked_pixel=[st["tracked_pixel"] for st in steps],
        tracked_visible=[st["tracked_visible"] for st in steps], tracked_mask=tracked_mask,
        oracle_success=meta["oracle_success"], path_length=meta["path_length"], intrinsics=intrinsics)


def read_index(f, summary: ShardSummary, name: str) -> list[EpisodeEntry]:
    """The shard's own episode index, from the ``pixnav.index`` metadata record."""
    found = [m for m in summary.metadata_indexes if m.name == INDEX_METADATA]
    if len(found) != 1:
        raise ShardError(name, f"{len(found)} {INDEX_METADATA} metadata records, expected 1")
    at = found[0].offset
    f.seek(at)
    raw = f.read(found[0].length)
    try:
        opcode, length = struct.unpack_from("<BQ", raw)
        if opcode != Opcode.METADATA or length != len(raw) - 9:
            raise ValueError("not a metadata record")
        meta = Metadata.read(ReadDataStream(io.BytesIO(raw[9:]))).metadata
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
        messages = self.episode_messages(entry)
        at = next(c.chunk_start_offset for c in self.summary.chunk_indexes
                  if c.message_end_time >= entry.log_time_start)
        if len(messages) != entry.messages:
            raise ShardError(self.name, f"{len(messages)} messages, index says {entry.messages}", entry.id, at)
        if verify_checksum and episode_checksum(messages) != entry.checksum:
            raise ShardError(self.name, "episode checksum mismatch (content changed)", entry.id, at)
        try:
            rec = assemble_episode(messages)
        except DECODE_ERRORS as e:
            raise ShardError(self.name, f"undecodable episode ({e})", entry.id, at) from None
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
