"""Writing MCAP shards (the format: ``shard_format``): the Foxglove and JSON message
encoders, ``encode_episode`` (one EpisodeRecord -> its messages in file order) and the
atomic ``ShardWriter``.

The same records, config and codec always give the same bytes: every payload is a
deterministic protobuf serialisation or canonical JSON, and times are synthetic.

Symbols: S steps, H x W image rows x columns.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.SceneEntityDeletion_pb2 import SceneEntityDeletion
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from pixnav_core.fileio import AtomicFile

from . import GENERATOR_VERSION
from .codecs import DEFAULT_RGB_CODEC
from .errors import ShardError
from .mcap_append import add_messages
from .millimetres import depth_mm as compiled_depth_mm
from .records import CameraIntrinsics, EpisodeRecord
from .shard_format import (BASE, CAMERA, EPISODE_EXTRA, EPISODE_FIELDS, EPOCH_NS, INDEX_METADATA,
                           JPEG_QUALITY, MAP, MAP_FROM_WORLD, OPTICAL, OPTIONAL_STEP_FIELDS,
                           PNG_FILTER, PNG_LEVEL, STEP_FIELDS, STEP_NS, WORLD, EpisodeEntry, RgbCodec, ShardInfo,
                           canonical_json, channels_of, difficulty_counts, episode_checksum, expected_schema, json_value,
                           shard_file, shard_format_version)
from .sim.config import SimConfig

#: the writer closes a chunk past this many uncompressed bytes (and always at an episode's end)
CHUNK_SIZE = 8 * 1024 * 1024


def _stamp(msg, t: int):
    msg.timestamp.seconds, msg.timestamp.nanos = divmod(t, 1_000_000_000)
    return msg


#: OpenCV's PNG parameters of the frames (``shard_format.PNG_LEVEL`` and ``PNG_FILTER``)
PNG_PARAMS = [cv2.IMWRITE_PNG_COMPRESSION, PNG_LEVEL,
              cv2.IMWRITE_PNG_FILTER, {"none": cv2.IMWRITE_PNG_FILTER_NONE}[PNG_FILTER]]


def rgb_encoding(codec: RgbCodec) -> dict:
    """How this writer stores RGB frames, as a split's manifest entry records it."""
    if codec is RgbCodec.RAW:
        return {"codec": codec.value, "encoding": "rgb8"}
    if codec is RgbCodec.PNG:
        return {"codec": codec.value, "png_level": PNG_LEVEL, "png_filter": PNG_FILTER}
    return {"codec": codec.value, "jpeg_quality": JPEG_QUALITY}


def _encode_rgb(img: np.ndarray, codec: RgbCodec) -> bytes:
    """A frame (H, W, 3) uint8 as the codec stores it: its rgb8 rows (raw) or a PNG / JPEG file."""
    if codec is RgbCodec.RAW:
        return np.ascontiguousarray(img, np.uint8).tobytes()
    # cvtColor gives the same BGR pixels as a reversed-channel copy (img[..., ::-1]) in a tenth of its time
    bgr = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    if codec is RgbCodec.PNG:
        ok, buf = cv2.imencode(".png", bgr, PNG_PARAMS)
    else:
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise ShardError("<encoder>", f"OpenCV could not encode a {img.shape} image as {codec.value}")
    return buf.tobytes()


def _rgb_msg(t: int, img: np.ndarray, codec: RgbCodec, encoded: bytes | None = None) -> bytes:
    """One frame (H, W, 3) as a RawImage rgb8 (raw) or a CompressedImage; ``encoded``, when given,
    is its ``_encode_rgb`` already."""
    data = _encode_rgb(img, codec) if encoded is None else encoded
    if codec is RgbCodec.RAW:
        return _raw_msg(t, "rgb8", img.shape, 3, data)
    return _stamp(CompressedImage(frame_id=OPTICAL, format=codec.value, data=data),
                  t).SerializeToString(deterministic=True)


def _raw_msg(t: int, encoding: str, shape: tuple[int, ...], bytes_per_pixel: int, data: bytes) -> bytes:
    """A RawImage of an (H, W[, C]) frame's rows, ``bytes_per_pixel`` bytes a pixel, no padding."""
    h, w = shape[:2]
    return _stamp(RawImage(frame_id=OPTICAL, width=w, height=h, encoding=encoding, step=bytes_per_pixel * w,
                           data=data), t).SerializeToString(deterministic=True)


def depth_mm(depth: np.ndarray) -> np.ndarray:
    """Metres (..., H, W) float32 to the stored millimetres, uint16 little-endian: rounded, clipped at
    MAX_DEPTH_MM. Elementwise, so a whole episode's frames are converted at once (in one compiled
    pass: ``millimetres.depth_mm``)."""
    return compiled_depth_mm(depth)


def mask_255(mask: np.ndarray) -> np.ndarray:
    """0/1 masks (..., H, W) to the stored 0/255 uint8 (visible in Foxglove)."""
    return mask.astype(np.uint8) * 255


def _depth_msg(t: int, mm: np.ndarray) -> bytes:
    """One frame's ``depth_mm`` (H, W) as a 16UC1 RawImage."""
    return _raw_msg(t, "16UC1", mm.shape, 2, mm.tobytes())


def _mask_msg(t: int, m255: np.ndarray) -> bytes:
    """One frame's ``mask_255`` (H, W) as a mono8 RawImage."""
    return _raw_msg(t, "mono8", m255.shape, 1, m255.tobytes())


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
        sp.pose.position.x, sp.pose.position.y, sp.pose.position.z = (float(v) for v in xyz)
        sp.pose.orientation.w = 1.0
        sp.size.x = sp.size.y = sp.size.z = size
        _color(sp.color, rgba)
    return m.SerializeToString(deterministic=True)


def _path_msg(t: int, positions: np.ndarray) -> bytes:
    """The agent's path so far (feet positions, (n, 3) in ``world``) as one line strip entity.
    The reference for ``_PathMessages``, which gives the same bytes step by step."""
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


class _PathMessages:
    """``_path_msg(t, positions[:s + 1])`` for s = 0, 1, ... of one episode without rebuilding the
    path each step: one message keeps its points and gains one a step (deterministic serialisation
    of the same content is the same bytes; a test holds it to ``_path_msg``). Building every prefix
    anew was quadratic in the episode's steps."""

    def __init__(self):
        self._m = SceneUpdate()
        self._e = self._m.entities.add()
        self._e.frame_id, self._e.id = WORLD, "path"
        self._line = self._e.lines.add()
        self._line.type = LinePrimitive.LINE_STRIP
        self._line.pose.orientation.w = 1.0
        self._line.thickness, self._line.scale_invariant = 3.0, True
        _color(self._line.color, PATH_RGBA)

    def next(self, t: int, xyz) -> bytes:
        """The message of step t, whose position ``xyz`` (3,) ends the path."""
        _stamp(self._e, t)
        p = self._line.points.add()
        p.x, p.y, p.z = (float(v) for v in xyz)
        return self._m.SerializeToString(deterministic=True)


def encode_episode(rec: EpisodeRecord, codec: RgbCodec, t0: int, camera_height: float,
                   generator: str = GENERATOR_VERSION) -> list[tuple[str, int, bytes]]:
    """The episode's MCAP messages, in file order: (topic, log_time, payload); ``generator`` the
    version its metadata names."""
    meta = {name: json_value(schema, getattr(rec, name))
            for name, schema in EPISODE_FIELDS.items() if name not in EPISODE_EXTRA}
    meta.update(num_steps=rec.num_steps, rgb_codec=codec.value, generator_version=generator)
    msgs = [("/episode", t0, canonical_json(meta)),
            ("/camera/calibration", t0, _calibration_msg(t0, rec.intrinsics))]
    msgs += _pose_msgs(t0, rec.start_position, rec.start_yaw, float(rec.pitch[0]), camera_height)
    # Optical frame (X right, Y down, Z forward) from the Habitat camera frame (X right, Y up, -Z forward).
    msgs.append(("/tf", t0, _tf_msg(t0, CAMERA, OPTICAL, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))))
    goal_image = _encode_rgb(rec.goal_rgb, codec)
    msgs += [("/goal/rgb", t0, _rgb_msg(t0, rec.goal_rgb, codec, goal_image)),
             ("/goal/depth", t0, _depth_msg(t0, depth_mm(rec.goal_depth))),
             ("/goal/mask", t0, _mask_msg(t0, mask_255(rec.goal_mask)))]
    h, w = rec.goal_mask.shape
    msgs += [("/tf_static", t0, _tf_msg(t0, MAP, WORLD, (0.0, 0.0, 0.0), MAP_FROM_WORLD)),
             ("/goal/annotations", t0, _annotation_msg(t0, rec.goal_pixel, h, w)),
             ("/scene", t0, _scene_start_msg(t0, rec))]
    # the episode's depth and masks converted once, not frame by frame (elementwise: the same values)
    mm, masks, path = depth_mm(rec.depth), mask_255(rec.tracked_mask), _PathMessages()
    optional = {name: schema for name, schema in OPTIONAL_STEP_FIELDS.items() if getattr(rec, name) is not None}
    for s in range(rec.num_steps):
        t = t0 + (s + 1) * STEP_NS
        label = {"step": s, **{name: json_value(schema, getattr(rec, name)[s])
                               for name, schema in (*STEP_FIELDS.items(), *optional.items()) if name != "step"}}
        # the first frame is the goal view itself (the generator's episodes): encoded once
        again = s == 0 and np.array_equal(rec.rgb[0], rec.goal_rgb)
        msgs += [("/camera/rgb", t, _rgb_msg(t, rec.rgb[s], codec, goal_image if again else None)),
                 ("/camera/depth", t, _depth_msg(t, mm[s])),
                 ("/goal/tracked_mask", t, _mask_msg(t, masks[s]))]
        msgs += _pose_msgs(t, rec.position[s], float(rec.yaw[s]), float(rec.pitch[s]), camera_height)
        msgs.append(("/step", t, canonical_json(label)))
        if rec.tracked_visible[s]:
            msgs.append(("/camera/annotations", t, _annotation_msg(t, rec.tracked_pixel[s], h, w)))
        msgs.append(("/scene", t, path.next(t, rec.position[s])))  # where frames 0..s were seen
    return msgs


class ShardWriter:
    """Streams one shard's episodes, in order, into ``path`` (atomically: nothing has the
    final name until ``close``). Use as a context manager; an exception aborts the shard.
    Each writer has a temporary of its own, so two writing one shard at once (a Ray task
    and its retry) cannot mix their bytes: the same shard written again is the same file.

    The same records, config and codec always give the same bytes. ``add`` raises
    ShardError (naming the episode) for a record that does not fit ``cfg`` or its place."""

    def __init__(self, path: str | Path, cfg: SimConfig, rgb_codec: str | RgbCodec = DEFAULT_RGB_CODEC,
                 generator: str = GENERATOR_VERSION):
        self.path, self.cfg, self.generator = Path(path), cfg, generator
        self.codec = RgbCodec.parse(rgb_codec)
        self.entries: list[EpisodeEntry] = []
        self.info: ShardInfo | None = None
        self._intrinsics = CameraIntrinsics.from_config(cfg)
        self._t0 = EPOCH_NS
        self._split, self._shard = "", -1
        self._file = AtomicFile(self.path, unique=True)
        self._w = Writer(self._file.out, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD,
                         enable_crcs=True, enable_data_crcs=True)
        self._w.start(profile="", library=f"{generator} {LIBRARY_IDENTIFIER}")
        schema_ids: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self.format_version = shard_format_version(self.codec)
        for topic, schema_name in channels_of(self.codec).items():
            encoding, data, msg_encoding = expected_schema(schema_name, self.format_version)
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
        msgs = encode_episode(rec, self.codec, self._t0, self.cfg.camera_height, self.generator)
        channels = self._channels
        add_messages(self._w, [(channels[topic], t, data, seq) for seq, (topic, t, data) in enumerate(msgs)])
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

    @property
    def bytes_written(self) -> int:
        """Bytes of the file so far (an episode's chunks are written when ``add`` returns)."""
        return self._file.out.size

    def close(self) -> ShardInfo:
        """Write the index and summary, fsync, and give the file its final name."""
        if self.info is not None:
            return self.info
        if not self.entries:
            self.abort()
            raise ShardError(self.path.name, "no episodes to write")
        try:
            self._w.add_metadata(INDEX_METADATA, {"format_version": str(self.format_version),
                                                  "episodes": canonical_json([e.to_dict() for e in self.entries]).decode()})
            self._w.finish()
            self._file.commit()
        except BaseException:  # a full disk while the summary is written: no temporary stays
            self.abort()
            raise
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
                rgb_codec: str | RgbCodec = DEFAULT_RGB_CODEC) -> ShardInfo:
    """Write one shard's episodes, in order, to ``path`` atomically (see ShardWriter)."""
    with ShardWriter(path, cfg, rgb_codec) as w:
        for rec in records:
            w.add(rec)
    return w.info
