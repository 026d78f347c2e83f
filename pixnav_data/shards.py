"""MCAP shards (DESIGN §5): write whole episodes, read one episode back by its time
range, and the low-level pieces ``verify`` re-uses. Three modules, one job each:

  shard_format   the on-disk format: topics and schemas, time rules, the /episode and
                 /step field lists, the episode index (``EpisodeEntry``) and its checksum
                 (the layout is drawn in its docstring)
  shard_writer   the message encoders, ``encode_episode`` and the atomic ``ShardWriter``
  shard_reader   the summary, the index, ``ShardReader`` and the pieces ``verify`` re-uses

This module re-exports their public names, so ``from pixnav_data.shards import ...``
works as it always has.
"""

from __future__ import annotations

from .shard_format import (BASE, CAMERA, CHANNELS, CHANNELS_V1, EPISODE_EXTRA, EPISODE_FIELDS, EPISODE_SCHEMA,
                           EPOCH_NS, FOOTER_LEN, FOXGLOVE_CHANNELS, INDEX_METADATA, JPEG_QUALITY, MAGIC, MAP,
                           MAP_FROM_WORLD, MAX_DEPTH_MM, OPTICAL, PNG_FILTER, PNG_LEVEL, PROTOBUF_TYPES,
                           RAW_SHARD_FORMAT_VERSION, READABLE_SHARD_VERSIONS, RECORD_HEADER, RECORD_HEADER_FMT,
                           RGB_CODECS, RGB_TOPICS, SHARD_FORMAT_VERSION, SHARDS_DIR, STEP_FIELDS, STEP_NS, STEP_SCHEMA,
                           WORLD, EpisodeEntry, RgbCodec, ShardInfo, canonical_json, channels_of, difficulty_counts,
                           episode_checksum, expected_schema, json_value, shard_file, shard_format_version)
from .shard_reader import (DECODE_ERRORS, ShardReader, ShardSummary, assemble_episode, decode_episode, format_channels,
                           iter_shard, parse_chunk, read_episode, read_index, read_summary, schema_problems)
from .shard_writer import (CHUNK_SIZE, GOAL_RGBA, NAV_GOAL_RGBA, PATH_RGBA, ShardWriter, encode_episode, rgb_encoding,
                           write_shard)

__all__ = [
    # shard_format
    "BASE", "CAMERA", "CHANNELS", "CHANNELS_V1", "EPISODE_EXTRA", "EPISODE_FIELDS", "EPISODE_SCHEMA", "EPOCH_NS",
    "FOOTER_LEN", "FOXGLOVE_CHANNELS", "INDEX_METADATA", "JPEG_QUALITY", "MAGIC", "MAP", "MAP_FROM_WORLD",
    "MAX_DEPTH_MM", "OPTICAL", "PNG_FILTER", "PNG_LEVEL", "PROTOBUF_TYPES", "RAW_SHARD_FORMAT_VERSION",
    "READABLE_SHARD_VERSIONS", "RECORD_HEADER", "RECORD_HEADER_FMT", "RGB_CODECS", "RGB_TOPICS", "SHARD_FORMAT_VERSION",
    "SHARDS_DIR", "STEP_FIELDS", "STEP_NS", "STEP_SCHEMA", "WORLD", "EpisodeEntry", "RgbCodec", "ShardInfo",
    "canonical_json", "channels_of", "difficulty_counts", "episode_checksum", "expected_schema", "json_value",
    "shard_file", "shard_format_version",
    # shard_reader
    "DECODE_ERRORS", "ShardReader", "ShardSummary", "assemble_episode", "decode_episode", "format_channels",
    "iter_shard", "parse_chunk",
    "read_episode", "read_index", "read_summary", "schema_problems",
    # shard_writer
    "CHUNK_SIZE", "GOAL_RGBA", "NAV_GOAL_RGBA", "PATH_RGBA", "ShardWriter", "encode_episode", "rgb_encoding",
    "write_shard",
]
