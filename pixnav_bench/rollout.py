"""The rollout harness: runs an agent on a benchmark's episodes in the simulator
and turns what happened into the per-episode records of ``metrics`` (DESIGN §7).

Work units are fixed batches: episodes ``[b * B, (b + 1) * B)`` of the benchmark
(B = ``batch_size``), whatever the number of workers; a worker takes whole
batches, runs all B episodes of one batch in lock-step (one batched policy call per
step) and keeps stepping until each has stopped or reached ``max_steps``. Episodes
that have ended get zero frames and their outputs are ignored, so a batch's
composition, and with it every number, is fixed by the benchmark order. Every
random choice (random agent, observation noise, goal shuffling, untrained weights)
comes from a stream keyed by (seed, episode or batch index), so the metrics and the
trajectories are the same for 1 or W workers.

Episodes of a batch may span scenes: a worker holds the ``Simulator`` of every
scene its batch needs (its own episodes' and, with a goal control, the goal
donors') and keeps up to ``KEEP_SCENES`` more, least recently used dropped first. Benchmark files are
grouped by scene, so a batch rarely needs more than two. Each episode drives its own agent
on its scene (``Simulator.fork``), stepped by ``Simulator.move``; the active episodes of a
scene are rendered in one ray cast (``Simulator.render_states``).

Each episode, before its first step: l is recomputed and the goal view re-rendered
from the stored start (``benchmarks.check_episode``); a mismatch stops the run.
Per step, the policy's wall time is the batched call's time divided by the
episodes it served (amortised; ``latency`` measures batch 1).

Goal controls (``RolloutSettings.goal_control``, ``GoalControl``): ``cross-scene-shuffle``
(``--shuffle-goals``) shows each episode the goal image and mask of another episode drawn by
a seeded derangement of the whole benchmark, so most donors are from another scene;
``same-scene-shuffle`` deranges within each scene, so the goal shows the right apartment
but the wrong place. A scene with one episode has no other goal to give it: that episode
keeps its own goal (a conservative choice: it can only raise the control's score), and the
result lists it (``settings.goal_control_unshuffled``); a benchmark where no scene has two
episodes is refused.

Twins (``benchmarks.Twin``): on a benchmark whose episodes carry twins, a run with goal
control ``none`` (and ``run_twins``) also rolls out every twin. A twin batch is its primary
batch with each twinned episode swapped for its twin (the others run again and are
dropped), under the same batch index and episode indices, so every random stream (the
random agent's, observation noise) and the batch's composition are the primary's: a
policy that ignores the mask acts identically in both. For each pair the harness records
the geodesic from each rollout's end to the *other* twin's navigable goal (``cross``),
read from the same distance fields d_T is, for ``metrics.twin_metrics``.

Threads: each worker gets cores / W threads for torch and Open3D (or ``threads``).

Symbols: B episodes of a batch, S steps of an episode, H0 x W0 the simulator's image.
"""

from __future__ import annotations

import enum
import hashlib
import math
import sys
import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np
from tqdm import tqdm

from pixnav_data.sim.agent import AgentState
from pixnav_data.sim.config import Action, SimConfig
from pixnav_data.sim.simulator import Simulator
from pixnav_data.sim.errors import PixNavDataError
from pixnav_data.executor import Executor

from .agents import (AgentSpec, AuthorsPixNavAgent, ModelAgent, build_model, check_spec, make_agent, stream_seed,
                     torch_threads)
from .benchmarks import TWIN_SUFFIX, BenchEpisode, Benchmark, check_episode, resolve_refs
from .errors import BenchConfigError, PixNavBenchError
from .metrics import episode_metrics, episode_record, walked_length

#: seed-key tag of the goal derangement (cross-scene) and of the per-scene ones (same-scene)
SHUFFLE_TAG = 0x73687566
SAME_SCENE_TAG = 0x73616D65


class GoalControl(str, enum.Enum):
    """Which goal an episode is shown (see the module docstring)."""

    NONE = "none"
    SAME_SCENE = "same-scene-shuffle"
    CROSS_SCENE = "cross-scene-shuffle"
#: scene contexts a worker keeps beyond the ones its current batch needs
KEEP_SCENES = 3


@dataclass(frozen=True)
class RolloutSettings:
    """Settings of one rollout run (recorded in the result)."""

    max_steps: int = 64
    """an episode ends on stop or after this many steps"""
    batch_size: int = 8
    """episodes per policy batch (fixed groups in benchmark order)"""
    seed: int = 0
    """seed of every random stream of the run"""
    noise_std: float = 0.0
    """std of Gaussian noise on the [0, 1]-scaled RGB and depth inputs"""
    goal_control: GoalControl = GoalControl.NONE
    """none, same-scene-shuffle or cross-scene-shuffle (another episode's goal image and mask)"""
    require_stop: bool = False
    """success needs the agent to have called stop (Habitat's rule)"""
    save_trajectories: bool = False
    """keep per-episode positions, actions and model outputs"""
    run_twins: bool = True
    """on a benchmark with twins and goal control none, roll the twins out too"""

    def __post_init__(self):
        try:
            object.__setattr__(self, "goal_control", GoalControl(self.goal_control))
        except ValueError:
            raise BenchConfigError("--goal-control", f"{self.goal_control!r} is not one of "
                                                     f"{', '.join(g.value for g in GoalControl)}") from None
        for name in ("max_steps", "batch_size"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise BenchConfigError(f"--{name.replace('_', '-')}", f"must be an integer >= 1, got {v!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise BenchConfigError("--seed", f"must be an integer >= 0, got {self.seed!r}")
        if not (isinstance(self.noise_std, (int, float)) and math.isfinite(self.noise_std) and self.noise_std >= 0):
            raise BenchConfigError("--noise-std", f"must be a number >= 0, got {self.noise_std!r}")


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


@dataclass
class RolloutRun:
    """What one run produced: records (metrics.RECORD_KEYS) and trajectories in benchmark order."""

    spec: AgentSpec
    settings: RolloutSettings
    records: list[dict]
    trajectories: list[dict]
    timing: dict
    parameters: int | None = None
    k: int | None = None
    """forward-stop: the k used (the best one when none was given)"""
    twin_records: list[dict] | None = None
    """records of the twins' rollouts (ids with TWIN_SUFFIX), None when no twin ran"""
    cross: dict[str, list] | None = None
    """primary id -> [geodesic from its rollout's end to the twin's goal, from the twin's end to its goal]
    (None = infinite)"""
    unshuffled: list[str] = field(default_factory=list)
    """same-scene-shuffle: episodes that kept their own goal (the only one of their scene)"""


def derangement(n: int, seed: int, rng: np.random.Generator | None = None) -> list[int]:
    """A seeded permutation of range(n) without fixed points (n >= 2): donor of each episode."""
    if n < 2:
        raise BenchConfigError("--goal-control", f"cross-scene-shuffle needs at least 2 episodes, got {n}")
    rng = rng if rng is not None else np.random.default_rng(stream_seed(seed, SHUFFLE_TAG, n))
    while True:
        p = rng.permutation(n)
        if not np.any(p == np.arange(n)):
            return [int(v) for v in p]


def same_scene_donors(eps: list[BenchEpisode], seed: int) -> tuple[list[int], list[str]]:
    """Donor of each episode drawn within its scene (a seeded derangement per scene, its stream
    keyed by (seed, scene id, episodes in the scene)), and the ids of the episodes that keep their
    own goal because their scene has no other. BenchConfigError when no scene has two episodes."""
    by_scene: dict[str, list[int]] = {}
    for i, e in enumerate(eps):
        by_scene.setdefault(e.scene, []).append(i)
    donors = list(range(len(eps)))
    kept = []
    for sid, idx in by_scene.items():
        if len(idx) < 2:
            kept.append(eps[idx[0]].id)
            continue
        key = int.from_bytes(hashlib.sha256(sid.encode()).digest()[:4], "little")
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(SAME_SCENE_TAG, key, len(idx))))
        for i, j in zip(idx, derangement(len(idx), seed, rng)):
            donors[i] = idx[j]
    if len(kept) == len(by_scene):
        raise BenchConfigError("--goal-control", "same-scene-shuffle needs a scene with at least 2 episodes; "
                               f"each of the {len(by_scene)} scene(s) has one")
    return donors, kept


def goal_donors(eps: list[BenchEpisode], st: RolloutSettings) -> tuple[list[int] | None, list[str]]:
    """The donor index of each episode under ``st.goal_control`` (None: own goals) and the kept ids."""
    if st.goal_control is GoalControl.CROSS_SCENE:
        return derangement(len(eps), st.seed), []
    if st.goal_control is GoalControl.SAME_SCENE:
        return same_scene_donors(eps, st.seed)
    return None, []


# ---------------------------------------------------------------------------
# worker side (one batch)

_CONTEXTS: dict = {}
_MODELS: dict = {}


def _contexts(refs: dict, needed: list[str], cfg: SimConfig, threads: int) -> dict:
    """The Simulator of each needed scene; those of other scenes beyond KEEP_SCENES are dropped."""
    from pixnav_data.generate import ref_from_dict
    from pixnav_data.sim.scenes import load_scene

    keys = {sid: (sid, refs[sid]["content_hash"], cfg, threads) for sid in needed}
    for key in keys.values():  # most recently used last
        if key in _CONTEXTS:
            _CONTEXTS[key] = _CONTEXTS.pop(key)
    for key in [k for k in _CONTEXTS if k not in keys.values()][:max(0, len(_CONTEXTS) - KEEP_SCENES)]:
        del _CONTEXTS[key]
    for sid, key in keys.items():
        if key not in _CONTEXTS:
            _CONTEXTS[key] = Simulator(load_scene(ref_from_dict(refs[sid])), cfg, n_threads=threads)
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


def _error_payload(exc: BaseException) -> dict:
    return {"module": type(exc).__module__, "qualname": type(exc).__qualname__, "message": str(exc),
            "attrs": dict(getattr(exc, "__dict__", {}))}


def _reraise(payload: dict):
    """Raise, in the parent, the error a worker met (same class, message and attributes)."""
    import importlib

    cls = getattr(importlib.import_module(payload["module"]), payload["qualname"], None)
    if not (isinstance(cls, type) and issubclass(cls, Exception)):
        raise PixNavBenchError(payload["message"])
    exc = cls.__new__(cls)
    Exception.__init__(exc, payload["message"])
    exc.__dict__.update(payload["attrs"])
    raise exc


def run_batch(job: dict, threads: int = 1, progress=None) -> dict:
    """Run one batch in this process with ``threads`` threads (the executor's per-worker count);
    returns its records and trajectories, or the error met. (``progress``: the executor's
    queue, unused: progress is counted per batch by the caller.)"""
    try:
        with torch_threads(threads):
            return _run_batch(job, threads)
    except Exception as exc:  # carried to the parent whole: custom exceptions do not unpickle
        if job.get("in_process"):
            raise
        return {"error": _error_payload(exc)}


def _run_batch(job: dict, threads: int) -> dict:
    from pixnav_data.episodes import goal_mask

    t_start = time.perf_counter()
    cfg: SimConfig = job["cfg"]
    spec: AgentSpec = job["spec"]
    st: RolloutSettings = job["settings"]
    eps = [BenchEpisode.from_dict(e) for e in job["episodes"]]
    donors = [BenchEpisode.from_dict(e) for e in job["donors"]] if job["donors"] else eps
    needed = list(dict.fromkeys([e.scene for e in eps] + [e.scene for e in donors]))
    ctxs = _contexts(job["refs"], needed, cfg, threads)
    t_loaded = time.perf_counter()
    best_k = spec.name == "forward-stop" and spec.k is None
    model = _model(spec) if spec.registry else None
    agent = make_agent(replace(spec, k=None) if best_k else spec, cfg, seed=st.seed, noise_std=st.noise_std,
                       model=model)
    sims = []
    for ep, donor, idx, didx in zip(eps, donors, job["indices"], job["donor_indices"]):
        g_rgb, g_depth = check_episode(ctxs[ep.scene], ep, job["source"], job["l_from"])
        if donor is not ep:  # the donor's goal view, re-rendered (and checked) in its own scene
            g_rgb, g_depth = check_episode(ctxs[donor.scene], donor, job["source"], job["l_from"])
        agent_sim = ctxs[ep.scene].fork()
        agent_sim.place(AgentState(np.asarray(ep.start_position), ep.start_yaw, 0.0))
        sim = EpisodeSim(ep=ep, index=idx, sim=agent_sim, goal_rgb=g_rgb, goal_depth=g_depth,
                         goal_mask=goal_mask(donor.goal_pixel[0], donor.goal_pixel[1], cfg.height, cfg.width),
                         goal_from=didx)
        sim.positions.append(sim.state.position.tolist())
        sim.yaws.append(sim.state.yaw)
        sim.pitches.append(sim.state.pitch)
        sims.append(sim)
    t_render = t_policy = 0.0
    batched_model = isinstance(agent, (ModelAgent, AuthorsPixNavAgent))
    state = agent.start(sims, job["batch"]) if batched_model else agent.start(sims)
    for t in range(st.max_steps):
        active = [s for s in sims if not s.done]
        if not active:
            break
        obs = None
        if agent.needs_observations:
            t0 = time.perf_counter()
            obs = _render(sims, cfg)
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
    records, trajs, k_tables, cross = [], [], [], []
    others = job.get("others") or [None] * len(sims)
    for s, other in zip(sims, others):
        nav_goal = np.asarray(s.ep.nav_goal)
        if best_k:
            pos = np.asarray(s.positions)
            field_ = s.sim.navmesh.distance_field(nav_goal)
            steps = np.linalg.norm(np.diff(pos, axis=0), axis=1)
            table = {"dtg": field_.distances(pos[:-1]).tolist(),
                     "path": np.concatenate([[0.0], np.cumsum(steps)[:-1]]).tolist(), "times": s.step_times}
            if other is not None:  # the other twin's goal, from the same kind of field as dtg
                table["cross"] = s.sim.navmesh.distance_field(np.asarray(other)).distances(pos[:-1]).tolist()
            k_tables.append(table)
        else:
            end = np.asarray(s.positions[-1])
            d_T = s.sim.geodesic_distance(end, nav_goal)
            records.append(episode_record(s.ep.id, s.ep.l, walked_length(np.asarray(s.positions)), d_T,
                                          s.stop_called, len(s.actions), s.step_times,
                                          success_distance=cfg.success_distance, require_stop=st.require_stop))
            cross.append(None if other is None else s.sim.geodesic_distance(end, np.asarray(other)))
        trajs.append(_trajectory(s) if st.save_trajectories else None)
    t_end = time.perf_counter()
    params = None if model is None else int(sum(p.numel() for p in model.parameters()))
    return {"batch": job["batch"], "run": job["run"], "twin": job.get("twin", False), "records": records,
            "trajectories": trajs, "k_tables": k_tables, "cross": cross, "parameters": params,
            "timing": {"load_s": t_loaded - t_start, "render_s": t_render, "policy_s": t_policy,
                       "harness_s": (t_end - t_loaded) - t_render - t_policy,
                       "steps": sum(len(s.actions) for s in sims)}}


def _trajectory(s: EpisodeSim) -> dict:
    return {"episode_id": s.ep.id, "index": s.index, "scene": s.ep.scene, "goal_from": s.goal_from,
            "positions": s.positions, "yaws": s.yaws, "pitches": s.pitches, "actions": s.actions,
            "stop_called": s.stop_called, "outputs": s.outputs}


# ---------------------------------------------------------------------------
# parent side


def _best_k(run_items: list[dict], eps: list[BenchEpisode], cfg: SimConfig, st: RolloutSettings):
    """forward-stop without k: the k in 0 .. max_steps-1 with the best overall SR, then SPL (ties: smaller k)."""
    tables = [t for item in run_items for t in item["k_tables"]]
    best, best_key = 0, None
    for k in range(st.max_steps):
        sr = spl = 0.0
        for ep, t in zip(eps, tables):
            if k >= len(t["dtg"]):
                continue
            m = episode_metrics(ep.l, t["path"][k], t["dtg"][k], True, cfg.success_distance, st.require_stop)
            sr += m["success"]
            spl += m["spl"]
        key = (sr, spl)
        if best_key is None or key > best_key:
            best, best_key = k, key
    records = [episode_record(ep.id, ep.l, t["path"][best], t["dtg"][best], True, best + 1,
                              t["times"][:best + 1], success_distance=cfg.success_distance,
                              require_stop=st.require_stop) for ep, t in zip(eps, tables)]
    return best, records


def _cut_trajectory(traj: dict, k: int) -> dict:
    return {**traj, "positions": traj["positions"][:k + 1], "yaws": traj["yaws"][:k + 1],
            "pitches": traj["pitches"][:k + 1], "actions": [int(Action.MOVE_FORWARD)] * k + [int(Action.STOP)],
            "stop_called": True}


def run_many(bench: Benchmark, items: list[tuple[AgentSpec, RolloutSettings]], *,
             scenes_root=None, allow_untextured: bool = False, workers: int = 1, executor: str = "local",
             threads: int | None = None, progress: bool = False) -> list[RolloutRun]:
    """Run several (agent, settings) pairs on one benchmark, sharing one pool of workers.

    ``threads``: torch and Open3D threads per worker (default cores / W). torch's CPU
    matrix products split their sums by thread count, so a model's predicted floats can
    differ in the last bits between thread counts (actions, poses and metrics did not in
    our tests); give the same ``threads`` to get bit-identical predictions for any W.

    Raises GeodesicMismatchError / BenchmarkFileError when the benchmark no longer
    matches the simulator or its scenes, BenchConfigError for impossible settings.
    """
    from pixnav_data.generate import ref_to_dict

    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise BenchConfigError("--workers", f"must be an integer >= 1, got {workers!r}")
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
        raise BenchConfigError("--threads", f"must be an integer >= 1, got {threads!r}")
    for spec, st in items:
        check_spec(spec, st.max_steps)
    refs = {sid: ref_to_dict(r) for sid, r in resolve_refs(bench, scenes_root, allow_untextured).items()}
    eps = bench.episodes
    jobs, kept = [], {}
    for run, (spec, st) in enumerate(items):
        donors, kept[run] = goal_donors(eps, st)
        twins = twins_run(bench, st)
        for b, lo in enumerate(range(0, len(eps), st.batch_size)):
            idx = list(range(lo, min(lo + st.batch_size, len(eps))))
            job = {"run": run, "batch": b, "cfg": bench.sim_config, "spec": spec, "settings": st,
                   "episodes": [eps[i].to_dict() for i in idx], "indices": idx,
                   "donors": [eps[donors[i]].to_dict() for i in idx] if donors else None,
                   "donor_indices": [donors[i] for i in idx] if donors else idx,
                   "refs": refs, "source": bench.source, "l_from": bench.l_from,
                   "in_process": workers == 1 and executor == "local"}
            if twins:
                job["others"] = [None if eps[i].twin is None else list(eps[i].twin.nav_goal) for i in idx]
                jobs.append(job)
                if any(eps[i].twin is not None for i in idx):
                    # the same batch with each twinned episode swapped for its twin (same indices, same streams)
                    jobs.append({**job, "twin": True,
                                 "episodes": [(eps[i].twin_episode() if eps[i].twin else eps[i]).to_dict()
                                              for i in idx],
                                 "others": [list(eps[i].nav_goal) if eps[i].twin else None for i in idx],
                                 "keep": [eps[i].twin is not None for i in idx]})
            else:
                jobs.append(job)
    # batch-major order: the runs of a sweep share each batch's scenes while they are loaded
    jobs.sort(key=lambda j: (j["batch"], j["run"], j.get("twin", False)))
    ex = Executor(executor, workers, threads=threads, passthrough=(PixNavDataError, PixNavBenchError))
    out: dict[tuple[int, int, bool], dict] = {}
    t0 = time.perf_counter()
    bar = tqdm(total=sum(len(j["episodes"]) for j in jobs), unit="ep", desc="episodes", disable=not progress,
               file=sys.stderr, dynamic_ncols=True, smoothing=0.1)
    try:
        for _, res in ex.map(run_batch, [(j,) for j in jobs]):
            if "error" in res:
                _reraise(res["error"])
            out[(res["run"], res["batch"], res["twin"])] = res
            bar.update(len(res["records"]) or len(res["k_tables"]))
    finally:
        bar.close()
        ex.close()
    wall = time.perf_counter() - t0
    runs = []
    for run, (spec, st) in enumerate(items):
        parts = [out[k] for k in sorted(k for k in out if k[0] == run and not k[2])]
        twin_parts = {k[1]: out[k] for k in out if k[0] == run and k[2]}
        records = [r for p in parts for r in p["records"]]
        trajs = [t for p in parts for t in p["trajectories"]] if st.save_trajectories else []
        k = spec.k
        if spec.name == "forward-stop" and spec.k is None:
            k, records = _best_k(parts, eps, bench.sim_config, st)
            trajs = [_cut_trajectory(t, k) for t in trajs]
        twin_records, cross = (_twin_outcomes(parts, twin_parts, jobs, run, k if spec.name == "forward-stop"
                                              and spec.k is None else None, eps, bench.sim_config, st)
                               if twins_run(bench, st) else (None, None))
        every = parts + [twin_parts[b] for b in sorted(twin_parts)]  # twin rollouts cost time too
        timing = {key: float(sum(p["timing"][key] for p in every))
                  for key in ("load_s", "render_s", "policy_s", "harness_s")}
        timing.update(steps=int(sum(p["timing"]["steps"] for p in every)), episodes=len(records),
                      wall_s=wall, workers=workers, threads=ex.threads)
        runs.append(RolloutRun(spec=spec, settings=st, records=records, trajectories=trajs, timing=timing,
                               parameters=parts[0]["parameters"], k=k, twin_records=twin_records, cross=cross,
                               unshuffled=kept[run]))
    return runs


def twins_run(bench: Benchmark, st: RolloutSettings) -> bool:
    """Whether a run of these settings on this benchmark rolls the twins out too."""
    return st.run_twins and st.goal_control is GoalControl.NONE and bench.has_twins


def _finite_or_none(d: float) -> float | None:
    return float(d) if math.isfinite(d) else None


def _twin_outcomes(parts: list[dict], twin_parts: dict[int, dict], jobs: list[dict], run: int, best_k: int | None,
                   eps: list[BenchEpisode], cfg: SimConfig, st: RolloutSettings):
    """(records of the twins' rollouts in benchmark order, {primary id: [cross of its rollout, cross of the
    twin's]}); with forward-stop's best k both read at that k."""
    keep = {j["batch"]: j["keep"] for j in jobs if j["run"] == run and j.get("twin")}
    # every primary rollout's cross distance, in benchmark order
    if best_k is None:
        primary_cross = [c for p in parts for c in p["cross"]]
    else:
        primary_cross = [t["cross"][best_k] if "cross" in t else None for p in parts for t in p["k_tables"]]
    twin_records, twin_cross = [], {}
    for b in sorted(twin_parts):
        part = twin_parts[b]
        lo = b * st.batch_size
        for j, kept in enumerate(keep[b]):
            if not kept:
                continue
            twin = eps[lo + j].twin_episode()
            if best_k is None:
                twin_records.append(part["records"][j])
                twin_cross[lo + j] = part["cross"][j]
            else:
                t = part["k_tables"][j]
                twin_records.append(episode_record(twin.id, twin.l, t["path"][best_k], t["dtg"][best_k], True,
                                                   best_k + 1, t["times"][:best_k + 1],
                                                   success_distance=cfg.success_distance,
                                                   require_stop=st.require_stop))
                twin_cross[lo + j] = t["cross"][best_k]
    cross = {eps[i].id: [_finite_or_none(primary_cross[i]), _finite_or_none(c)] for i, c in sorted(twin_cross.items())}
    return twin_records, cross


def rollout(bench: Benchmark, spec: AgentSpec, settings: RolloutSettings | None = None, **kw) -> RolloutRun:
    """One agent on one benchmark (see ``run_many``)."""
    return run_many(bench, [(spec, settings or RolloutSettings())], **kw)[0]


def result_settings(run: RolloutRun, bench: Benchmark, *, workers: int, executor: str,
                    scenes_root=None) -> dict:
    """Every setting of a run, as the result file records it."""
    st = run.settings
    d = {**run.spec.describe(), **asdict(st), "goal_control": st.goal_control.value,
         "success_distance": bench.sim_config.success_distance,
         "device": run.spec.device, "workers": workers, "threads": run.timing["threads"], "executor": executor,
         "benchmark_source": bench.source, "benchmark_version": bench.version,
         "scenes_root": None if scenes_root is None else str(scenes_root),
         "sim_config": bench.sim_config.to_dict(), "timing": run.timing}
    if st.goal_control is GoalControl.SAME_SCENE:
        d["goal_control_unshuffled"] = list(run.unshuffled)
    if run.twin_records is not None:
        d["twins"] = {"pairs": len(run.twin_records), "twin_suffix": TWIN_SUFFIX}
    if run.spec.name == "forward-stop":
        d["k"] = run.k
        d["k_selected"] = "given" if run.spec.k is not None else "best on this benchmark (upper bound)"
    if run.spec.registry and d.get("history") is None:
        d["history"] = 64
    return d
