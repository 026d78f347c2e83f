"""The Foxglove view of a shard (issue 15, item 3), read with the ``mcap`` reader and message classes
built from the protobuf descriptors embedded in the file (``mcap_protobuf``'s DecoderFactory), not
our code nor the foxglove package's classes: the Z-up ``map`` root above ``world``, ImageAnnotations
exactly on the steps where the tracked goal is visible, the agent's path, times from
2024-01-01T00:00:00Z; and the shipped layout names only topics that exist."""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from pixnav_data import shards
from pixnav_data.episodes import MASK_HALF
from pixnav_data.shards import ShardReader, shard_file, write_shard
from pixnav_data.verify import verify_shard
from synthetic_episodes import SMALL, shard_records
from nav_scenes import rotate_by_quaternion

LAYOUT = Path(__file__).resolve().parents[1] / "docs" / "foxglove-layout.json"
EPOCH = dt.datetime(2024, 1, 1, tzinfo=dt.timezone.utc)


@pytest.fixture(scope="module")
def shard(tmp_path_factory):
    recs = shard_records(SMALL, "train", 0, 3, seed=4)
    path = tmp_path_factory.mktemp("fox") / shard_file("train", 0)
    info = write_shard(path, recs, SMALL)
    return path, recs, info


def _decoded(path: Path):
    """(topic, log_time, schema name, message) in file order, messages from the file's own descriptors."""
    out, factory, decoders = [], DecoderFactory(), {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f, validate_crcs=True).iter_messages(log_time_order=False):
            if schema.encoding == "protobuf":
                if channel.id not in decoders:
                    decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
                out.append((channel.topic, message.log_time, schema.name, decoders[channel.id](message.data)))
    return out


def test_map_frame_is_z_up_above_world(shard):
    path, recs, _ = shard
    tfs = [(t, m) for topic, t, _, m in _decoded(path) if topic == "/tf_static"]
    assert len(tfs) == len(recs)  # one per episode, at its start
    for _, m in tfs:
        assert (m.parent_frame_id, m.child_frame_id) == ("map", "world")
        q = (m.rotation.x, m.rotation.y, m.rotation.z, m.rotation.w)
        np.testing.assert_allclose(rotate_by_quaternion(q, [0, 1, 0]), [0, 0, 1], atol=1e-12)  # world up -> map up (REP-103)
        np.testing.assert_allclose(rotate_by_quaternion(q, [0, 0, -1]), [0, 1, 0], atol=1e-12)  # Habitat forward -> map +Y
    frames = {(m.parent_frame_id, m.child_frame_id) for topic, _, _, m in _decoded(path) if topic == "/tf"}
    assert ("world", "base_link") in frames and not any(c == "map" for _, c in frames)  # map is the root


def test_annotations_exactly_where_the_goal_is_visible(shard):
    path, recs, info = shard
    msgs = _decoded(path)
    ann = {t: m for topic, t, _, m in msgs if topic == "/camera/annotations"}
    assert all(type(m).DESCRIPTOR.full_name == "foxglove.ImageAnnotations" for m in ann.values())
    from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
    assert not any(isinstance(m, ImageAnnotations) for m in ann.values())  # built from the file's descriptors
    visible_total = hidden_total = 0
    for rec, entry in zip(recs, info.entries):
        for s in range(rec.num_steps):
            t = entry.log_time_start + (s + 1) * shards.STEP_NS
            if rec.tracked_visible[s]:
                visible_total += 1
                m = ann[t]
                r, c = rec.tracked_pixel[s]
                assert len(m.circles) == 1 and (m.circles[0].position.x, m.circles[0].position.y) == (c + 0.5, r + 0.5)
                sq = m.points[0]
                assert sq.type == 2  # LINE_LOOP in foxglove.PointsAnnotation.Type
                xs, ys = [p.x for p in sq.points], [p.y for p in sq.points]
                rows, cols = np.nonzero(rec.tracked_mask[s])  # the square is the mask's outline
                assert (min(xs), max(xs), min(ys), max(ys)) == (cols.min(), cols.max() + 1, rows.min(), rows.max() + 1)
                assert max(xs) - min(xs) <= 2 * MASK_HALF
                assert m.circles[0].timestamp.seconds * 10**9 + m.circles[0].timestamp.nanos == t
            else:
                hidden_total += 1
                assert t not in ann, f"an annotation at a step where the goal is hidden ({rec.episode_id} step {s})"
    assert visible_total > 0 and hidden_total > 0  # the synthetic goals come in and out of view
    assert len(ann) == visible_total
    goal_ann = [m for topic, _, _, m in msgs if topic == "/goal/annotations"]
    assert [(m.circles[0].position.y - 0.5, m.circles[0].position.x - 0.5) for m in goal_ann] == \
           [tuple(float(v) for v in r.goal_pixel) for r in recs]


def test_path_and_goal_in_the_scene(shard):
    path, recs, info = shard
    scene = [(t, m) for topic, t, _, m in _decoded(path) if topic == "/scene"]
    assert len(scene) == sum(r.num_steps + 1 for r in recs)
    for rec, entry in zip(recs, info.entries):
        own = [m for t, m in scene if entry.log_time_start <= t <= entry.log_time_end]
        assert own[0].deletions[0].type == 1  # ALL: the previous episode's path goes
        goal = own[0].entities[0]
        assert goal.frame_id == "world" and len(goal.spheres) == 2
        assert [goal.spheres[1].pose.position.x, goal.spheres[1].pose.position.y,
                goal.spheres[1].pose.position.z] == pytest.approx(list(rec.nav_goal))
        last = own[-1].entities[0]
        assert (last.id, last.frame_id, last.lines[0].type) == ("path", "world", 0)  # LINE_STRIP
        pts = np.array([[p.x, p.y, p.z] for p in last.lines[0].points])
        np.testing.assert_allclose(pts, rec.position)


def test_times_start_at_the_fixed_epoch_and_repeat(shard, tmp_path):
    path, recs, info = shard
    with open(path, "rb") as f:
        times = [m.log_time for _, _, m in make_reader(f).iter_messages(log_time_order=False)]
    assert times[0] == shards.EPOCH_NS == info.entries[0].log_time_start
    assert EPOCH + dt.timedelta(microseconds=(times[0] - shards.EPOCH_NS) // 1000) == \
           dt.datetime.fromtimestamp(times[0] // 10**9, dt.timezone.utc)
    assert times == sorted(times)
    span = dt.timedelta(microseconds=(times[-1] - times[0]) / 1000)
    assert span == dt.timedelta(microseconds=(info.entries[-1].log_time_end - shards.EPOCH_NS) / 1000) < dt.timedelta(hours=1)
    for topic, t, _, m in _decoded(path):  # every header stamp is its log time
        stamp = getattr(m, "timestamp", None)
        if stamp is not None and m.HasField("timestamp"):
            assert stamp.seconds * 10**9 + stamp.nanos == t, topic
    again = tmp_path / shard_file("train", 0)
    write_shard(again, shard_records(SMALL, "train", 0, 3, seed=4), SMALL)
    assert again.read_bytes() == path.read_bytes()  # deterministic


def test_format_2_reads_back_and_verifies(shard):
    path, recs, info = shard
    with ShardReader(path) as r:
        got = [r.read_episode(e) for e in r.index()]
    assert [g.episode_id for g in got] == [r.episode_id for r in recs]
    assert all(np.array_equal(g.tracked_pixel, r.tracked_pixel) for g, r in zip(got, recs))
    problems = verify_shard(path)
    assert problems == [], problems


def _topics(node) -> set[str]:
    if isinstance(node, dict):
        out = set().union(*(_topics(v) for v in node.values())) if node else set()
        return out | {k for k in node if k.startswith("/")}
    if isinstance(node, list):
        return set().union(*(_topics(v) for v in node)) if node else set()
    return {node} if isinstance(node, str) and node.startswith("/") else set()


def test_layout_names_only_topics_that_exist():
    layout = json.loads(LAYOUT.read_text())
    assert set(layout) >= {"configById", "layout"}
    topics = _topics(layout["configById"])
    assert topics and topics <= set(shards.CHANNELS), sorted(topics - set(shards.CHANNELS))
    panels = layout["configById"]
    images = {p["imageMode"]["imageTopic"]: p["imageMode"] for k, p in panels.items() if k.startswith("Image!")}
    assert set(images) == {"/camera/rgb", "/camera/depth", "/goal/rgb"}
    assert "/camera/annotations" in images["/camera/rgb"]["annotations"]
    three_d = next(p for k, p in panels.items() if k.startswith("3D!"))
    assert three_d["followTf"] == "map" and "/scene" in three_d["topics"]

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)  # every panel placed, none missing
