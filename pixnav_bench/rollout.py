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
from the stored start (``episode_sets.check_episode``); a mismatch stops the run.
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

Twins (``episode_sets.Twin``): on a benchmark whose episodes carry twins, a run with goal
control ``none`` (and ``run_twins``) also rolls out every twin. A twin batch is its primary
batch with each twinned episode swapped for its twin (the others run again and are
dropped), under the same batch index and episode indices, so every random stream (the
random agent's, observation noise) and the batch's composition are the primary's: a
policy that ignores the mask acts identically in both. For each pair the harness records
the geodesic from each rollout's end to the *other* twin's navigable goal (``cross``),
read from the same distance fields d_T is, for ``metrics.twin_metrics``.

Threads: each worker gets cores / W threads for torch and Open3D (or ``threads``).

This module is the parent side (goal donors, the batch jobs, gathering the runs);
one batch on a worker (``BatchJob`` in, ``BatchResult`` out, both frozen dataclasses that
pickle as they are) is ``pixnav_bench.rollout_batch``.

Symbols: B episodes of a batch, S steps of an episode, H0 x W0 the simulator's image.
"""

from __future__ import annotations

import hashlib
import math
import sys
import time
from dataclasses import asdict, dataclass, field, replace

import numpy as np
from tqdm import tqdm

from pixnav_core.executor import Executor
from pixnav_data import DEFAULT_HISTORY
from pixnav_data.sim.config import Action, SimConfig

from .agents import AgentSpec, BuiltinAgent, check_spec, stream_seed
from .episode_sets import TWIN_SUFFIX, BenchEpisode, Benchmark, resolve_refs
from .errors import BenchConfigError
from .metrics import episode_metrics, episode_record
from .rollout_batch import (KEEP_SCENES, BatchFailure, BatchJob, BatchResult, EpisodeSim,  # noqa: F401 (re-exported)
                            StopTable, run_batch)
from .rollout_settings import GoalControl, RolloutSettings

#: seed-key tag of the goal derangement (cross-scene) and of the per-scene ones (same-scene)
SHUFFLE_TAG = 0x73687566
SAME_SCENE_TAG = 0x73616D65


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
# parent side


def _best_k(run_items: list[BatchResult], eps: list[BenchEpisode], cfg: SimConfig, st: RolloutSettings):
    """forward-stop without k: the k in 0 .. max_steps-1 with the best overall SR, then SPL (ties: smaller k)."""
    tables = [t for item in run_items for t in item.k_tables]
    best, best_key = 0, None
    for k in range(st.max_steps):
        sr = spl = 0.0
        for ep, t in zip(eps, tables):
            if k >= len(t.dtg):
                continue
            m = episode_metrics(ep.l, t.path[k], t.dtg[k], True, cfg.success_distance, st.require_stop,
                                rule=st.success_rule, dtg_euclid=None if t.euclid is None else t.euclid[k])
            sr += m["success"]
            spl += m["spl"]
        key = (sr, spl)
        if best_key is None or key > best_key:
            best, best_key = k, key
    return best, [_stopped_at(ep, t, best, cfg, st) for ep, t in zip(eps, tables)]


def _stopped_at(ep: BenchEpisode, t: StopTable, k: int, cfg: SimConfig, st: RolloutSettings) -> dict:
    """The record of an episode that stops after its first k forward steps (forward-stop's best k)."""
    return episode_record(ep.id, ep.l, t.path[k], t.dtg[k], True, k + 1, t.times[:k + 1],
                          success_distance=cfg.success_distance, require_stop=st.require_stop,
                          difficulty=ep.difficulty, rule=st.success_rule, dtg_euclid=None if t.euclid is None else t.euclid[k])


def _cut_trajectory(traj: dict, k: int) -> dict:
    return {**traj, "positions": traj["positions"][:k + 1], "yaws": traj["yaws"][:k + 1],
            "pitches": traj["pitches"][:k + 1], "actions": [int(Action.MOVE_FORWARD)] * k + [int(Action.STOP)],
            "stop_called": True}


def run_many(bench: Benchmark, items: list[tuple[AgentSpec, RolloutSettings]], *,
             scenes_root=None, allow_untextured: bool = False, workers: int = 1, executor: str = "local",
             threads: int | None = None, progress: bool = False, store=None) -> list[RolloutRun]:
    """Run several (agent, settings) pairs on one benchmark, sharing one pool of workers.

    ``store`` (a ``batch_store.BatchStore``, open): batches it holds are taken from it, not run
    again, and each batch run is put there as it finishes, so a killed run can be resumed.

    ``threads``: torch and Open3D threads per worker (default cores / W). torch's CPU
    matrix products split their sums by thread count, so a model's predicted floats can
    differ in the last bits between thread counts (actions, poses and metrics did not in
    our tests); give the same ``threads`` to get bit-identical predictions for any W.

    Raises GeodesicMismatchError / BenchmarkFileError when the benchmark no longer
    matches the simulator or its scenes, BenchConfigError for impossible settings.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise BenchConfigError("--workers", f"must be an integer >= 1, got {workers!r}")
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int) or threads < 1):
        raise BenchConfigError("--threads", f"must be an integer >= 1, got {threads!r}")
    for spec, st in items:
        check_spec(spec, st.max_steps)
    refs = resolve_refs(bench, scenes_root, allow_untextured)
    eps = bench.episodes
    kept = {}
    jobs = []
    for run, (spec, st) in enumerate(items):
        donors, kept[run] = goal_donors(eps, st)
        jobs += batch_jobs(bench, run, spec, st, donors, refs, in_process=workers == 1 and executor == "local")
    # batch-major order: the runs of a sweep share each batch's scenes while they are loaded
    jobs.sort(key=lambda j: (j.batch, j.run, j.twin))
    ex = Executor(executor, workers, threads=threads)
    out: dict[tuple[int, int, bool], BatchResult] = {}
    if store is not None:
        wanted = {(j.run, j.batch, j.twin) for j in jobs}
        out = {k: v for k, v in store.done().items() if k in wanted}
    todo = [j for j in jobs if (j.run, j.batch, j.twin) not in out]
    t0 = time.perf_counter()
    bar = tqdm(total=sum(len(j.episodes) for j in jobs), unit="ep", desc="episodes", disable=not progress,
               file=sys.stderr, dynamic_ncols=True, smoothing=0.1,
               initial=sum(len(j.episodes) for j in jobs if (j.run, j.batch, j.twin) in out))
    try:
        for _, res in ex.map(run_batch, [(j,) for j in todo]):
            if isinstance(res, BatchFailure):
                res.reraise()
            out[(res.run, res.batch, res.twin)] = res
            if store is not None:
                store.put(res)
            bar.update(len(res.records) or len(res.k_tables))
    finally:
        bar.close()
        ex.close()
    wall = time.perf_counter() - t0
    runs = []
    for run, (spec, st) in enumerate(items):
        parts = [out[k] for k in sorted(k for k in out if k[0] == run and not k[2])]
        twin_parts = {k[1]: out[k] for k in out if k[0] == run and k[2]}
        records = [r for p in parts for r in p.records]
        trajs = [t for p in parts for t in p.trajectories] if st.save_trajectories else []
        k = spec.k
        if spec.name == BuiltinAgent.FORWARD_STOP and spec.k is None:
            k, records = _best_k(parts, eps, bench.sim_config, st)
            trajs = [_cut_trajectory(t, k) for t in trajs]
        twin_records, cross = (_twin_outcomes(parts, twin_parts, jobs, run, k if spec.name == BuiltinAgent.FORWARD_STOP
                                              and spec.k is None else None, eps, bench.sim_config, st)
                               if twins_run(bench, st) else (None, None))
        every = parts + [twin_parts[b] for b in sorted(twin_parts)]  # twin rollouts cost time too
        timing = {key: float(sum(getattr(p.timing, key) for p in every))
                  for key in ("load_s", "render_s", "policy_s", "harness_s")}
        timing.update(steps=int(sum(p.timing.steps for p in every)), episodes=len(records),
                      wall_s=wall, workers=workers, threads=ex.threads)
        runs.append(RolloutRun(spec=spec, settings=st, records=records, trajectories=trajs, timing=timing,
                               parameters=parts[0].parameters, k=k, twin_records=twin_records, cross=cross,
                               unshuffled=kept[run]))
    return runs


def batch_jobs(bench: Benchmark, run: int, spec: AgentSpec, st: RolloutSettings, donors: list[int] | None,
               refs: dict, *, in_process: bool) -> list[BatchJob]:
    """The fixed batches of one (agent, settings) pair: episodes [b * B, (b + 1) * B), each shown
    its donor's goal under a goal control; with twins, after each batch that has one its twin job
    (each twinned episode swapped for its twin, same indices and so the same random streams)."""
    eps = bench.episodes
    twins = twins_run(bench, st)
    jobs = []
    for b, lo in enumerate(range(0, len(eps), st.batch_size)):
        idx = tuple(range(lo, min(lo + st.batch_size, len(eps))))
        job = BatchJob(run=run, batch=b, cfg=bench.sim_config, spec=spec, settings=st,
                       episodes=tuple(eps[i] for i in idx), indices=idx,
                       donors=tuple(eps[donors[i]] for i in idx) if donors else None,
                       donor_indices=tuple(donors[i] for i in idx) if donors else idx,
                       refs=refs, source=bench.source, l_from=bench.l_from, in_process=in_process)
        if not twins:
            jobs.append(job)
            continue
        job = replace(job, others=tuple(None if eps[i].twin is None else eps[i].twin.nav_goal for i in idx))
        jobs.append(job)
        if any(eps[i].twin is not None for i in idx):
            jobs.append(replace(job, twin=True,
                                episodes=tuple(eps[i].twin_episode() if eps[i].twin else eps[i] for i in idx),
                                others=tuple(eps[i].nav_goal if eps[i].twin else None for i in idx),
                                keep=tuple(eps[i].twin is not None for i in idx)))
    return jobs


def twins_run(bench: Benchmark, st: RolloutSettings) -> bool:
    """Whether a run of these settings on this benchmark rolls the twins out too."""
    return st.run_twins and st.goal_control is GoalControl.NONE and bench.has_twins


def _finite_or_none(d: float) -> float | None:
    return float(d) if math.isfinite(d) else None


def _twin_outcomes(parts: list[BatchResult], twin_parts: dict[int, BatchResult], jobs: list[BatchJob], run: int,
                   best_k: int | None, eps: list[BenchEpisode], cfg: SimConfig, st: RolloutSettings):
    """(records of the twins' rollouts in benchmark order, {primary id: [cross of its rollout, cross of the
    twin's]}); with forward-stop's best k both read at that k."""
    keep = {j.batch: j.keep for j in jobs if j.run == run and j.twin}
    # every primary rollout's cross distance, in benchmark order
    if best_k is None:
        primary_cross = [c for p in parts for c in p.cross]
    else:
        primary_cross = [t.cross[best_k] if t.cross is not None else None for p in parts for t in p.k_tables]
    twin_records, twin_cross = [], {}
    for b in sorted(twin_parts):
        part = twin_parts[b]
        lo = b * st.batch_size
        for j, kept in enumerate(keep[b]):
            if not kept:
                continue
            twin = eps[lo + j].twin_episode()
            if best_k is None:
                twin_records.append(part.records[j])
                twin_cross[lo + j] = part.cross[j]
            else:
                t = part.k_tables[j]
                twin_records.append(_stopped_at(twin, t, best_k, cfg, st))
                twin_cross[lo + j] = t.cross[best_k]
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
         "success_rule": st.success_rule.value,
         "success_distance": bench.sim_config.success_distance,
         "device": run.spec.device, "workers": workers, "threads": run.timing["threads"], "executor": executor,
         "benchmark_source": bench.source, "benchmark_version": bench.version,
         "scenes_root": None if scenes_root is None else str(scenes_root),
         "sim_config": bench.sim_config.to_dict(), "timing": run.timing}
    if st.goal_control is GoalControl.SAME_SCENE:
        d["goal_control_unshuffled"] = list(run.unshuffled)
    if run.twin_records is not None:
        d["twins"] = {"pairs": len(run.twin_records), "twin_suffix": TWIN_SUFFIX}
    if run.spec.name == BuiltinAgent.FORWARD_STOP:
        d["k"] = run.k
        d["k_selected"] = "given" if run.spec.k is not None else "best on this benchmark (upper bound)"
    if run.spec.registry and d.get("history") is None:
        d["history"] = DEFAULT_HISTORY
    return d
