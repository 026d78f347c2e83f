"""Dataset generation: capacity probes, shard work units, executors, resume (DESIGN §4–5).

A run writes one split of a dataset folder::

    DIR/
      manifest.json                 written last, when every shard of the run is done
      shards/<split>-NNNNN.mcap     one scene each, renamed into place when complete
      shards/.<split>-NNNNN.mcap.*.tmp  a shard being written (one per attempt; removed when the
                                    run ends and by the next run)
      .work/<split>/plan.json       the plan, fixed when the run starts (resume reuses it)
      .work/<split>/NNNNN.json      a finished shard's index and rejection counts
      .work/<split>/probes/*.json   capacity probes per scene (cached for resume)

``.work/<split>`` is removed once the manifest holds the split, so a finished
dataset is exactly the manifest plus its shards. ``--resume`` keeps every shard whose
sidecar matches its file, and a shard without one (finished while a Ctrl-C shut the run
down) when ``shard_recovery`` recognises it by its own contents.

Determinism: every random choice flows from ``numpy.random.SeedSequence(seed,
spawn_key=(split key, shard, attempt))`` (and ``("probe", scene hash)`` for the
capacity probes), never from worker identity or completion order, so the same
seed gives the same bytes whatever the executor or number of workers. Progress
(episodes, from every worker, through a queue) goes to stderr only.

Threads: with W workers on C cores each worker gives Open3D, numba and torch
max(1, C // W) threads (DESIGN §10: processes times threads must not exceed cores).

A run has two halves: ``plan_split`` fixes the plan (``pixnav_data.planning``: settings,
quotas, shard plans; re-exported here) from the capacity probes, or reads it back on
``--resume``; ``run_split`` calibrates, checks the disk and runs the shards. The work units
(``probe_scene``, ``calibrate``, ``run_shard``) take and return frozen dataclasses
(``SceneRef``, ``SimConfig``, ``GenSettings``, ``ShardPlan``, ``Calibration``, ``ShardResult``),
which pickle to worker processes and Ray tasks as they are; dicts are for the files only
(plan, probe cache, shard sidecars, manifest).
"""

from __future__ import annotations

import hashlib
import heapq
import json
import math
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pixnav_core.errors import WorkerError
from pixnav_core.executor import Executor, available_cores, set_threads
from pixnav_core.outputs import FREE_BYTES_ENV, free_bytes, human_bytes  # noqa: F401 (pixnav_data.generate's names)

from .sim.config import Difficulty, SimConfig
from .errors import GenerationError
from .planning import (ATTEMPT_CAP, ATTEMPT_MARGIN, MIN_CAPACITY, PLAN_VERSION, PLAN_VERSIONS,  # noqa: F401
                       PROBE_ATTEMPTS, PROBE_STEP, GenSettings, Plan, ShardPlan, capacities, difficulty_totals,
                       make_plan, probe_needed, shard_count)
from .scene_use import unused_note, unused_scenes
from .sampler_stream import generator_version, stream_entry
from .sim.scenes import SceneRef, load_scene

if TYPE_CHECKING:
    from .shards import ShardInfo

#: head-room on the disk projection
DISK_MARGIN = 1.05


def split_key(split: str) -> int:
    """A stable 32-bit integer for a split name, for seed keys."""
    return int.from_bytes(hashlib.sha256(split.encode()).digest()[:4], "little")


def attempt_rng(seed: int, split: str, shard: int, attempt: int) -> np.random.Generator:
    """The random stream of one attempt of one shard."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(split_key(split), shard, attempt)))


def probe_rng(seed: int, scene_hash: str) -> np.random.Generator:
    """The random stream of a scene's capacity probe."""
    key = int.from_bytes(bytes.fromhex(scene_hash[:8]), "little") if scene_hash else 0
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0x70726F62, key)))


# ---------------------------------------------------------------------------
# the per-process scene cache


_CONTEXTS: dict = {}


def scene_context(ref: SceneRef, cfg: SimConfig, threads: int):
    """The SceneContext of one scene, loaded once per process and reused by the shards of that
    scene (the plan keeps a scene's shards together, so a worker rarely loads a scene twice)."""
    from .episodes import SceneContext

    key = (ref.id, ref.content_hash, cfg, threads)
    if key not in _CONTEXTS:
        _CONTEXTS.clear()  # one scene at a time per process keeps memory bounded
        _CONTEXTS[key] = SceneContext.build(load_scene(ref), cfg, n_threads=threads)
    return _CONTEXTS[key]


# ---------------------------------------------------------------------------
# capacity probes


def probe_key(ref: SceneRef, cfg: SimConfig, seed: int, difficulties) -> str:
    """Cache key of a probe: everything its result depends on."""
    text = json.dumps([ref.id, ref.content_hash, cfg.to_dict(), seed, list(difficulties), PROBE_ATTEMPTS],
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def probe_scene(ref: SceneRef, cfg: SimConfig, seed: int, difficulties: tuple[str, ...], threads: int = 1,
                progress=None) -> dict:
    """Measure a scene's capacity per difficulty on a fixed sample of start/goal pairs: every
    goal candidate of PROBE_ATTEMPTS random start views. A difficulty's capacity is the chance
    that a random start and a random candidate of its view fall in the difficulty's bin (the
    mean over views of the share of the view's candidates in the bin; 0 for a view without
    candidates) -- what PixNav's draw-and-check accepts. Returns {"scene", "content_hash",
    "attempts", "capacity": {d: share}, "views": {d: views with a candidate in d}, "seconds"}
    (the probe cache's file form). ``progress`` is unused (executor symmetry)."""
    from .episodes import bin_mask, sample_view

    set_threads(threads, env=False)
    t0 = time.perf_counter()
    ctx = scene_context(ref, cfg, threads)
    rng = probe_rng(seed, ref.content_hash)
    top = max(Difficulty(d).bounds[1] for d in difficulties)
    share = {d: 0.0 for d in difficulties}
    views = {d: 0 for d in difficulties}
    for _ in range(PROBE_ATTEMPTS):
        view, _ = sample_view(ctx, rng, top)
        if view is None:
            continue
        for d in difficulties:
            k = int(bin_mask(Difficulty(d), view.l).sum())
            share[d] += k / len(view.l)
            views[d] += int(k > 0)
    return {"scene": ref.id, "content_hash": ref.content_hash, "attempts": PROBE_ATTEMPTS,
            "capacity": {d: share[d] / PROBE_ATTEMPTS for d in difficulties}, "views": views,
            "seconds": time.perf_counter() - t0}


# ---------------------------------------------------------------------------
# one shard


@dataclass(frozen=True)
class ShardResult:
    """What ``run_shard`` made of one shard; ``to_dict`` is its sidecar ``.work/<split>/NNNNN.json``."""

    index: int
    info: "ShardInfo"
    """the manifest's shard row and the shard's episode index (``ShardWriter.info``)"""
    rejections: dict[str, int]
    """{rejection reason: attempts rejected for it}"""
    attempts: int
    seconds: float
    load_seconds: float
    """of ``seconds``, loading the scene (0 when this process had it already)"""

    def to_dict(self) -> dict:
        row = {**self.info.to_dict(), "entries": [e.to_dict() for e in self.info.entries]}
        return {"index": self.index, "info": row, "rejections": self.rejections, "attempts": self.attempts,
                "seconds": self.seconds, "load_seconds": self.load_seconds}

    @classmethod
    def from_dict(cls, d: dict) -> "ShardResult":
        from .shards import EpisodeEntry, ShardInfo

        row = {k: v for k, v in d["info"].items() if k != "entries"}
        info = ShardInfo(**row, entries=[EpisodeEntry.from_dict(e) for e in d["info"]["entries"]])
        return cls(index=d["index"], info=info, rejections=d["rejections"], attempts=d["attempts"],
                   seconds=d["seconds"], load_seconds=d["load_seconds"])


def shard_draws(ctx, shard: ShardPlan, settings: GenSettings, rejections: dict[str, int] | None = None):
    """A shard's draws in order: yields (attempt, draft) for each kept draft until every quota is
    met or ``shard.attempt_cap`` attempts are made (then the generator returns; the caller sees the
    quotas unmet). The one draw loop of ``run_shard`` and ``calibrate``. ``rejections``, when given,
    counts the rejected attempts by reason. The caller records each draft before the next is drawn."""
    from .episodes import draft_episode

    # in the settings' (easy, medium, hard) order, never the dict's: a plan read back from
    # plan.json has its keys sorted, and the order of the wanted bins steers the draws
    need = {d: shard.quotas[d] for d in settings.difficulties if shard.quotas.get(d, 0) > 0}
    cap = shard.attempt_cap
    attempt = 0
    while need and attempt < cap:
        rng = attempt_rng(settings.seed, settings.split, shard.index, attempt)
        draft, why = draft_episode(ctx, rng, [Difficulty(d) for d in need], lazy_field=True,
                                   stream=settings.sampler_stream)
        if draft is None:
            if rejections is not None:
                rejections[why.value] += 1
        else:
            need[draft.difficulty.value] -= 1
            if need[draft.difficulty.value] == 0:
                del need[draft.difficulty.value]
            yield attempt, draft
        attempt += 1


def run_shard(shard: ShardPlan, settings: GenSettings, cfg: SimConfig, out_dir: str, threads: int = 1,
              progress=None) -> ShardResult:
    """Generate one shard and stream it to ``out_dir/shards`` (renamed into place when
    complete); returns its index row, rejection counts, attempts and seconds.

    ``progress``, when given, has ``put(n)`` and receives 1 per kept episode.
    Raises GenerationError when ``shard.attempt_cap`` attempts leave a quota unmet.
    """
    from .episodes import Rejection, record_episode
    from .shards import ShardWriter, shard_file

    set_threads(threads, env=False)
    ref = shard.ref
    t0 = time.perf_counter()
    ctx = scene_context(ref, cfg, threads)
    t_load = time.perf_counter() - t0
    rejections = {r.value: 0 for r in Rejection}
    kept = {d: 0 for d in shard.quotas}
    path = Path(out_dir) / "shards" / shard_file(settings.split, shard.index)
    with ShardWriter(path, cfg, settings.rgb_codec, generator_version(settings.sampler_stream)) as writer:
        for attempt, draft in shard_draws(ctx, shard, settings, rejections):
            writer.add(record_episode(ctx, draft, split=settings.split, shard=shard.index,
                                      index=sum(kept.values()), attempt=attempt))
            kept[draft.difficulty.value] += 1
            if progress is not None:
                progress.put(1)
        attempts = sum(rejections.values()) + sum(kept.values())  # every attempt was kept or rejected
        missing = {d: q - kept[d] for d, q in shard.quotas.items() if kept[d] < q}
        if missing:
            text = ", ".join(f"{d} ({n} of {shard.quotas[d]} missing)" for d, n in missing.items())
            raise GenerationError(f"shard {shard.index} of split {settings.split!r}: scene {ref.id} gave too "
                                  f"few episodes after {attempts} attempts (the cap: {ATTEMPT_CAP} a quota episode, or "
                                  f"{ATTEMPT_MARGIN:g} / capacity for a rare difficulty): {text}")
    return ShardResult(index=shard.index, info=writer.info, rejections=rejections, attempts=attempts,
                       seconds=time.perf_counter() - t0, load_seconds=t_load)


# ---------------------------------------------------------------------------
# disk and time projection


@dataclass(frozen=True)
class CalibrationEpisode:
    """One calibration episode: what it cost and what it wrote."""

    difficulty: str
    bytes: int
    """its chunk and message indexes in the shard, plus its row of the shard's index"""
    frames: int
    seconds: float
    """recording (oracle, rendering, tracking), encoding and writing it; not the draws"""


@dataclass(frozen=True)
class Calibration:
    """What ``calibrate`` measured on one shard's scene, one worker."""

    index: int
    """the plan's shard that was started"""
    scene: str
    whole: bool
    """the shard's quotas were within CALIBRATION_PER_DIFFICULTY: these are the run's episodes of it"""
    episodes: tuple[CalibrationEpisode, ...]
    attempts: int
    """draws made (kept or not)"""
    attempt_seconds: float
    """seconds of all the draws (start view, candidate, geodesic check)"""
    shard_bytes: int
    """bytes of a shard beyond its episodes (header, schemas, channels, summary)"""
    load_seconds: float
    """loading the scene (0 when this process had it already)"""


def calibrate(shard: ShardPlan, settings: GenSettings, cfg: SimConfig, threads: int = 1,
              progress=None) -> Calibration:
    """The start of one of the plan's shards, drawn exactly as ``run_shard`` draws it (its own
    random streams, the same loop: ``shard_draws``) with each quota cut to
    CALIBRATION_PER_DIFFICULTY, written to a temporary shard; bytes, frames and seconds measured
    per episode. A shard whose quotas are that small is made exactly as the run will make it; in a
    larger one each kept episode of a difficulty is still a draw from that difficulty's episodes
    (the plain rule's draw, conditioned on its bin, does not depend on which others are wanted)."""
    import tempfile
    from dataclasses import replace

    from .episodes import Rejection, record_episode
    from .shards import ShardWriter, canonical_json, shard_file

    set_threads(threads, env=False)
    ref = shard.ref
    t0 = time.perf_counter()
    ctx = scene_context(ref, cfg, threads)
    t_load = time.perf_counter() - t0
    cut = replace(shard, quotas={d: min(q, CALIBRATION_PER_DIFFICULTY) for d, q in shard.quotas.items() if q > 0})
    rejections = {r.value: 0 for r in Rejection}
    episodes, rows, draw_seconds, kept = [], 0, 0.0, 0
    with tempfile.TemporaryDirectory(prefix="pixnav-calibration-") as tmp:
        with ShardWriter(Path(tmp) / shard_file(settings.split, shard.index), cfg, settings.rgb_codec,
                         generator_version(settings.sampler_stream)) as w:
            written = w.bytes_written
            draws = shard_draws(ctx, cut, settings, rejections)
            while True:
                t = time.perf_counter()
                nxt = next(draws, None)
                draw_seconds += time.perf_counter() - t
                if nxt is None:
                    break
                attempt, draft = nxt
                t, before = time.perf_counter(), w.bytes_written
                rec = record_episode(ctx, draft, split=settings.split, shard=shard.index, index=kept,
                                     attempt=attempt)
                row = len(canonical_json(w.add(rec).to_dict()))  # its row of the index in the shard's metadata
                rows += row
                kept += 1
                episodes.append(CalibrationEpisode(difficulty=draft.difficulty.value,
                                                   bytes=w.bytes_written - before + row, frames=rec.num_steps,
                                                   seconds=time.perf_counter() - t))
            if not episodes:
                raise GenerationError(f"calibration: scene {ref.id} gave no episode of "
                                      f"{', '.join(cut.quotas)} in {sum(rejections.values())} attempts")
            written = w.bytes_written - written
    whole = cut.quotas == {d: q for d, q in shard.quotas.items() if q > 0} and kept == shard.total
    return Calibration(index=shard.index, scene=ref.id, whole=whole, episodes=tuple(episodes),
                       attempts=sum(rejections.values()) + kept,
                       attempt_seconds=draw_seconds, shard_bytes=max(0, w.info.bytes - written - rows),
                       load_seconds=t_load)


#: calibration episodes per difficulty of each calibrated shard (its quotas cut to this) ...
CALIBRATION_PER_DIFFICULTY = 4
#: ... and the shards calibrated, spread over the plan, other scenes first (each one worker's job)
CALIBRATION_SHARDS = 4
#: the projection's interval: mean +- this many standard errors (about 95 %)
PROJECTION_Z = 1.96


def calibration_shards(plan_shards: list[ShardPlan]) -> list[ShardPlan]:
    """The shards ``calibrate`` starts: up to CALIBRATION_SHARDS, the first shard of scenes spread
    evenly over the plan, then (fewer scenes than that) further shards spread over the rest."""
    firsts: dict[str, ShardPlan] = {}
    for s in plan_shards:
        firsts.setdefault(s.ref.id, s)
    scenes = list(firsts.values())
    k = min(CALIBRATION_SHARDS, len(scenes))
    picked = [scenes[int(i * len(scenes) / k)] for i in range(k)]
    rest = [s for s in plan_shards if s not in picked]
    k = min(CALIBRATION_SHARDS - len(picked), len(rest))
    picked += [rest[int(i * len(rest) / k)] for i in range(k)] if k > 0 else []
    return sorted(picked, key=lambda s: s.index)


def projection(plan_shards: list[ShardPlan], calibs: list[Calibration], workers: int) -> dict:
    """Projected bytes, frames and hours of the shards ``plan_shards`` on ``workers`` workers.

    A shard a calibration made whole (its quotas within CALIBRATION_PER_DIFFICULTY) counts as
    measured: the run makes the same episodes. Every other shard is projected per difficulty, its
    quotas times the calibrated means of that difficulty, with an interval of mean +-
    PROJECTION_Z standard errors (of the calibration means and of the run's own draws). Bytes
    exclude DISK_MARGIN. Time, on one worker: every draw (rejections included: per shard the
    difficulty slowest to fill at its probed capacity sets them, max over d of quota / capacity,
    at the calibrated seconds per draw) plus recording each episode, plus one scene load per
    scene; over the workers: the makespan of handing the shards out in plan order to the first
    free worker, as the executor does (``makespan``), so a few long shards on many workers are
    not projected as an even split."""
    eps = [e for c in calibs for e in c.episodes]
    whole = {c.index: c for c in calibs if c.whole}
    attempts_cal = sum(c.attempts for c in calibs)
    per_attempt = sum(c.attempt_seconds for c in calibs) / max(1, attempts_cal)
    kept_share = {d: sum(1 for e in eps if e.difficulty == d) / max(1, attempts_cal) for d in
                  {e.difficulty for e in eps}}
    bytes_, frames, var_b, var_s, draws = 0.0, 0.0, 0.0, 0.0, 0.0
    totals: dict[str, int] = {}
    shard_seconds: list[float] = []  # per shard in plan order; recording added once ``per`` is known
    for s in plan_shards:
        if s.index in whole:
            c = whole[s.index]
            bytes_ += sum(e.bytes for e in c.episodes) + c.shard_bytes
            frames += sum(e.frames for e in c.episodes)
            shard_seconds.append(sum(e.seconds for e in c.episodes) + c.attempt_seconds)
            draws += c.attempts
            continue
        for d, q in s.quotas.items():
            if q > 0:
                totals[d] = totals.get(d, 0) + q
        draws_s = max((q / max(s.capacity.get(d, 0.0) or kept_share.get(d, 0.0), MIN_CAPACITY)
                       for d, q in s.quotas.items() if q > 0), default=0.0)
        draws += draws_s
        shard_seconds.append(draws_s * per_attempt)
        bytes_ += float(np.mean([c.shard_bytes for c in calibs]))
    per: dict[str, dict] = {}
    for d, n in totals.items():
        sample = [e for e in eps if e.difficulty == d] or eps  # none of d calibrated: every difficulty's
        b = np.array([e.bytes for e in sample], dtype=np.float64)
        t = np.array([e.seconds for e in sample], dtype=np.float64)
        f = np.array([e.frames for e in sample], dtype=np.float64)
        k = len(sample)
        sb = float(b.std(ddof=1)) if k > 1 else float(b.mean())
        st = float(t.std(ddof=1)) if k > 1 else float(t.mean())
        per[d] = {"episodes": n, "calibrated": k, "bytes_per_episode": float(b.mean()), "bytes_sd": sb,
                  "frames_per_episode": float(f.mean()), "seconds_per_episode": float(t.mean())}
        bytes_ += n * b.mean()
        frames += n * f.mean()
        var_b += sb ** 2 * (n * n / k + n)
        var_s += st ** 2 * (n * n / k + n)
    for i, s in enumerate(plan_shards):
        if s.index not in whole:
            shard_seconds[i] += sum(q * per[d]["seconds_per_episode"] for d, q in s.quotas.items() if q > 0)
    scenes = {s.ref.id for s in plan_shards}
    load = float(np.mean([c.load_seconds for c in calibs]))
    seconds = sum(shard_seconds) + len(scenes) * load  # worker-seconds
    n_eps = sum(s.total for s in plan_shards)
    half_b, half_s = PROJECTION_Z * math.sqrt(var_b), PROJECTION_Z * math.sqrt(var_s)
    w = max(1, workers)
    wall = makespan(shard_seconds, [s.ref.id for s in plan_shards], load, w)
    # the interval of the worker-seconds, carried over to the wall time in proportion
    rel = half_s / seconds if seconds > 0 else 0.0
    return {"episodes": n_eps, "shards": len(plan_shards),
            "bytes": int(round(bytes_)), "bytes_low": int(max(0.0, bytes_ - half_b)),
            "bytes_high": int(round(bytes_ + half_b)),
            "frames": int(round(frames)), "hours": wall / 3600.0,
            "hours_low": max(0.0, wall * (1.0 - rel)) / 3600.0, "hours_high": wall * (1.0 + rel) / 3600.0,
            "worker_seconds": seconds, "draws": draws, "workers": w,
            "bytes_per_episode": bytes_ / max(1, n_eps), "frames_per_episode": frames / max(1, n_eps),
            "seconds_per_episode": seconds / max(1, n_eps), "per_difficulty": per,
            "calibration": {"scenes": [c.scene for c in calibs], "shards": [c.index for c in calibs],
                            "whole_shards": sorted(i for i in whole if any(s.index == i for s in plan_shards)),
                            "episodes": len(eps), "attempts": attempts_cal, "seconds_per_attempt": per_attempt},
            "interval": f"mean +- {PROJECTION_Z:g} standard errors of the shards not calibrated whole "
                        f"(calibration means and the run's own draws)"}


def makespan(shard_seconds: list[float], scenes: list[str], load_seconds: float, workers: int) -> float:
    """Wall seconds of running shards of ``shard_seconds`` (plan order) on ``workers`` workers that
    each take the next shard when free (the executor's pool and Ray's queue), a worker paying
    ``load_seconds`` when a shard's scene (``scenes``) is not the one it holds (``scene_context``
    keeps one). At least the even split of the work; the longest shard where workers outnumber shards."""
    free = [(0.0, k) for k in range(max(1, workers))]  # (time the worker is free, worker)
    held: list[str | None] = [None] * len(free)
    end = 0.0
    for t_shard, scene in zip(shard_seconds, scenes):
        t, k = heapq.heappop(free)
        t += t_shard + (load_seconds if held[k] != scene else 0.0)
        held[k] = scene
        end = max(end, t)
        heapq.heappush(free, (t, k))
    return end


#: the projection's keys a manifest records: what the seed fixes (not times, not the workers)
RECORDED_PROJECTION = ("episodes", "shards", "bytes", "bytes_low", "bytes_high", "frames", "draws",
                       "bytes_per_episode", "frames_per_episode", "interval")


def recorded_projection(proj: dict) -> dict:
    """The part of a ``projection`` a manifest records: bytes, frames and draws, per difficulty too,
    and which shards were calibrated; the same for the same seed whatever the workers or machine."""
    out = {k: proj[k] for k in RECORDED_PROJECTION}
    out["per_difficulty"] = {d: {k: v[k] for k in ("episodes", "calibrated", "bytes_per_episode", "bytes_sd",
                                                   "frames_per_episode")}
                             for d, v in proj["per_difficulty"].items()}
    out["calibration"] = {k: proj["calibration"][k] for k in ("scenes", "shards", "whole_shards", "episodes",
                                                             "attempts")}
    return out


# ---------------------------------------------------------------------------
# the run


def work_dir(out: Path, split: str) -> Path:
    return out / ".work" / split


def _write_json(path: Path, obj) -> None:
    from pixnav_core.fileio import atomic_write_bytes

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, (json.dumps(obj, sort_keys=True, indent=1) + "\n").encode())


def _shard_done(out: Path, split: str, shard: ShardPlan) -> ShardResult | None:
    """The sidecar of a finished shard whose file is present and matches it, else None."""
    from .sim.scenes import file_sha256
    from .shards import shard_file

    side = work_dir(out, split) / f"{shard.index:05d}.json"
    path = out / "shards" / shard_file(split, shard.index)
    if not (side.is_file() and path.is_file()):
        return None
    try:
        done = json.loads(side.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    row = done.get("info", {})
    if row.get("bytes") != path.stat().st_size or row.get("sha256") != file_sha256(path):
        return None
    return ShardResult.from_dict(done)


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _check_dataset(out: Path, settings: GenSettings, cfg: SimConfig, refs: list[SceneRef], resume: bool):
    """The manifest already in ``out`` (or None) after checking that this split may join it."""
    from .manifest import load_manifest, manifest_path

    if not manifest_path(out).is_file():
        return None
    manifest = load_manifest(out)
    where = manifest_path(out)
    if settings.split in manifest["splits"]:
        if resume:
            return manifest
        raise GenerationError(f"{out}: split {settings.split!r} already exists; choose another --split or --out")
    if manifest["config"]["sim"] != cfg.to_dict():
        raise GenerationError(f"{where}: the dataset was made with other camera/agent settings; "
                              f"use the same --resolution/--hfov/--camera-height/--max-steps or another --out")
    if manifest["config"]["rgb_codec"] != settings.rgb_codec:
        raise GenerationError(f"{where}: the dataset stores RGB as {manifest['config']['rgb_codec']}, "
                              f"not {settings.rgb_codec}; use the same --rgb-codec")
    taken = {s["id"]: n for n, sp in manifest["splits"].items() for s in sp["scenes"]}
    for r in refs:
        if r.id in taken:
            raise GenerationError(f"{out}: scene {r.id} of split {settings.split!r} is already in split "
                                  f"{taken[r.id]!r}; a scene may be in one split of a dataset only")
    return manifest


def generate(out: str | Path, refs: list[SceneRef], settings: GenSettings, cfg: SimConfig, *,
             workers: int | None = None, executor: str = "local", ray_address: str | None = None,
             ray_retries: int | None = None, resume: bool = False, dry_run: bool = False,
             progress: bool = True) -> dict:
    """Plan and run one split of a dataset into ``out``; returns a summary dict.

    ``dry_run`` probes and calibrates (nothing is written to ``out``) and returns the plan
    as ``plan_detail``. ``ray_retries``: how often a Ray task lost with its worker or node runs
    again (None: the executor's default; recorded nowhere: the bytes do not depend on it).
    Raises GenerationError (plan impossible, not enough disk, a shard failed or its Ray task
    was lost past its retries) and the package's other errors for bad scenes or manifests.
    Finished shards survive any failure; ``resume=True`` continues a stopped run from its saved plan.
    """
    out = Path(out)
    workers = workers or available_cores()
    if not refs:
        raise GenerationError("no scenes to generate from")
    manifest = _check_dataset(out, settings, cfg, refs, resume)
    if manifest is not None and settings.split in manifest["splits"]:
        _tidy(out, work_dir(out, settings.split), True)  # a run stopped between its manifest and this
        _say(f"{out}: split {settings.split!r} is already complete")
        return {"complete": True, "episodes": manifest["splits"][settings.split]["episodes"],
                "difficulty_counts": manifest["splits"][settings.split]["difficulty_counts"]}
    wdir = work_dir(out, settings.split)
    plan_file = wdir / "plan.json"
    if plan_file.is_file() and not resume and not dry_run:
        raise GenerationError(f"{out}: an unfinished run of split {settings.split!r} is there; "
                              f"pass --resume to continue it, or remove {wdir}")
    fresh = not plan_file.is_file()
    existed = out.exists()
    ex = Executor(executor, workers, ray_address, retries=ray_retries)
    try:
        plan = plan_split(ex, refs, settings, cfg, saved=plan_file if resume else None,
                          cache=None if dry_run else wdir / "probes", progress=progress)
        results = _finished_shards(out, settings.split, plan) if resume else {}
        if resume and not dry_run:
            _recover(ex, out, plan, results, settings, cfg)
        todo = [s for s in plan.shards if s.index not in results]
        summary = _budget(ex, out, plan, todo, settings, cfg, len(refs))
        if dry_run:
            _say_unused(plan)
            return {"dry_run": True, **summary, "plan_detail": plan, "unused_scenes": unused_scenes(plan)}
        if not (wdir / "projection.json").is_file():  # a resumed run keeps the projection of its start
            _write_json(wdir / "projection.json", summary["projection"])
        if not summary["fits"]:
            per = summary["projection"]["bytes_per_episode"]
            raise GenerationError(f"{out}: the run needs about {human_bytes(summary['need_bytes'])} "
                                  f"({sum(s.total for s in todo)} episodes x {human_bytes(per)}) but only "
                                  f"{human_bytes(summary['free_bytes'])} is free; free space or ask for fewer "
                                  f"--episodes")
        fresh = False
        t_run = time.perf_counter()
        run_split(ex, out, plan, todo, results, settings, cfg, progress)
        t_run = time.perf_counter() - t_run
    except BaseException:
        if fresh:  # refused before the first shard: leave nothing behind
            _tidy(out, wdir, existed)
        raise
    finally:
        ex.close()
    projected = json.loads((wdir / "projection.json").read_text())
    m = _finish_split(out, plan, results, settings, cfg, refs, manifest, projected=projected)
    shutil.rmtree(wdir, ignore_errors=True)
    if (out / ".work").is_dir() and not any((out / ".work").iterdir()):
        (out / ".work").rmdir()
    _say_unused(plan)
    sp = m["splits"][settings.split]
    measured = {**sp["generation"]["measured"], "wall_seconds": t_run,
                "worker_seconds": sum(r.seconds for r in results.values())}
    return {"complete": True, "episodes": sp["episodes"], "difficulty_counts": sp["difficulty_counts"],
            "attempts": sp["generation"]["attempts"], **summary, "projection": projected, "measured": measured,
            "unused_scenes": unused_scenes(plan)}


def _say_unused(plan: Plan) -> None:
    """The run's closing note on the scenes asked for that got no episodes (``scene_use``)."""
    note = unused_note(plan)
    if note:
        _say(note)


def plan_split(ex: Executor, refs: list[SceneRef], settings: GenSettings, cfg: SimConfig, *,
               saved: Path | None = None, cache: Path | None = None, progress: bool = False) -> Plan:
    """The plan of a run: the one in ``saved`` (a plan.json; GenerationError when it was made for
    other settings or scenes), else a fresh one from as many capacity probes as it needs
    (``probe_needed``), run on ``ex`` and cached under ``cache``."""
    if saved is not None and saved.is_file():
        plan = Plan.from_json(saved.read_text())
        asked = json.loads(json.dumps([settings.to_dict(), cfg.to_dict(), [r.to_dict() for r in refs]]))
        if plan.settings["plan_version"] != settings.plan_version:
            raise GenerationError(f"{saved}: the run was planned with --plan-version {plan.settings['plan_version']}; "
                                  f"repeat the original command with it and --resume")
        if [plan.settings, plan.config, plan.scenes] != asked:
            was = GenSettings.from_dict(plan.settings).sampler_stream
            hint = (f" (it draws with the {was.value} stream: add --sampler-stream {was.value})"
                    if was != settings.sampler_stream else "")
            raise GenerationError(f"{saved}: --resume with other settings or scenes than the run it "
                                  f"continues; repeat the original command with --resume{hint}")
        return plan
    probes: dict[str, dict] = {}
    while (k := probe_needed(settings, refs, probes)):
        probes = _probe_all(ex, refs[:k], cfg, settings, cache, progress, done=probes)
    return make_plan(settings, cfg, refs, probes)


def _recover(ex: Executor, out: Path, plan: Plan, results: dict[int, ShardResult], settings: GenSettings,
             cfg: SimConfig) -> None:
    """``--resume``: add to ``results`` the shards that finished without their sidecar (a Ctrl-C's
    shutdown) and that ``shard_recovery`` recognises, writing their sidecars; say what was kept."""
    from .shard_recovery import Recovery, recover_shards

    kept, remade = recover_shards(ex, out, plan, set(results), settings, cfg, replay_shard)
    for r in kept:
        res = ShardResult(index=r.index, info=r.info, rejections=r.rejections, attempts=r.attempts,
                          seconds=r.seconds, load_seconds=r.load_seconds)
        _write_json(work_dir(out, settings.split) / f"{r.index:05d}.json", res.to_dict())
        results[r.index] = res
    note = Recovery(kept=len(results), recognised=len(kept), remade=remade).note(len(plan.shards))
    if note:
        _say(note)


def replay_shard(shard: ShardPlan, settings: GenSettings, cfg: SimConfig, threads: int = 1):
    """A shard's draws as ``run_shard`` makes them, without recording: ([(attempt, difficulty, l)
    of each kept draw], {rejection reason: attempts}, seconds loading the scene)."""
    from .episodes import Rejection

    t0 = time.perf_counter()
    ctx = scene_context(shard.ref, cfg, threads)
    t_load = time.perf_counter() - t0
    rejections = {r.value: 0 for r in Rejection}
    drawn = [(attempt, draft.difficulty.value, draft.geodesic)
             for attempt, draft in shard_draws(ctx, shard, settings, rejections)]
    return drawn, rejections, t_load


def _finished_shards(out: Path, split: str, plan: Plan) -> dict[int, ShardResult]:
    """{index: result} of the plan's shards a stopped run finished (file present and matching)."""
    results = {}
    for s in plan.shards:
        done = _shard_done(out, split, s)
        if done is not None:
            results[s.index] = done
    return results


def _budget(ex: Executor, out: Path, plan: Plan, todo: list[ShardPlan], settings: GenSettings, cfg: SimConfig,
            n_scenes: int) -> dict:
    """The run's summary before its first shard: the plan in numbers, the calibrated projection,
    and whether the episodes still to make fit on the disk of ``out``."""
    units = calibration_shards(todo or plan.shards)
    calibs = [r for _, r in sorted(ex.map(calibrate, [(u, settings, cfg) for u in units]), key=lambda pr: pr[0])]
    need = int(projection(todo, calibs, ex.workers)["bytes"] * DISK_MARGIN) if todo else 0
    free = free_bytes(out)
    return {"plan": {"shards": len(plan.shards), "episodes": plan.episodes, "scenes": n_scenes,
                     "quotas": difficulty_totals(settings.episodes, settings.difficulties)},
            "projection": projection(plan.shards, calibs, ex.workers),
            "free_bytes": free, "need_bytes": need, "fits": need <= free,
            "workers": ex.workers, "threads": ex.threads}


def run_split(ex: Executor, out: Path, plan: Plan, todo: list[ShardPlan], results: dict[int, ShardResult],
              settings: GenSettings, cfg: SimConfig, progress: bool = False) -> None:
    """Run the shards ``todo`` of ``plan`` on ``ex`` into ``out``, each one's sidecar written as it
    finishes and its result added to ``results``; stops cleanly (GenerationError) when the episodes
    left would no longer fit on the disk, projected from the bytes written so far."""
    from tqdm import tqdm

    wdir = work_dir(out, settings.split)
    (out / "shards").mkdir(parents=True, exist_ok=True)
    if not (wdir / "plan.json").is_file():
        _write_json(wdir / "plan.json", plan.to_dict())
    _remove_temporaries(out, settings.split)
    left = sum(s.total for s in todo)
    bar = tqdm(total=plan.episodes, initial=plan.episodes - left, desc=f"pixnav-gen {settings.split}",
               unit="ep", disable=not progress, file=sys.stderr, dynamic_ncols=True, smoothing=0.1)
    written = sum(r.info.bytes for r in results.values())

    def advance(n: int) -> None:  # a retried Ray task reports its episodes again: never past the total
        bar.update(max(0, min(n, plan.episodes - bar.n)))

    results_in = ex.map(run_shard, [(s, settings, cfg, str(out)) for s in todo], on_progress=advance)
    try:
        for pos, res in results_in:
            shard = todo[pos]
            _write_json(wdir / f"{shard.index:05d}.json", res.to_dict())
            results[shard.index] = res
            written += res.info.bytes
            left -= shard.total
            done_eps = plan.episodes - left
            need = int(left * written / max(1, done_eps) * DISK_MARGIN)
            free = free_bytes(out)
            if need > free:
                raise GenerationError(
                    f"{out}: stopping cleanly: the {left} episodes left need about {human_bytes(need)}, "
                    f"more than the {human_bytes(free)} free; {len(results)} of {len(plan.shards)} shards are "
                    f"done — free space and rerun with --resume")
        bar.update(plan.episodes - bar.n)  # progress still in flight when the last shard returned
    except WorkerError as e:
        raise GenerationError(f"{out}: {e}; {len(results)} of {len(plan.shards)} shards are done — "
                              f"rerun with --resume") from None
    finally:
        results_in.close()  # stops the workers still running (an error, Ctrl-C): none writes after this
        bar.close()
        # what attempts left: cut short by that stop, or lost with their Ray worker or node
        _remove_temporaries(out, settings.split)


def _remove_temporaries(out: Path, split: str) -> None:
    """Remove the split's shard temporaries: of a stopped run, or of attempts lost mid-write."""
    for stale in (out / "shards").glob(f".{split}-*.tmp"):
        stale.unlink(missing_ok=True)


def _tidy(out: Path, wdir: Path, keep_out: bool) -> None:
    """Remove a run's work folder, and ``out`` itself when this run created it and it is empty."""
    shutil.rmtree(wdir, ignore_errors=True)
    for d in ([out / ".work"] + ([] if keep_out else [out])):
        if d.is_dir() and not any(d.iterdir()):
            d.rmdir()


def _finish_split(out: Path, plan: Plan, results: dict[int, ShardResult], settings: GenSettings, cfg: SimConfig,
                  refs: list[SceneRef], manifest: dict | None, projected: dict | None = None) -> dict:
    """Add the split made of ``results`` (every shard of ``plan``) to the manifest and write it;
    ``projected`` (the run's projection at its start) goes beside what the run measured."""
    from .manifest import add_split, manifest_path, new_manifest, write_manifest
    from .shards import rgb_encoding

    infos, rejections = [], {}
    for idx in sorted(results):
        res = results[idx]
        infos.append(res.info)
        for k, v in res.rejections.items():
            rejections[k] = rejections.get(k, 0) + v
    generation = {"episodes": settings.episodes, "episodes_per_shard": settings.episodes_per_shard,
                  "difficulties": [d.value for d in settings.difficulties], "rgb_codec": settings.rgb_codec.value,
                  "rgb_encoding": rgb_encoding(settings.rgb_codec),
                  "attempts": sum(r.attempts for r in results.values()),
                  "capacity": plan.capacity, "probe_attempts": PROBE_ATTEMPTS,
                  "quotas": {f"{s.index:05d}": s.quotas for s in plan.shards},
                  **stream_entry(settings.sampler_stream)}
    if settings.plan_version != 1:  # plan 1 datasets (all before issue 30) keep their bytes: no key
        generation["plan_version"] = settings.plan_version
    if projected is not None:
        # what the run projected at its start and what it measured (issue 14; datasets before it lack
        # both): bytes, frames and draws only, which the seed fixes; times would make the manifest
        # differ from run to run (the run's summary prints them)
        generation["projection"] = recorded_projection(projected)
        generation["measured"] = {
            "episodes": sum(r.info.episodes for r in results.values()),
            "bytes": sum(r.info.bytes for r in results.values()),
            "frames": sum(e.length for r in results.values() for e in r.info.entries),
            "attempts": sum(r.attempts for r in results.values())}
    generator = generator_version(settings.sampler_stream)
    base = manifest if manifest is not None else new_manifest(cfg, settings.rgb_codec.value, generator)
    m = add_split(base, settings.split, cfg=cfg, seed=settings.seed,
                  scenes=[{"id": r.id, "content_hash": r.content_hash, "up": r.up} for r in refs],
                  shards=infos, difficulties=settings.difficulties, generation=generation,
                  rejections=rejections, where=manifest_path(out), generator=generator)
    write_manifest(out, m)
    return m


def _probe_all(ex: Executor, refs, cfg: SimConfig, settings: GenSettings, cache: Path | None, progress: bool,
               done: dict | None = None) -> dict:
    """Capacity probes of ``refs`` (those not already in ``done``), in parallel; cached under
    ``cache`` (a run's work folder)."""
    from tqdm import tqdm

    probes, todo = dict(done or {}), []
    for r in refs:
        f = cache / f"{probe_key(r, cfg, settings.seed, settings.difficulties)}.json" if cache else None
        if r.id in probes:
            continue
        if f is not None and f.is_file():
            probes[r.id] = json.loads(f.read_text())
        else:
            todo.append(r)
    if progress and todo and not done:  # the first probes take a while: say what they measure
        print(f"capacity probes: measuring each scene's share of start/goal pairs per difficulty (every goal "
              f"candidate of {PROBE_ATTEMPTS} random start views; it sets the quotas and attempt caps, and is "
              f"cached for --resume)", file=sys.stderr, flush=True)
    bar = tqdm(total=len(refs), initial=len(probes), desc="capacity probes", unit="scene",
               disable=not progress, file=sys.stderr, dynamic_ncols=True)
    args = [(r, cfg, settings.seed, settings.difficulties) for r in todo]
    try:
        for pos, res in ex.map(probe_scene, args):
            r = todo[pos]
            probes[r.id] = res
            if cache is not None:
                _write_json(cache / f"{probe_key(r, cfg, settings.seed, settings.difficulties)}.json", res)
            bar.update(1)
    finally:
        bar.close()
    return probes
