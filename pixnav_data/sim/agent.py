"""The agent: its state (feet position, yaw, pitch) and Habitat's six discrete
actions with the navmesh collision filter.

Conventions (DESIGN §2): Y up; at yaw 0 the agent looks along -Z; positive yaw
turns left (counter-clockwise seen from above); positive pitch looks up.
A forward move goes ``forward_step`` along the heading and is filtered by the
navmesh: it slides along walls (Detour's moveAlongSurface, approximated by
sub-steps that keep the walkable axis component) and follows the floor height
up and down steps; it counts as a collision when
``|filtered - start|^2 + 1e-5 < |unfiltered - start|^2`` (Habitat's test).
Shapes: position (3,) float64 metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import geodesic as G
from .config import Action, SimConfig, Tol
from .errors import ConfigError, NavmeshError
from .navmesh import NavMesh


def heading_vector(yaw: float) -> np.ndarray:
    """(3,) unit horizontal direction the agent faces: -Z rotated by yaw about +Y."""
    return np.array([-math.sin(yaw), 0.0, -math.cos(yaw)])


def wrap_angle(a: float) -> float:
    """a wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True, eq=False)
class AgentState:
    """Agent pose: feet ``position`` (3,) on the floor, ``yaw`` and ``pitch`` in radians.
    Immutable (the position array is read-only); equal when all three are equal."""

    position: np.ndarray
    yaw: float = 0.0
    pitch: float = 0.0

    def __post_init__(self):
        p = np.array(self.position, dtype=np.float64)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise ConfigError("position", f"must be a finite (3,) point, got {self.position!r}")
        p.setflags(write=False)
        object.__setattr__(self, "position", p)
        for name in ("yaw", "pitch"):
            v = getattr(self, name)
            if not isinstance(v, (int, float, np.floating)) or not math.isfinite(v):
                raise ConfigError(name, f"must be a finite angle in radians, got {v!r}")
            object.__setattr__(self, name, float(v))

    def __eq__(self, other) -> bool:
        if not isinstance(other, AgentState):
            return NotImplemented
        same_place = bool(np.array_equal(self.position, other.position))
        return same_place and self.yaw == other.yaw and self.pitch == other.pitch

    __hash__ = None

    @property
    def heading(self) -> np.ndarray:
        return heading_vector(self.yaw)


def to_action(action) -> Action:
    """Action from an int or Action; ConfigError for an unknown id."""
    try:
        return Action(int(action))
    except (ValueError, TypeError):
        raise ConfigError("action", f"unknown action id {action!r}; known: "
                          + ", ".join(f"{a.value} {a.name.lower()}" for a in Action)) from None


def forward(nm: NavMesh, node: int, position: np.ndarray, yaw: float, cfg: SimConfig) -> tuple[int, np.ndarray, bool]:
    """One filtered forward move from ``position`` on ``node``:
    (node reached, position (3,), collided)."""
    hd = heading_vector(yaw)
    target = position + cfg.forward_step * hd
    m, x, z = G.move_along(node, position[0], position[2], target[0], target[2], nm.x0, nm.z0, nm.cell_size,
                           nm.nbr, nm.ix, nm.iz, cfg.sliding)
    end = np.array([x, float(nm.h[m]), z])
    collided = float(np.sum((end - position) ** 2)) + Tol.COLLISION_EPS < float(np.sum((target - position) ** 2))
    return int(m), end, collided


def step(state: AgentState, action, navmesh: NavMesh, cfg: SimConfig) -> tuple[AgentState, bool]:
    """Apply one action: (new state, collided). Only move_forward can collide;
    NavmeshError when a forward move starts off the navmesh."""
    a = to_action(action)
    if a == Action.MOVE_FORWARD:
        n = navmesh.node_of(state.position)
        if n < 0:
            raise NavmeshError(navmesh.scene_id, f"agent at {state.position.round(3).tolist()} is off the navmesh")
        _, end, collided = forward(navmesh, n, state.position, state.yaw, cfg)
        return AgentState(end, state.yaw, state.pitch), collided
    if a == Action.TURN_LEFT:
        return AgentState(state.position, wrap_angle(state.yaw + cfg.turn), state.pitch), False
    if a == Action.TURN_RIGHT:
        return AgentState(state.position, wrap_angle(state.yaw - cfg.turn), state.pitch), False
    if a == Action.LOOK_UP:
        return AgentState(state.position, state.yaw, min(state.pitch + cfg.tilt, cfg.max_pitch)), False
    if a == Action.LOOK_DOWN:
        return AgentState(state.position, state.yaw, max(state.pitch - cfg.tilt, -cfg.max_pitch)), False
    return state, False
