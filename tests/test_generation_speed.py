"""The generator's fast paths (issue 29, item 2) against their readable references: each gives
the same frames, messages and checksums, so a shard's bytes do not change."""

from __future__ import annotations

import dataclasses
import hashlib
import struct

import numpy as np

from pixnav_data import generate as gen
from pixnav_data import shard_writer
from pixnav_data.episodes import record_episode, render_frames, render_frames_reference
from pixnav_data.shard_format import RgbCodec, episode_checksum
from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.oracle import ShortestPathFollower, choose_primitive
from pixnav_data.sim.scenes import resolve_scenes
from synthetic_episodes import SMALL, make_record

CFG = SimConfig(height=60, width=80, max_steps=16)


def _drafts(n: int):
    """The first ``n`` kept drafts of a procedural shard (the lazy stream) and their context."""
    ref = resolve_scenes(["procedural:1:7"])[0]
    settings = gen.GenSettings(episodes=n, episodes_per_shard=n, difficulties=("easy",), seed=3)
    ctx = gen.scene_context(ref, CFG, 1)
    shard = gen.ShardPlan(index=0, ref=ref, quotas={"easy": n})
    return ctx, [d for _, d in gen.shard_draws(ctx, shard, settings)]


def test_an_episodes_frames_are_every_pose_rendered_with_the_first_from_its_goal_view():
    ctx, drafts = _drafts(2)
    for draft in drafts:
        rec = record_episode(ctx, draft, split="train", shard=0, index=0, attempt=0)
        assert rec.num_steps > 1
        rgb, depth = render_frames_reference(ctx, rec.position, rec.yaw, rec.pitch)
        assert np.array_equal(rec.rgb, rgb) and np.array_equal(rec.depth, depth)
        assert np.array_equal(rec.rgb[0], rec.goal_rgb) and np.array_equal(rec.depth[0], rec.goal_depth)
        # a pose other than the goal view's is rendered, not copied
        moved = rec.position.copy()
        moved[0] = rec.position[1]
        got = render_frames(ctx, draft, moved, rec.yaw, rec.pitch)
        want = render_frames_reference(ctx, moved, rec.yaw, rec.pitch)
        assert all(np.array_equal(a, b) for a, b in zip(got, want))


def _reference_checksum(messages) -> str:
    h = hashlib.sha256()
    for topic, t, data in messages:
        h.update(struct.pack("<H", len(topic)))
        h.update(topic.encode())
        h.update(struct.pack("<QQ", t, len(data)))
        h.update(data)
    return h.hexdigest()


def _frame_png(msgs, topic: str, k: int = 0) -> bytes:
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

    data = [d for name, _, d in msgs if name == topic][k]
    return CompressedImage.FromString(data).data


def test_the_goal_views_image_is_encoded_once_only_when_it_is_the_first_frame():
    rec = make_record(SMALL, "train", 0, 0, "easy", seed=2)
    same = dataclasses.replace(rec, rgb=np.concatenate([rec.goal_rgb[None], rec.rgb[1:]]))
    msgs = shard_writer.encode_episode(same, RgbCodec.PNG, 0, SMALL.camera_height)
    assert _frame_png(msgs, "/camera/rgb") == _frame_png(msgs, "/goal/rgb") == \
        shard_writer._encode_rgb(same.goal_rgb, RgbCodec.PNG)
    other = same.rgb.copy()
    other[0, 0, 0, 0] ^= 1  # one value off the goal view: its own encoding
    msgs = shard_writer.encode_episode(dataclasses.replace(same, rgb=other), RgbCodec.PNG, 0, SMALL.camera_height)
    assert _frame_png(msgs, "/camera/rgb") == shard_writer._encode_rgb(other[0], RgbCodec.PNG)
    assert _frame_png(msgs, "/camera/rgb") != _frame_png(msgs, "/goal/rgb")
    assert episode_checksum(msgs) == _reference_checksum(msgs)


def test_the_heaps_hole_sifts_leave_the_arrays_of_the_swap_sifts():
    from pixnav_data.sim import geodesic as G

    rng = np.random.default_rng(5)
    cap = 600
    heaps = [(np.zeros(cap), np.zeros(cap, np.int32)) for _ in range(2)]
    sizes = [0, 0]
    keys = np.round(rng.uniform(0, 4, 2000), 1)  # many equal keys: ties must break the same way
    for k, key in enumerate(keys):
        pop = sizes[0] > 0 and rng.random() < 0.45
        got = []
        for j, (push_fn, pop_fn) in enumerate([(G._push, G._pop), (G._push_reference, G._pop_reference)]):
            hk, hv = heaps[j]
            if pop:
                out = pop_fn(hk, hv, sizes[j])
                sizes[j] = out[2]
                got.append(out[:2])
            else:
                sizes[j] = push_fn(hk, hv, sizes[j], key, k)
        assert sizes[0] == sizes[1] and (not pop or got[0] == got[1])
        assert np.array_equal(heaps[0][0], heaps[1][0]) and np.array_equal(heaps[0][1], heaps[1][1])
    assert max(sizes) > 50


class _Scoring(ShortestPathFollower):
    """The follower on its scoring path (``_choose`` overridden, here with the plain rule itself)."""

    def _choose(self, scores):
        return choose_primitive(scores)


def test_the_compiled_choice_is_the_scores_choice_at_every_state_of_oracle_episodes():
    from pixnav_data.sim import oracle as O
    from pixnav_data.sim.agent import AgentState, step
    from pixnav_data.sim.config import Action, Tol

    ctx, drafts = _drafts(4)
    nm, cfg = ctx.navmesh, CFG
    checked = 0
    for draft in drafts:
        plain = ShortestPathFollower(nm, cfg, draft.nav_goal, field=draft.field)
        scoring = _Scoring(nm, cfg, draft.nav_goal, field=draft.field)
        state, rng = AgentState(draft.start, draft.yaw, 0.0), np.random.default_rng(1)
        for _ in range(cfg.max_steps):
            a = plain.next_action(state)
            assert a == scoring.next_action(state)
            # the kernel against the scores at this state and at a few random yaws (incomplete field too)
            node = nm.node_of(state.position)
            d = plain.field.node_distance(node, state.position[0], state.position[2])
            p = state.position
            for yaw in (state.yaw, *rng.uniform(-np.pi, np.pi, 3)):
                args = (node, p[0], p[1], p[2], yaw, cfg.turn, plain.n_turns, cfg.forward_step, plain.field.values,
                        nm.clearance_values, nm.x0, nm.z0, nm.cell_size, nm.nbr, nm.ix, nm.iz, nm.h, cfg.sliding,
                        Tol.COLLISION_EPS)
                d_after, collided, clr, known = O._simulate(*args)
                want = choose_primitive(O.primitive_scores(d, d_after, collided, clr, cfg.forward_step))
                assert O._simulate_choose(*args, d) == (want, known)
                checked += 1
            if a == Action.STOP:
                break
            state, _ = step(state, a, nm, cfg)
    assert checked > 40


def _mcap_bytes(add, episodes, chunk_size: int) -> bytes:
    """A whole MCAP file of ``episodes`` (lists of (channel, t, data, seq)) written through ``add``."""
    import io

    from mcap.writer import CompressionType, Writer

    out = io.BytesIO()
    w = Writer(out, chunk_size=chunk_size, compression=CompressionType.ZSTD, enable_crcs=True, enable_data_crcs=True)
    w.start(profile="", library="test")
    schema = w.register_schema("s", "jsonschema", b"{}")
    for topic in ("/a", "/b", "/c"):
        w.register_channel(topic, "json", schema)
    for msgs in episodes:
        add(w, msgs)
        w.flush()
    w.finish()
    return out.getvalue()


def test_appending_an_episodes_messages_gives_mcaps_own_bytes(monkeypatch):
    """Forced on (whatever mcap is installed): a release whose layout differs fails here, and only
    then is it left out of FAST_MCAP."""
    from pixnav_data import mcap_append
    from pixnav_data.mcap_append import add_messages, add_messages_reference

    monkeypatch.setattr(mcap_append, "MCAP_LAYOUT_KNOWN", True)

    rng = np.random.default_rng(4)
    episodes, t = [], 1_000
    for _ in range(4):
        msgs = []
        for seq in range(int(rng.integers(1, 120))):
            t += int(rng.integers(0, 3)) * 50  # several messages share a log time
            msgs.append((int(rng.integers(1, 4)), t, rng.bytes(int(rng.integers(0, 3000))), seq))
        episodes.append(msgs)
    for chunk_size in (8 * 1024 * 1024, 20_000, 1):  # one chunk an episode, chunks closed mid-episode, one a message
        want = _mcap_bytes(add_messages_reference, episodes, chunk_size)
        assert _mcap_bytes(add_messages, episodes, chunk_size) == want


def test_the_goal_is_projected_into_all_cameras_at_once_as_into_each_alone():
    from pixnav_data.episodes import goal_in_view, goal_in_view_reference

    cfg = SimConfig()
    rng = np.random.default_rng(8)
    seen = 0
    for _ in range(40):
        goal = rng.uniform(-5, 5, 3)
        S = int(rng.integers(1, 65))
        eyes = goal + rng.normal(0, 3, (S, 3))
        eyes[: S // 4] = goal + rng.normal(0, 1e-3, (S // 4, 3))  # near the goal: large pixel coordinates
        yaws, pitches = rng.uniform(-np.pi, np.pi, S), rng.choice([0.0, 0.5236, -0.5236], S)
        rc, inside = goal_in_view(goal, eyes, yaws, pitches, cfg)
        want_rc, want_inside = goal_in_view_reference(goal, eyes, yaws, pitches, cfg)
        assert np.array_equal(rc, want_rc) and np.array_equal(inside, want_inside)
        seen += int(inside.sum())
    assert seen > 40  # many cameras see it, more do not
    rc, inside = goal_in_view(np.zeros(3), np.zeros((0, 3)), np.zeros(0), np.zeros(0), cfg)
    assert rc.shape == (0, 2) and inside.shape == (0,)


def test_a_records_image_checks_name_every_bad_value():
    rec = make_record(SMALL, "train", 0, 0, "easy", seed=2)
    assert rec.check(SMALL) == []
    for field, value, problem in [("depth", np.nan, "depth: needs finite"), ("depth", np.inf, "depth: needs finite"),
                                  ("depth", -0.5, "depth: needs finite"), ("goal_depth", np.nan, "goal_depth: needs"),
                                  ("goal_depth", -np.inf, "goal_depth: needs"), ("goal_mask", 2, "goal_mask: values"),
                                  ("tracked_mask", 255, "tracked_mask: values")]:
        bad = getattr(rec, field).copy()
        bad.flat[len(bad.flat) // 2] = value
        assert any(p.startswith(problem) for p in dataclasses.replace(rec, **{field: bad}).check(SMALL)), field
    hidden = np.flatnonzero(~rec.tracked_visible)
    assert len(hidden)
    masks = rec.tracked_mask.copy()
    masks[hidden[-1], 3, 3] = 1
    assert "tracked_mask: not empty where tracked_visible is false" in \
        dataclasses.replace(rec, tracked_mask=masks).check(SMALL)


def test_depth_in_millimetres_is_the_references_on_every_rounding_boundary():
    from pixnav_data.millimetres import depth_mm, depth_mm_reference

    # each half millimetre (where rint rounds to even) and its float32 neighbours, up to past the clip
    half = (np.arange(0, 2 * 65_600 + 1) / 2000.0).astype(np.float32)
    values = np.concatenate([half, np.nextafter(half, np.float32(0)), np.nextafter(half, np.float32(100)),
                             np.float32([0.0, 65.535, 65.5355, 70.0, 1e30, np.inf]),
                             np.random.default_rng(0).uniform(0, 70, 200_000).astype(np.float32)])
    assert np.array_equal(depth_mm(values), depth_mm_reference(values))
    frames = values[: 6 * 40 * 50].reshape(6, 40, 50)[:, ::2]  # strided, several frames
    got = depth_mm(frames)
    assert got.dtype == np.dtype("<u2") and np.array_equal(got, depth_mm_reference(frames))
    wide = values[:1000].astype(np.float64)  # another dtype: the reference itself
    assert np.array_equal(depth_mm(wide), depth_mm_reference(wide))
    assert shard_writer.depth_mm(frames).tobytes() == depth_mm_reference(frames).tobytes()


def test_the_compiled_permutation_is_numpys_and_leaves_the_generator_where_numpy_does():
    from pixnav_data.pcg_permutation import permutation

    buffered = 0
    for seed in range(12):
        for n in (2, 3, 17, 4096, 19_200, 70_000):
            ours, theirs = np.random.default_rng(seed), np.random.default_rng(seed)
            for rng in (ours, theirs):
                rng.integers(1000, size=seed % 3)
            for _ in range(2):  # the second often starts on the 32-bit half the first left buffered
                buffered += ours.bit_generator.state["has_uint32"]
                got, want = permutation(ours, n), theirs.permutation(n)
                assert got.dtype == want.dtype and np.array_equal(got, want), (seed, n)
                assert ours.bit_generator.state == theirs.bit_generator.state
            assert ours.random() == theirs.random()
    assert buffered > 10
    other = np.random.Generator(np.random.MT19937(3))  # another bit generator: numpy's own call
    assert np.array_equal(permutation(other, 50), np.random.Generator(np.random.MT19937(3)).permutation(50))
    assert np.array_equal(permutation(np.random.default_rng(1), 1), [0])


def test_a_nodes_quad_and_a_bins_test_of_one_value_are_their_array_forms():
    from pixnav_data.episodes import bin_mask
    from pixnav_data.sim.config import Difficulty

    ctx, _ = _drafts(1)
    nm = ctx.navmesh
    for n in range(0, nm.num_nodes, 7):
        linked = [m for m in nm.nbr[n] if m >= 0]
        want = np.unique([n, *linked, *(q for m in linked for q in nm.nbr[m] if q >= 0)])
        got = nm._quad(n)
        assert got.dtype == want.dtype and np.array_equal(got, want)
    values = [0.0, 1.0, 1.0000001, 2.9999, 3.0, 4.99, 5.0, 8.0, 8.0001, np.inf, np.nan, -1.0]
    for d in Difficulty:
        assert [d.contains(v) for v in values] == bin_mask(d, np.array(values)).tolist()
