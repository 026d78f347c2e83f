"""The on-disk format of an MCAP shard (DESIGN §5): topics, schemas, time rules, the
episode index, and the names both ``shard_writer`` and ``shard_reader`` build on.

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
             /goal/rgb           foxglove.RawImage           rgb8, lossless (format 3: codec raw), or
                                 foxglove.CompressedImage    PNG (lossless; zlib level PNG_LEVEL,
                                                             row filter PNG_FILTER) or JPEG (format 2)
             /goal/depth         foxglove.RawImage           16UC1, millimetres
             /goal/mask          foxglove.RawImage           mono8, 0/255
             /tf_static          foxglove.FrameTransform     map->world (format 2)
             /goal/annotations   foxglove.ImageAnnotations   the goal pixel and mask square (format 2)
             /scene              foxglove.SceneUpdate        clears the last episode; goal point and
                                                             navigable goal as spheres (format 2)
  each step  /camera/rgb, /camera/depth, /goal/tracked_mask  as above
             /tf                 world->base_link, base_link->camera
             /step               pixnav.Step (JSON)          action, distance, pose, tracked goal (and the
                                                             action taken, closed-loop rounds only:
                                                             OPTIONAL_STEP_FIELDS)
             /camera/annotations foxglove.ImageAnnotations   tracked goal: a circle at the tracked
                                                             pixel and the mask's square; logged only
                                                             on steps where it is visible (format 2)
             /scene              foxglove.SceneUpdate        the agent's path so far, a line strip
                                                             in ``world`` (format 2)

Frames: ``world`` is Habitat's (Y up, -Z forward). ``map`` is a Z-up root (REP-103,
so Foxglove's 3-D panel shows the floor flat): map->world is +90 degrees about X,
(x, y, z)_world -> (x, -z, y)_map. Format 1 shards (no map frame, no annotations or
scene, times from 0) stay readable. The writer writes format 2 for the codecs png and jpeg
(their bytes are pinned by the shipped specs) and format 3 for raw: format 2 with the RGB
topics as RawImage rgb8 and ``raw`` among the /episode schema's codecs (``channels_of``).

RGB under the codec raw (issue 29) is stored as the rendered pixels: the chunk's zstd
compresses a frame to within 12 % of PNG level 1's size either way, at a quarter to a half of
its encode time, and the reader copies it instead of inflating it.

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
import json
import math
import struct
from dataclasses import asdict, dataclass, field

from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap_protobuf.schema import build_file_descriptor_set

from .codecs import RGB_CODECS, RgbCodec  # noqa: F401  (re-exported: part of the format)
from .sim.config import DIFFICULTIES

#: synthetic step period of log_time, nanoseconds (a nominal 10 Hz)
STEP_NS = 100_000_000
#: folder of the shards inside a dataset
SHARDS_DIR = "shards"
#: name of the MCAP metadata record holding the shard's own episode index
INDEX_METADATA = "pixnav.index"
#: format written for png and jpeg; 2 added the map frame, annotations, the scene and EPOCH_NS times
SHARD_FORMAT_VERSION = 2
#: format written for raw RGB (``shard_format_version``): format 2 with RawImage rgb8 RGB topics
RAW_SHARD_FORMAT_VERSION = 3
#: formats the reader and ``verify`` read
READABLE_SHARD_VERSIONS = (1, 2, 3)
#: log_time of a format-2 shard's first message: 2024-01-01T00:00:00Z in ns since the Unix epoch
EPOCH_NS = 1_704_067_200 * 1_000_000_000
#: zlib level of PNG frames: on 120 x 160 frames level 1 is within 3 % of level 3's size at
#: about 60 % of its encode time, and encoding is most of the writer's cost
PNG_LEVEL = 1
#: PNG row filter of the frames (``cv2.IMWRITE_PNG_FILTER``). "none" since issue 14; shards from
#: before it used OpenCV's default, libpng's adaptive choice among all five filters per row. On
#: rendered 120 x 160 frames "none" is 3 % smaller on average (flat shading leaves little for a
#: filter to predict) and cuts the writer's time by about 30 %, because trying every filter on
#: every row was most of the encode. Either way the pixels are lossless and any PNG decoder
#: (the loader, ``verify``, Foxglove) reads both; the split's manifest entry records the
#: setting (``generation.rgb_encoding``).
PNG_FILTER = "none"
JPEG_QUALITY = 95
MAX_DEPTH_MM = 65535
MAP, WORLD, BASE, CAMERA, OPTICAL = "map", "world", "base_link", "camera", "camera_optical"
#: map <- world: +90 degrees about X takes Habitat's Y-up world to a Z-up map, as [x, y, z, w]
MAP_FROM_WORLD = (math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))
#: MCAP's file magic, at the start and at the end of a shard
MAGIC = b"\x89MCAP0\r\n"
#: bytes before an MCAP record's body: its opcode (uint8) and body length (uint64), ``RECORD_HEADER_FMT``
RECORD_HEADER = 9
RECORD_HEADER_FMT = "<BQ"
#: the footer record: header, then summary start and summary offset start (uint64 each) and a CRC (uint32)
FOOTER_LEN = RECORD_HEADER + 8 + 8 + 4




def canonical_json(obj) -> bytes:
    """Sorted keys, no spaces, no NaN: the bytes of every JSON payload and the index."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def _json_schema(title: str, properties: dict) -> bytes:
    return canonical_json({"$schema": "https://json-schema.org/draft/2020-12/schema", "title": title,
                           "type": "object", "properties": properties, "required": sorted(properties)})


_NUM, _INT, _STR, _BOOL = {"type": "number"}, {"type": "integer"}, {"type": "string"}, {"type": "boolean"}
_VEC3 = {"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3}
_PIX = {"type": "array", "items": _INT, "minItems": 2, "maxItems": 2}

#: the /episode message (pixnav.Episode): field -> JSON schema. Every field but EPISODE_EXTRA is the
#: EpisodeRecord attribute of that name, written as is (``json_value``) and handed back as read.
EPISODE_FIELDS: dict[str, dict] = {
    "episode_id": _STR, "split": _STR, "shard": _INT, "index_in_shard": _INT, "scene_id": _STR,
    "scene_hash": _STR, "difficulty": {"enum": list(DIFFICULTIES)}, "attempt": _INT,
    "start_position": _VEC3, "start_yaw": _NUM, "goal_pixel": _PIX, "goal_point": _VEC3, "nav_goal": _VEC3,
    "geodesic": _NUM, "oracle_success": _BOOL, "path_length": _NUM, "num_steps": _INT,
    "rgb_codec": {"enum": list(RGB_CODECS[:2])}, "generator_version": _STR}
#: /episode fields that describe the shard's encoding rather than copy the record
EPISODE_EXTRA = ("num_steps", "rgb_codec", "generator_version")
#: the /step message (pixnav.Step): field -> JSON schema. Every field but ``step`` (the step index)
#: holds step s of the EpisodeRecord array of that name.
STEP_FIELDS: dict[str, dict] = {
    "step": _INT, "action": _INT, "distance": _NUM, "position": _VEC3, "yaw": _NUM, "pitch": _NUM,
    "tracked_pixel": _PIX, "tracked_visible": _BOOL}
#: /step fields written only by records that carry them (``EpisodeRecord.executed_action`` of closed-loop
#: rounds): the schema lists only the required STEP_FIELDS (JSON Schema allows more properties), so
#: every shard keeps the one schema and readers that do not know a field ignore it
OPTIONAL_STEP_FIELDS: dict[str, dict] = {"executed_action": _INT}
EPISODE_SCHEMA = _json_schema("pixnav.Episode", EPISODE_FIELDS)
#: format 3's /episode schema: format 2's with every codec (raw included) in the enum
EPISODE_SCHEMA_V3 = _json_schema("pixnav.Episode", {**EPISODE_FIELDS, "rgb_codec": {"enum": list(RGB_CODECS)}})
STEP_SCHEMA = _json_schema("pixnav.Step", STEP_FIELDS)


def json_value(schema: dict, value):
    """A record value as the JSON of its field: numbers, booleans and vectors as Python's own types
    (numpy scalars and arrays converted), anything else (strings, enums) as it is."""
    if schema == _VEC3:
        return [float(v) for v in value]
    if schema == _PIX:
        return [int(v) for v in value]
    if schema == _INT:
        return int(value)
    if schema == _NUM:
        return float(value)
    if schema == _BOOL:
        return bool(value)
    return value


#: protobuf schema name -> message class, for the Foxglove topics
PROTOBUF_TYPES = {cls.DESCRIPTOR.full_name: cls for cls in (CompressedImage, RawImage, CameraCalibration,
                                                            FrameTransform, ImageAnnotations, SceneUpdate)}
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
#: topic -> schema name of format 2 (the Foxglove topics' order is the registration order)
CHANNELS: dict[str, str] = {**CHANNELS_V1, **FOXGLOVE_CHANNELS}
#: the topics whose schema the RGB codec decides
RGB_TOPICS = ("/goal/rgb", "/camera/rgb")


def shard_format_version(codec: RgbCodec) -> int:
    """The shard format a writer with this codec writes: 3 for raw, 2 for png and jpeg."""
    return RAW_SHARD_FORMAT_VERSION if codec is RgbCodec.RAW else SHARD_FORMAT_VERSION


def channels_of(codec: RgbCodec) -> dict[str, str]:
    """Topic -> schema name of the shards written with ``codec`` (format 2's or format 3's)."""
    return {t: codec.schema if t in RGB_TOPICS else name for t, name in CHANNELS.items()}


def expected_schema(name: str, version: int = SHARD_FORMAT_VERSION) -> tuple[str, bytes, str]:
    """(schema encoding, schema data, message encoding) shard format ``version`` uses for a schema name."""
    if name in PROTOBUF_TYPES:
        return "protobuf", build_file_descriptor_set(PROTOBUF_TYPES[name]).SerializeToString(), "protobuf"
    if name == "pixnav.Episode" and version >= RAW_SHARD_FORMAT_VERSION:
        return "jsonschema", EPISODE_SCHEMA_V3, "json"
    return "jsonschema", _JSON_SCHEMAS[name], "json"


def shard_file(split: str, index: int) -> str:
    """File name of a shard, e.g. ``train-00003.mcap``."""
    return f"{split}-{index:05d}.mcap"


def episode_checksum(messages) -> str:
    """SHA-256 (hex) over (topic, log_time, payload) of each message, in file order."""
    h = hashlib.sha256()
    for topic, t, data in messages:
        name = topic.encode()
        # one update of the message's header (the same bytes as four: SHA-256 is over the concatenation)
        h.update(struct.pack("<H", len(topic)) + name + struct.pack("<QQ", t, len(data)))
        h.update(data)
    return h.hexdigest()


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
    counts = dict.fromkeys(DIFFICULTIES, 0)
    for d in difficulties:
        counts[d] += 1
    return counts
