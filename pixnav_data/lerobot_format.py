"""The LeRobotDataset v3.0 layout (what LeRobot 0.4 reads), as facts written from LeRobot's own
source: huggingface/lerobot at tag v0.4.4 (commit 8fff0fde7c79f23a93d845d1a50e985de01f8b8a),
``src/lerobot/datasets/{utils,lerobot_dataset,compute_stats,video_utils}.py``; each constant names
its file and line. LeRobot itself cannot be imported here (it pins its own torch), so the
export (``lerobot_export``) is held to these facts by tests/test_lerobot_export.py, and
docs/lerobot.md gives the field table.

Layout of an export (one LeRobot episode per PixNav episode)::

    OUT/meta/info.json                               codebase_version, fps, totals, features
    OUT/meta/stats.json                              per-feature stats over the export
    OUT/meta/tasks.parquet                           one task, index = its text
    OUT/meta/episodes/chunk-000/file-000.parquet     one row per episode: where its frames and
                                                     video segments are, its stats
    OUT/data/chunk-CCC/file-FFF.parquet              one row per frame (video features excluded)
    OUT/videos/<key>/chunk-CCC/file-FFF.mp4          the frames of consecutive episodes, one stream

Symbols: S frames of an episode, H x W image rows x columns.
"""

from __future__ import annotations

from enum import Enum

from .sim.config import Action, SimConfig

#: lerobot_dataset.py L83 ``CODEBASE_VERSION = "v3.0"``
CODEBASE_VERSION = "v3.0"
#: utils.py L50-52: files per chunk folder, and the size (MB) at which a data / video file is closed
CHUNKS_SIZE = 1000
DATA_FILES_SIZE_IN_MB = 100
VIDEO_FILES_SIZE_IN_MB = 200
#: utils.py L54-67: the paths, relative to the dataset root
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
CHUNK_FILE_PATTERN = "chunk-{chunk_index:03d}/file-{file_index:03d}"
EPISODES_PATH = "meta/episodes/" + CHUNK_FILE_PATTERN + ".parquet"
DATA_PATH = "data/" + CHUNK_FILE_PATTERN + ".parquet"
VIDEO_PATH = "videos/{video_key}/" + CHUNK_FILE_PATTERN + ".mp4"
#: utils.py L73-79: the columns every frame has, appended after the dataset's own features
DEFAULT_FEATURES = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}
#: compute_stats.py L20 and L46: the quantiles of the stats, keyed q01 ... q99
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_KEYS = tuple(f"q{int(q * 100):02d}" for q in QUANTILES)
#: the one task of every episode (``meta/tasks.parquet``; each frame's ``task_index`` is 0)
TASK = "go to the marked pixels"
#: our frame rate: the shards' nominal 10 Hz (``shard_format.STEP_NS``); timestamps are
#: frame_index / fps (lerobot_dataset.py L1189)
FPS = 10
ROBOT_TYPE = "pixnav-agent"
#: ``Action`` names, lower case, in id order: what an ``action`` value means
ACTION_NAMES = [a.name.lower() for a in Action]


class VideoCodec(str, Enum):
    """How the video features are encoded (``info.json``'s ``video.codec`` / ``video.pix_fmt``)."""

    H264_RGB_LOSSLESS = "libx264rgb"
    """H.264 High 4:4:4 Predictive, planar RGB (gbrp), qp 0: every pixel exact; PyAV's FFmpeg
    encodes it and FFmpeg's native h264 decoder (torchcodec's and PyAV's) reads it"""


#: encoder options per video feature: qp 0 lossless, no B-frames (packets in presentation order), and
#: every episode starts on a keyframe. The agent's view keeps a keyframe every 2 frames, LeRobot's
#: default (video_utils.py L396 ``g=2``: cheap random access); the goal image, the same picture all
#: episode long, only its episode-start keyframe (the repeats cost bytes only as keyframes: on
#: 120 x 160 renders g=2 made the goal video 5.2 KB a frame)
VIDEO_OPTIONS = {"observation.images.rgb": {"qp": "0", "g": "2", "bf": "0", "preset": "veryfast"},
                 "observation.images.goal": {"qp": "0", "g": "1000", "bf": "0", "preset": "veryfast"}}
#: what PyAV reports for such a stream (``video_utils.get_video_info`` L990-1000 reads these)
VIDEO_STREAM = {"codec": "h264", "pix_fmt": "gbrp"}
#: depth is stored in millimetres (as the shards store it), clipped at 65.535 m
DEPTH_SCALE_MM = 1000.0


def video_feature(cfg: SimConfig) -> dict:
    """A video feature's entry: shape (H, W, 3) named as utils.py L658-662 names camera features,
    with the ``info`` that ``LeRobotDatasetMetadata.update_video_info`` (lerobot_dataset.py
    L427-439) would write from ``get_video_info`` (video_utils.py L976-1008)."""
    return {"dtype": "video", "shape": [cfg.height, cfg.width, 3], "names": ["height", "width", "channels"],
            "info": {"video.height": cfg.height, "video.width": cfg.width, "video.codec": VIDEO_STREAM["codec"],
                     "video.pix_fmt": VIDEO_STREAM["pix_fmt"], "video.is_depth_map": False, "video.fps": FPS,
                     "video.channels": 3, "has_audio": False}}


def _numeric(dtype: str, shape: list[int], names, **extra) -> dict:
    # every non-video feature carries the fps, as LeRobot's v2.1 -> v3.0 conversion writes it
    # (v30/convert_dataset_v21_to_v30.py L439-443)
    return {"dtype": dtype, "shape": shape, "names": names, "fps": FPS, **extra}


#: the video features, in the order their files are written
VIDEO_KEYS = ("observation.images.rgb", "observation.images.goal")


def dataset_features(cfg: SimConfig) -> dict[str, dict]:
    """``info.json``'s ``features``: ours, then ``DEFAULT_FEATURES`` (lerobot_dataset.py L520).

    Inputs a policy sees are ``observation.*`` (LeRobot's ``dataset_to_policy_features``,
    utils.py L697-740, makes them its inputs); the PixNav training labels (distance, tracked goal)
    and the privileged pose are ``label.*``, which that function leaves out."""
    H, W = cfg.height, cfg.width
    feats = {
        "observation.images.rgb": video_feature(cfg),
        "observation.images.goal": video_feature(cfg),
        "observation.depth": _numeric("uint16", [H, W], ["height", "width"], unit="mm"),
        "observation.goal_mask": _numeric("uint8", [H, W], ["height", "width"]),
        "observation.goal_pixel": _numeric("int32", [2], ["row", "col"]),
        "action": _numeric("int64", [1], ["action_index"], action_names=ACTION_NAMES),
        "label.distance": _numeric("float32", [1], ["metres"]),
        "label.tracked_pixel": _numeric("int32", [2], ["row", "col"]),
        "label.tracked_visible": _numeric("bool", [1], None),
        "label.pose": _numeric("float64", [5], ["x", "y", "z", "yaw", "pitch"]),
    }
    return {**feats, **{k: dict(v, fps=FPS) for k, v in DEFAULT_FEATURES.items()}}


def info_json(cfg: SimConfig, features: dict, episodes: int, frames: int, splits: dict[str, str]) -> dict:
    """``meta/info.json`` with the keys and order of ``create_empty_dataset_info`` (utils.py
    L795-831); ``splits`` as "first:end" episode ranges (lerobot_dataset.py L420 writes
    {"train": "0:N"}; an export of several PixNav splits names each)."""
    return {"codebase_version": CODEBASE_VERSION, "robot_type": ROBOT_TYPE, "total_episodes": episodes,
            "total_frames": frames, "total_tasks": 1, "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB, "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
            "fps": FPS, "splits": splits, "data_path": DATA_PATH, "video_path": VIDEO_PATH, "features": features}


def next_file(chunk_index: int, file_index: int) -> tuple[int, int]:
    """The (chunk, file) after a full file: ``update_chunk_file_indices`` (utils.py L99-105)."""
    if file_index == CHUNKS_SIZE - 1:
        return chunk_index + 1, 0
    return chunk_index, file_index + 1
