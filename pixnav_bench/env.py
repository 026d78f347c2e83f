"""``PixNav-v0``: pixel-goal navigation as a Gymnasium environment.

    >>> import gymnasium as gym, pixnav_bench
    >>> env = gym.make("PixNav-v0", benchmark="procedural-val-v2-90")
    >>> obs, info = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

Episodes come from a benchmark file (``benchmark``: a shipped id or a path; ``scenes_root`` finds
its mesh files, the repository's ``scenes/`` by default) or are sampled on the fly from scene
specs (``scenes=[...]``, ``episodes`` of them, seeded by ``sample_seed``) with the benchmark's
sampler. ``reset(seed=S)`` draws the episode from the environment's generator
(``options={"episode": i}`` picks one); the same seed gives the same episode, so
``gymnasium.vector.AsyncVectorEnv`` with a fixed seed is deterministic, and under
``gymnasium.make_vec(..., vectorization_mode="sync"|"async")`` each sub-environment plays what a single
environment reset with its seed plays, autoreset included (tests/test_env_vector.py).

Spaces (H x W = ``SimConfig`` height x width, 120 x 160 by default):

* action ``Discrete(6)``, the toolkit's ids (0 stop, 1 move_forward, 2 turn_left, 3 turn_right,
  4 look_up, 5 look_down); STOP ends the episode (``terminated``), ``max_steps`` actions
  truncate it;
* observation ``Dict``: ``goal_rgb`` (H, W, 3) uint8, ``goal_mask`` (H, W) uint8 0/1,
  ``goal_depth`` (H, W) float32 metres (the goal view, fixed over an episode), ``rgb`` (H, W, 3)
  uint8 and ``depth`` (H, W) float32 metres (the agent's view now).

``info``: ``episode_id``, ``scene``, ``distance_to_goal`` (geodesic metres to the navigable goal),
``collided`` (this step), ``collisions`` (so far), ``steps``; at the end also ``success``,
``spl``, ``soft_spl``, ``dtg``, ``path_length`` and ``stop_called``, computed by
``metrics.episode_metrics`` from the same quantities as ``pixnav-bench eval`` (l as stored, the
walked path, d_T by ``navmesh.geodesic``), so the numbers are the benchmark's.

Reward (``RewardConfig``): habitat-lab's PointNav reward, per step
``slack + distance_scale * (d_{t-1} - d_t)`` with d the geodesic distance to the navigable goal
(slack -0.01, scale 1), plus ``success`` (+2.5) on the last step of a successful episode (success as
``pixnav-bench`` scores it: within the success distance, with ``require_stop`` also having called
stop). Habitat's reward ends episodes only on stop; here a truncated episode near the goal is a
success too unless ``require_stop``, as in the benchmark.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from pixnav_data.sim.agent import AgentState
from pixnav_data.sim.config import NUM_ACTIONS, Action, SimConfig

from .agents import ORACLE_FIELD_MARGIN
from .errors import BenchConfigError
from .metrics import episode_metrics, walked_length

#: scenes an environment keeps loaded (least recently used dropped first)
KEEP_SCENES = 2


@dataclass(frozen=True)
class RewardConfig:
    """habitat-lab's PointNav reward terms (``habitat.task.reward_measure`` etc.)."""

    slack: float = -0.01
    """added every step (habitat-lab's ``slack_reward``)"""
    success: float = 2.5
    """added on the last step of a successful episode (``success_reward``)"""
    distance_scale: float = 1.0
    """times the decrease of the geodesic distance to the goal this step (metres)"""

    def __post_init__(self):
        for name in ("slack", "success", "distance_scale"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise BenchConfigError(f"reward.{name}", f"must be a finite number, got {v!r}")


class PixNavEnv(gym.Env):
    """Pixel-goal navigation in the toolkit's simulator (see the module docstring)."""

    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, benchmark=None, *, scenes_root=None, scenes: list[str] | None = None,
                 episodes: int | None = None, sample_seed: int = 0, max_steps: int = 64,
                 require_stop: bool = False, reward: RewardConfig | dict | None = None,
                 allow_untextured: bool = False, threads: int = 1, render_mode: str | None = None):
        from .episode_sets import DEFAULT_BENCHMARK, load_benchmark

        if benchmark is not None and scenes:
            raise BenchConfigError("benchmark/scenes", "give a benchmark file or scene specs, not both")
        if scenes:
            from pixnav_data.sim.scenes import resolve_scenes

            from .episode_sets import make_benchmark

            refs = resolve_scenes(list(scenes), allow_untextured=allow_untextured, root=scenes_root)
            bench = make_benchmark(refs, SimConfig(), episodes or 16, sample_seed, bench_id="sampled",
                                   specs=list(scenes))
        else:
            bench = load_benchmark(benchmark or DEFAULT_BENCHMARK).subset(episodes)
        if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
            raise BenchConfigError("max_steps", f"must be an integer >= 1, got {max_steps!r}")
        if render_mode not in (None, "rgb_array"):
            raise BenchConfigError("render_mode", f"must be None or 'rgb_array', got {render_mode!r}")
        self.bench, self.scenes_root, self.allow_untextured = bench, scenes_root, allow_untextured
        self.cfg: SimConfig = bench.sim_config
        self.max_steps, self.require_stop, self.threads = max_steps, bool(require_stop), threads
        self.reward_config = RewardConfig(**reward) if isinstance(reward, dict) else reward or RewardConfig()
        self.render_mode = render_mode
        H, W = self.cfg.height, self.cfg.width
        far = float(np.finfo(np.float32).max)  # depth is not clipped; Box wants a finite bound
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self.observation_space = spaces.Dict({
            "goal_rgb": spaces.Box(0, 255, (H, W, 3), np.uint8),
            "goal_mask": spaces.Box(0, 1, (H, W), np.uint8),
            "goal_depth": spaces.Box(0.0, far, (H, W), np.float32),
            "rgb": spaces.Box(0, 255, (H, W, 3), np.uint8),
            "depth": spaces.Box(0.0, far, (H, W), np.float32),
        })
        self._sims: dict = {}
        self._refs = None
        self.sim = None
        self.episode = None

    # -- scenes -----------------------------------------------------------

    def _simulator(self, scene_id: str):
        """The scene's Simulator, loaded on first use (so building the env, as vector envs do in the
        parent process, loads nothing)."""
        from pixnav_data.sim.scenes import load_scene
        from pixnav_data.sim.simulator import Simulator

        from .episode_sets import resolve_refs

        if scene_id in self._sims:
            self._sims[scene_id] = self._sims.pop(scene_id)
        else:
            if self._refs is None:
                self._refs = resolve_refs(self.bench, self.scenes_root, self.allow_untextured)
            while len(self._sims) >= KEEP_SCENES:
                self._sims.pop(next(iter(self._sims))).close()
            self._sims[scene_id] = Simulator(load_scene(self._refs[scene_id]), self.cfg, n_threads=self.threads)
        return self._sims[scene_id]

    # -- the episode ------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode: ``options["episode"]`` (an index into the benchmark) or one drawn from
        the environment's generator. Returns (obs, info)."""
        from pixnav_data.episodes import goal_mask

        from .episode_sets import check_episode

        super().reset(seed=seed)
        n = len(self.bench.episodes)
        i = (options or {}).get("episode")
        if i is None:
            i = int(self.np_random.integers(n))
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 0 <= i < n:
            raise BenchConfigError("options.episode", f"must be an index in 0..{n - 1}, got {i!r}")
        ep = self.bench.episodes[int(i)]
        scene = self._simulator(ep.scene)
        goal_rgb, goal_depth = check_episode(scene, ep, self.bench.source, self.bench.l_from)
        self.sim = scene.fork()
        self.sim.place(AgentState(np.asarray(ep.start_position), ep.start_yaw, 0.0))
        self.episode, self.index = ep, int(i)
        self._goal = {"goal_rgb": goal_rgb, "goal_mask": goal_mask(ep.goal_pixel[0], ep.goal_pixel[1],
                                                                   self.cfg.height, self.cfg.width),
                      "goal_depth": goal_depth}
        self._field = self.sim.navmesh.distance_field(np.asarray(ep.nav_goal))
        self._positions = [self.sim.agent_state.position.tolist()]
        self._steps = self._collisions = 0
        self._done = False
        self._distance = self._field.distance(self.sim.agent_state.position)
        rgb, depth = self.sim.render()
        self._frame = rgb
        return self._obs(rgb, depth), self._info(False)

    def _obs(self, rgb, depth) -> dict:
        # fresh arrays every call: a caller may keep or modify what it was given
        return {**{k: v.copy() for k, v in self._goal.items()}, "rgb": rgb, "depth": depth}

    def _info(self, collided: bool) -> dict:
        return {"episode_id": self.episode.id, "index": self.index, "scene": self.episode.scene,
                "distance_to_goal": float(self._distance), "collided": bool(collided),
                "collisions": self._collisions, "steps": self._steps}

    def step(self, action):
        """One action -> (obs, reward, terminated, truncated, info)."""
        if self.sim is None or self._done:
            raise BenchConfigError("step", "call reset() first: the episode has ended or not begun")
        if not self.action_space.contains(action):
            raise BenchConfigError("action", f"must be an integer 0..{NUM_ACTIONS - 1}, got {action!r}")
        a = int(action)
        self._steps += 1
        collided = False
        if a != Action.STOP:
            collided = self.sim.move(a)
            self._collisions += int(collided)
            self._positions.append(self.sim.agent_state.position.tolist())
        before, self._distance = self._distance, self._field.distance(self.sim.agent_state.position)
        terminated = a == Action.STOP
        truncated = not terminated and self._steps >= self.max_steps
        r = self.reward_config
        progress = before - self._distance if math.isfinite(before) and math.isfinite(self._distance) else 0.0
        reward = r.slack + r.distance_scale * progress
        info = self._info(collided)
        if terminated or truncated:
            self._done = True
            ep = self.episode
            end = np.asarray(self._positions[-1])
            path = walked_length(np.asarray(self._positions))
            d_T = self.sim.geodesic_distance(end, np.asarray(ep.nav_goal))  # as the rollout reads d_T
            m = episode_metrics(ep.l, path, d_T, terminated, self.cfg.success_distance, self.require_stop)
            info.update(m, path_length=path, stop_called=bool(terminated))
            reward += r.success * m["success"]
        rgb, depth = self.sim.render()
        self._frame = rgb
        return self._obs(rgb, depth), float(reward), bool(terminated), bool(truncated), info

    def oracle_action(self) -> int:
        """The SPF oracle's next action towards the episode's navigable goal (privileged; the
        same follower, field bound included, as ``pixnav-bench eval --model oracle``)."""
        if self.sim is None:
            raise BenchConfigError("oracle_action", "call reset() first")
        ep = self.episode
        return int(self.sim.oracle_action(ep.nav_goal, max_distance=ep.l + ORACLE_FIELD_MARGIN))

    def render(self):
        """The agent's current view, (H, W, 3) uint8 (render_mode 'rgb_array')."""
        return None if self.render_mode is None else getattr(self, "_frame", None)

    def close(self):
        for s in self._sims.values():
            s.close()
        self._sims.clear()
        self.sim = None
