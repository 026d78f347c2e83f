"""``pixnav-gen export --format lerobot``: a dataset as a LeRobotDataset v3.0 (the layout LeRobot 0.4
reads; facts and layout in ``lerobot_format``, statistics in ``lerobot_stats``, the field table in
docs/lerobot.md).

One LeRobot episode per PixNav episode, one frame per recorded step (the view before the step's
action): the agent's RGB and the goal image as lossless H.264 videos, depth (uint16 mm), the goal
mask and pixel, the oracle's ``action`` index, and the labels (distance, tracked goal pixel and
visibility, pose). Episodes are taken split by split (the manifest's order, or ``--split``'s),
ids in natural order, the first ``--episodes`` of them; ``info.json``'s ``splits`` gives each
split's episode range.

Atomic: everything is written into a temporary folder beside OUT and renamed to OUT at the end; an
error removes it, so OUT is either complete or absent. OUT must not exist.

Symbols: S frames of an episode, H x W image rows x columns.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .lerobot_format import (DATA_FILES_SIZE_IN_MB, DATA_PATH, DEPTH_SCALE_MM, EPISODES_PATH, FPS, INFO_PATH,
                             STATS_PATH, TASK, TASKS_PATH, VIDEO_FILES_SIZE_IN_MB, VIDEO_KEYS, VIDEO_OPTIONS,
                             VIDEO_PATH, VideoCodec, dataset_features, info_json, next_file)
from .lerobot_stats import aggregate, numeric_stats, to_json, video_stats
from .records import EpisodeRecord
from .sim.config import SimConfig
from .sim.errors import ConfigError, PixNavDataError

LEROBOT_HINT = "pip install 'pixnav[lerobot]'"
MB = 1024 ** 2


class LeRobotExportError(PixNavDataError):
    """An export that cannot be made (bad dataset folder, OUT exists); names the file."""

    def __init__(self, path, problem: str):
        self.path = str(path)
        super().__init__(f"{path}: {problem}")


def _pyarrow():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ConfigError("--format lerobot", f"needs the lerobot extra: {LEROBOT_HINT}") from None
    return pa, pq


def select_episodes(manifest: dict, root: Path, splits: list[str] | None, limit: int | None) -> list[dict]:
    """The manifest rows exported, in order (module doc)."""
    from pixnav_core.cli_args import natural_key

    order = list(splits) if splits else list(manifest["splits"])
    for s in order:
        if s not in manifest["splits"]:
            raise LeRobotExportError(root / "manifest.json",
                                     f"no split {s!r} (splits: {', '.join(manifest['splits'])})")
    rows = sorted((e for e in manifest["episodes"] if e["split"] in order),
                  key=lambda e: (order.index(e["split"]), natural_key(e["id"])))
    rows = rows[:limit] if limit is not None else rows
    if not rows:
        raise LeRobotExportError(root / "manifest.json", f"no episode in split(s) {', '.join(order)}")
    return rows


def frame_columns(rec: EpisodeRecord, episode_index: int, first_index: int) -> dict[str, np.ndarray]:
    """The Parquet columns of one episode, feature -> (S, *shape) array (video features excluded)."""
    S = rec.num_steps
    depth_mm = np.clip(np.rint(rec.depth.astype(np.float64) * DEPTH_SCALE_MM), 0, 65535).astype(np.uint16)
    frame_index = np.arange(S, dtype=np.int64)
    pose = np.concatenate([rec.position, rec.yaw[:, None], rec.pitch[:, None]], axis=1)  # (S, 5)
    return {
        "observation.depth": depth_mm,                                                   # (S, H, W)
        "observation.goal_mask": np.broadcast_to(rec.goal_mask, (S, *rec.goal_mask.shape)),
        "observation.goal_pixel": np.tile(np.asarray(rec.goal_pixel, np.int32), (S, 1)),  # (S, 2)
        "action": rec.action.astype(np.int64),
        "label.distance": rec.distance.astype(np.float32),
        "label.tracked_pixel": rec.tracked_pixel.astype(np.int32),
        "label.tracked_visible": rec.tracked_visible.astype(bool),
        "label.pose": pose.astype(np.float64),
        "timestamp": (frame_index / FPS).astype(np.float32),
        "frame_index": frame_index,
        "episode_index": np.full(S, episode_index, np.int64),
        "index": first_index + frame_index,
        "task_index": np.zeros(S, np.int64),
    }


def video_frames(rec: EpisodeRecord) -> dict[str, np.ndarray]:
    """The video features of one episode, key -> (S, H, W, 3) uint8."""
    return {"observation.images.rgb": rec.rgb,
            "observation.images.goal": np.broadcast_to(rec.goal_rgb, rec.rgb.shape)}


def arrow_column(pa, values: np.ndarray, shape: list[int]):
    """A feature's Arrow column as ``datasets`` types it (utils.py L564-599): shape (1,) a plain
    value, (n,) a fixed-size list, (H, W) a list of lists (``Array2D``'s storage)."""
    v = np.ascontiguousarray(values)
    if shape == [1]:
        return pa.array(v)
    if len(shape) == 1:
        return pa.FixedSizeListArray.from_arrays(pa.array(v.reshape(-1)), shape[0])
    S, H, W = v.shape
    rows = pa.ListArray.from_arrays(pa.array(np.arange(0, S * H * W + 1, W, dtype=np.int32)), pa.array(v.reshape(-1)))
    return pa.ListArray.from_arrays(pa.array(np.arange(0, S * H + 1, H, dtype=np.int32)), rows)


class _VideoFile:
    """One MP4 file of a video feature: consecutive episodes' frames in one lossless stream,
    frame k of the file at pts k / fps, each episode's first frame a keyframe."""

    def __init__(self, path: Path, cfg: SimConfig, options: dict[str, str]):
        import av

        path.parent.mkdir(parents=True, exist_ok=True)
        self.path, self.frames = path, 0
        self._c = av.open(str(path), "w")
        self._s = self._c.add_stream(VideoCodec.H264_RGB_LOSSLESS.value, rate=FPS, options=dict(options))
        self._s.pix_fmt, self._s.width, self._s.height = "rgb24", cfg.width, cfg.height

    def add(self, frames: np.ndarray) -> None:
        """Append one episode's (S, H, W, 3) frames."""
        import av
        from av.video.frame import PictureType

        for t, f in enumerate(frames):
            vf = av.VideoFrame.from_ndarray(np.ascontiguousarray(f), format="rgb24")
            vf.pts = self.frames
            if t == 0:
                vf.pict_type = PictureType.I
            self._c.mux(self._s.encode(vf))
            self.frames += 1

    def size_mb(self) -> float:
        return self.path.stat().st_size / MB

    def close(self) -> None:
        if self._c is not None:
            self._c.mux(self._s.encode())
            self._c.close()
            self._c = None


@dataclass
class _Position:
    """Where the next episode of a data or video feature goes: (chunk, file) and the frames in it."""

    chunk: int = 0
    file: int = 0
    frames: int = 0


class _Writer:
    """The open data file and video files of an export in progress, rolled over at the size limits
    by LeRobot's rule (lerobot_dataset.py L1456-1470 and L1549-1560): a file is closed before an
    episode whose estimated size (the file's bytes per frame so far) would take it to its limit."""

    def __init__(self, tmp: Path, cfg: SimConfig, features: dict):
        self.pa, self.pq = _pyarrow()
        self.tmp, self.cfg, self.features = tmp, cfg, features
        self.data_keys = [k for k, f in features.items() if f["dtype"] != "video"]
        self.schema = self.pa.schema([(k, self._type(features[k])) for k in self.data_keys])
        self.data_pos, self._data = _Position(), None
        self.video_pos = {k: _Position() for k in VIDEO_KEYS}
        self._videos: dict[str, _VideoFile] = {}

    def _type(self, ft: dict):
        pa = self.pa
        value = pa.from_numpy_dtype(np.dtype(ft["dtype"]))
        if ft["shape"] == [1]:
            return value
        if len(ft["shape"]) == 1:
            return pa.list_(value, ft["shape"][0])
        return pa.list_(pa.list_(value))

    @staticmethod
    def _full(size_mb: float, frames_in: int, frames_new: int, limit_mb: int) -> bool:
        per_frame = size_mb / frames_in if frames_in else 0.0
        return frames_in > 0 and size_mb + per_frame * frames_new >= limit_mb

    def write_data(self, cols: dict[str, np.ndarray]) -> tuple[int, int]:
        """Append one episode's rows; returns its (chunk, file)."""
        p, S = self.data_pos, len(cols["index"])
        if self._data is not None and self._full(self._data_path().stat().st_size / MB, p.frames, S,
                                                  DATA_FILES_SIZE_IN_MB):
            self._data.close()
            self._data = None
            p.chunk, p.file = next_file(p.chunk, p.file)
            p.frames = 0
        if self._data is None:
            path = self._data_path()
            path.parent.mkdir(parents=True, exist_ok=True)
            # snappy and dictionaries, as LeRobot's own writer (lerobot_dataset.py L1481-1483)
            self._data = self.pq.ParquetWriter(path, self.schema, compression="snappy", use_dictionary=True)
        table = self.pa.Table.from_arrays(
            [arrow_column(self.pa, cols[k], self.features[k]["shape"]) for k in self.data_keys], schema=self.schema)
        self._data.write_table(table)
        p.frames += S
        return p.chunk, p.file

    def _data_path(self) -> Path:
        return self.tmp / DATA_PATH.format(chunk_index=self.data_pos.chunk, file_index=self.data_pos.file)

    def write_video(self, key: str, frames: np.ndarray) -> dict:
        """Append one episode's frames of a video feature; returns its episode-table columns."""
        p, S = self.video_pos[key], len(frames)
        v = self._videos.get(key)
        if v is not None and self._full(v.size_mb(), p.frames, S, VIDEO_FILES_SIZE_IN_MB):
            v.close()
            p.chunk, p.file = next_file(p.chunk, p.file)
            p.frames, v = 0, None
        if v is None:
            v = self._videos[key] = _VideoFile(
                self.tmp / VIDEO_PATH.format(video_key=key, chunk_index=p.chunk, file_index=p.file), self.cfg,
                VIDEO_OPTIONS[key])
        start = p.frames
        v.add(frames)
        p.frames += S
        return {f"videos/{key}/chunk_index": p.chunk, f"videos/{key}/file_index": p.file,
                f"videos/{key}/from_timestamp": start / FPS, f"videos/{key}/to_timestamp": (start + S) / FPS}

    def close(self) -> None:
        if self._data is not None:
            self._data.close()
            self._data = None
        for v in self._videos.values():
            v.close()
        self._videos.clear()


def _tasks_table(pa):
    """``meta/tasks.parquet`` as ``pandas.DataFrame({"task_index": [0]}, index=[TASK]).to_parquet``
    writes it (utils.py L336-339, lerobot_dataset.py L317): the task text is the frame's index, which
    ``pandas.read_parquet`` restores from the "pandas" schema metadata (LeRobot looks tasks up by it,
    lerobot_dataset.py L305 and L1111)."""
    table = pa.table({"task_index": pa.array([0], pa.int64()), "__index_level_0__": pa.array([TASK])})
    meta = {"index_columns": ["__index_level_0__"],
            "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object",
                                "metadata": {"encoding": "UTF-8"}}],
            "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
                         "numpy_type": "int64", "metadata": None},
                        {"name": None, "field_name": "__index_level_0__", "pandas_type": "unicode",
                         "numpy_type": "object", "metadata": None}],
            "creator": {"library": "pyarrow", "version": pa.__version__}, "pandas_version": "2.2.3"}
    return table.replace_schema_metadata({"pandas": json.dumps(meta)})


def export_lerobot(root: str | Path, out: str | Path, splits: list[str] | None = None,
                   episodes: int | None = None) -> dict:
    """Write the LeRobot dataset OUT from the dataset at ``root``; returns what it wrote."""
    from .manifest import load_manifest, shard_path
    from .shards import EpisodeEntry, ShardReader

    pa, pq = _pyarrow()
    root, out = Path(root), Path(out)
    if not root.is_dir():
        raise LeRobotExportError(root, "does not exist" if not root.exists() else "is not a dataset folder")
    if out.exists():
        raise LeRobotExportError(out, "already exists (the export writes a new folder)")
    if not out.parent.is_dir():
        raise LeRobotExportError(out.parent, "folder does not exist")
    if episodes is not None and episodes < 1:
        raise ConfigError("--episodes", f"must be >= 1, got {episodes}")
    m = load_manifest(root)
    cfg = SimConfig.from_dict(m["config"]["sim"])
    rows = select_episodes(m, root, splits, episodes)
    features = dataset_features(cfg)
    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    readers: dict[str, ShardReader] = {}
    writer = None
    try:
        writer = _Writer(tmp, cfg, features)
        ep_rows, ep_stats, ranges = [], [], {}
        frames = 0
        for e_idx, row in enumerate(rows):
            entry = EpisodeEntry.from_dict(row)
            if entry.shard not in readers:
                readers[entry.shard] = ShardReader(shard_path(root, entry.shard))
            rec = readers[entry.shard].read_episode(entry)
            cols = frame_columns(rec, e_idx, frames)
            vids = video_frames(rec)
            S = rec.num_steps
            chunk, file = writer.write_data(cols)
            meta = {"episode_index": e_idx, "tasks": [TASK], "length": S, "data/chunk_index": chunk,
                    "data/file_index": file, "dataset_from_index": frames, "dataset_to_index": frames + S}
            for key in VIDEO_KEYS:
                meta.update(writer.write_video(key, vids[key]))
            stats = {k: video_stats(vids[k]) if k in vids else numeric_stats(cols[k]) for k in features}
            meta.update({f"stats/{k}/{name}": v.tolist() for k, s in stats.items() for name, v in s.items()})
            meta.update({"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0,
                         "pixnav/episode_id": rec.episode_id, "pixnav/split": rec.split, "pixnav/scene": rec.scene_id,
                         "pixnav/difficulty": rec.difficulty, "pixnav/geodesic": rec.geodesic})
            ep_rows.append(meta)
            ep_stats.append(stats)
            lo, _ = ranges.get(rec.split, (e_idx, e_idx))
            ranges[rec.split] = (lo, e_idx + 1)
            frames += S
        writer.close()
        ep_path = tmp / EPISODES_PATH.format(chunk_index=0, file_index=0)
        ep_path.parent.mkdir(parents=True)
        pq.write_table(pa.Table.from_pylist(ep_rows), ep_path, compression="snappy")
        pq.write_table(_tasks_table(pa), tmp / TASKS_PATH)
        info = info_json(cfg, features, len(rows), frames, {s: f"{a}:{b}" for s, (a, b) in ranges.items()})
        # indent 4, as LeRobot's write_json (utils.py L260-271)
        (tmp / INFO_PATH).write_text(json.dumps(info, indent=4) + "\n")
        total = {k: aggregate([s[k] for s in ep_stats]) for k in features}
        (tmp / STATS_PATH).write_text(json.dumps(to_json(total), indent=4) + "\n")
        os.rename(tmp, out)
    except BaseException as exc:
        if writer is not None:
            try:
                writer.close()
            except Exception:  # noqa: BLE001  (a full disk fails the close too: the first error is the one to report)
                pass
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(exc, OSError) and not exc.filename:  # pyarrow and PyAV name no file: say where
            raise LeRobotExportError(out, f"cannot write the export ({' '.join(str(exc).split())})") from None
        raise
    finally:
        for r in readers.values():
            r.close()
    return {"out": str(out), "format": "lerobot", "codebase_version": info["codebase_version"],
            "episodes": len(rows), "frames": frames, "splits": info["splits"], "fps": FPS}
