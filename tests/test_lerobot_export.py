"""pixnav-gen export --format lerobot (pixnav_data/lerobot_export.py): a small synthetic dataset's
export read back with pyarrow and PyAV, as LeRobot 0.4 reads it. Every frame's RGB and goal image
equal the shard's (the videos are lossless), the Parquet columns equal the records (action, depth
in mm, masks, goal and tracked pixels, distance, pose), info.json's features match the Parquet
schema and the video streams (codec, pixel format, size, frame count, fps), a frame is found where
LeRobot's decoder looks for it (from_timestamp + timestamp, within its 1e-4 s tolerance), and
meta/stats.json and the episodes' stats equal a recomputation from the files. Bad input fails with
one line naming the file and leaves nothing behind."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pa = pytest.importorskip("pyarrow")
import pyarrow.parquet as pq  # noqa: E402
import av  # noqa: E402

from pixnav_data.cli import main  # noqa: E402
from pixnav_data.lerobot_format import QUANTILE_KEYS, QUANTILES, TASK, VIDEO_KEYS  # noqa: E402
from pixnav_data.shards import MAX_DEPTH_MM  # noqa: E402
from synthetic_episodes import make_dataset  # noqa: E402

TOLERANCE_S = 1e-4  # LeRobotDataset's default tolerance_s (lerobot_dataset.py L574)


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    root = tmp_path_factory.mktemp("ds") / "data"
    m, records = make_dataset(root, split="train", shards=2, per_shard=3, seed=0)
    _, val = make_dataset(root, split="val", shards=1, per_shard=2, seed=1, manifest=m)
    return root, {**records, **val}


@pytest.fixture(scope="module")
def export(source, tmp_path_factory):
    root, _ = source
    out = tmp_path_factory.mktemp("lr") / "pixnav-lerobot"
    assert main(["export", str(root), "--format", "lerobot", "--out", str(out)]) == 0
    return out


def _info(out: Path) -> dict:
    return json.loads((out / "meta" / "info.json").read_text())


def _episodes(out: Path) -> list[dict]:
    return pq.read_table(out / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()


def _data(out: Path, ep: dict) -> dict[str, list]:
    path = out / _info(out)["data_path"].format(chunk_index=ep["data/chunk_index"], file_index=ep["data/file_index"])
    table = pq.read_table(path)
    rows = table.filter(pa.compute.equal(table["episode_index"], ep["episode_index"]))
    return rows.to_pydict()


def _decode(path: Path) -> tuple[list[float], list[np.ndarray], av.video.stream.VideoStream]:
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        got = [(float(f.pts * f.time_base), f.to_ndarray(format="rgb24")) for f in c.decode(s)]
        info = {"codec": s.codec_context.name, "pix_fmt": s.pix_fmt, "width": s.width, "height": s.height,
                "frames": s.frames, "fps": s.average_rate, "base_rate": s.base_rate}
    return [t for t, _ in got], [f for _, f in got], info


def test_layout_and_totals(export, source):
    _, records = source
    info = _info(export)
    assert info["codebase_version"] == "v3.0" and info["fps"] == 10
    assert info["total_episodes"] == 8 and info["total_frames"] == sum(r.num_steps for r in records.values())
    assert info["splits"] == {"train": "0:6", "val": "6:8"} and info["total_tasks"] == 1
    assert (info["chunks_size"], info["data_files_size_in_mb"], info["video_files_size_in_mb"]) == (1000, 100, 200)
    files = sorted(str(p.relative_to(export)) for p in export.rglob("*") if p.is_file())
    assert files == ["data/chunk-000/file-000.parquet", "meta/episodes/chunk-000/file-000.parquet",
                     "meta/info.json", "meta/stats.json", "meta/tasks.parquet",
                     "videos/observation.images.goal/chunk-000/file-000.mp4",
                     "videos/observation.images.rgb/chunk-000/file-000.mp4"]
    assert not list(export.parent.glob(".*tmp*"))
    assert info["features"]["action"]["action_names"] == ["stop", "move_forward", "turn_left", "turn_right",
                                                         "look_up", "look_down"]


def test_tasks_table_reads_back_as_lerobot_reads_it(export):
    t = pq.read_table(export / "meta" / "tasks.parquet")
    assert t.to_pydict() == {"task_index": [0], "__index_level_0__": [TASK]}
    pd = pytest.importorskip("pandas")
    df = pd.read_parquet(export / "meta" / "tasks.parquet")  # LeRobot's load_tasks (utils.py L342-344)
    assert list(df.index) == [TASK] and int(df.loc[TASK].task_index) == 0 and df.iloc[0].name == TASK


def test_features_match_the_parquet_schema_and_the_video_streams(export):
    info = _info(export)
    feats = info["features"]
    schema = pq.read_schema(export / "data" / "chunk-000" / "file-000.parquet")
    assert schema.names == [k for k, f in feats.items() if f["dtype"] != "video"]
    for name in schema.names:
        ft, typ = feats[name], schema.field(name).type
        value = pa.from_numpy_dtype(np.dtype(ft["dtype"]))
        if ft["shape"] == [1]:
            assert typ == value, name
        elif len(ft["shape"]) == 1:
            assert typ == pa.list_(value, ft["shape"][0]), name
        else:
            assert typ == pa.list_(pa.list_(value)), name
    for key in VIDEO_KEYS:
        ft = feats[key]
        assert ft["dtype"] == "video" and ft["names"] == ["height", "width", "channels"]
        _, frames, s = _decode(export / info["video_path"].format(video_key=key, chunk_index=0, file_index=0))
        vi = ft["info"]
        assert (s["codec"], s["pix_fmt"]) == (vi["video.codec"], vi["video.pix_fmt"]) == ("h264", "gbrp")
        assert (s["height"], s["width"]) == (vi["video.height"], vi["video.width"]) == tuple(ft["shape"][:2])
        assert s["frames"] == len(frames) == info["total_frames"]
        assert s["fps"] == s["base_rate"] == vi["video.fps"] == info["fps"]


def _keyframes(path: Path) -> list[int]:
    with av.open(str(path)) as c:
        return [i for i, pk in enumerate(p for p in c.demux(video=0) if p.size) if pk.is_keyframe]


def test_every_episode_starts_on_a_keyframe_and_the_goal_has_no_other(export):
    info = _info(export)
    starts = [e["dataset_from_index"] for e in _episodes(export)]
    path = lambda k: export / info["video_path"].format(video_key=k, chunk_index=0, file_index=0)  # noqa: E731
    rgb = _keyframes(path("observation.images.rgb"))
    assert set(starts) <= set(rgb) and len(rgb) > len(starts)  # and more: LeRobot's g=2
    assert _keyframes(path("observation.images.goal")) == starts


def test_every_frame_and_field_equals_the_shard(export, source):
    _, records = source
    info = _info(export)
    fps = info["fps"]
    videos = {k: _decode(export / info["video_path"].format(video_key=k, chunk_index=0, file_index=0))
              for k in VIDEO_KEYS}
    episodes = _episodes(export)
    assert [e["episode_index"] for e in episodes] == list(range(8))
    start = 0
    for ep in episodes:
        rec = records[ep["pixnav/episode_id"]]
        S = rec.num_steps
        assert ep["length"] == S and ep["tasks"] == [TASK]
        assert (ep["dataset_from_index"], ep["dataset_to_index"]) == (start, start + S)
        d = _data(export, ep)
        assert d["index"] == list(range(start, start + S)) and d["frame_index"] == list(range(S))
        assert d["task_index"] == [0] * S
        np.testing.assert_array_equal(d["timestamp"], np.arange(S, dtype=np.float32) / np.float32(fps))
        np.testing.assert_array_equal(d["action"], rec.action)
        # the shard's depth: millimetres, clipped at 65.535 m (shard_format.MAX_DEPTH_MM)
        mm = np.clip(np.rint(rec.depth.astype(np.float64) * 1000), 0, MAX_DEPTH_MM)
        np.testing.assert_array_equal(np.array(d["observation.depth"]), mm)
        np.testing.assert_array_equal(np.array(d["observation.goal_mask"]),
                                      np.broadcast_to(rec.goal_mask, (S, *rec.goal_mask.shape)))
        np.testing.assert_array_equal(d["observation.goal_pixel"], [list(rec.goal_pixel)] * S)
        np.testing.assert_array_equal(d["label.tracked_pixel"], rec.tracked_pixel)
        np.testing.assert_array_equal(d["label.tracked_visible"], rec.tracked_visible)
        np.testing.assert_array_equal(np.array(d["label.distance"], np.float32), rec.distance)
        np.testing.assert_array_equal(d["label.pose"], np.column_stack([rec.position, rec.yaw, rec.pitch]))
        for key, want in (("observation.images.rgb", rec.rgb), ("observation.images.goal", [rec.goal_rgb] * S)):
            pts, frames, _ = videos[key]
            t0 = ep[f"videos/{key}/from_timestamp"]
            assert ep[f"videos/{key}/to_timestamp"] == pytest.approx(t0 + S / fps)
            for t, ts in enumerate(d["timestamp"]):
                q = t0 + ts  # LeRobot's query (lerobot_dataset.py L1060-1064), frame round(q * fps) (torchcodec)
                k = round(q * fps)
                assert abs(pts[k] - q) < TOLERANCE_S
                np.testing.assert_array_equal(frames[k], want[t])  # lossless: every pixel
        start += S
    assert start == info["total_frames"]


def _stats(rows: np.ndarray, count: int) -> dict:
    """An independent recomputation: rows (N, C) -> the stats LeRobot keeps, per column."""
    rows = rows.astype(np.float64)
    q = np.quantile(rows, QUANTILES, axis=0) if len(rows) > 1 else [rows.mean(0)] * len(QUANTILES)
    return {"min": rows.min(0), "max": rows.max(0), "mean": rows.mean(0), "std": rows.std(0), "count": [count],
            **dict(zip(QUANTILE_KEYS, q))}


def test_stats_equal_a_recomputation_from_the_files(export):
    info = _info(export)
    feats = info["features"]
    episodes = _episodes(export)
    videos = {k: _decode(export / info["video_path"].format(video_key=k, chunk_index=0, file_index=0))[1]
              for k in VIDEO_KEYS}
    per: dict[str, list] = {k: [] for k in feats}   # episode -> (rows, frames)
    for ep in episodes:
        d = _data(export, ep)
        S = ep["length"]
        for key, ft in feats.items():
            if ft["dtype"] == "video":
                fr = np.stack(videos[key][ep["dataset_from_index"]: ep["dataset_to_index"]])
                rows = fr.reshape(-1, 3) / 255.0
            else:
                v = np.array(d[key], dtype=np.float64)
                rows = v.reshape(-1, 1) if v.ndim == 1 else v.reshape(-1, v.shape[-1])
            per[key].append((rows, S))
            want = _stats(rows, S)
            for name, value in want.items():
                got = np.array(ep[f"stats/{key}/{name}"], np.float64).reshape(np.shape(value))
                np.testing.assert_allclose(got, value, rtol=1e-12, atol=1e-12,
                                           err_msg=f"{ep['episode_index']} {key} {name}")
    stats = json.loads((export / "meta" / "stats.json").read_text())
    assert set(stats) == set(feats)
    for key, eps in per.items():
        rows = np.concatenate([r for r, _ in eps])
        counts = np.array([n for _, n in eps], np.float64)
        s = stats[key]
        shape = (3, 1, 1) if feats[key]["dtype"] == "video" else (rows.shape[1],)
        # min, max, mean and std over every frame of the export; quantiles the episodes' weighted by frames
        # (LeRobot's aggregate_feature_stats, compute_stats.py L565-602)
        exact = {"min": rows.min(0), "max": rows.max(0), "mean": rows.mean(0), "std": rows.std(0)}
        for name, value in exact.items():
            np.testing.assert_allclose(np.array(s[name]).reshape(-1), value, rtol=1e-9, atol=1e-9,
                                       err_msg=f"{key} {name}")
            assert np.array(s[name]).shape == shape
        assert s["count"] == [int(counts.sum())]
        for name in QUANTILE_KEYS:
            q = sum(_stats(r, n)[name] * n for r, n in eps) / counts.sum()
            np.testing.assert_allclose(np.array(s[name]).reshape(-1), q, rtol=1e-9, atol=1e-9, err_msg=f"{key} {name}")


def test_split_and_episode_limit(source, tmp_path, capsys):
    root, records = source
    out = tmp_path / "val2"
    assert main(["export", str(root), "--format", "lerobot", "--out", str(out), "--split", "val",
                 "--episodes", "1"]) == 0
    res = json.loads(capsys.readouterr().out)
    info = _info(out)
    assert res["episodes"] == info["total_episodes"] == 1 and info["splits"] == {"val": "0:1"}
    ep = _episodes(out)[0]
    assert ep["pixnav/episode_id"] == "val-00000-0000" and info["total_frames"] == records["val-00000-0000"].num_steps


def test_errors_name_the_file_and_leave_nothing(source, export, tmp_path, capsys, monkeypatch):
    root, _ = source

    def run(*argv) -> list[str]:
        code = main(["export", *map(str, argv), "--format", "lerobot"])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 1 and len(err) == 1, err
        return err[0]

    assert str(export) in run(root, "--out", export) and "already exists" in run(root, "--out", export)
    assert str(tmp_path / "nope") in run(tmp_path / "nope", "--out", tmp_path / "o1")
    (tmp_path / "empty").mkdir()
    assert "manifest.json" in run(tmp_path / "empty", "--out", tmp_path / "o2")
    assert "'test'" in run(root, "--out", tmp_path / "o3", "--split", "test")
    # a failure part-way (a damaged shard on the 4th episode): no OUT, no temporary folder
    calls = {"n": 0}
    from pixnav_data.errors import ShardError
    from pixnav_data.shards import ShardReader

    orig = ShardReader.read_episode

    def flaky(self, entry, verify_checksum=True):
        calls["n"] += 1
        if calls["n"] == 4:
            raise ShardError(self.name, "fails its CRC", entry.id, 123)
        return orig(self, entry, verify_checksum)

    monkeypatch.setattr(ShardReader, "read_episode", flaky)
    assert "fails its CRC" in run(root, "--out", tmp_path / "o4")
    assert calls["n"] == 4 and not (tmp_path / "o4").exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_habitat_export_refuses_episodes(source, tmp_path, capsys):
    root, _ = source
    assert main(["export", str(root), "--format", "habitat", "--out", str(tmp_path / "h"), "--episodes", "2"]) == 2
    assert "--episodes" in capsys.readouterr().err
