"""The lazy goal draw (issue 29, the ``lazy`` sampler stream) against the full-view draw on the
shared scenes and a procedural apartment: the same candidates in every view, the same
distribution of the chosen pixel (row, column, l) per bin; and the full-view stream still
gives pixnav-gen/0.2.0's bytes for the shipped specs and benchmarks, which pin it."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import ks_2samp

from pixnav_data.episodes import (BandView, SceneContext, _random_view, bin_mask, draft_episode, draw_candidate,
                                  eye_of, snap_goals)
from pixnav_data.lazy_draw import LAZY_FIRST_BATCH, candidates_in_order, draw_candidate_lazy, lazy_batches
from pixnav_data.sampler_stream import SamplerStream
from pixnav_data.sim.config import Difficulty, SimConfig
from pixnav_data.sim.scenes import load_scene, resolve_scenes

from conftest import SHARED_SCENES

REPO = Path(__file__).resolve().parents[1]
CFG = SimConfig()
APARTMENT = "procedural:1:3"
#: views per scene (shared scenes, then the apartment): 50 in all
VIEWS = (13, 13, 12, 12)
#: per scene, bin and sampler: draws in the bin kept (>= N_PER_BIN pooled over the scenes that have the
#: bin), each from a view chosen uniformly among those where the bin holds >= ELIGIBLE of the candidates,
#: and at most MAX_DRAWS draws
PER_SCENE = 500
ELIGIBLE = 0.15
MAX_DRAWS = 4000
N_PER_BIN = 1000


def _full_candidates(ctx, start, yaw, depth, island) -> dict[int, np.ndarray]:
    """The full view's candidates {row-major pixel: point}: every band pixel that snaps."""
    view = BandView(ctx, start, yaw, depth)
    band = np.flatnonzero(view.in_band)
    pts = view.points(band)
    _, ok = snap_goals(ctx, island, pts)
    flat = view.rows[band] * ctx.cfg.width + view.cols[band]
    return {int(f): p for f, p, k in zip(flat, pts, ok) if k}


@pytest.fixture(scope="module")
def scenes(scenes_dir):
    """Per scene (one loaded at a time): for each view whether the lazy draw's candidates (read to
    the end in a random order) are the full view's, points bit for bit; and PER_SCENE draws of each
    sampler per bin as (row, col, l), l from the start's field (the same for both)."""
    out = {}
    specs = [str(scenes_dir / n) for n in SHARED_SCENES] + [APARTMENT]
    for i, (spec, n_views) in enumerate(zip(specs, VIEWS)):
        ctx = SceneContext.build(load_scene(resolve_scenes([spec])[0]), CFG, n_threads=1)
        rng = np.random.default_rng(100 + i)
        views, same = [], []
        while len(views) < n_views:
            start, yaw, island, cast = _random_view(ctx, rng)
            full = _full_candidates(ctx, start, yaw, cast.depth, island)
            if not full:
                continue
            lazy = {r * CFG.width + c: p for (r, c), p, _ in
                    candidates_in_order(ctx, start, yaw, island, rng.permutation(CFG.height * CFG.width))}
            same.append(set(lazy) == set(full) and all(np.array_equal(lazy[k], full[k]) for k in full))
            field = ctx.navmesh.distance_field(start, max_distance=8.0 + CFG.cell_size)
            keys = np.fromiter(full, dtype=np.int64)
            nav, _ = snap_goals(ctx, island, np.array([full[k] for k in keys]))
            l = np.full(CFG.height * CFG.width, np.nan)  # (H*W,) l of each candidate, nan elsewhere
            l[keys] = field.distances(nav)
            views.append((start, yaw, island, cast.depth, l))
        draws = {}
        for k, d in enumerate(Difficulty):
            # the views where the bin holds at least ELIGIBLE of the candidates (hard is rare: this keeps
            # the draws affordable), the same for both samplers
            share = [float(bin_mask(d, v[4]).sum()) / float((~np.isnan(v[4])).sum()) for v in views]
            able = [v for v, x in zip(views, share) if x >= ELIGIBLE]
            if not able:
                continue
            for name, seed in (("full", 1), ("lazy", 2)):
                # streams of their own per scene and bin: the lazy draw maps one permutation to the same
                # pixel in every view where that pixel is a candidate, so a shared stream draws alike
                pick, draw_rng = np.random.default_rng([i, k, seed]), np.random.default_rng([i, k, seed + 10])
                rows = []
                for _ in range(MAX_DRAWS):
                    start, yaw, island, depth, l = able[int(pick.integers(len(able)))]
                    if name == "full":
                        got = draw_candidate(ctx, start, yaw, depth, island, draw_rng)
                    else:
                        got = draw_candidate_lazy(ctx, start, yaw, island, draw_rng)
                    (r, c), _, _ = got
                    x = l[r * CFG.width + c]  # nan: not a candidate of the full view
                    if np.isnan(x) or bin_mask(d, np.array([x]))[0]:
                        rows.append((r, c, x))
                    if len(rows) >= PER_SCENE:
                        break
                draws[d, name] = np.array(rows)
        out[Path(spec).name] = {"same": same, "draws": draws}
        del ctx, views
    return out


def test_the_lazy_draw_can_return_exactly_the_full_views_candidates(scenes):
    """On 50 views, every pixel the lazy draw can return (its candidates in a permutation's order,
    read to the end) is a candidate of the full view with the same point, and vice versa; and
    every drawn pixel of either sampler is a candidate."""
    assert sum(len(s["same"]) for s in scenes.values()) == 50
    for name, s in scenes.items():
        assert all(s["same"]), f"{name}: views whose candidate sets differ: {[i for i, x in enumerate(s['same']) if not x]}"
        for (_, sampler), d in s["draws"].items():
            assert not np.isnan(d[:, 2]).any(), f"{name}: the {sampler} draw returned a non-candidate"


@pytest.mark.parametrize("d", list(Difficulty), ids=lambda d: d.value)
def test_the_lazy_draw_picks_the_pixel_as_the_full_view_draw_does(scenes, d):
    """Pooled over the scenes with the bin, per bin: KS of row, column and l between the two samplers."""
    sel = {k: np.concatenate([s["draws"][d, k] for s in scenes.values() if (d, k) in s["draws"]])
           for k in ("full", "lazy")}
    assert min(len(v) for v in sel.values()) >= N_PER_BIN, {k: len(v) for k, v in sel.items()}
    for j, what in enumerate(("row", "column", "l")):
        p = ks_2samp(sel["full"][:, j], sel["lazy"][:, j]).pvalue
        assert p > 0.01, f"{d.value}: KS on {what}, p {p:.3g}"


def test_lazy_batches_cover_the_permutation_in_growing_batches():
    cuts = list(lazy_batches(19200))
    assert cuts[0] == (0, LAZY_FIRST_BATCH) and cuts[-1][1] == 19200
    assert all(a[1] == b[0] for a, b in zip(cuts, cuts[1:])) and len(cuts) < 20


def test_a_lazy_draft_has_its_full_views_goal_image_and_a_candidate():
    """The kept draft's goal image is its start view rendered whole, its pixel a candidate of it."""
    ctx = SceneContext.build(load_scene(resolve_scenes([APARTMENT])[0]), CFG, n_threads=1)
    kept = 0
    for s in range(12):
        draft, _ = draft_episode(ctx, np.random.default_rng(s), list(Difficulty), stream="lazy")
        if draft is None:
            continue
        kept += 1
        rgb, depth = ctx.renderer.render_one(eye_of(draft.start, CFG), draft.yaw, 0.0)
        np.testing.assert_array_equal(draft.goal_rgb, rgb)
        np.testing.assert_array_equal(draft.goal_depth, depth)
        full = _full_candidates(ctx, draft.start, draft.yaw, depth, draft.island)
        r, c = draft.goal_pixel
        np.testing.assert_array_equal(full[r * CFG.width + c], draft.goal_point)
        assert draft.difficulty.contains(draft.geodesic)
    assert kept >= 4, kept


# --------------------------------------------------------------------------- the full-view stream's bytes

#: SHA-256 over the first 6 attempts' drafts (see _draft_digest) in procedural-v2:1:0 of shard 0 of each
#: shipped spec's (seed, split) and of each shipped benchmark's seed, computed before the lazy stream existed
DRAFT_DIGESTS = {
    ("spec", 0, "train"): "b674d712c2fb1618e27824c12c9648cdbf2dd833501ce4cec9d5f382e117c6ef",
    ("spec", 0, "val"): "8e416d87b20f49ca461b62871fabaa288728d5d616085b06f1fbfa4408d36088",
    ("spec", 6, "train"): "3743b3fa601f71e4ae3fb8b67437469cbaacbd0331dd7db6e63e9f461eadf5ff",
    ("spec", 6, "val"): "db8ffb40453a1b18edaeba53f90b1540e5d12aec9938da238ceaecfd406c7e6b",
    ("spec", 13, "train"): "b1d908b0d100d4b7781f8f6cff3792d0450bae2f6f3efd96ba26f6ad967f0a19",
    ("spec", 13, "val"): "a7d8bab7d293661ba7716e8d31ce5f6e80fc0c3919cd9a7a9d56d90a97dd43c0",
    ("spec", 13, "test"): "c36463bf466475b3e20df5016b52d6595158c9a4263d58f65762fbfa4efc51a3",
    ("bench", 0): "1bfefc6c70720c53e9c6fdc2a9c21d1d8f578fc4046c923087ed740d63963be2",
    ("bench", 6): "0e4124b4cedcde41a55059174e8395679d4a35f4248b6e534d7e9dbb4d8abb61",
    ("bench", 13): "d60b93828e897ecd38d88a90625b1203e36ecd942d8fccd2045bc9c57e13f9a9",
}
#: a 3-episode dataset (procedural:1:7, 60 x 80, 8 steps, seed 13) with the full-view stream, before it
DATASET_DIGESTS = {"shards/train-00000.mcap": "90b826bd6cce5106f7a409b2457b59b3c0b903f3dc96ccdbd391887f3f60dca1"}
#: SHA-256 of its manifest's episode rows (canonical JSON), the same inline (format 2, as then) or in
#: episodes.parquet (format 3, which moved the index only)
EPISODE_ROWS_SHA256 = "c06bd9041b8cec8c3d39c847b6a7a45bf4f938c36f4591d6339be7f9e1f47d9a"
#: make_benchmark(procedural:1:100003, 3 episodes, seed 5) with the full-view stream, before it
BENCH_SHA256 = "8ba423a012431516fcdac2ba8890622f5a85ac3bbe2f7f669c8b11e6dfb5410c"


def _draft_digest(ctx, rngs) -> str:
    h = hashlib.sha256()
    for rng in rngs:
        d, why = draft_episode(ctx, rng, list(Difficulty), lazy_field=True, stream="full-view")
        if d is None:
            h.update(why.value.encode())
            continue
        for a in (np.asarray(d.start, np.float64), np.float64(d.yaw), np.asarray(d.goal_pixel, np.int64),
                  np.asarray(d.goal_point, np.float64), np.asarray(d.nav_goal, np.float64), np.float64(d.geodesic)):
            h.update(a.tobytes())
        h.update(d.difficulty.value.encode())
        h.update(d.goal_rgb.tobytes())
        h.update(d.goal_depth.tobytes())
    return h.hexdigest()


def _shipped(kind: str) -> list[dict]:
    return [json.loads(p.read_text()) for p in sorted((REPO / "manifests" / kind).glob("*.json"))]


def test_every_shipped_spec_pins_the_full_view_stream_and_records_it_as_before():
    """Each split of each shipped spec runs with --sampler-stream full-view, whose settings record
    no stream (the plan and manifest keep pixnav-gen/0.2.0's keys)."""
    from pixnav_data.cli_parser import build_parser
    from pixnav_data.dataset_spec import generate_argv, load_dataset_spec
    from pixnav_data.planning import GenSettings

    specs = sorted((REPO / "manifests" / "datasets").glob("*.json"))
    assert len(specs) >= 5
    for path in specs:
        for split in load_dataset_spec(path).splits:
            argv = generate_argv(split, "/scenes")
            args = build_parser().parse_args(["generate", *argv, "--out", "x"])
            assert args.sampler_stream == "full-view", (path.name, split["split"])
            s = GenSettings(episodes=1, sampler_stream=args.sampler_stream)
            assert "sampler_stream" not in s.to_dict() and GenSettings.from_dict(s.to_dict()) == s
    assert GenSettings(episodes=1).sampler_stream is SamplerStream.LAZY  # a new dataset's default
    assert GenSettings(episodes=1).to_dict()["sampler_stream"] == "lazy"


def test_the_full_view_stream_draws_the_shipped_specs_and_benchmarks_drafts_as_before():
    from pixnav_bench.episode_sets import attempt_rng as bench_rng
    from pixnav_data.generate import attempt_rng

    keys = {("spec", {**doc.get("defaults", {}), **sp}.get("seed", 0), sp["split"])
            for doc in _shipped("datasets") for sp in doc["splits"]}
    keys |= {("bench", doc["sampler"]["seed"]) for doc in _shipped("benchmarks")}
    assert keys == set(DRAFT_DIGESTS)
    ref = resolve_scenes(["procedural-v2:1:0"])[0]
    ctx = SceneContext.build(load_scene(ref), CFG, n_threads=1)
    for key in sorted(keys, key=str):
        if key[0] == "spec":
            rngs = (attempt_rng(key[1], key[2], 0, a) for a in range(6))
        else:
            rngs = (bench_rng(key[1], ref.id, a) for a in range(6))
        assert _draft_digest(ctx, rngs) == DRAFT_DIGESTS[key], key


def test_the_full_view_stream_writes_a_dataset_and_a_benchmark_as_before(tmp_path):
    from pixnav_bench.episode_sets import load_benchmark, make_benchmark, write_benchmark
    from pixnav_data import generate as gen
    from pixnav_data.manifest import load_manifest

    # the shipped specs pin the stream, the plan and the codec of their bytes
    assert all({"sampler_stream": "full-view", "plan_version": 1, "rgb_codec": "png"}.items() <= doc["defaults"].items()
               for doc in _shipped("datasets"))
    out = tmp_path / "d"
    gen.generate(out, resolve_scenes(["procedural:1:7"]),
                 gen.GenSettings(episodes=3, episodes_per_shard=3, seed=13, sampler_stream="full-view", plan_version=1,
                                 rgb_codec="png"),
                 CFG.replace(height=60, width=80, max_steps=8), workers=1, progress=False)
    got = {str(p.relative_to(out)): hashlib.sha256(p.read_bytes()).hexdigest() for p in out.rglob("*.mcap")}
    assert got == DATASET_DIGESTS
    rows = json.dumps(load_manifest(out)["episodes"], sort_keys=True).encode()
    assert hashlib.sha256(rows).hexdigest() == EPISODE_ROWS_SHA256
    b = make_benchmark(resolve_scenes(["procedural:1:100003"]), CFG, 3, 5, bench_id="tiny", stream="full-view")
    assert b.sha256 == BENCH_SHA256 and b.generator_version == "pixnav-gen/0.2.0"
    lazy = make_benchmark(resolve_scenes(["procedural:1:100003"]), CFG, 3, 5, bench_id="tiny")
    assert (lazy.sampler["sampler_stream"], lazy.generator_version, lazy.sampler_stream) == \
        ("lazy", "pixnav-gen/0.3.0", SamplerStream.LAZY)
    back = load_benchmark(write_benchmark(tmp_path / "lazy.json", lazy))
    assert (back.sampler_stream, back.generator_version, back.sha256) == (SamplerStream.LAZY, "pixnav-gen/0.3.0", lazy.sha256)
    assert {load_benchmark(doc["id"]).sampler_stream for doc in _shipped("benchmarks")} == {SamplerStream.FULL_VIEW}


def test_a_spec_with_an_unknown_stream_names_the_field(tmp_path):
    from pixnav_data.dataset_spec import load_dataset_spec
    from pixnav_data.errors import SpecError

    p = tmp_path / "s.json"
    p.write_text(json.dumps({"format": "pixnav-dataset-spec/1", "id": "s", "defaults": {"sampler_stream": "fast"},
                             "splits": [{"split": "train", "episodes": 1, "scenes": ["procedural:1:0"]}]}))
    with pytest.raises(SpecError, match=r"defaults\.sampler_stream: expected full-view or lazy, got \"fast\""):
        load_dataset_spec(p)


def test_resuming_a_full_view_run_without_its_stream_says_which_to_add(tmp_path):
    """A plan that names no stream (a run from before the choice, or --sampler-stream full-view)
    resumed with the new default stops and names the option that continues it."""
    from pixnav_data import generate as gen
    from pixnav_data.errors import GenerationError
    from pixnav_data.planning import GenSettings
    from pixnav_data.sim.scenes import SceneRef

    refs = [SceneRef(id="procedural:1:3", kind="procedural", path=None, seed=3, up="y", content_hash="ab" * 32)]
    probes = {"procedural:1:3": {"capacity": {"easy": 0.5, "medium": 0.2, "hard": 0.05}}}
    old = gen.GenSettings(episodes=6, episodes_per_shard=3, sampler_stream="full-view")
    saved = tmp_path / "plan.json"
    saved.write_text(gen.make_plan(old, CFG, refs, probes).to_json())
    assert "sampler_stream" not in json.loads(saved.read_text())["settings"]
    assert GenSettings.from_dict(gen.plan_split(None, refs, old, CFG, saved=saved).settings) == old
    with pytest.raises(GenerationError, match=r"--resume with other settings .* add --sampler-stream full-view\)$"):
        gen.plan_split(None, refs, gen.GenSettings(episodes=6, episodes_per_shard=3), CFG, saved=saved)
