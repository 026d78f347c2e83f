"""Habitat's greedy shortest-path follower (the SPF oracle, DESIGN §3) and a
helper that drives it through one episode.

At each step it scores the primitives ``[left]*n + [forward]`` and
``[right]*n + [forward]`` for n = 0, 1, ... as long as Habitat's loop
``for (float angle = 0; angle < M_PI; angle += turnAmount_)`` runs (float32 sums
against pi: n = 0 ... 6 at 30 deg, a 180 deg turn included), each simulated
with the real collision filter, by
``(d_before - d_after) / forward_step - 0.0125 n - 0.25 collided
- 0.05 [clearance after < 0.2 m]``; the best (strictly above -0.25, left
before right at equal n, the search stopping once the best exceeds 0.99 after a
left/right pair, as ``GreedyFollower.cpp`` checks it: ``choose_primitive``) gives
the action. It never uses the pitch actions (pitch stays as it is, 0 for the
generator's starts).
Shapes: positions (3,) float64; a trajectory of K actions has K + 1 states.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field as dc_field

import numpy as np
from numba import njit

from . import geodesic as G
from .agent import AgentState, step
from .config import Action, SimConfig, Tol
from .errors import ConfigError, NavmeshError
from .navmesh import DistanceField, NavMesh

TURN_PENALTY = 0.0125
COLLISION_PENALTY = 0.25
CLOSE_PENALTY = 0.05
CLOSE_DISTANCE = 0.2
GOOD_ENOUGH = 0.99
INITIAL_BEST = -0.25
THRASH_WINDOW = 16
#: the oracle's field reaches this far beyond the start's distance (a greedy step never needs more)
BAND_MARGIN = 1.0


def habitat_turn_count(turn: float) -> int:
    """Primitives per side Habitat's follower scores for a turn of ``turn`` radians: the
    iterations of ``for (float angle = 0; angle < M_PI; angle += turnAmount_)`` with
    ``turnAmount_`` and the sum in float32 (7 at 30 deg, 13 at 15, 19 at 10). Pi is taken in
    double here; Magnum's pi (``Mn::Constants::pi()``) is a float constant, and the count is the
    same against either for every turn of 1 to 90 deg tried."""
    step = np.float32(turn)
    if not step > 0:
        raise ConfigError("turn_deg", f"must be > 0, got {math.degrees(turn)}")
    angle, n = np.float32(0.0), 0
    while float(angle) < math.pi:
        n += 1
        angle = np.float32(angle + step)
    return n


@njit(cache=True)
def _simulate(node, px, py, pz, yaw, turn, n_turns, fstep, T, clear, x0, z0, c, nbr, ix, iz, h, sliding, eps):
    """The 2 * n_turns primitives (left n, right n interleaved by n): distance
    after, collided flag and clearance after, each (2 * n_turns,), and whether every
    distance read only fixed nodes of T (``geodesic.field_known``: always final on a
    complete field; on one still being marched, False asks for more of it)."""
    K = 2 * n_turns
    d_after = np.empty(K)
    collided = np.zeros(K, np.bool_)
    clr = np.empty(K)
    known = True
    for k in range(K):
        n = k // 2
        sign = 1.0 if k % 2 == 0 else -1.0
        a = yaw + sign * n * turn
        tx = px - fstep * math.sin(a)
        tz = pz - fstep * math.cos(a)
        m, x, z = G.move_along(node, px, pz, tx, tz, x0, z0, c, nbr, ix, iz, sliding)
        y = h[m]
        moved = (x - px) ** 2 + (y - py) ** 2 + (z - pz) ** 2
        asked = (tx - px) ** 2 + (tz - pz) ** 2
        collided[k] = moved + eps < asked
        d_after[k] = G.field_value(T, m, x, z, x0, z0, c, nbr, ix, iz)
        known = known and G.field_known(T, m, x, z, x0, z0, c, nbr, ix, iz)
        clr[k] = clear[m]
    return d_after, collided, clr, known


def primitive_scores(d_before: float, d_after: np.ndarray, collided: np.ndarray, clr: np.ndarray,
                     forward_step: float) -> np.ndarray:
    """Habitat's score of each primitive (2 n_turns,) from ``_simulate``'s distances after,
    collisions and clearances: the progress in forward steps less the turn, collision and
    closeness penalties."""
    n = np.arange(len(d_after)) // 2
    return ((d_before - d_after) / forward_step - TURN_PENALTY * n
            - COLLISION_PENALTY * collided - CLOSE_PENALTY * (clr < CLOSE_DISTANCE))


@njit(cache=True)
def _simulate_choose(node, px, py, pz, yaw, turn, n_turns, fstep, T, clear, x0, z0, c, nbr, ix, iz, h, sliding,
                     eps, d_before):
    """``choose_primitive(primitive_scores(d_before, *_simulate(...)[:3], fstep))`` and ``_simulate``'s
    ``known`` in one compiled call: the same operations on the same float64 values, score by score
    (a test holds it to the two), without the per-step arrays and Python loop."""
    d_after, collided, clr, known = _simulate(node, px, py, pz, yaw, turn, n_turns, fstep, T, clear, x0, z0, c,
                                              nbr, ix, iz, h, sliding, eps)
    best, best_k = INITIAL_BEST, -1
    for k in range(2 * n_turns):
        hit = COLLISION_PENALTY * (1.0 if collided[k] else 0.0)
        close = CLOSE_PENALTY * (1.0 if clr[k] < CLOSE_DISTANCE else 0.0)
        score = (d_before - d_after[k]) / fstep - TURN_PENALTY * (k // 2) - hit - close
        if score > best:
            best, best_k = score, k
        if k % 2 == 1 and best > GOOD_ENOUGH:
            break
    return best_k, known


def choose_primitive(scores) -> int:
    """Position k of the primitive Habitat's follower takes from ``scores`` (2 n_turns,), left n and
    right n interleaved by n: the first best strictly above INITIAL_BEST, the search stopping once
    the best so far exceeds GOOD_ENOUGH after a left/right pair (``GreedyFollower.cpp`` checks its
    break after scoring both turns of an angle, so a better right turn at that angle still wins);
    -1 when no score beats INITIAL_BEST."""
    best, best_k = INITIAL_BEST, -1
    for k, score in enumerate(scores):
        if score > best:
            best, best_k = float(score), k
        if k % 2 == 1 and best > GOOD_ENOUGH:
            break
    return best_k


class ShortestPathFollower:
    """Greedy geodesic follower towards ``goal`` (3,) on ``navmesh``; reuse one per episode."""

    def __init__(self, navmesh: NavMesh, cfg: SimConfig, goal, field: DistanceField | None = None,
                 max_distance: float | None = None):
        self.navmesh, self.cfg = navmesh, cfg
        goal = np.asarray(goal, dtype=np.float64)
        if field is not None and (field.navmesh is not navmesh or not np.allclose(field.goal, goal, atol=1e-6)):
            raise NavmeshError(navmesh.scene_id, f"distance field is for goal {np.round(field.goal, 3).tolist()} "
                               f"on {field.navmesh.scene_id}, not goal {np.round(goal, 3).tolist()} here")
        self.field = field if field is not None else navmesh.distance_field(goal, max_distance)
        self.goal = self.field.goal
        self.n_turns = habitat_turn_count(cfg.turn)
        self.history: list[Action] = []
        self._queue: list[Action] = []
        self.error = False
        """whether the last STOP came from an error (unreachable goal or no useful move)"""

    def _best_primitive(self, state: AgentState, node: int, d_before: float) -> list[Action] | None:
        nm, cfg = self.navmesh, self.cfg
        p = state.position
        # the plain rule scores and chooses in one compiled call; a follower with a rule of its own
        # (``_choose`` overridden) gets the scores
        plain = type(self)._choose is ShortestPathFollower._choose
        while True:
            args = (node, p[0], p[1], p[2], state.yaw, cfg.turn, self.n_turns, cfg.forward_step, self.field.values,
                    nm.clearance_values, nm.x0, nm.z0, nm.cell_size, nm.nbr, nm.ix, nm.iz, nm.h, cfg.sliding,
                    Tol.COLLISION_EPS)
            if plain:
                best_k, known = _simulate_choose(*args, d_before)
            else:
                d_after, collided, clr, known = _simulate(*args)
            if known or self.field.complete:
                break
            self.field.extend()  # a field still being marched: march on until the reads are final
        if not plain:
            best_k = self._choose(primitive_scores(d_before, d_after, collided, clr, cfg.forward_step))
        if best_k < 0:
            return None
        turn = Action.TURN_LEFT if best_k % 2 == 0 else Action.TURN_RIGHT
        return [turn] * (best_k // 2) + [Action.MOVE_FORWARD]

    def _choose(self, scores: np.ndarray) -> int:
        """The primitive picked from ``scores`` (``choose_primitive``)."""
        return choose_primitive(scores)

    def _thrashing(self) -> bool:
        last = self.history[-THRASH_WINDOW:]
        if len(last) < THRASH_WINDOW:
            return False
        turns = (Action.TURN_LEFT, Action.TURN_RIGHT)
        return all(a in turns for a in last) and all(a != b for a, b in zip(last, last[1:]))

    def next_action(self, state: AgentState) -> Action:
        """The oracle's action at ``state``; STOP at the goal or on error (``self.error``)."""
        action = self._next(state)
        self.history.append(action)
        return action

    def took(self, action) -> None:
        """Tell the follower which action was taken at the state of its last answer, when another
        policy chose it (closed-loop rounds): its memory of recent actions, which the anti-thrashing
        rule reads, holds the action taken, and a committed primitive is dropped once the agent left
        it. Taking the follower's own answer changes nothing, so an oracle-driven episode is the
        generator's."""
        action = Action(int(action))
        if not self.history:
            raise ConfigError("action", "took() before any next_action()")
        if action != self.history[-1]:
            self.history[-1] = action
            self._queue = []

    def _next(self, state: AgentState) -> Action:
        self.error = False
        if self._queue:
            return self._queue.pop(0)
        nm = self.navmesh
        node = nm.node_of(state.position)
        d = self.field.node_distance(node, state.position[0], state.position[2]) if node >= 0 else math.inf
        if not math.isfinite(d):
            self.error = True
            return Action.STOP
        if d < self.cfg.goal_radius:
            return Action.STOP
        prim = self._best_primitive(state, node, d)
        if prim is None:
            self.error = True
            return Action.STOP
        if self._thrashing():
            # Habitat: commit to the whole primitive instead of replanning after every turn
            self._queue = prim[1:]
        return prim[0]


@dataclass
class OracleTrajectory:
    """One oracle episode: K actions, K + 1 states (states[i] is where actions[i] was taken)."""

    states: list[AgentState]
    actions: list[Action]
    collisions: list[bool]
    success: bool
    """stopped within the success distance; a stop the follower called on a path error counts as a
    stop, as in ``episodes.record_episode`` and habitat-lab's follower (``stop_on_error``)"""
    path_length: float
    """sum of 3-D Euclidean steps, metres"""
    spl: float
    geodesic: float
    """start-to-goal geodesic distance l, metres"""
    final_distance: float
    """geodesic distance to the goal at the end, metres"""
    errors: int = 0
    """stops called on a path error (unreachable goal or no useful move)"""
    distances: list[float] = dc_field(default_factory=list)
    """geodesic distance to the goal at each state (K + 1)"""


def run_oracle(navmesh: NavMesh, cfg: SimConfig, start_state: AgentState, goal, max_steps: int,
               field: DistanceField | None = None) -> OracleTrajectory:
    """Drive the oracle from ``start_state`` for at most ``max_steps`` actions
    (STOP included). Without ``field`` it builds one bounded to the start's
    distance + BAND_MARGIN."""
    if field is None:
        l = navmesh.geodesic(start_state.position, goal)
        band = l + BAND_MARGIN if math.isfinite(l) else 0.0
        field = navmesh.distance_field(goal, band)
    follower = ShortestPathFollower(navmesh, cfg, goal, field=field)
    l = field.distance(start_state.position)
    states, actions, collisions, dists = [start_state], [], [], [l]
    state, path, errors, stopped = start_state, 0.0, 0, False
    for _ in range(max_steps):
        a = follower.next_action(state)
        actions.append(a)
        if a == Action.STOP:
            errors += follower.error
            stopped = True  # an error's stop is a stop (record_episode, habitat-lab's stop_on_error)
            collisions.append(False)
            states.append(state)
            dists.append(dists[-1])
            break
        new, hit = step(state, a, navmesh, cfg)
        path += float(np.linalg.norm(new.position - state.position))
        state = new
        states.append(state)
        collisions.append(hit)
        dists.append(field.distance(state.position))
    d_T = dists[-1]
    success = stopped and d_T <= cfg.success_distance
    spl = float(success) * l / max(l, path) if math.isfinite(l) and l > 0 else 0.0
    return OracleTrajectory(states, actions, collisions, success, path, spl, l, d_T, errors, dists)
