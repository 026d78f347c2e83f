"""The SPF oracle: its rules (stop, error, tie-breaking, thrashing), its fast
primitive simulation held to the agent's own step, and its success/SPL on
procedural and shared scenes, with every trajectory checked against the mesh."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nav_scenes import mesh_violations, random_pairs, raycaster, shared_scene
from pixnav_data.sim.agent import AgentState, step
from pixnav_data.sim.config import Action, SimConfig
from pixnav_data.sim.errors import NavmeshError
from pixnav_data.sim.navmesh import NavMesh
from pixnav_data.sim.oracle import THRASH_WINDOW, ShortestPathFollower, _simulate, habitat_turn_count, run_oracle
from pixnav_data.sim.procgen.primitives import box_room, room_with_wall
from pixnav_data.sim.procgen.v1 import generate_apartment

CFG = SimConfig()
PAIRS = 200


@pytest.fixture(scope="module")
def room():
    return NavMesh.build(box_room(8.0, 8.0), CFG)


def test_fast_primitives_match_the_agent_step():
    """The reference: each primitive replayed action by action with agent.step."""
    nm = NavMesh.build(generate_apartment(4), CFG)
    rng = np.random.default_rng(3)
    goal = nm.sample(rng, 0)
    field = nm.distance_field(goal)
    f = ShortestPathFollower(nm, CFG, goal, field=field)
    for _ in range(40):
        s = AgentState(nm.sample(rng, 0), float(rng.uniform(-math.pi, math.pi)))
        p = s.position
        d, hit, clr, _ = _simulate(nm.node_of(p), p[0], p[1], p[2], s.yaw, CFG.turn, f.n_turns, CFG.forward_step,
                                   field.values, nm.clearance_values, nm.x0, nm.z0, nm.cell_size, nm.nbr, nm.ix,
                                   nm.iz, nm.h, CFG.sliding, 1e-5)
        for k in range(2 * f.n_turns):
            t = s
            for _ in range(k // 2):
                t, _ = step(t, Action.TURN_LEFT if k % 2 == 0 else Action.TURN_RIGHT, nm, CFG)
            t, h = step(t, Action.MOVE_FORWARD, nm, CFG)
            assert h == hit[k]
            assert d[k] == pytest.approx(field.distance(t.position), abs=1e-9) or d[k] == field.distance(t.position)
            assert clr[k] == pytest.approx(nm.clearance(t.position))


def test_stops_at_the_goal_and_errors_when_unreachable(room):
    goal = np.array([1.0, 0.0, 1.0])
    f = ShortestPathFollower(room, CFG, goal)
    assert f.n_turns == 7  # Habitat's float loop at 30 degrees: n = 0 ... 6, a 180-degree turn included
    assert f.next_action(AgentState(goal + [0.3, 0.0, 0.0])) == Action.STOP and not f.error
    with pytest.raises(NavmeshError, match="distance field"):
        ShortestPathFollower(room, CFG, goal + 1.0, field=f.field)
    split = NavMesh.build(room_with_wall(0.0), CFG)
    g = ShortestPathFollower(split, CFG, np.array([0.0, 0.0, 1.0]))
    assert g.next_action(AgentState(np.array([0.0, 0.0, -1.0]))) == Action.STOP and g.error


def _float_loop(turn_deg: float) -> int:
    """Habitat's ``for (float angle = 0; angle < M_PI; angle += turnAmount_)``, iterations counted,
    with every float operation rounded to float32 by hand (struct packing, not numpy)."""
    import struct

    def f32(x: float) -> float:
        return struct.unpack("<f", struct.pack("<f", x))[0]

    step, angle, n = f32(math.radians(turn_deg)), 0.0, 0
    while angle < math.pi:
        n += 1
        angle = f32(angle + step)
    return n


@pytest.mark.parametrize("deg,count", [(30.0, 7), (15.0, 13), (10.0, 19), (45.0, 4), (90.0, 2)])
def test_turn_count_is_habitats_float_loop(deg, count):
    assert habitat_turn_count(math.radians(deg)) == _float_loop(deg) == count
    assert ShortestPathFollower(NavMesh.build(box_room(4.0, 4.0), CFG), CFG.replace(turn_deg=deg),
                                np.array([1.0, 0.0, 1.0])).n_turns == count


def test_goal_behind_turns_left_six_times_then_forward(room):
    """Straight behind in open space: [left]*6 + [forward] and [right]*6 + [forward] score the
    same; left is scored first and comparisons are strict, so left wins, six times over."""
    state = AgentState(np.array([0.0, 0.0, -2.0]), yaw=0.0)  # facing -z; the goal is 4 m behind, at +z
    f = ShortestPathFollower(room, CFG, np.array([0.0, 0.0, 2.0]))
    actions = []
    for _ in range(8):
        a = f.next_action(state)
        actions.append(a)
        state, _ = step(state, a, room, CFG)
    assert actions == [Action.TURN_LEFT] * 6 + [Action.MOVE_FORWARD] * 2


@pytest.mark.parametrize("where,first", [((0.0, -2.0), Action.MOVE_FORWARD), ((-2.0, 0.0), Action.TURN_LEFT),
                                         ((2.0, 0.0), Action.TURN_RIGHT)])
def test_first_action_points_at_the_goal(room, where, first):
    f = ShortestPathFollower(room, CFG, np.array([where[0], 0.0, where[1]]))
    assert f.next_action(AgentState(np.zeros(3), yaw=0.0)) == first


def test_thrashing_commits_to_the_whole_primitive(room):
    f = ShortestPathFollower(room, CFG, np.array([-2.0, 0.0, 0.0]))  # 90 degrees left: left, left, left, forward
    f.history = [Action.TURN_LEFT, Action.TURN_RIGHT] * (THRASH_WINDOW // 2)
    s = AgentState(np.zeros(3), yaw=0.0)
    assert f.next_action(s) == Action.TURN_LEFT
    # committed: even from a pose facing the goal (where replanning says forward) the queue plays out
    facing = AgentState(np.zeros(3), yaw=math.pi / 2)
    assert [f.next_action(facing) for _ in range(3)] == [Action.TURN_LEFT, Action.TURN_LEFT, Action.MOVE_FORWARD]
    assert f.next_action(facing) == Action.MOVE_FORWARD  # replanning again


def test_run_oracle_trajectory_bookkeeping(room):
    start = AgentState(np.array([-3.0, 0.0, 3.0]), yaw=1.0)
    goal = np.array([2.5, 0.0, -2.5])
    tr = run_oracle(room, CFG, start, goal, 500)
    assert tr.success and tr.actions[-1] == Action.STOP
    assert len(tr.states) == len(tr.actions) + 1 == len(tr.distances)
    steps = [np.linalg.norm(b.position - a.position) for a, b in zip(tr.states, tr.states[1:])]
    assert tr.path_length == pytest.approx(sum(steps))
    assert tr.geodesic == pytest.approx(np.linalg.norm(goal - start.position), rel=0.02)
    assert tr.spl == pytest.approx(tr.geodesic / max(tr.geodesic, tr.path_length))
    assert tr.final_distance < CFG.goal_radius
    short = run_oracle(room, CFG, start, goal, 5)
    assert not short.success and len(short.actions) == 5


def _evaluate(mesh, nm: NavMesh, seed: int):
    rng = np.random.default_rng(seed)
    scene = raycaster(mesh)
    results, problems = [], []
    for start, goal, field in random_pairs(nm, rng, PAIRS):
        tr = run_oracle(nm, CFG, start, goal, 500, field=field)
        assert 1.0 <= tr.geodesic <= 8.0 + 0.05
        assert set(tr.actions) <= {Action.STOP, Action.MOVE_FORWARD, Action.TURN_LEFT, Action.TURN_RIGHT}
        assert all(s.pitch == 0.0 for s in tr.states)
        results.append((tr.success, tr.spl))
        problems += mesh_violations(scene, np.array([s.position for s in tr.states]), CFG)
    r = np.array(results, float)
    return r[:, 0].mean(), r[:, 1].mean(), problems


@pytest.mark.parametrize("make", [lambda: room_with_wall(0.8), lambda: generate_apartment(5),
                                  lambda: generate_apartment(6, two_storey=True)],
                         ids=["doorway", "apartment", "two-storey"])
def test_oracle_on_procedural_scenes(make):
    mesh = make()
    nm = NavMesh.build(mesh, CFG)
    sr, spl, problems = _evaluate(mesh, nm, 11)
    assert sr >= 0.98 and spl >= 0.95, (sr, spl)
    assert not problems, problems[:5]


@pytest.mark.parametrize("name", ["aws_small_house_nodoors.glb", "aws_hospital_partial.glb",
                                  "rendu_fireplace_room.glb"])
def test_oracle_on_shared_scenes(scenes_dir, name):
    mesh, nm = shared_scene(scenes_dir, name)
    sr, spl, problems = _evaluate(mesh, nm, 12)
    assert sr >= 0.98 and spl >= 0.95, (sr, spl)
    assert not problems, problems[:5]


def test_good_enough_break_comes_after_each_left_right_pair():
    """GreedyFollower.cpp checks its 0.99 break after scoring both turns of an angle: a left turn
    above 0.99 still loses to a better right turn of the same angle."""
    from pixnav_data.sim.oracle import GOOD_ENOUGH, choose_primitive

    #          left 0, right 0 (both [forward]), left 1, right 1, left 2, right 2
    pair = [0.5, 0.5, 0.995, 0.998, 2.0, 2.0]
    assert GOOD_ENOUGH == 0.99 and choose_primitive(pair) == 3  # right 1; the search stops before n = 2
    assert choose_primitive([0.995, 0.995, 2.0, 2.0]) == 0  # forward is good enough; ties keep the first
    assert choose_primitive([0.5, 0.5, 0.7, 0.9, 0.8, 0.6]) == 3  # nothing good enough: the best
    assert choose_primitive([-0.3, -0.3, -0.25, -0.25]) == -1  # nothing above -0.25


def test_run_oracle_counts_a_stop_on_a_path_error_as_a_stop(room, monkeypatch):
    """As record_episode (and habitat-lab's follower, stop_on_error): a STOP the follower calls on a
    path error within the success distance is a success; the error is still counted."""
    from pixnav_data.sim import oracle

    class GivesUp(oracle.ShortestPathFollower):
        def _best_primitive(self, state, node, d_before):  # no useful move once within 0.9 m
            return None if d_before < 0.9 else super()._best_primitive(state, node, d_before)

    monkeypatch.setattr(oracle, "ShortestPathFollower", GivesUp)
    tr = oracle.run_oracle(room, CFG, AgentState(np.array([-3.0, 0.0, 3.0]), yaw=1.0), np.array([2.5, 0.0, -2.5]), 500)
    assert tr.actions[-1] == Action.STOP and tr.errors == 1
    assert CFG.goal_radius <= tr.final_distance < CFG.success_distance and tr.success and tr.spl > 0
