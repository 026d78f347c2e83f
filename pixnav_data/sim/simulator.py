"""``Simulator``: one scene behind one object (DESIGN §6, "sim -> everyone").

The scene is loaded once; its navmesh, renderer and the SPF oracle sit behind
the object together with one agent. ``reset`` places the agent (a random
navigable start when no pose is given), ``step`` applies one of the six actions
(``config.Action``) with the navmesh's collision filter and renders what the
agent then sees. The generator (``pixnav_data.episodes``), the benchmark's
rollouts and the Gymnasium environment (``pixnav_bench.env``) all step through
``Simulator.move``, so there is one step loop.

Conventions (DESIGN §2): world frame Y up, the agent looks along -Z at yaw 0,
positive yaw turns left, positive pitch looks up; metres and radians. Positions
are the agent's feet, shape (3,) float64; the camera sits ``cfg.camera_height``
above them. Images: rgb (H, W, 3) uint8 in RGB order, depth (H, W) float32
z-depth in metres, 0 where nothing was hit (H x W = ``cfg.height`` x ``cfg.width``).

Several agents in one scene (the benchmark runs a batch of episodes in lock-step)
share one loaded scene through ``fork``; ``render_states`` renders the poses of
many agents in one ray cast.

    >>> sim = Simulator("procedural:1:0")
    >>> obs = sim.reset(seed=0)
    >>> goal = sim.sample_navigable_point(np.random.default_rng(1), island=sim.island_of(sim.agent_state.position))
    >>> while (a := sim.oracle_action(goal)) != Action.STOP:
    ...     obs = sim.step(a)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .agent import AgentState, step as agent_step, to_action
from .config import Action, SimConfig
from .errors import ConfigError, NavmeshError
from .mesh import SceneMesh
from .navmesh import NavMesh
from .oracle import ShortestPathFollower
from .render import Renderer
from .scenes import SceneRef, load_scene, resolve_scenes

#: random starts only on islands at least this "radius" sqrt(area / pi) (habitat-lab's
#: ISLAND_RADIUS_LIMIT), so no start lands on a table top or a bed
ISLAND_RADIUS_LIMIT = 1.5


@dataclass(frozen=True)
class Observations:
    """What the agent sees after ``reset`` or ``step``."""

    rgb: np.ndarray
    """(H, W, 3) uint8, RGB order"""
    depth: np.ndarray
    """(H, W) float32 z-depth in metres, 0 where nothing was hit"""
    collided: bool
    """the last action was a forward move the navmesh stopped or deflected (Habitat's test)"""


def start_islands(navmesh: NavMesh) -> tuple[np.ndarray, np.ndarray]:
    """(ids, probabilities) of the islands whose radius sqrt(area / pi) reaches ISLAND_RADIUS_LIMIT,
    area-weighted; NavmeshError when none does."""
    areas = np.asarray(navmesh.islands, dtype=np.float64)
    ok = np.flatnonzero(np.sqrt(areas / math.pi) >= ISLAND_RADIUS_LIMIT)
    if len(ok) == 0:
        raise NavmeshError(navmesh.scene_id, f"no walkable island is large enough to start an episode "
                                             f"(largest {areas.max():.2f} m², need radius {ISLAND_RADIUS_LIMIT} m)")
    return ok, areas[ok] / areas[ok].sum()


class _Scene:
    """The loaded, shared part of a simulator: mesh, navmesh, renderer, start islands."""

    def __init__(self, mesh: SceneMesh, cfg: SimConfig, n_threads: int | None):
        self.mesh, self.cfg = mesh, cfg
        self.navmesh = NavMesh.build(mesh, cfg)
        self.renderer = Renderer(mesh, cfg, n_threads=n_threads)
        self.starts: tuple[np.ndarray, np.ndarray] | None = None


class Simulator:
    """One scene, one agent: ``reset`` / ``step`` / ``render`` and the navmesh's queries.

    ``scene`` is a scene spec of DESIGN §2 that names exactly one scene (a mesh file,
    ``procedural:1:SEED``, ``procedural-v1:1:SEED``, ``hm3d:ROOT:SPLIT`` with one scene, ...),
    a resolved ``SceneRef`` or an already loaded ``SceneMesh``. ``up`` and
    ``allow_untextured`` apply to a mesh file; ``scenes_root`` is the folder file specs
    are relative to; ``n_threads`` the renderer's ray-casting threads (None: all cores).
    """

    def __init__(self, scene: str | Path | SceneRef | SceneMesh, cfg: SimConfig | None = None, *,
                 scenes_root: str | Path | None = None, up: str = "y", allow_untextured: bool = False,
                 n_threads: int | None = None):
        cfg = SimConfig() if cfg is None else cfg
        if not isinstance(cfg, SimConfig):
            raise ConfigError("cfg", f"must be a SimConfig, got {type(cfg).__name__}")
        self._scene = _Scene(_load(scene, up, allow_untextured, scenes_root), cfg, n_threads)
        self._state: AgentState | None = None
        self._follower: ShortestPathFollower | None = None

    @classmethod
    def _sharing(cls, scene: _Scene) -> "Simulator":
        sim = cls.__new__(cls)
        sim._scene, sim._state, sim._follower = scene, None, None
        return sim

    def fork(self) -> "Simulator":
        """A new simulator on the same loaded scene (mesh, navmesh and renderer shared, nothing
        copied) with its own agent, not yet placed. Not thread-safe: the renderer is shared."""
        return Simulator._sharing(self._scene)

    # -- the scene --------------------------------------------------------

    @property
    def cfg(self) -> SimConfig:
        """Camera, agent, action and navmesh settings."""
        return self._scene.cfg

    @property
    def mesh(self) -> SceneMesh:
        """The scene's triangles and appearance (``mesh.id``, ``mesh.content_hash``)."""
        return self._scene.mesh

    @property
    def navmesh(self) -> NavMesh:
        return self._scene.navmesh

    @property
    def renderer(self) -> Renderer:
        return self._scene.renderer

    @property
    def scene_id(self) -> str:
        return self._scene.mesh.id

    # -- the agent --------------------------------------------------------

    @property
    def agent_state(self) -> AgentState:
        """The agent's pose: feet position (3,) metres, yaw and pitch radians (immutable)."""
        if self._state is None:
            raise ConfigError("agent_state", "the agent is not placed yet: call reset() first")
        return self._state

    def start_islands(self) -> tuple[np.ndarray, np.ndarray]:
        """Islands a random start is drawn on and their probabilities (area-weighted; cached)."""
        if self._scene.starts is None:
            self._scene.starts = start_islands(self.navmesh)
        return self._scene.starts

    def sample_start(self, rng: np.random.Generator) -> np.ndarray:
        """A random start (3,) uniform over the area of the start islands (ISLAND_RADIUS_LIMIT)."""
        ids, p = self.start_islands()
        island = int(ids[0]) if len(ids) == 1 else int(rng.choice(ids, p=p))
        return self.navmesh.sample(rng, island=island)

    def place(self, state: AgentState) -> None:
        """Put the agent at ``state`` without rendering (NavmeshError when its feet are off the
        navmesh); forgets the oracle's goal."""
        if not isinstance(state, AgentState):
            raise ConfigError("state", f"must be an AgentState, got {type(state).__name__}")
        if not self.navmesh.is_navigable(state.position):
            raise NavmeshError(self.scene_id, f"start {state.position.round(3).tolist()} is not on the navmesh")
        self._state = state
        self._follower = None

    def reset(self, position=None, yaw: float | None = None, *, pitch: float = 0.0,
              seed: int | np.random.Generator | None = None) -> Observations:
        """Place the agent and return what it sees (``collided`` False).

        position (3,) feet in metres (None: a random start on a start island, drawn from
        ``seed``); yaw radians (None: uniform in [-pi, pi) from the same stream); pitch radians.
        """
        rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        p = self.sample_start(rng) if position is None else np.asarray(position, dtype=np.float64)
        y = float(rng.uniform(-math.pi, math.pi)) if yaw is None else yaw
        self.place(AgentState(p, y, pitch))
        rgb, depth = self.render()
        return Observations(rgb, depth, False)

    def move(self, action) -> bool:
        """Apply one action (an ``Action`` or its id 0-5) without rendering; returns whether it
        collided. STOP leaves the agent where it is. ConfigError for an unknown id."""
        a = to_action(action)
        self._state, collided = agent_step(self.agent_state, a, self.navmesh, self.cfg)
        return collided

    def step(self, action) -> Observations:
        """Apply one action and render the new view: ``Observations`` with rgb (H, W, 3) uint8,
        depth (H, W) float32 metres and ``collided``."""
        collided = self.move(action)
        rgb, depth = self.render()
        return Observations(rgb, depth, collided)

    # -- rendering --------------------------------------------------------

    def eye(self, position) -> np.ndarray:
        """Camera position (3,) of an agent whose feet are at ``position`` (3,)."""
        return np.asarray(position, dtype=np.float64) + np.array([0.0, self.cfg.camera_height, 0.0])

    def render(self, position=None, yaw: float | None = None, pitch: float | None = None):
        """The view of an agent at (position (3,) feet, yaw, pitch radians); each left out is the
        agent's own. Returns rgb (H, W, 3) uint8 and depth (H, W) float32 metres."""
        s = self._state
        if s is None and (position is None or yaw is None):
            raise ConfigError("position/yaw", "the agent is not placed: give a pose or call reset() first")
        position = s.position if position is None else position
        yaw = s.yaw if yaw is None else yaw
        pitch = (s.pitch if s is not None else 0.0) if pitch is None else pitch
        return self.renderer.render_one(self.eye(position), yaw, pitch)

    def render_poses(self, positions, yaws, pitches):
        """Views of N poses cast together: positions (N, 3) feet, yaws (N,), pitches (N,) radians.
        Returns rgb (N, H, W, 3) uint8 and depth (N, H, W) float32 metres."""
        positions = np.asarray(positions, dtype=np.float64)
        if positions.ndim != 2 or positions.shape[1] != 3:
            raise ConfigError("positions", f"must have shape (N, 3), got {positions.shape}")
        eyes = positions + np.array([0.0, self.cfg.camera_height, 0.0])  # (N, 3)
        return self.renderer.render(eyes, np.asarray(yaws, dtype=np.float64), np.asarray(pitches, dtype=np.float64))

    def render_states(self, states: list[AgentState]):
        """Views of N agent states of this scene cast together: rgb (N, H, W, 3), depth (N, H, W)."""
        return self.render_poses(np.stack([s.position for s in states]), [s.yaw for s in states],
                                 [s.pitch for s in states])

    # -- navmesh queries --------------------------------------------------

    def geodesic_distance(self, a, b) -> float:
        """Geodesic distance in metres from a (3,) to b (3,) over the navmesh; inf across islands
        or off the mesh."""
        return self.navmesh.geodesic(a, b)

    def shortest_path(self, a, b) -> np.ndarray:
        """The shortest walkable polyline from a (3,) to b (3,): (K, 3) points, metres;
        (0, 3) when b cannot be reached."""
        return self.navmesh.shortest_path(a, b)

    def sample_navigable_point(self, rng: np.random.Generator, island: int | None = None) -> np.ndarray:
        """A walkable point (3,) uniform over the walkable area (of one island when given)."""
        return self.navmesh.sample(rng, island=island)

    def snap(self, point) -> np.ndarray:
        """The nearest walkable point (3,) to ``point`` (3,), feet on the floor."""
        return self.navmesh.snap(point)

    def is_navigable(self, point) -> bool:
        return self.navmesh.is_navigable(point)

    def island_of(self, point) -> int:
        """Island id of a point (3,), -1 off the navmesh."""
        return self.navmesh.island_of(point)

    def oracle_action(self, goal, *, max_distance: float | None = None, field=None) -> Action:
        """Habitat's greedy shortest-path follower's next action from the agent's state towards
        ``goal`` (3,) (a walkable point); STOP within ``cfg.goal_radius`` or when the goal cannot be
        reached. The follower and its distance field (``field``, a ``navmesh.DistanceField`` from
        ``goal`` already built, or one bounded to ``max_distance`` metres, None: the whole island)
        are kept while the goal stays the same: the follower remembers its recent actions."""
        goal = np.asarray(goal, dtype=np.float64)
        f = self._follower
        if f is None or not np.array_equal(f.goal, goal):
            f = self._follower = ShortestPathFollower(self.navmesh, self.cfg, goal, field=field,
                                                              max_distance=max_distance)
        return f.next_action(self.agent_state)

    def close(self) -> None:
        """Drop this simulator's agent and its reference to the scene (a fork keeps its own)."""
        self._state = self._follower = None
        self._scene = None


def _load(scene, up: str, allow_untextured: bool, root) -> SceneMesh:
    if isinstance(scene, SceneMesh):
        return scene
    if isinstance(scene, SceneRef):
        return load_scene(scene)
    if not isinstance(scene, (str, Path)):
        raise ConfigError("scene", f"must be a scene spec, a SceneRef or a SceneMesh, got {type(scene).__name__}")
    refs = resolve_scenes([str(scene)], up=up, allow_untextured=allow_untextured, root=root)
    if len(refs) != 1:
        raise ConfigError("scene", f"{scene!r} names {len(refs)} scenes; a Simulator takes one")
    return load_scene(refs[0])
