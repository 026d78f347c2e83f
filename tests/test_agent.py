"""Agent state and actions: conventions, validation, and the navmesh collision
filter (stops at the radius, slides along walls, follows steps, keeps islands)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pixnav_data.sim.agent import AgentState, heading_vector, step
from pixnav_data.sim.config import Action, SimConfig
from pixnav_data.sim.errors import ConfigError, NavmeshError
from pixnav_data.sim.navmesh import NavMesh
from pixnav_data.sim.procgen.primitives import box_room, step_scene

CFG = SimConfig()
HALF = 2.0  # box_room(4, 4): interior |x|, |z| <= 2


@pytest.fixture(scope="module")
def room():
    return NavMesh.build(box_room(2 * HALF, 2 * HALF), CFG)


def _walk(state, nm, n, cfg=CFG):
    out = []
    for _ in range(n):
        state, hit = step(state, Action.MOVE_FORWARD, nm, cfg)
        out.append((state, hit))
    return out


def test_heading_convention():
    assert np.allclose(heading_vector(0.0), [0, 0, -1])  # yaw 0 looks along -Z
    assert np.allclose(heading_vector(math.pi / 2), [-1, 0, 0])  # positive yaw turns left (CCW from above)
    assert np.allclose(heading_vector(-math.pi / 2), [1, 0, 0])


def test_state_is_validated_at_the_boundary(room):
    with pytest.raises(ConfigError, match="position"):
        AgentState(np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ConfigError, match="position"):
        AgentState(np.zeros(2))
    with pytest.raises(ConfigError, match="yaw"):
        AgentState(np.zeros(3), yaw=math.inf)
    with pytest.raises(ConfigError, match="action"):
        step(AgentState(np.zeros(3)), 7, room, CFG)
    with pytest.raises(NavmeshError, match="off the navmesh"):
        step(AgentState(np.array([30.0, 0.0, 0.0])), Action.MOVE_FORWARD, room, CFG)


def test_turns_looks_and_stop(room):
    s = AgentState(np.zeros(3), yaw=0.0, pitch=0.0)
    left, hit = step(s, Action.TURN_LEFT, room, CFG)
    assert left.yaw == pytest.approx(CFG.turn) and not hit and np.array_equal(left.position, s.position)
    right, _ = step(s, Action.TURN_RIGHT, room, CFG)
    assert right.yaw == pytest.approx(-CFG.turn)
    six = s
    for _ in range(6):
        six, _ = step(six, Action.TURN_LEFT, room, CFG)
    assert abs(math.remainder(six.yaw - math.pi, 2 * math.pi)) < 1e-9  # 180 degrees, wrapped
    up = s
    for _ in range(3):
        up, _ = step(up, Action.LOOK_UP, room, CFG)
    assert up.pitch == pytest.approx(CFG.max_pitch)  # clamped at +60 degrees
    down, _ = step(up, Action.LOOK_DOWN, room, CFG)
    assert down.pitch == pytest.approx(CFG.max_pitch - CFG.tilt)
    for _ in range(5):
        down, _ = step(down, Action.LOOK_DOWN, room, CFG)
    assert down.pitch == pytest.approx(-CFG.max_pitch)
    stopped, hit = step(s, Action.STOP, room, CFG)
    assert stopped == s and not hit
    assert AgentState([0.0, 0.0, 0.0]) == AgentState(np.zeros(3)) != AgentState(np.zeros(3), yaw=0.1)


def test_forward_in_the_open_moves_one_step(room):
    s = AgentState(np.zeros(3), yaw=math.radians(30))
    new, hit = step(s, Action.MOVE_FORWARD, room, CFG)
    assert not hit
    # the floor height under the new position comes from a float32 ray cast (Open3D): exact to ~1e-7 m
    assert np.allclose(new.position, s.position + CFG.forward_step * heading_vector(s.yaw), rtol=0, atol=1e-6)


def test_walking_into_a_wall_stops_at_the_radius(room):
    s = AgentState(np.zeros(3), yaw=-math.pi / 2)  # facing +x, the wall's face at x = 2
    trace = _walk(s, room, 12)
    final, hit = trace[-1]
    gap = HALF - final.position[0]
    assert CFG.agent_radius <= gap <= CFG.agent_radius + 2 * CFG.cell_size
    assert hit and final.position[2] == pytest.approx(0.0)
    first_hit = next(i for i, (_, h) in enumerate(trace) if h)
    assert not any(h for _, h in trace[:first_hit])
    assert all(room.is_navigable(st.position) for st, _ in trace)


def test_walking_at_45_degrees_slides_along_the_wall(room):
    s = AgentState(np.array([1.0, 0.0, 0.5]), yaw=-math.pi / 4)  # heading (+x, -z) / sqrt(2)
    trace = _walk(s, room, 8)
    xs = np.array([st.position[0] for st, _ in trace])
    zs = np.array([st.position[2] for st, _ in trace])
    stuck = [i for i in range(1, 8) if xs[i] >= xs.max() - 1e-9 and trace[i][1]]
    assert stuck, "never reached the wall"
    i = stuck[0]
    along = zs[i - 1] - zs[i]  # moving along the wall (-z) while pressed against it
    assert along == pytest.approx(CFG.forward_step / math.sqrt(2), rel=0.1)
    assert HALF - xs.max() >= CFG.agent_radius


def test_no_sliding_stops_dead():
    cfg = CFG.replace(sliding=False)
    nm = NavMesh.build(box_room(2 * HALF, 2 * HALF), cfg)
    s = AgentState(np.array([1.6, 0.0, 0.5]), yaw=-math.pi / 4)
    trace = _walk(s, nm, 4, cfg)
    assert trace[-1][1]
    assert np.allclose(trace[-1][0].position, trace[-2][0].position)  # blocked: no slide


def test_forward_follows_a_climbable_step_and_not_a_high_one():
    low = NavMesh.build(step_scene(0.15), CFG)
    s = AgentState(np.array([-1.0, 0.0, 0.0]), yaw=-math.pi / 2)  # towards the platform at x > 0
    trace = _walk(s, low, 8)
    assert trace[-1][0].position[1] == pytest.approx(0.15, abs=1e-4)
    assert trace[-1][0].position[0] > 0.5
    ys = [st.position[1] for st, _ in trace]
    assert all(b >= a for a, b in zip(ys, ys[1:]))  # climbs once, never sinks
    high = NavMesh.build(step_scene(0.4), CFG)
    trace = _walk(s, high, 8)
    assert all(abs(st.position[1]) < 1e-4 for st, _ in trace)
    assert trace[-1][1] and trace[-1][0].position[0] < 0
    assert all(high.island_of(st.position) == high.island_of(s.position) for st, _ in trace)
