"""MCAP shards: round trip, Foxglove schemas, one episode per chunk, determinism,
record validation, and atomic writes under SIGKILL."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from pixnav_data import shard_writer, shards
from pixnav_data.errors import ShardError
from pixnav_data.sim.errors import ConfigError
from pixnav_data.records import EpisodeRecord
from pixnav_data.shards import ShardReader, iter_shard, read_episode, shard_file, write_shard
from pixnav_data.verify import verify_shard
from synthetic_episodes import SMALL, shard_records

FOXGLOVE = {"/camera/calibration": CameraCalibration, "/tf": FrameTransform, "/goal/rgb": CompressedImage,
            "/camera/rgb": CompressedImage, "/goal/depth": RawImage, "/goal/mask": RawImage,
            "/camera/depth": RawImage, "/goal/tracked_mask": RawImage, "/tf_static": FrameTransform,
            "/goal/annotations": ImageAnnotations, "/camera/annotations": ImageAnnotations, "/scene": SceneUpdate}
#: format 3 (codec raw): the RGB topics are RawImage rgb8
FOXGLOVE_RAW = {**FOXGLOVE, "/goal/rgb": RawImage, "/camera/rgb": RawImage}


@pytest.fixture(params=["raw", "png"])
def written(tmp_path, request):
    recs = shard_records(SMALL, "train", 3, 4, seed=1)
    recs[1].depth[0, 5, 5] = 70.0  # beyond 16-bit millimetres: clipped
    path = tmp_path / shard_file("train", 3)
    return path, recs, write_shard(path, recs, SMALL, rgb_codec=request.param)


def assert_same(got: EpisodeRecord, want: EpisodeRecord) -> None:
    for name in ("rgb", "goal_rgb", "goal_mask", "tracked_mask", "action", "distance", "position", "yaw",
                 "pitch", "tracked_pixel", "tracked_visible", "start_position", "goal_point", "nav_goal"):
        a, b = getattr(got, name), getattr(want, name)
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b), name
    for name in ("depth", "goal_depth"):
        a, b = getattr(got, name), np.minimum(getattr(want, name), 65.535)
        assert a.dtype == np.float32 and a.shape == b.shape
        assert np.abs(a - b).max() <= 0.0005 + 1e-6, name
        assert np.array_equal(a == 0, b == 0), f"{name}: holes (0) must stay holes"
    for name in ("episode_id", "split", "shard", "index_in_shard", "scene_id", "scene_hash", "difficulty",
                 "attempt", "start_yaw", "goal_pixel", "geodesic", "oracle_success", "path_length", "intrinsics"):
        assert getattr(got, name) == getattr(want, name), name


def test_round_trip_png_exact_depth_within_a_millimetre(written):
    path, recs, info = written
    assert (info.file, info.split, info.index, info.episodes) == ("train-00003.mcap", "train", 3, 4)
    assert info.bytes == path.stat().st_size
    assert info.difficulty_counts == {"easy": 2, "medium": 1, "hard": 1}
    for rec, entry in zip(recs, info.entries):
        assert_same(read_episode(path, entry), rec)
    assert [r.episode_id for r in iter_shard(path)] == [r.episode_id for r in recs]
    assert read_episode(path, info.entries[1]).depth[0, 5, 5] == pytest.approx(65.535, abs=1e-6)


def test_jpeg_on_request_and_unknown_codec(tmp_path):
    recs = shard_records(SMALL, "val", 0, 1)
    path = tmp_path / shard_file("val", 0)
    info = write_shard(path, recs, SMALL, rgb_codec="jpeg")
    back = read_episode(path, info.entries[0])
    err = np.abs(back.rgb.astype(int) - recs[0].rgb.astype(int))
    assert err.mean() < 4 and err.max() > 0  # lossy but close
    with open(path, "rb") as f:
        formats = {CompressedImage.FromString(m.data).format
                   for _, _, m in make_reader(f).iter_messages(topics=["/camera/rgb"])}
    assert formats == {"jpeg"}
    with pytest.raises(ConfigError, match="rgb_codec"):
        write_shard(path, recs, SMALL, rgb_codec="webp")


def test_every_image_calibration_and_pose_decodes_with_foxglove_schemas(written):
    path, recs, info = written
    seen: dict[str, int] = {}
    raw = read_summary_codec(path) == "raw"
    foxglove = FOXGLOVE_RAW if raw else FOXGLOVE
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        for schema, channel, message in reader.iter_messages():
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
            if channel.topic in foxglove:
                cls = foxglove[channel.topic]
                assert (schema.name, schema.encoding, channel.message_encoding) == \
                       (cls.DESCRIPTOR.full_name, "protobuf", "protobuf")
                cls.FromString(message.data)  # the Foxglove library's own class parses it
            else:
                assert (schema.encoding, channel.message_encoding) == ("jsonschema", "json")
        decoded = {c.topic: d for _, c, _, d in reader.iter_decoded_messages(topics=list(foxglove))
                   if c.topic in ("/camera/calibration", "/goal/depth", "/goal/mask", "/goal/rgb")}
    steps = sum(r.num_steps for r in recs)
    assert seen["/camera/rgb"] == seen["/camera/depth"] == seen["/step"] == seen["/goal/tracked_mask"] == steps
    assert seen["/tf"] == 3 * len(recs) + 2 * steps and seen["/goal/rgb"] == seen["/episode"] == len(recs)
    cal = decoded["/camera/calibration"]
    fx = (SMALL.width / 2) / math.tan(math.radians(SMALL.hfov_deg) / 2)
    assert type(cal).DESCRIPTOR.full_name == "foxglove.CameraCalibration"
    assert (cal.width, cal.height) == (SMALL.width, SMALL.height)
    assert list(cal.K) == pytest.approx([fx, 0, (SMALL.width - 1) / 2, 0, fx, (SMALL.height - 1) / 2, 0, 0, 1])
    assert (decoded["/goal/depth"].encoding, decoded["/goal/mask"].encoding) == ("16UC1", "mono8")
    goal = decoded["/goal/rgb"]
    if raw:  # Foxglove's own RawImage rgb8: the rendered pixels, row by row
        assert (goal.encoding, goal.width, goal.height, goal.step) == ("rgb8", SMALL.width, SMALL.height, 3 * SMALL.width)
        assert np.array_equal(np.frombuffer(goal.data, np.uint8).reshape(SMALL.height, SMALL.width, 3),
                              recs[-1].goal_rgb)
    else:
        assert goal.format == "png"


def read_summary_codec(path: Path) -> str:
    """The codec a shard's index names for its episodes (each /episode carries it too)."""
    with open(path, "rb") as f:
        return {json.loads(m.data)["rgb_codec"] for _, _, m in make_reader(f).iter_messages(topics=["/episode"])}.pop()


def test_raw_shards_are_format_3_and_png_shards_keep_format_2s_schemas(tmp_path):
    """png keeps format 2's bytes (the shipped specs pin them): its /episode schema lists png and jpeg
    only; raw writes format 3, whose schema adds raw and whose RGB topics are RawImage."""
    recs = shard_records(SMALL, "train", 0, 2, seed=4)
    found = {}
    for codec in ("png", "raw"):
        path = tmp_path / codec / shard_file("train", 0)
        path.parent.mkdir()
        write_shard(path, recs, SMALL, rgb_codec=codec)
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            meta = {m.name: m.metadata for m in reader.iter_metadata()}[shards.INDEX_METADATA]
        schema_of = {ch.topic: summary.schemas[ch.schema_id] for ch in summary.channels.values()}
        enum = json.loads(schema_of["/episode"].data)["properties"]["rgb_codec"]["enum"]
        found[codec] = (meta["format_version"], schema_of["/camera/rgb"].name, schema_of["/goal/rgb"].name, enum)
        with ShardReader(path) as r:
            assert not shards.schema_problems(r.summary)
            assert_same(r.read_episode(r.index()[1]), recs[1])
    assert found["png"] == ("2", "foxglove.CompressedImage", "foxglove.CompressedImage", ["png", "jpeg"])
    assert found["raw"] == ("3", "foxglove.RawImage", "foxglove.RawImage", ["png", "jpeg", "raw"])


def test_tf_carries_the_pose(written):
    path, recs, info = written
    rec = recs[0]
    with open(path, "rb") as f:
        tfs = [FrameTransform.FromString(m.data) for _, _, m in
               make_reader(f).iter_messages(topics=["/tf"], ending_at=info.entries[0].log_time_end)]
    base = [t for t in tfs if t.child_frame_id == "base_link"][1:]  # [0] is the start pose
    cams = [t for t in tfs if t.child_frame_id == "camera"][1:]
    s = rec.num_steps - 1
    tr, q = base[s].translation, base[s].rotation
    assert [tr.x, tr.y, tr.z] == pytest.approx(rec.position[s].tolist())
    yaw = 2 * math.atan2(q.y, q.w)
    assert (math.cos(yaw), math.sin(yaw)) == pytest.approx((math.cos(rec.yaw[s]), math.sin(rec.yaw[s])))
    assert 2 * math.atan2(cams[s].rotation.x, cams[s].rotation.w) == pytest.approx(rec.pitch[s])
    assert cams[s].translation.y == pytest.approx(SMALL.camera_height)


def test_each_episode_owns_its_chunks_and_a_disjoint_time_range(written, monkeypatch, tmp_path):
    path, recs, info = written
    monkeypatch.setattr(shard_writer, "CHUNK_SIZE", 20_000)  # force several chunks per episode
    small = tmp_path / "many" / shard_file("train", 3)
    small.parent.mkdir()
    many = write_shard(small, recs, SMALL)
    for p, entries in ((path, info.entries), (small, many.entries)):
        with ShardReader(p) as reader:
            chunks = reader.summary.chunk_indexes
        owners = []
        for c in chunks:
            inside = [e.index for e in entries
                      if e.log_time_start <= c.message_start_time <= c.message_end_time <= e.log_time_end]
            assert len(inside) == 1, "a chunk holds exactly one episode"
            owners.append(inside[0])
        assert owners == sorted(owners) and set(owners) == set(range(len(recs)))
        ends = [(e.log_time_start, e.log_time_end) for e in entries]
        assert all(a[1] < b[0] for a, b in zip(ends, ends[1:]))
    assert len(chunks) > 2 * len(recs)
    for rec, entry in zip(recs, many.entries):
        assert_same(read_episode(small, entry), rec)
    assert verify_shard(small, many.entries) == []


def test_reader_and_verify_hold_an_episode_to_its_entry_alike(written):
    path, recs, info = written
    e = info.entries[1]
    off = dataclasses.replace(e, messages=e.messages + 1)
    with pytest.raises(ShardError, match=f"{e.messages} messages, the index says {e.messages + 1}"):
        read_episode(path, off)
    problems = verify_shard(path, [off if x.index == 1 else x for x in info.entries])
    assert any(f"{e.messages} messages, the index says {e.messages + 1}" in p for p in problems), problems
    assert read_episode(path, off.to_dict() | {"messages": e.messages}).episode_id == e.id


def test_same_records_give_byte_identical_shards(tmp_path):
    infos = []
    for d in ("a", "b"):
        (tmp_path / d).mkdir()
        infos.append(write_shard(tmp_path / d / shard_file("train", 0), shard_records(SMALL, "train", 0, 3), SMALL))
    a, b = (tmp_path / d / "train-00000.mcap" for d in ("a", "b"))
    assert a.read_bytes() == b.read_bytes()
    assert infos[0] == infos[1]
    assert not list(tmp_path.rglob("*.tmp"))


def test_two_writers_of_one_shard_at_once_give_the_one_shard(tmp_path):
    """A Ray task and its retry may write one shard at the same time: each has a temporary of
    its own, so interleaved they still leave exactly the bytes of one writer alone."""
    recs = shard_records(SMALL, "train", 0, 3)
    (tmp_path / "alone").mkdir()
    alone = write_shard(tmp_path / "alone" / shard_file("train", 0), recs, SMALL)
    want = (tmp_path / "alone" / shard_file("train", 0)).read_bytes()
    path = tmp_path / shard_file("train", 0)
    first, second = shards.ShardWriter(path, SMALL), shards.ShardWriter(path, SMALL)
    assert first._file.tmp != second._file.tmp and first._file.tmp.exists() and second._file.tmp.exists()
    for rec in recs:
        first.add(rec)
        second.add(rec)
    first.close()
    assert path.read_bytes() == want
    second.close()  # the later rename replaces the file with the same bytes
    assert path.read_bytes() == want
    assert first.info == second.info == alone
    assert sorted(p.name for p in tmp_path.iterdir()) == ["alone", "train-00000.mcap"], "no temporary left"


@pytest.mark.parametrize("spoil, match", [
    (lambda r: setattr(r, "depth", r.depth * np.nan), "depth"),
    (lambda r: r.goal_mask.__setitem__((0, 0), 2), "goal_mask"),
    (lambda r: setattr(r, "rgb", r.rgb[:, :-1]), "rgb: shape"),
    (lambda r: r.tracked_pixel.__setitem__(np.nonzero(~r.tracked_visible)[0][0], (3, 3)), "tracked_pixel"),
    (lambda r: r.action.__setitem__(0, 9), "action"),
])
def test_unfit_record_is_refused_naming_the_episode(tmp_path, spoil, match):
    recs = shard_records(SMALL, "train", 0, 2)
    recs[1].tracked_visible[0] = False
    recs[1].tracked_pixel[0] = -1
    recs[1].tracked_mask[0] = 0
    spoil(recs[1])
    with pytest.raises(ShardError, match=f"episode train-00000-0001.*{match}"):
        write_shard(tmp_path / shard_file("train", 0), recs, SMALL)
    assert not list(tmp_path.iterdir()), "nothing left behind"


def test_shard_name_and_order_must_match_the_records(tmp_path):
    recs = shard_records(SMALL, "train", 0, 2)
    with pytest.raises(ShardError, match="belong in train-00000.mcap"):
        write_shard(tmp_path / "x.mcap", recs, SMALL)
    with pytest.raises(ShardError, match="record 0"):
        write_shard(tmp_path / shard_file("train", 0), recs[::-1], SMALL)
    with pytest.raises(ShardError, match="no episodes"):
        write_shard(tmp_path / shard_file("train", 0), [], SMALL)


KILL_SCRIPT = """
import sys
sys.path.insert(0, {tests!r})
from pathlib import Path
from pixnav_data.sim.config import SimConfig
from pixnav_data.shards import shard_file, write_shard
from synthetic_episodes import shard_records
cfg = SimConfig(max_steps=16)
out = Path({out!r})
for k in range(3):
    recs = shard_records(cfg, "train", k, 2 if k == 0 else 24)
    write_shard(out / shard_file("train", k), recs, cfg)
    print("wrote", k, flush=True)
"""


def test_sigkill_mid_write_never_leaves_an_incomplete_final_file(tmp_path):
    tests = str(Path(__file__).parent)
    proc = subprocess.Popen([sys.executable, "-c", KILL_SCRIPT.format(tests=tests, out=str(tmp_path))],
                            stdout=subprocess.PIPE, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    try:
        assert proc.stdout.readline().split() == ["wrote", "0"]
        deadline = time.monotonic() + 120
        while proc.poll() is None and time.monotonic() < deadline:
            try:  # the writer's own temporary, once it holds bytes (it may be renamed under us)
                if any(t.stat().st_size > 0 for t in tmp_path.glob(".train-00001.mcap.*tmp")):
                    break
            except FileNotFoundError:
                pass
            time.sleep(0.002)
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    finals = sorted(p.name for p in tmp_path.glob("train-*.mcap"))
    assert "train-00000.mcap" in finals and "train-00002.mcap" not in finals
    for name in finals:  # every file with a final name is whole
        assert verify_shard(tmp_path / name) == [], name
    if "train-00001.mcap" not in finals:
        tmps = list(tmp_path.glob(".train-00001.mcap.*tmp"))
        assert len(tmps) == 1, "the kill landed mid-write: only the temporary name holds the partial shard"
        assert verify_shard(tmps[0]) != []


def test_streaming_writer_and_abort(tmp_path):
    recs = shard_records(SMALL, "train", 0, 3)
    path = tmp_path / shard_file("train", 0)
    with shards.ShardWriter(path, SMALL) as w:
        for rec in recs[:2]:
            assert w.add(rec).id == rec.episode_id
            assert not path.exists(), "the final name appears only when the shard is complete"
    assert w.info.episodes == 2 and verify_shard(path, w.info.entries) == []
    with pytest.raises(RuntimeError):
        with shards.ShardWriter(tmp_path / shard_file("train", 1), SMALL) as w:
            w.add(shard_records(SMALL, "train", 1, 1)[0])
            raise RuntimeError("generator failed")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["train-00000.mcap"]


H, W = SMALL.height, SMALL.width


@pytest.mark.parametrize("topic, edit, problem", [
    ("/camera/rgb", dict(encoding="bgr8"), f"bgr8 (step {3 * W}) with {3 * H * W} bytes is not rgb8 {H} x {W}"),
    ("/camera/rgb", dict(data=b"\x00" * 100), f"rgb8 (step {3 * W}) with 100 bytes is not rgb8 {H} x {W}"),
    ("/camera/rgb", dict(width=8), f"is {H} x 8, calibration says {H} x {W}"),
    ("/camera/depth", dict(encoding="mono16"), f"mono16 (step {2 * W}) with {2 * H * W} bytes is not 16UC1 {H} x {W}"),
    ("/goal/tracked_mask", dict(step=W + 1), f"mono8 (step {W + 1}) with {H * W} bytes is not mono8 {H} x {W}"),
])
def test_a_raw_frame_that_is_not_the_calibrations_rgb8_is_refused_by_name(topic, edit, problem):
    """The reader holds every raw frame (RGB under raw, depth, masks) to its encoding at the calibration's
    size: a frame of another encoding, row step, length or width raises, naming the topic and step (the
    loader and verify turn it into a ShardError)."""
    rec = shard_records(SMALL, "train", 0, 1, seed=2)[0]
    msgs = shard_writer.encode_episode(rec, shards.RgbCodec.RAW, 0, SMALL.camera_height)
    at = next(i for i, (name, _, _) in enumerate(msgs) if name == topic)
    frame = RawImage.FromString(msgs[at][2])
    for name, value in edit.items():
        setattr(frame, name, value)
    msgs[at] = (msgs[at][0], msgs[at][1], frame.SerializeToString())
    with pytest.raises(ValueError, match=re.escape(f"{topic} 0") + ".*" + re.escape(problem)):
        shards.assemble_episode(msgs)
    assert_same(shards.assemble_episode(shard_writer.encode_episode(rec, shards.RgbCodec.RAW, 0, SMALL.camera_height)),
                rec)
