"""Issue 14: the generator's fast paths held to their references, the encoder change, and the
projections.

- ``navmesh.Marcher`` (fast marching in steps, a field marched only as far as it is read)
  against ``geodesic.fast_march`` and ``NavMesh.geodesic``, bit for bit;
- ``episodes.BandView`` / ``band_points`` (points only where a draw looks) against
  ``band_points_reference`` (``camera.unproject``), bit for bit, and the BLAS property they rest on;
- ``Renderer.cast_view`` (RGB shaded on demand) against ``render_one``;
- the writer's per-episode conversions and incremental path message against the per-frame ones;
- PNG frames without a row filter (issue 14) against OpenCV's default filter: the same episodes,
  read by ``verify``, the reader and the loader alike;
- projected bytes within 15 % of the bytes two small runs wrote (bytes are deterministic), and
  ``pixnav-gen info`` showing the projection beside the measurement.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import cv2
import numpy as np
import pytest

from conftest import REPO
from pixnav_data import generate as gen
from pixnav_data import shard_writer
from pixnav_data.episodes import BandView, _random_view, band_points, band_points_reference
from pixnav_data.manifest import load_manifest
from pixnav_data.shard_format import EpisodeEntry, RgbCodec
from pixnav_data.shard_reader import ShardReader
from pixnav_data.sim import camera
from pixnav_data.sim import geodesic as G
from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.scenes import resolve_scenes
from pixnav_data.verify import verify_dataset

CFG = SimConfig()


def _bits(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    return a.view(np.uint64 if a.dtype == np.float64 else np.uint32)


@pytest.fixture(scope="module")
def ctx():
    return gen.scene_context(resolve_scenes(["procedural:1:0"])[0], CFG, 1)


# --------------------------------------------------------------------------- resumable fast marching


def test_a_march_in_steps_is_fast_march_bit_for_bit(ctx):
    nm = ctx.navmesh
    rng = np.random.default_rng(0)
    for trial in range(6):
        goal = nm.sample(rng, island=0)
        start = nm.sample(rng, island=0)
        bound = [3.0, 8.0 + 3.0, None][trial % 3]
        ref = nm.distance_field(goal, bound)  # geodesic.fast_march, the reference
        # the generator's way: stop at the start, then march on in uneven steps
        m = nm.marcher(goal, bound)
        quick = m.geodesic_to(start, limit=5.0)
        assert _bits(np.array(quick)) == _bits(np.array(nm.geodesic(start, goal, 5.0)))
        for lim in sorted(rng.uniform(0.0, 12.0, 3)):
            m.advance(lim)
        m.advance(math.inf)
        assert m.complete
        assert np.array_equal(_bits(m.field().values), _bits(ref.values))
        m.release()
    # a released march's arrays are reused and give the same field again
    goal = nm.sample(rng, island=0)
    a = nm.marcher(goal, 6.0)
    a.advance(math.inf)
    va = a.field().values.copy()
    a.release()
    b = nm.marcher(goal, 6.0)
    b.advance(math.inf)
    assert np.array_equal(_bits(b.field().values), _bits(va))
    with pytest.raises(Exception, match="released"):
        a.advance(1.0)


def test_a_field_read_while_marching_reads_the_finished_field(ctx):
    nm = ctx.navmesh
    rng = np.random.default_rng(1)
    for _ in range(4):
        goal = nm.sample(rng, island=0)
        ref = nm.distance_field(goal, 9.0)
        m = nm.marcher(goal, 9.0)
        lazy = m.field()
        pts = np.stack([nm.sample(rng, island=0) for _ in range(40)])
        # point by point from the goal outwards, as an oracle walks, then all at once
        for p in pts[np.argsort(np.linalg.norm(pts - goal, axis=1))]:
            assert _bits(np.array(lazy.distance(p))) == _bits(np.array(ref.distance(p)))
        assert np.array_equal(_bits(lazy.distances(pts)), _bits(ref.distances(pts)))
        m.release()


def test_a_lazy_drafts_episode_is_the_eager_drafts(ctx):
    from pixnav_data.episodes import draft_episode, record_episode
    from pixnav_data.sim.config import Difficulty

    kept = 0
    for seed in range(40):
        a, _ = draft_episode(ctx, np.random.default_rng(seed), list(Difficulty))
        b, _ = draft_episode(ctx, np.random.default_rng(seed), list(Difficulty), lazy_field=True)
        assert (a is None) == (b is None)
        if a is None:
            continue
        assert a.field.marcher is None and a.field.complete  # a kept draft holds no march arrays
        ra = record_episode(ctx, a, split="train", shard=0, index=0, attempt=seed)
        rb = record_episode(ctx, b, split="train", shard=0, index=0, attempt=seed)
        for f in ("action", "position", "yaw", "distance", "tracked_pixel", "rgb", "depth", "goal_rgb"):
            assert np.array_equal(getattr(ra, f), getattr(rb, f)), f
        b.field.finish()
        assert np.array_equal(_bits(a.field.values), _bits(b.field.values))
        kept += 1
        if kept == 3:
            break
    assert kept == 3


def test_field_known_is_false_only_where_an_unfixed_node_is_read(ctx):
    nm = ctx.navmesh
    goal = nm.sample(np.random.default_rng(2), island=0)
    m = nm.marcher(goal, 20.0)
    m.advance(1.0)
    P = m.field().values
    done = np.flatnonzero(np.isfinite(P))
    far = np.flatnonzero(~np.isfinite(P))[:50]
    for n in done[:50]:
        x, _, z = nm.node_position(n)
        known = G.field_known(P, n, x, z, nm.x0, nm.z0, nm.cell_size, nm.nbr, nm.ix, nm.iz)
        assert known == all(np.isfinite(P[q]) for q in nm._quad(n) if q in _corners(nm, n, x, z))
    for n in far:
        x, _, z = nm.node_position(n)
        assert not G.field_known(P, n, x, z, nm.x0, nm.z0, nm.cell_size, nm.nbr, nm.ix, nm.iz)
    m.release()


def _corners(nm, n, x, z) -> set:
    """The nodes ``geodesic.field_value`` reads at (x, z) on node n."""
    c = nm.cell_size
    fx = (x - (nm.x0 + (nm.ix[n] + 0.5) * c)) / c
    fz = (z - (nm.z0 + (nm.iz[n] + 0.5) * c)) / c
    a, b = nm.nbr[n, 1 if fx >= 0 else 0], nm.nbr[n, 3 if fz >= 0 else 2]
    d = nm.nbr[a, 3 if fz >= 0 else 2] if a >= 0 else -1
    if d < 0 and b >= 0:
        d = nm.nbr[b, 1 if fx >= 0 else 0]
    return {int(q) for q in (n, a, b, d) if q >= 0}


# --------------------------------------------------------------------------- goal sampling


def test_band_points_and_band_view_are_unproject_bit_for_bit(ctx):
    rng = np.random.default_rng(3)
    for _ in range(8):
        start, yaw, _, view = _random_view(ctx, rng)
        depth = view.depth.copy()
        if rng.random() < 0.5:  # views with misses too
            depth[rng.random(depth.shape) < 0.2] = 0.0
        rows, cols, pts, band = band_points_reference(ctx, start, yaw, depth)
        fast = band_points(ctx, start, yaw, depth)
        assert np.array_equal(fast[0], rows) and np.array_equal(fast[1], cols) and np.array_equal(fast[3], band)
        assert np.array_equal(_bits(fast[2]), _bits(pts))
        bv = BandView(ctx, start, yaw, depth)
        assert np.array_equal(bv.in_band, band) and np.array_equal(bv.rows, rows) and np.array_equal(bv.cols, cols)
        for m in (1, 7, 64):
            sel = np.sort(rng.choice(len(rows), min(m, len(rows)), replace=False))
            assert np.array_equal(_bits(bv.points(sel)), _bits(pts[sel]))


def test_a_matrix_product_row_does_not_depend_on_the_other_rows():
    """What ``BandView.points`` rests on: BLAS gives the rows of a subset the bits of the full
    product's rows (on a platform where this fails, BandView would not match unproject)."""
    rng = np.random.default_rng(4)
    for _ in range(200):
        k = int(rng.integers(500, 19201))
        cam = rng.normal(size=(k, 3)) * rng.uniform(0.1, 10.0)
        rt = camera.rotation(rng.uniform(-math.pi, math.pi), 0.0).T
        full = cam @ rt
        for m in (1, 3, 64, 65):
            sel = np.sort(rng.choice(k, m, replace=False))
            assert np.array_equal(_bits(cam[sel] @ rt), _bits(full[sel]))


def test_a_view_cast_and_shaded_later_is_render_one(ctx):
    rng = np.random.default_rng(5)
    for _ in range(3):
        eye = ctx.sample_start(rng) + [0.0, CFG.camera_height, 0.0]
        yaw = float(rng.uniform(-math.pi, math.pi))
        rgb, depth = ctx.renderer.render_one(eye, yaw, 0.0)
        v = ctx.renderer.cast_view(eye, yaw, 0.0)
        assert v.depth.dtype == np.float32 and np.array_equal(_bits(v.depth), _bits(depth))
        assert np.array_equal(v.rgb(), rgb) and v.rgb() is v.rgb()


# --------------------------------------------------------------------------- the writer


def test_the_writers_episode_conversions_are_the_per_frame_ones():
    rng = np.random.default_rng(6)
    img = rng.integers(0, 256, (120, 160, 3), dtype=np.uint8)
    assert np.array_equal(cv2.cvtColor(img, cv2.COLOR_RGB2BGR), np.ascontiguousarray(img[..., ::-1]))
    depth = rng.uniform(0.0, 70.0, (5, 120, 160)).astype(np.float32)
    mm = shard_writer.depth_mm(depth)
    for s in range(5):  # what _depth_msg computed frame by frame before
        one = np.rint(np.minimum(depth[s], 65535 / 1000.0) * 1000.0).astype("<u2")
        assert mm[s].tobytes() == one.tobytes()
    pos = rng.normal(size=(9, 3))
    path = shard_writer._PathMessages()
    for s in range(9):
        t = 10**9 + s
        assert path.next(t, pos[s]) == shard_writer._path_msg(t, pos[:s + 1])


# --------------------------------------------------------------------------- the encoder change


OLD_PNG = [cv2.IMWRITE_PNG_COMPRESSION, 1]  # before issue 14: OpenCV's default (adaptive) row filter


def _make(out, monkeypatch, params):
    with monkeypatch.context() as mp:
        mp.setattr(shard_writer, "PNG_PARAMS", params)
        gen.generate(out, resolve_scenes(["procedural:1:3"]),
                     gen.GenSettings(episodes=3, episodes_per_shard=2, seed=4, rgb_codec="png"), CFG, workers=1,
                     progress=False)


def _episodes(root):
    m = load_manifest(root)
    out = []
    for e in m["episodes"]:
        with ShardReader(root / "shards" / e["shard"]) as r:
            out.append(r.read_episode(EpisodeEntry.from_dict(e)))
    return out


def test_png_frames_without_a_row_filter_hold_the_same_episodes_and_read_alike(tmp_path, monkeypatch):
    old, new = tmp_path / "old", tmp_path / "new"
    _make(old, monkeypatch, OLD_PNG)
    _make(new, monkeypatch, shard_writer.PNG_PARAMS)
    assert verify_dataset(old) == [] and verify_dataset(new) == []
    a, b = _episodes(old), _episodes(new)
    assert len(a) == len(b) == 3
    for x, y in zip(a, b):
        for f in x.__dataclass_fields__:
            u, v = getattr(x, f), getattr(y, f)
            assert (np.array_equal(u, v) if isinstance(u, np.ndarray) else u == v), f
    # only the RGB payloads differ: the per-episode checksums do, the index rows otherwise do not
    ma, mb = load_manifest(old), load_manifest(new)
    strip = lambda m: [{k: v for k, v in e.items() if k != "checksum"} for e in m["episodes"]]  # noqa: E731
    assert strip(ma) == strip(mb)
    assert mb["splits"]["train"]["generation"]["rgb_encoding"] == {"codec": "png", "png_level": 1,
                                                                   "png_filter": "none"}
    from pixnav_data.dataset import PixNavDataset

    da, db = PixNavDataset(old, "train"), PixNavDataset(new, "train")
    for i in range(len(da)):
        xa, xb = da[i], db[i]
        assert xa.keys() == xb.keys()
        for k in xa:
            assert np.array_equal(np.asarray(xa[k]), np.asarray(xb[k])), k


def test_rgb_encoding_names_the_setting():
    assert shard_writer.rgb_encoding(RgbCodec.PNG)["png_filter"] == "none"
    assert shard_writer.rgb_encoding(RgbCodec.JPEG) == {"codec": "jpeg", "jpeg_quality": 95}


# --------------------------------------------------------------------------- projections


def _run(out, specs, **kw) -> dict:
    gen.generate(out, resolve_scenes(specs), gen.GenSettings(**kw), CFG, workers=1, progress=False)
    return load_manifest(out)["splits"]["train"]["generation"]


@pytest.mark.slow
def test_projected_bytes_are_within_15_percent_of_the_bytes_written(tmp_path, scenes_dir):
    # two apartments, easy and hard, in 8 shards: 4 calibrated whole, 4 projected from them
    a = _run(tmp_path / "a", ["procedural:2:3"], episodes=24, episodes_per_shard=3, difficulties=("easy", "hard"),
             seed=1)
    # a real scene, easy and medium, 2 shards of 10: none whole, every episode projected
    b = _run(tmp_path / "b", [str(scenes_dir / "rendu_fireplace_room.glb")], episodes=20, episodes_per_shard=10,
             difficulties=("easy", "medium"), seed=2)
    for g, whole in ((a, 4), (b, 0)):
        p, m = g["projection"], g["measured"]
        assert len(p["calibration"]["whole_shards"]) == whole
        assert abs(m["bytes"] / p["bytes"] - 1.0) <= 0.15, (m["bytes"], p["bytes"])
        assert p["bytes_low"] <= p["bytes"] <= p["bytes_high"]
        assert m["episodes"] == p["episodes"] and set(m) == {"episodes", "bytes", "frames", "attempts"}
        assert not {"hours", "worker_seconds"} & set(p)  # times stay out of the manifest (they vary run to run)
    p = subprocess.run([sys.executable, "-m", "pixnav_data.cli", "info", str(tmp_path / "b")], cwd=REPO,
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-800:]
    assert "projected" in p.stdout and "measured / projected" in p.stdout and "the interval" in p.stdout
    assert "draws" in p.stdout
    j = json.loads(subprocess.run([sys.executable, "-m", "pixnav_data.cli", "info", str(tmp_path / "b"), "--json"],
                                  cwd=REPO, capture_output=True, text=True, timeout=300).stdout)
    assert j["splits"]["train"]["projection"]["bytes"] == b["projection"]["bytes"]


def test_info_of_a_dataset_from_before_the_projections_says_so():
    p = subprocess.run([sys.executable, "-m", "pixnav_data.cli", "info", str(REPO / "tests/fixtures/v1-dataset")],
                       cwd=REPO, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-800:]
    assert "projection     not recorded" in p.stdout


def test_calibration_starts_the_plans_shards_spread_over_its_scenes():
    refs = [gen.SceneRef(id=f"s{i}", kind="procedural", path=None, seed=i, up="y", content_hash=f"{i:08x}" * 8)
            for i in range(6)]
    shards = [gen.ShardPlan(index=i, ref=refs[i // 3], quotas={"easy": 5}) for i in range(18)]
    picked = gen.calibration_shards(shards)
    assert len(picked) == gen.CALIBRATION_SHARDS and len({s.ref.id for s in picked}) == gen.CALIBRATION_SHARDS
    few = gen.calibration_shards(shards[:6])  # two scenes: their first shards, then shards between
    assert [s.index for s in few][:1] == [0] and len(few) == gen.CALIBRATION_SHARDS
    assert {s.ref.id for s in few} == {"s0", "s1"}


def test_projected_wall_time_is_the_makespan_of_the_shards_over_the_workers():
    """Hours over W workers are the executor's schedule (next shard to the first free worker),
    not worker-seconds / W: 3 equal shards on 2 workers take 2 shards' time, not 1.5."""
    assert gen.makespan([10.0] * 3, ["a"] * 3, 0.0, 2) == 20.0
    assert gen.makespan([10.0] * 4, ["a"] * 4, 0.0, 2) == 20.0  # an even split when it exists
    assert gen.makespan([30.0, 1.0, 1.0, 1.0], ["a"] * 4, 0.0, 8) == 30.0  # the longest shard bounds it
    # a scene load each time a worker meets a scene other than the one it holds
    assert gen.makespan([10.0] * 4, ["a", "a", "b", "b"], 1.0, 2) == 22.0
    assert gen.makespan([10.0] * 4, ["a", "b", "a", "b"], 1.0, 1) == 44.0
    for w in (1, 2, 3, 5):  # never below the even split, and exactly the sum on one worker
        t = gen.makespan([3.0, 7.0, 2.0, 9.0, 4.0], ["a"] * 5, 0.5, w)
        assert t >= 25.0 / w + 0.5 - 1e-9 and (w > 1 or t == 25.5)


@pytest.mark.slow
def test_the_generation_benchmark_prints_stage_shares():
    p = subprocess.run([sys.executable, str(REPO / "benchmarks" / "generate.py"), "--quick"], cwd=REPO,
                       capture_output=True, text=True, timeout=900, env={**__import__("os").environ,
                                                                           "OMP_NUM_THREADS": "1"})
    assert p.returncode == 0, p.stderr[-2000:]
    assert "share of a shard's time per stage" in p.stdout and "gen/render" in p.stdout
    for head in ("cast", "shade", "goals", "oracle", "visib", "images", "mcap", "hash"):
        assert head in p.stdout
