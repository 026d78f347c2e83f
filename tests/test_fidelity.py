"""Dataset fidelity (DESIGN §4): geometric goal visibility, the plain-rule goal draw
held to a direct implementation of PixNav's rule, and version-1 datasets still read."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.stats import chisquare, ks_2samp

from pixnav_data.sim import camera
from pixnav_data.sim.config import Difficulty, SimConfig
from pixnav_data.episodes import (SceneContext, bin_mask, draft_episode, draw_candidate, eye_of, sample_view,
                                  track_goal)
from pixnav_data.sim.procgen.primitives import box_room, room_with_wall
from pixnav_data.sim.procgen.v1 import generate_apartment

CFG = SimConfig()
FIXTURE = Path(__file__).parent / "fixtures" / "v1-dataset"


def _in_image(points, pos, yaw):
    rc, z = camera.project(points, eye_of(pos, CFG), yaw, 0.0, CFG.height, CFG.width, CFG.hfov)
    return (z > 0) & (rc[:, 0] >= 0) & (rc[:, 0] < CFG.height) & (rc[:, 1] >= 0) & (rc[:, 1] < CFG.width)


def _labels(ctx, points, pos, yaw):
    """track_goal's visibility of each point from one pose."""
    return np.array([track_goal(ctx, p, pos[None], np.array([yaw]), np.array([0.0]))[1][0] for p in points])


def test_open_floor_goals_in_the_image_are_visible_at_every_distance():
    """The old depth test labelled 33 % of these hidden at 4 m and 92 % at 8 m (grazing floor)."""
    ctx = SceneContext.build(box_room(20.0, 20.0), CFG, n_threads=1)
    pos, yaw = np.array([0.0, 0.0, 9.0]), 0.0  # facing -z down the room
    d = np.linspace(1.0, 8.0, 57)
    x = np.linspace(-3.0, 3.0, 13)
    pts = np.array([[xi, 0.0, 9.0 - di] for di in d for xi in x])
    inside = _in_image(pts, pos, yaw)
    assert inside.sum() > 300 and np.hypot(pts[inside, 0], pts[inside, 2] - 9.0).max() > 7.9
    vis = _labels(ctx, pts[inside], pos, yaw)
    assert vis.all(), pts[inside][~vis][:5]
    assert not _labels(ctx, pts[~inside][:20], pos, yaw).any()  # below the image: never visible


def test_goals_behind_a_wall_are_hidden():
    ctx = SceneContext.build(room_with_wall(0.0), CFG, n_threads=1)
    pos, yaw = np.array([0.0, 0.0, 1.5]), 0.0
    pts = np.array([[x, 0.0, -1.2] for x in np.linspace(-2.0, 2.0, 21)])
    inside = _in_image(pts, pos, yaw)
    assert inside.sum() >= 10
    assert not _labels(ctx, pts[inside], pos, yaw).any()


def test_goals_half_behind_a_door_frame_follow_the_ray():
    """Doorway x in [-0.5, 0.5] in a 0.1 m wall at z = 0; from (0, 0.88, 1.5) a floor point
    (x, 0, -1.5) is seen through it exactly when the ray clears both faces of the wall."""
    ctx = SceneContext.build(room_with_wall(1.0), CFG, n_threads=1)
    pos, yaw = np.array([0.0, 0.0, 1.5]), 0.0
    xs = np.array([x for x in np.linspace(-1.6, 1.6, 65) if abs(abs(x) - 0.5 / (1.55 / 3.0)) > 0.05])
    pts = np.stack([xs, np.zeros_like(xs), np.full_like(xs, -1.5)], axis=1)
    inside = _in_image(pts, pos, yaw)
    assert inside.all()
    expected = np.abs(xs) * (1.55 / 3.0) < 0.5  # the far face of the wall is the tighter one
    assert 0 < expected.sum() < len(xs)
    np.testing.assert_array_equal(_labels(ctx, pts, pos, yaw), expected)


# --------------------------------------------------------------------------- the goal draw

#: low resolution and a coarse navmesh keep ~20k draws affordable; the rule does not depend on either
LOW = CFG.replace(height=30, width=40, cell_size=0.1)
#: draws per bin and sampler: at 1,000 the old bin-first rule (a bin among those the view offers,
#: then a candidate of it), put back in draft_episode, fails every bin (KS p 1e-5 on easy's l, 2e-3
#: on medium's, 5e-22 on hard's share; 0.01 is the bar)
N_PER_BIN = 1000


def _fraction(view, d: Difficulty) -> float:
    return float(bin_mask(d, view.l).sum()) / len(view.l)


@pytest.fixture(scope="module")
def draws():
    """Per bin, for the quota-filling sampler and for PixNav's rule written out: l and the
    drawn view's share of candidates in the bin, N_PER_BIN of each. Two rooms joined by a
    1.5 m doorway: occlusion, and all three bins (hard about 10 % of draws)."""
    ctx = SceneContext.build(room_with_wall(1.5, width=12.0, depth=10.0), LOW, n_threads=1)
    got = {d: ([], []) for d in Difficulty}
    ref = {d: ([], []) for d in Difficulty}
    rng = np.random.default_rng(0)
    while wanted := [d for d in Difficulty if len(got[d][0]) < N_PER_BIN]:
        draft, _ = draft_episode(ctx, rng, wanted)  # as a shard fills its quotas: only bins still short
        if draft is None:
            continue
        view, _ = _view_at(ctx, draft)
        got[draft.difficulty][0].append(draft.geodesic)
        got[draft.difficulty][1].append(_fraction(view, draft.difficulty))
    rng = np.random.default_rng(1)
    while wanted := [d for d in Difficulty if len(ref[d][0]) < N_PER_BIN]:
        # PixNav's rule as written: a random view, one uniform candidate, kept when in a bin asked for
        view, _ = sample_view(ctx, rng, 8.0)
        if view is None:
            continue
        k = int(rng.integers(len(view.l)))
        d = Difficulty.of(float(view.l[k]))
        if d in wanted:
            ref[d][0].append(float(view.l[k]))
            ref[d][1].append(_fraction(view, d))
    return got, ref


def _view_at(ctx, draft):
    """The drafted view's candidates and their l, as the plain rule's reference sees them."""
    from pixnav_data.episodes import View, goal_candidates

    pixels, points, goals = goal_candidates(ctx, draft.start, draft.yaw, draft.goal_depth, draft.island)
    field = ctx.navmesh.distance_field(draft.start, max_distance=8.0 + ctx.cfg.cell_size)
    l = np.asarray(field.distances(goals), dtype=np.float64)
    return View(draft.start, draft.yaw, draft.island, draft.goal_rgb, draft.goal_depth, pixels, points, goals, l), None


@pytest.mark.parametrize("d", list(Difficulty), ids=lambda d: d.value)
def test_quota_draws_follow_the_plain_rule(draws, d):
    got, ref = draws
    assert len(got[d][0]) >= N_PER_BIN and len(ref[d][0]) >= N_PER_BIN
    assert ks_2samp(got[d][0], ref[d][0]).pvalue > 0.01
    assert ks_2samp(got[d][1], ref[d][1]).pvalue > 0.01


def _candidates_by_hand(ctx, start, yaw, depth) -> dict[tuple[int, int], np.ndarray]:
    """Every candidate pixel of a start view by PixNav's rule written out, with its surface point:
    a pixel centre's point between floor - 0.2 m and floor + 1.0 m whose nearest walkable cell of
    the start's island (in 3-D) is at most 1 m from it horizontally."""
    cfg = ctx.cfg
    rows, cols = np.nonzero(depth > 0)
    rc = np.stack([rows + 0.5, cols + 0.5], axis=1)
    pts = camera.unproject(rc, depth[rows, cols].astype(np.float64), eye_of(start, cfg), yaw, 0.0,
                           cfg.height, cfg.width, cfg.hfov)
    band = np.flatnonzero((pts[:, 1] >= start[1] - 0.2) & (pts[:, 1] <= start[1] + 1.0))
    cells = ctx.navmesh.island_points(ctx.navmesh.island_of(start))
    _, near = cKDTree(cells).query(pts[band])
    ok = np.hypot(cells[near, 0] - pts[band, 0], cells[near, 2] - pts[band, 2]) <= 1.0
    return {(int(rows[k]), int(cols[k])): pts[k] for k in band[ok]}


#: draws of draw_candidate per view: about five per candidate (a view has some 630 at LOW)
N_DRAWS = 3000


@pytest.mark.parametrize("start, yaw", [((0.0, 0.0, 4.0), 0.0), ((-4.0, 0.0, 3.0), -0.6), ((3.0, 0.0, -4.0), 2.8)])
def test_draw_candidate_is_uniform_over_the_views_candidates(start, yaw):
    """The generator's draw (and so the benchmark sampler's) against the rule written out: each
    drawn pixel is a candidate with its own surface point, and the draws spread over the image rows
    (near floor at the bottom, far at the top) and columns as the candidates do. The first candidate
    in row-major order, or one biased by distance or side, fails a chi-square (p ~ 0)."""
    ctx = SceneContext.build(room_with_wall(1.5, width=12.0, depth=10.0), LOW, n_threads=1)
    start = ctx.navmesh.snap(np.asarray(start))
    island = ctx.navmesh.island_of(start)
    depth = ctx.renderer.cast_view(eye_of(start, LOW), yaw, 0.0).depth
    cands = _candidates_by_hand(ctx, start, yaw, depth)
    assert len(cands) > 100
    want = np.zeros((2, max(LOW.height, LOW.width)))  # candidates per image row and per column
    for r, c in cands:
        want[0, r] += 1
        want[1, c] += 1
    got = np.zeros_like(want)
    seen = set()
    for s in range(N_DRAWS):
        (r, c), point, nav = draw_candidate(ctx, start, yaw, depth, island, np.random.default_rng(s))
        assert (r, c) in cands, (r, c)
        np.testing.assert_allclose(point, cands[r, c], atol=1e-9)
        assert np.hypot(nav[0] - point[0], nav[2] - point[2]) <= 1.0
        got[0, r] += 1
        got[1, c] += 1
        seen.add((r, c))
    for axis, (g, w) in zip(("rows", "columns"), zip(got, want)):
        used = w > 0
        expected = w[used] / w.sum() * N_DRAWS
        p = chisquare(g[used], expected).pvalue
        assert p > 1e-3, (f"{axis}: chi-square p {p:.2g}, drawn {g[used].astype(int).tolist()} against "
                          f"{expected.round().astype(int).tolist()} expected")
    # about five draws per candidate: nearly every one is drawn
    assert len(seen) > 0.95 * len(cands), f"{len(seen)} of {len(cands)} candidates drawn"


def test_draft_is_deterministic_for_a_seed_and_matches_its_view():
    """Same seed, same draft; and each draft is its view's: the goal image is the start view
    re-rendered, the goal pixel a candidate of it (the rule written out) with that point, l the
    geodesic between start and navigable goal and the difficulty its bin."""
    ctx = SceneContext.build(generate_apartment(3), CFG, n_threads=1)
    a = [draft_episode(ctx, np.random.default_rng(s), list(Difficulty))[0] for s in range(20)]
    b = [draft_episode(ctx, np.random.default_rng(s), list(Difficulty))[0] for s in range(20)]
    drafts = [x for x in a if x is not None]
    assert [x is None for x in a] == [y is None for y in b]
    assert len(drafts) >= 10, len(drafts)  # 13 of the 20 seeds give one
    for x, y in zip(a, b):
        if x is not None:
            assert x.goal_pixel == y.goal_pixel and x.geodesic == y.geodesic and np.array_equal(x.start, y.start)
            assert x.yaw == y.yaw and np.array_equal(x.goal_rgb, y.goal_rgb)
    assert len({(tuple(x.start), x.goal_pixel) for x in drafts}) == len(drafts)  # seeds give other drafts
    for x in drafts:
        view = ctx.renderer.cast_view(eye_of(x.start, CFG), x.yaw, 0.0)
        assert np.array_equal(x.goal_depth, view.depth) and np.array_equal(x.goal_rgb, view.rgb())
        cands = _candidates_by_hand(ctx, x.start, x.yaw, view.depth)
        assert x.goal_pixel in cands, x.goal_pixel
        np.testing.assert_allclose(x.goal_point, cands[x.goal_pixel], atol=1e-9)
        assert x.geodesic == pytest.approx(ctx.navmesh.geodesic(x.start, x.nav_goal), abs=1e-6)
        assert x.geodesic >= np.hypot(*(x.nav_goal - x.start)[[0, 2]]) - 2 * CFG.cell_size
        assert x.difficulty is Difficulty.of(x.geodesic)


# --------------------------------------------------------------------------- format versions


def test_a_version_1_dataset_reads_with_one_warning(tmp_path, capfd):
    from pixnav_data import manifest as M
    from pixnav_data.dataset import PixNavDataset
    from pixnav_data.verify import verify_dataset

    root = tmp_path / "v1"
    shutil.copytree(FIXTURE, root)
    M._WARNED.clear()
    m = M.load_manifest(root)
    assert (m["format"], m["format_version"], m["generator_version"]) == ("pixnav-dataset", 1, "pixnav-gen/0.1.0")
    ds = PixNavDataset(root, "train")
    rec = ds.read_record(0)
    assert rec.num_steps >= 1 and ds[1]["obs_rgb"].shape[-2:] == (60, 80)
    assert verify_dataset(root) == []
    err = capfd.readouterr().err
    assert err.count("predate exact visibility") == 1, err


def test_a_new_dataset_has_the_new_labels_and_format_3(tmp_path, capfd):
    from pixnav_data import generate as gen
    from pixnav_data.manifest import LABELS, load_manifest
    from pixnav_data.sim.scenes import resolve_scenes

    out = tmp_path / "v2"
    gen.generate(out, resolve_scenes(["procedural:1:7"]), gen.GenSettings(episodes=2, episodes_per_shard=2,
                                                                          difficulties=("easy",)),
                 CFG.replace(height=60, width=80, max_steps=8), workers=1, progress=False)
    m = load_manifest(out)
    # format 3: the episode index in episodes.parquet (issue 29); labels of version 2 (exact masks, follower)
    assert (m["format"], m["format_version"], m["generator_version"]) == ("pixnav-dataset", 3, "pixnav-gen/0.3.0")
    assert (out / "episodes.parquet").is_file() and "episodes" not in json.loads((out / "manifest.json").read_text())
    assert m["splits"]["train"]["generation"]["sampler_stream"] == "lazy"  # the default stream, recorded
    assert m["config"]["labels"] == LABELS
    assert "predate" not in capfd.readouterr().err
    assert math.isfinite(m["episodes"][0]["geodesic"])
