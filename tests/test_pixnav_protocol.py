"""PixNav's evaluation protocol beside ours (issue 25): the ``pixnav`` sampler held to PixNav's rule
written out here from ``evaluate_policy.py`` (two-sample KS on the drawn pixels' depth and height and
on l), Habitat's snap extents, the ``pixnav`` success rule on hand-built ends, and the authors' mask."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import ks_2samp

from pixnav_bench.authors_mask import authors_mask, goal_pixel_of_mask
from pixnav_bench.errors import BenchConfigError, MetricError
from pixnav_bench.metrics import episode_metrics, episode_record
from pixnav_bench.results import new_result, validate_result
from pixnav_bench.rollout_settings import RolloutSettings
from pixnav_bench.success_rules import euclid_to_goal
from pixnav_data.episodes import goal_mask
from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.habitat_snap import habitat_snap
from pixnav_data.sim.navmesh import NavMesh
from pixnav_data.sim.procgen.primitives import MeshBuilder

CFG = SimConfig()
SCENE = "pal_home.glb"
#: episodes per depth band on each side of the KS comparison
PER_BAND = 40


# ------------------------------------------------------------ Habitat's snap


@pytest.fixture(scope="module")
def two_floors():
    """Two separate 4 x 4 m floor slabs (two islands), 8 m apart along x."""
    b = MeshBuilder()
    b.add_box((-2.0, -0.1, -2.0), (2.0, 0.0, 2.0))
    b.add_box((8.0, -0.1, -2.0), (12.0, 0.0, 2.0))
    return NavMesh.build(b.build(id="two-floors"), CFG)


def _edge_x(nm: NavMesh, island: int) -> float:
    """The largest x of the walkable cells of an island (their squares' far side)."""
    n = np.flatnonzero(nm.island == island)
    return float(nm.x0 + (nm.ix[n].max() + 1) * nm.cell_size)


def test_habitat_snap_reaches_2_m_horizontally_and_4_m_vertically(two_floors):
    nm = two_floors
    island = nm.island_of(np.zeros(3))
    edge = _edge_x(nm, island)
    near = habitat_snap(nm, np.array([edge + 1.5, 0.0, 0.0]), CFG.max_climb)
    assert near is not None
    point, node = near
    assert point[0] == pytest.approx(edge, abs=1e-4) and point[2] == pytest.approx(0.0, abs=nm.cell_size)
    assert nm.island[node] == island and nm.node_of(point) == node
    assert habitat_snap(nm, np.array([edge + 2.5, 0.0, 0.0]), CFG.max_climb) is None  # 2.5 m: outside the box
    # above the floor: the vertical half-extent is 4 m
    above = habitat_snap(nm, np.array([0.3, 3.5, 0.2]), CFG.max_climb)
    assert above is not None and np.allclose(above[0], [0.3, 0.0, 0.2], atol=1e-6)
    assert habitat_snap(nm, np.array([0.3, 4.5, 0.2]), CFG.max_climb) is None


def test_habitat_snap_takes_any_island(two_floors):
    nm = two_floors
    home = nm.island_of(np.zeros(3))
    other = nm.island_of(np.array([10.0, 0.0, 0.0]))
    assert other >= 0 and other != home
    # 1.5 m short of the far slab's edge and 4+ m from the home slab's: only the far slab is in the box
    left = float(nm.x0 + nm.ix[np.flatnonzero(nm.island == other)].min() * nm.cell_size)
    got = habitat_snap(nm, np.array([left - 1.5, 0.0, 0.0]), CFG.max_climb)
    assert got is not None and nm.island[got[1]] == other


# ------------------------------------------------------------ the pixnav sampler against PixNav's rule


def _reference_snap(nm: NavMesh, p: np.ndarray) -> tuple[np.ndarray, int] | None:
    """Detour's findNearestPoly with polyPickExt {2, 4, 2}, over every cell of the navmesh."""
    c = nm.cell_size
    lo_x, lo_z = nm.x0 + nm.ix * c, nm.z0 + nm.iz * c
    h = nm.h.astype(np.float64)
    box = (lo_x + c >= p[0] - 2) & (lo_x <= p[0] + 2) & (lo_z + c >= p[2] - 2) & (lo_z <= p[2] + 2) & \
          (np.abs(h - p[1]) <= 4)
    idx = np.flatnonzero(box)
    if len(idx) == 0:
        return None
    best, best_d, best_q = -1, math.inf, None
    for n in idx:
        qx = min(max(p[0], lo_x[n]), lo_x[n] + c)
        qz = min(max(p[2], lo_z[n]), lo_z[n] + c)
        if qx == p[0] and qz == p[2]:
            d = max(abs(p[1] - h[n]) - CFG.max_climb, 0.0) ** 2
        else:
            d = (qx - p[0]) ** 2 + (h[n] - p[1]) ** 2 + (qz - p[2]) ** 2
        if d < best_d:
            best, best_d, best_q = int(n), d, np.array([qx, h[n], qz])
    eps = 1e-6 * c  # strictly inside the cell, as the sampler's point
    best_q[0] = min(max(best_q[0], lo_x[best] + eps), lo_x[best] + c - eps)
    best_q[2] = min(max(best_q[2], lo_z[best] + eps), lo_z[best] + c - eps)
    return best_q, best


def _pixnav_reference(sim, rng, band_lo, band_hi):
    """evaluate_policy.py's random_pixel_goal and skips, on our simulator: (depth, height, l) or None."""
    from pixnav_data.sim import camera
    from pixnav_data.sim.config import Action

    nm = sim.navmesh
    robot = sim.sample_start(rng)
    yaw = float(rng.uniform(-math.pi, math.pi))
    eye = robot + np.array([0.0, CFG.camera_height, 0.0])
    _, depth = sim.renderer.render_one(eye, yaw, 0.0)
    zs, xs = np.nonzero(depth > -1)  # every pixel, as get_pointcloud_from_depth
    d = depth[zs, xs].astype(np.float64)
    pts = camera.unproject(np.stack([zs + 0.5, xs + 0.5], 1), d, eye, yaw, 0.0, CFG.height, CFG.width, CFG.hfov)
    cond = np.where((pts[:, 1] < robot[1] + 1.0) & (pts[:, 1] > robot[1] - 0.2) & (d > band_lo) & (d < band_hi))[0]
    if cond.shape[0] == 0:
        return None
    i = rng.choice(cond)
    target = pts[i].copy()
    height = target[1] - robot[1]
    target[1] = robot[1]
    snap = _reference_snap(nm, target)
    if snap is None or nm.island[snap[1]] != nm.island_of(robot):
        return None
    l = nm.geodesic(robot, snap[0])
    in_bin = l < 3.0 or 3.0 < l < 5.0 or 5.0 < l < 8.0
    if not (math.isfinite(l) and in_bin):
        return None
    sim.reset(robot, yaw)
    if sim.oracle_action(snap[0], max_distance=l + 3.0) == Action.STOP:
        return None
    return float(d[i]), float(height), float(l)


@pytest.fixture(scope="module")
def scene_sim(scenes_dir):
    from pixnav_data.sim.scenes import load_mesh
    from pixnav_data.sim.simulator import Simulator

    return Simulator(load_mesh(scenes_dir / SCENE), CFG)


def test_band_pixels_and_snap_are_pixnav_rule_view_by_view(scene_sim):
    """The KS test below has little power against small shifts (floor pixels share depths row by row);
    this holds the sampler's candidate pixels and snap to the rule written out, exactly, on the same views."""
    from pixnav_bench.pixnav_sampler import DEPTH_BANDS, band_pixels
    from pixnav_data.episodes import SceneContext
    from pixnav_data.sim import camera

    ctx, nm = SceneContext(scene_sim), scene_sim.navmesh
    rng = np.random.default_rng(7)
    for _ in range(12):
        start = scene_sim.sample_start(rng)
        yaw = float(rng.uniform(-math.pi, math.pi))
        eye = start + np.array([0.0, CFG.camera_height, 0.0])
        _, depth = scene_sim.renderer.render_one(eye, yaw, 0.0)
        zs, xs = np.nonzero(depth > -1)
        d = depth[zs, xs].astype(np.float64)
        pts = camera.unproject(np.stack([zs + 0.5, xs + 0.5], 1), d, eye, yaw, 0.0, CFG.height, CFG.width, CFG.hfov)
        for band, (lo, hi) in DEPTH_BANDS.items():
            want = (pts[:, 1] < start[1] + 1.0) & (pts[:, 1] > start[1] - 0.2) & (d > lo) & (d < hi)
            rows, cols, got_pts = band_pixels(ctx, start, yaw, depth, band)
            assert set(zip(rows.tolist(), cols.tolist())) == set(zip(zs[want].tolist(), xs[want].tolist())), band
            assert np.allclose(got_pts, pts[want], atol=1e-9)
            for k in rng.choice(len(rows), size=min(3, len(rows)), replace=False):
                g = got_pts[k].copy()
                g[1] = start[1]
                a, b = habitat_snap(nm, g, CFG.max_climb), _reference_snap(nm, g)
                assert (a is None) == (b is None)
                if a is not None:
                    assert a[1] == b[1] and np.allclose(a[0], b[0], atol=1e-9)


@pytest.fixture(scope="module")
def sampled(scenes_dir):
    from pixnav_bench.pixnav_sampler import make_pixnav_benchmark
    from pixnav_data.sim.scenes import resolve_scenes

    refs = resolve_scenes([str(scenes_dir / SCENE)], up="y", allow_untextured=False, root=None)
    return make_pixnav_benchmark(refs, CFG, 3 * PER_BAND, 3, bench_id="pixnav-test", twins=True)


def test_pixnav_sampler_matches_pixnav_rule_written_out(scene_sim, sampled):
    from pixnav_data.sim import camera

    sim = scene_sim
    rng = np.random.default_rng(12345)
    ref = []
    for lo, hi in ((1.0, 3.0), (3.0, 5.0), (5.0, 8.0)):
        got = 0
        while got < PER_BAND:
            x = _pixnav_reference(sim, rng, lo, hi)
            if x is not None:
                ref.append(x)
                got += 1
    ref = np.array(ref)  # (3 PER_BAND, 3): depth, height, l
    ours = []
    for e in sampled.episodes:
        start, gp = np.asarray(e.start_position), np.asarray(e.goal_point)
        _, z = camera.project(gp[None], start + [0, CFG.camera_height, 0], e.start_yaw, 0.0, CFG.height, CFG.width,
                              CFG.hfov)
        ours.append((float(z[0]), gp[1] - start[1], e.l))
    ours = np.array(ours)
    assert len(ours) == len(ref)
    for j, what in enumerate(("camera depth", "height above the base", "l")):
        p = ks_2samp(ours[:, j], ref[:, j]).pvalue
        assert p > 0.01, (what, p)
    # the drawn pixels obey the bands, and the bins are PixNav's (easy includes l < 1 m)
    assert ((ours[:, 0] > 1.0) & (ours[:, 0] < 8.0)).all()
    assert ((ours[:, 1] > -0.2) & (ours[:, 1] < 1.0)).all()
    for e in sampled.episodes:
        assert e.difficulty == ("easy" if e.l < 3 else "medium" if 3 < e.l < 5 else "hard")


def test_pixnav_benchmark_file_records_its_sampler_and_skips(sampled, tmp_path):
    from pixnav_bench.episode_sets import load_benchmark, write_benchmark

    s = sampled.sampler
    assert s["name"] == s["binning"] == "pixnav"
    assert set(s["skipped"]) == {"no_pixel", "unreachable", "stop_first", "outside_bins"}
    assert s["attempts"] == len(sampled.episodes) + sum(s["skipped"].values())
    assert sum(sum(b.values()) for b in s["drawn"].values()) == len(sampled.episodes)
    assert all(sum(s["drawn"][b].values()) == PER_BAND for b in ("easy", "medium", "hard"))
    back = load_benchmark(write_benchmark(tmp_path / "b.json", sampled))
    assert [e.to_dict() for e in back.episodes] == [e.to_dict() for e in sampled.episodes]
    # the nav goal is Habitat's snap of the goal point at the robot's height, on the start's floor
    for e in back.episodes:
        assert e.nav_goal[1] == pytest.approx(e.start_position[1], abs=0.3)


def test_pixnav_twins_are_pixnav_candidates_of_the_same_view(scene_sim, sampled):
    from pixnav_bench.benchmark_format import TWIN_MIN_SEPARATION, masks_overlap
    from pixnav_data.sim import camera

    nm = scene_sim.navmesh
    twinned = [e for e in sampled.episodes if e.twin is not None]
    assert len(twinned) >= len(sampled.episodes) // 4
    for e in twinned:
        t, start = e.twin, np.asarray(e.start_position)
        assert t.difficulty == e.difficulty and not masks_overlap(t.goal_pixel, e.goal_pixel)
        eye = start + [0, CFG.camera_height, 0]
        z = [camera.project(np.asarray(g)[None], eye, e.start_yaw, 0.0, CFG.height, CFG.width, CFG.hfov)[1][0]
             for g in (e.goal_point, t.goal_point)]
        bands = [next(b for b, (lo, hi) in ((0, (1, 3)), (1, (3, 5)), (2, (5, 8))) if lo < v < hi) for v in z]
        assert bands[0] == bands[1]  # the same depth band as its episode
        assert -0.2 < t.goal_point[1] - start[1] < 1.0
        assert t.l == pytest.approx(nm.geodesic(start, np.asarray(t.nav_goal)), abs=1e-9)
        assert t.separation >= TWIN_MIN_SEPARATION


# ------------------------------------------------------------ the pixnav success rule


def test_pixnav_success_rule_on_hand_built_ends():
    start, goal_point = np.array([0.0, 0.1, 0.0]), np.array([2.0, 0.7, 0.0])  # goal on a table 0.6 m up
    l = 2.5

    def rule(end, p, d_T):
        e = euclid_to_goal(end, goal_point, start)
        return e, episode_metrics(l, p, d_T, False, 1.0, rule="pixnav", dtg_euclid=e)

    e, m = rule([1.2, 0.1, 0.0], 1.2, 1.5)  # 0.8 m short, behind a corner (geodesic 1.5 m)
    assert e == pytest.approx(0.8) and m["success"] and m["spl"] == 1.0  # p < l: PixNav's SPL clips at 1
    assert not episode_metrics(l, 1.2, 1.5, False, 1.0)["success"]  # ours: d_T > 1 m
    e, m = rule([1.0, 0.1, 0.0], 1.0, 0.9)  # exactly 1 m: PixNav's test is strict
    assert e == pytest.approx(1.0) and not m["success"] and m["spl"] == 0.0
    assert episode_metrics(l, 1.0, 0.9, False, 1.0)["success"]  # ours: d_T <= 1 m
    e, m = rule([2.0, 0.1, 0.5], 4.0, 0.5)
    assert m["success"] and m["spl"] == pytest.approx(2.5 / (4.0 + 1e-6))
    assert episode_metrics(l, 4.0, 0.5, False, 1.0)["spl"] == pytest.approx(2.5 / 4.0)
    _, m = rule([0.0, 0.1, 0.0], 0.0, 2.5)  # never moved, 2 m away: fails
    assert not m["success"] and m["spl"] == 0.0
    with pytest.raises(MetricError, match="dtg_euclid"):
        episode_metrics(l, 1.0, 1.0, False, 1.0, rule="pixnav")
    with pytest.raises(BenchConfigError, match="require-stop"):
        RolloutSettings(success_rule="pixnav", require_stop=True)


def test_pixnav_rule_is_recomputed_from_stored_records():
    rec = [episode_record("a", 2.5, 1.2, 1.5, False, 5, [0.01] * 5, rule="pixnav", dtg_euclid=0.8),
           episode_record("b", 2.5, 4.0, 0.5, True, 9, [0.01] * 9, rule="pixnav", dtg_euclid=1.2)]
    assert [r["success"] for r in rec] == [True, False]
    settings = {"success_distance": 1.0, "require_stop": False, "success_rule": "pixnav"}
    result = new_result("forward", "b", "0" * 64, settings, rec)
    validate_result(result)
    from pixnav_bench.metrics import success_rates_by_rule

    rates = success_rates_by_rule(rec, 1.0)
    assert rates["sr_pixnav"] == 0.5 and rates["sr_any"] == 0.5  # "b" is within 1 m geodesically, not Euclidean
    old = [{k: v for k, v in r.items() if k != "dtg_euclid"} for r in rec]  # a record made before the field
    assert success_rates_by_rule(old, 1.0)["sr_pixnav"] is None
    bad = {**result, "settings": {**settings, "success_rule": "toolkit"}}
    with pytest.raises(Exception, match="recomputed"):
        validate_result(bad)


# ------------------------------------------------------------ the authors' mask


@pytest.mark.parametrize("r,c", [(60, 80), (0, 0), (2, 158), (119, 3), (37, 101)])
def test_authors_mask_is_their_10x10_window_at_480x640(r, c):
    import cv2

    ours = goal_mask(r, c, 120, 160)
    assert goal_pixel_of_mask(ours) == (r, c)
    got = authors_mask(ours, (224, 224))
    # evaluate_policy.py lines 53-58 at the sensor pixel of our pixel's centre, then policy_agent.py's resize
    target_z, target_x = 4 * r + 2, 4 * c + 2
    m = np.zeros((480, 640), np.uint8)
    m[max(target_z - 5, 0):min(target_z + 5, 480), max(target_x - 5, 0):min(target_x + 5, 640)] = 255
    want = cv2.resize(m, (224, 224)).astype(np.float32) / 255.0
    assert np.array_equal(got, want)
    if 2 <= r <= 117 and 2 <= c <= 157:  # not clipped: 100 of the sensor's 480 x 640 pixels
        assert m.sum() == 100 * 255
        before = cv2.resize(ours * 255, (224, 224)).astype(np.float32) / 255.0  # our 8 x 8, resized the same way
        assert 0.07 < got.sum() / before.sum() < 0.13  # about a tenth (100 / 307200 against 64 / 19200)


def test_authors_mask_refuses_a_mask_that_is_not_a_goal_window():
    m = np.zeros((120, 160), np.uint8)
    m[10:20, 10:20] = 1
    with pytest.raises(BenchConfigError, match="8 x 8"):
        goal_pixel_of_mask(m)
    assert authors_mask(np.zeros((120, 160), np.uint8), (224, 224)).sum() == 0


# ------------------------------------------------------------ the shipped test-v2-pixnav


def test_test_v2_pixnav_is_test_v2s_scenes_by_pixnav_rule_and_replays():
    """manifests/benchmarks/test-v2-pixnav.json: test-v2's eight scenes (same ids and hashes), 600
    episodes by PixNav's rule with its skips recorded, and its episodes still hold against the simulator."""
    from pixnav_bench.episode_sets import check_episode, load_benchmark, resolve_refs
    from pixnav_bench.pixnav_bins import pixnav_difficulty
    from pixnav_data.episodes import SceneContext
    from pixnav_data.sim.scenes import load_scene

    ours, theirs = load_benchmark("test-v2-pixnav"), load_benchmark("test-v2")
    assert ours.scenes == theirs.scenes and ours.sampler["specs"] == theirs.sampler["specs"]
    assert len(ours.episodes) == 600 and ours.sampler["name"] == "pixnav"
    assert all(sum(b.values()) == 200 for b in ours.sampler["drawn"].values())  # 200 a depth band
    assert ours.sampler["attempts"] == 600 + sum(ours.sampler["skipped"].values())
    assert all(pixnav_difficulty(e.l) == e.difficulty for e in ours.episodes)
    assert sum(e.twin is not None for e in ours.episodes) == sum(ours.sampler["twins"]["made"].values()) > 0
    first = ours.episodes[0].scene
    ctx = SceneContext.build(load_scene(resolve_refs(ours, None)[first]), ours.sim_config)
    for e in [e for e in ours.episodes if e.scene == first][:8]:
        check_episode(ctx, e, ours.source)
        if e.twin is not None:
            check_episode(ctx, e.twin_episode(), ours.source)
