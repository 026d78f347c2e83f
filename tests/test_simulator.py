"""``pixnav_data.sim.Simulator`` (DESIGN §6): the oracle driven through it reaches random
goals on every shared scene and a procedural one; ``step`` gives the frames the generator
records, bit for bit; ``render`` at a pose equals ``step``'s output there."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pixnav_data.episodes import SceneContext, draft_episode, record_episode
from pixnav_data.sim import Action, AgentState, Simulator
from pixnav_data.sim.config import Difficulty, SimConfig
from pixnav_data.sim.errors import ConfigError, NavmeshError
from pixnav_data.sim.procgen.v1 import generate_apartment

from conftest import SCENES_DIR, require

PAIRS = 100
#: the oracle's budget per pair (goals up to MAX_L away)
MAX_ACTIONS = 400
MIN_L, MAX_L = 1.5, 12.0
SHARED_GLBS = sorted(p.name for p in SCENES_DIR.glob("*.glb")) if SCENES_DIR.is_dir() else []


def oracle_pairs(sim: Simulator, n: int, seed: int) -> tuple[float, float]:
    """(success rate, mean SPL) of the SPF oracle driven through ``sim`` over n random
    start/goal pairs on one island (MIN_L <= l <= MAX_L), Habitat's success (stop within
    success_distance)."""
    rng = np.random.default_rng(seed)
    succ, spls = [], []
    while len(succ) < n:
        sim.reset(seed=rng)
        start = sim.agent_state.position
        goal = sim.sample_navigable_point(rng, island=sim.island_of(start))
        field = sim.navmesh.distance_field(goal, max_distance=MAX_L + 1.0)
        l = field.distance(start)
        if not (MIN_L <= l <= MAX_L):
            continue
        path = 0.0
        stopped = False
        for _ in range(MAX_ACTIONS):
            a = sim.oracle_action(goal, field=field)
            if a == Action.STOP:
                stopped = True
                break
            before = sim.agent_state.position
            sim.move(a)
            path += float(np.linalg.norm(sim.agent_state.position - before))
        d_T = sim.geodesic_distance(sim.agent_state.position, goal)
        ok = stopped and d_T <= sim.cfg.success_distance
        succ.append(ok)
        spls.append(float(ok) * l / max(l, path))
    return float(np.mean(succ)), float(np.mean(spls))


@pytest.mark.slow
def test_oracle_through_the_simulator_on_a_procedural_scene():
    sim = Simulator("procedural:1:5", n_threads=1)
    sr, spl = oracle_pairs(sim, PAIRS, seed=1)
    assert sr >= 0.98 and spl >= 0.95, (sr, spl)


@pytest.mark.slow
@pytest.mark.shared
@pytest.mark.parametrize("glb", SHARED_GLBS or ["aws_small_house_nodoors.glb"])
def test_oracle_through_the_simulator_on_each_shared_scene(glb):
    require((SCENES_DIR / glb).is_file(), f"{SCENES_DIR / glb}")
    sim = Simulator(SCENES_DIR / glb, n_threads=1, scenes_root=SCENES_DIR)
    sr, spl = oracle_pairs(sim, PAIRS, seed=2)
    assert sr >= 0.98 and spl >= 0.95, (glb, sr, spl)


def test_all_seven_shared_scenes_are_exercised():
    require(SCENES_DIR.is_dir(), f"{SCENES_DIR}")
    assert len(SHARED_GLBS) == 7, SHARED_GLBS


@pytest.fixture(scope="module")
def recorded():
    """An episode recorded by the generator on a procedural apartment, and its scene."""
    mesh = generate_apartment(3)
    cfg = SimConfig()
    ctx = SceneContext.build(mesh, cfg, n_threads=1)
    rng = np.random.default_rng(7)
    for _ in range(200):
        draft, _ = draft_episode(ctx, rng, [Difficulty.MEDIUM])
        if draft is not None:
            break
    rec = record_episode(ctx, draft, split="train", shard=0, index=0, attempt=0)
    assert len(rec.action) > 5
    return mesh, cfg, rec


def test_step_gives_the_generators_recorded_frames_bit_for_bit(recorded):
    mesh, cfg, rec = recorded
    sim = Simulator(mesh, cfg, n_threads=1)  # a fresh simulator: its own navmesh and renderer
    obs = sim.reset(rec.start_position, rec.start_yaw)
    assert not obs.collided
    frames, poses = [(obs.rgb, obs.depth)], [sim.agent_state]
    for a in rec.action[:-1]:  # the last recorded action is the oracle's stop
        obs = sim.step(int(a))
        frames.append((obs.rgb, obs.depth))
        poses.append(sim.agent_state)
    assert len(frames) == len(rec.rgb)
    for t, (rgb, depth) in enumerate(frames):
        assert rgb.dtype == np.uint8 and rgb.shape == (cfg.height, cfg.width, 3)
        assert depth.dtype == np.float32 and depth.shape == (cfg.height, cfg.width)
        assert np.array_equal(rgb, rec.rgb[t]), t
        assert np.array_equal(depth, rec.depth[t]), t
        assert np.array_equal(poses[t].position, rec.position[t]) and poses[t].yaw == rec.yaw[t], t


def test_render_at_a_pose_equals_step_there(recorded):
    mesh, cfg, rec = recorded
    sim = Simulator(mesh, cfg, n_threads=1)
    sim.reset(rec.start_position, rec.start_yaw)
    for a in (Action.MOVE_FORWARD, Action.TURN_LEFT, Action.LOOK_DOWN, Action.MOVE_FORWARD):
        obs = sim.step(a)
    s = sim.agent_state
    other = Simulator(mesh, cfg, n_threads=1)  # rendering is a function of the pose alone
    for r in (sim, other):
        rgb, depth = r.render(s.position, s.yaw, s.pitch)
        assert np.array_equal(rgb, obs.rgb) and np.array_equal(depth, obs.depth)
    rgb, depth = sim.render_states([s, s])
    assert np.array_equal(rgb[1], obs.rgb) and np.array_equal(depth[1], obs.depth)


def test_queries_and_validation(recorded):
    mesh, cfg, rec = recorded
    sim = Simulator(mesh, cfg, n_threads=1)
    with pytest.raises(ConfigError, match="reset"):
        sim.step(Action.MOVE_FORWARD)
    sim.reset(rec.start_position, rec.start_yaw)
    with pytest.raises(ConfigError, match="unknown action id 7"):
        sim.step(7)
    a, b = np.asarray(rec.start_position), np.asarray(rec.nav_goal)
    l = sim.geodesic_distance(a, b)
    path = sim.shortest_path(a, b)
    walked = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()  # the polyline's length
    assert path.shape[1] == 3 and np.allclose(path[0], a) and abs(walked - l) < 0.25, (walked, l)
    assert abs(l - rec.geodesic) < 0.05
    p = sim.sample_navigable_point(np.random.default_rng(0))
    assert sim.is_navigable(p) and np.allclose(sim.snap(p), p)
    assert sim.oracle_action(b) in set(Action)
    with pytest.raises(NavmeshError):
        sim.reset(a + np.array([0.0, 5.0, 0.0]))
    fork = sim.fork()
    fork.reset(seed=3)
    assert fork.navmesh is sim.navmesh and not np.array_equal(fork.agent_state.position, sim.agent_state.position)
    assert math.isfinite(sim.geodesic_distance(a, a))
    with pytest.raises(ConfigError, match="names 2 scenes"):
        Simulator("procedural:2:0")
    assert isinstance(sim.agent_state, AgentState)
