"""The worker side of the rollout harness (``pixnav_bench.rollout``): one fixed batch of
episodes, run in lock-step in whatever process the executor chose.

A ``BatchJob`` (frozen, pickles to a spawned process or a Ray task as it is) says what to run;
``run_batch`` sets the batch up (scenes, agent, each episode checked against the simulator and
placed at its start), steps it until every episode has stopped or run out of steps, and scores
it, returning a ``BatchResult`` — or a ``BatchFailure`` carrying the error it met, since the
package's exceptions do not unpickle. Records (``metrics.episode_record``) and trajectories
are dicts: they are what the result file and its sidecar hold.

A worker keeps the ``Simulator`` of every scene its batch needs and up to ``KEEP_SCENES`` more
(least recently used dropped first), and the last registry model it built.

Symbols: B episodes of a batch, S steps of an episode, H0 x W0 the simulator's image.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from pixnav_data.sim.agent import AgentState
from pixnav_data.sim.config import Action, SimConfig
from pixnav_data.sim.scenes import SceneRef
from pixnav_data.sim.simulator import Simulator

from .agents import AgentSpec, AuthorsPixNavAgent, BuiltinAgent, ModelAgent, build_model, make_agent, torch_threads
from .episode_sets import BenchEpisode, check_episode
from .errors import PixNavBenchError
from .metrics import episode_record, walked_length
from .success_rules import euclid_to_goal, goal_at_robot_height

if TYPE_CHECKING:
    from .rollout_settings import RolloutSettings

#: scene contexts a worker keeps beyond the ones its current batch needs
KEEP_SCENES = 3


@dataclass
class EpisodeSim:
    """One episode being simulated: what the harness tracks, and what agents may read (see ``agents``)."""

    ep: BenchEpisode
    index: int
    """position in the benchmark"""
    sim: Simulator
    """this episode's agent in its scene (a fork of the scene's simulator)"""
    goal_rgb: np.ndarray
    """(H0, W0, 3) uint8 goal image shown to the agent"""
    goal_depth: np.ndarray
    """(H0, W0) float32 metres"""
    goal_mask: np.ndarray
    """(H0, W0) uint8 0/1"""
    goal_from: int
    """index of the episode whose goal is shown (== index unless goals are shuffled)"""
    done: bool = False
    stop_called: bool = False
    collided: bool = False
    """the episode's last action collided (Simulator.move)"""
    positions: list = field(default_factory=list)
    yaws: list = field(default_factory=list)
    pitches: list = field(default_factory=list)
    actions: list = field(default_factory=list)
    step_times: list = field(default_factory=list)
    outputs: dict = field(default_factory=dict)

    @property
    def state(self) -> AgentState:
        """The agent's pose now."""
        return self.sim.agent_state


@dataclass(frozen=True)
class BatchJob:
    """One batch of one run: episodes ``indices`` of the benchmark under one agent and settings."""

    run: int
    """position of the (agent, settings) pair in ``run_many``'s items"""
    batch: int
    """batch index b: episodes [b * B, (b + 1) * B) of the benchmark"""
    cfg: SimConfig
    spec: AgentSpec
    settings: "RolloutSettings"
    episodes: tuple[BenchEpisode, ...]
    """the batch's episodes (a twin job: each twinned one swapped for its twin)"""
    indices: tuple[int, ...]
    """their positions in the benchmark"""
    donors: tuple[BenchEpisode, ...] | None
    """with a goal control, the episode whose goal each one is shown; None: its own"""
    donor_indices: tuple[int, ...]
    """the donors' positions (== indices without a goal control)"""
    refs: dict[str, SceneRef]
    """every scene of the benchmark, by id"""
    source: str
    """the benchmark file (for error messages)"""
    l_from: str
    """how the benchmark's l was computed (``episode_sets.recompute_l``)"""
    in_process: bool = False
    """the caller's own process runs the job: errors propagate as they are"""
    twin: bool = False
    """the twin rollout of batch ``batch``"""
    others: tuple[tuple[float, float, float] | None, ...] | None = None
    """with twins: per episode the other twin's navigable goal (None: no twin)"""
    keep: tuple[bool, ...] | None = None
    """a twin job: which episodes were swapped for their twin (the others are dropped)"""


@dataclass(frozen=True)
class StopTable:
    """forward-stop without k: what every stopping step k would give one episode, for ``_best_k``."""

    dtg: list[float]
    """geodesic to the goal after k forward steps, k = 0 .. S-1"""
    path: list[float]
    """path length walked by then"""
    times: list[float]
    """policy seconds per step"""
    cross: list[float] | None = None
    """geodesic to the other twin's goal after k steps (twin benchmarks)"""
    euclid: list[float] | None = None
    """Euclidean distance to the goal point at the robot's height after k steps (success_rules)"""


@dataclass(frozen=True)
class BatchTiming:
    """Seconds spent in one batch, and the steps it took."""

    load_s: float
    render_s: float
    policy_s: float
    harness_s: float
    steps: int


@dataclass(frozen=True)
class BatchResult:
    """What one batch produced, in the order of its episodes."""

    run: int
    batch: int
    twin: bool
    records: list[dict]
    """metrics.RECORD_KEYS per episode (empty for forward-stop without k: see k_tables)"""
    trajectories: list[dict | None]
    """per episode its trajectory with save_trajectories, else None"""
    k_tables: list[StopTable]
    cross: list[float | None]
    """per episode the geodesic from its end to the other twin's navigable goal (None: no twin)"""
    parameters: int | None
    """parameters of the registry model (None for other agents)"""
    timing: BatchTiming


@dataclass(frozen=True)
class BatchFailure:
    """The error a batch met, carried to the parent whole (custom exceptions do not unpickle)."""

    module: str
    qualname: str
    message: str
    attrs: dict

    @classmethod
    def of(cls, exc: BaseException) -> "BatchFailure":
        return cls(module=type(exc).__module__, qualname=type(exc).__qualname__, message=str(exc),
                   attrs=dict(getattr(exc, "__dict__", {})))

    def reraise(self):
        """Raise, in the parent, the error the worker met (same class, message and attributes)."""
        import importlib

        cls = getattr(importlib.import_module(self.module), self.qualname, None)
        if not (isinstance(cls, type) and issubclass(cls, Exception)):
            raise PixNavBenchError(self.message)
        exc = cls.__new__(cls)
        Exception.__init__(exc, self.message)
        exc.__dict__.update(self.attrs)
        raise exc


_CONTEXTS: dict = {}
_MODELS: dict = {}


def scene_contexts(refs: dict[str, SceneRef], needed: list[str], cfg: SimConfig, threads: int) -> dict:
    """The Simulator of each needed scene; those of other scenes beyond KEEP_SCENES are dropped."""
    from pixnav_data.sim.scenes import load_scene

    keys = {sid: (sid, refs[sid].content_hash, cfg, threads) for sid in needed}
    for key in keys.values():  # most recently used last
        if key in _CONTEXTS:
            _CONTEXTS[key] = _CONTEXTS.pop(key)
    for key in [k for k in _CONTEXTS if k not in keys.values()][:max(0, len(_CONTEXTS) - KEEP_SCENES)]:
        del _CONTEXTS[key]
    for sid, key in keys.items():
        if key not in _CONTEXTS:
            _CONTEXTS[key] = Simulator(load_scene(refs[sid]), cfg, n_threads=threads)
    return {sid: _CONTEXTS[key] for sid, key in keys.items()}


def _model(spec: AgentSpec):
    if spec not in _MODELS:
        _MODELS.clear()
        _MODELS[spec] = build_model(spec)
    return _MODELS[spec]


def _render(sims: list[EpisodeSim], cfg: SimConfig) -> dict[str, np.ndarray]:
    """Observations of the active episodes: rgb (B, H0, W0, 3) uint8, depth (B, H0, W0); zeros for ended ones."""
    rgb = np.zeros((len(sims), cfg.height, cfg.width, 3), np.uint8)
    depth = np.zeros((len(sims), cfg.height, cfg.width), np.float32)
    groups: dict[int, list[int]] = {}
    for i, s in enumerate(sims):
        if not s.done:
            groups.setdefault(id(s.sim.renderer), []).append(i)  # one group per scene
    for idx in groups.values():
        rgb[idx], depth[idx] = sims[idx[0]].sim.render_states([sims[i].state for i in idx])
    return {"rgb": rgb, "depth": depth}


def run_batch(job: BatchJob, threads: int = 1, progress=None) -> BatchResult | BatchFailure:
    """Run one batch in this process with ``threads`` threads (the executor's per-worker count);
    returns its records and trajectories, or the error met. (``progress``: the executor's
    queue, unused: progress is counted per batch by the caller.)"""
    try:
        with torch_threads(threads):
            return _run_batch(job, threads)
    except Exception as exc:  # carried to the parent whole: custom exceptions do not unpickle
        if job.in_process:
            raise
        return BatchFailure.of(exc)


def _run_batch(job: BatchJob, threads: int) -> BatchResult:
    t_start = time.perf_counter()
    ctxs = scene_contexts(job.refs, _scenes_needed(job), job.cfg, threads)
    t_loaded = time.perf_counter()
    spec, st = job.spec, job.settings
    best_k = spec.name == BuiltinAgent.FORWARD_STOP and spec.k is None
    model = _model(spec) if spec.registry else None
    agent = make_agent(replace(spec, k=None) if best_k else spec, job.cfg, seed=st.seed, noise_std=st.noise_std,
                       model=model)
    sims = _place_episodes(job, ctxs)
    t_render, t_policy = _step_batch(job, agent, sims)
    records, trajs, k_tables, cross = _score_batch(job, sims, best_k)
    t_end = time.perf_counter()
    params = None if model is None else int(sum(p.numel() for p in model.parameters()))
    timing = BatchTiming(load_s=t_loaded - t_start, render_s=t_render, policy_s=t_policy,
                         harness_s=(t_end - t_loaded) - t_render - t_policy,
                         steps=sum(len(s.actions) for s in sims))
    return BatchResult(run=job.run, batch=job.batch, twin=job.twin, records=records, trajectories=trajs,
                       k_tables=k_tables, cross=cross, parameters=params, timing=timing)


def _scenes_needed(job: BatchJob) -> list[str]:
    """The scenes of the batch's episodes and of their goal donors, in first-use order."""
    donors = job.donors if job.donors is not None else job.episodes
    return list(dict.fromkeys([e.scene for e in job.episodes] + [e.scene for e in donors]))


def _place_episodes(job: BatchJob, ctxs: dict) -> list[EpisodeSim]:
    """Each episode checked against its scene (``episode_sets.check_episode``), given the goal it is
    shown and its own agent at its start."""
    from pixnav_data.episodes import goal_mask

    cfg = job.cfg
    donors = job.donors if job.donors is not None else job.episodes
    sims = []
    for ep, donor, idx, didx in zip(job.episodes, donors, job.indices, job.donor_indices):
        g_rgb, g_depth = check_episode(ctxs[ep.scene], ep, job.source, job.l_from)
        if didx != idx:  # the donor's goal view, re-rendered (and checked) in its own scene
            g_rgb, g_depth = check_episode(ctxs[donor.scene], donor, job.source, job.l_from)
        agent_sim = ctxs[ep.scene].fork()
        agent_sim.place(AgentState(np.asarray(ep.start_position), ep.start_yaw, 0.0))
        sim = EpisodeSim(ep=ep, index=idx, sim=agent_sim, goal_rgb=g_rgb, goal_depth=g_depth,
                         goal_mask=goal_mask(donor.goal_pixel[0], donor.goal_pixel[1], cfg.height, cfg.width),
                         goal_from=didx)
        sim.positions.append(sim.state.position.tolist())
        sim.yaws.append(sim.state.yaw)
        sim.pitches.append(sim.state.pitch)
        sims.append(sim)
    return sims


def _step_batch(job: BatchJob, agent, sims: list[EpisodeSim]) -> tuple[float, float]:
    """Step every episode in lock-step (one batched policy call a step) until each has stopped or
    taken max_steps actions; returns the seconds spent rendering and in the policy."""
    st = job.settings
    t_render = t_policy = 0.0
    batched_model = isinstance(agent, (ModelAgent, AuthorsPixNavAgent))
    state = agent.start(sims, job.batch) if batched_model else agent.start(sims)
    for t in range(st.max_steps):
        active = [s for s in sims if not s.done]
        if not active:
            break
        obs = None
        if agent.needs_observations:
            t0 = time.perf_counter()
            obs = _render(sims, job.cfg)
            t_render += time.perf_counter() - t0
        t0 = time.perf_counter()
        state, actions, outputs = agent.step(state, obs, sims)
        dt = time.perf_counter() - t0
        t_policy += dt
        for i, s in enumerate(sims):
            if s.done:
                continue
            a = int(actions[i])
            s.actions.append(a)
            s.step_times.append(dt / len(active))
            if st.save_trajectories:
                for k, v in outputs.items():
                    s.outputs.setdefault(k, []).append(np.asarray(v[i]).tolist())
            if a == Action.STOP:
                s.done = s.stop_called = True
                continue
            s.collided = s.sim.move(a)
            s.positions.append(s.state.position.tolist())
            s.yaws.append(s.state.yaw)
            s.pitches.append(s.state.pitch)
            if len(s.actions) >= st.max_steps:
                s.done = True
    return t_render, t_policy


def _score_batch(job: BatchJob, sims: list[EpisodeSim], best_k: bool):
    """(records, trajectories, stop tables, cross distances) of the finished episodes: a record
    each, or with forward-stop's best k a table of every stopping step instead."""
    st, cfg = job.settings, job.cfg
    records, trajs, k_tables, cross = [], [], [], []
    others = job.others or [None] * len(sims)
    for s, other in zip(sims, others):
        nav_goal = np.asarray(s.ep.nav_goal)
        if best_k:
            pos = np.asarray(s.positions)
            field_ = s.sim.navmesh.distance_field(nav_goal)
            steps = np.linalg.norm(np.diff(pos, axis=0), axis=1)
            dtg = field_.distances(pos[:-1]).tolist()
            path = np.concatenate([[0.0], np.cumsum(steps)[:-1]]).tolist()
            cross_k = None
            if other is not None:  # the other twin's goal, from the same kind of field as dtg
                cross_k = s.sim.navmesh.distance_field(np.asarray(other)).distances(pos[:-1]).tolist()
            goal = goal_at_robot_height(s.ep.goal_point, s.ep.start_position)
            euclid = np.linalg.norm(pos[:-1] - goal, axis=1).tolist()
            k_tables.append(StopTable(dtg=dtg, path=path, times=s.step_times, cross=cross_k, euclid=euclid))
        else:
            end = np.asarray(s.positions[-1])
            d_T = s.sim.geodesic_distance(end, nav_goal)
            records.append(episode_record(s.ep.id, s.ep.l, walked_length(np.asarray(s.positions)), d_T,
                                          s.stop_called, len(s.actions), s.step_times,
                                          success_distance=cfg.success_distance, require_stop=st.require_stop,
                                          difficulty=s.ep.difficulty, rule=st.success_rule,
                                          dtg_euclid=euclid_to_goal(end, s.ep.goal_point, s.ep.start_position)))
            cross.append(None if other is None else s.sim.geodesic_distance(end, np.asarray(other)))
        trajs.append(_trajectory(s) if st.save_trajectories else None)
    return records, trajs, k_tables, cross


def _trajectory(s: EpisodeSim) -> dict:
    return {"episode_id": s.ep.id, "index": s.index, "scene": s.ep.scene, "goal_from": s.goal_from,
            "positions": s.positions, "yaws": s.yaws, "pitches": s.pitches, "actions": s.actions,
            "stop_called": s.stop_called, "outputs": s.outputs}
