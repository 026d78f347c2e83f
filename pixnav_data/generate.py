"""Dataset generation: planning, shard work units, executors, resume (DESIGN §4–5).

A run writes one split of a dataset folder::

    DIR/
      manifest.json                 written last, when every shard of the run is done
      shards/<split>-NNNNN.mcap     one scene each, renamed into place when complete
      .work/<split>/plan.json       the plan, fixed when the run starts (resume reuses it)
      .work/<split>/NNNNN.json      a finished shard's index and rejection counts
      .work/<split>/probes/*.json   capacity probes per scene (cached for resume)

``.work/<split>`` is removed once the manifest holds the split, so a finished
dataset is exactly the manifest plus its shards.

Determinism: every random choice flows from ``numpy.random.SeedSequence(seed,
spawn_key=(split key, shard, attempt))`` (and ``("probe", scene hash)`` for the
capacity probes), never from worker identity or completion order, so the same
seed gives the same bytes whatever the executor or number of workers.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from . import GENERATOR_VERSION
from .config import Difficulty, SimConfig
from .errors import GenerationError, PixNavDataError
from .scenes import SceneRef, load_scene

#: start/goal pairs drawn per scene to measure its capacity per difficulty
PROBE_ATTEMPTS = 64
#: a difficulty accepted in under this share of the probes gets no quota in that scene
MIN_CAPACITY = 0.01
#: a shard fails after this many attempts per episode of its quota
ATTEMPT_CAP = 50
#: episodes drawn for the disk and time calibration
CALIBRATION_EPISODES = 3
#: head-room on the disk projection
DISK_MARGIN = 1.05


@dataclass
class GenSettings:
    """What a generation run was asked for; recorded in the plan and the manifest."""

    episodes: int
    split: str = "train"
    seed: int = 0
    episodes_per_shard: int = 100
    difficulties: tuple[str, ...] = ("easy", "medium", "hard")
    rgb_codec: str = "png"

    def __post_init__(self):
        if self.episodes < 1:
            raise GenerationError(f"--episodes must be at least 1, got {self.episodes}")
        if self.episodes_per_shard < 1:
            raise GenerationError(f"--episodes-per-shard must be at least 1, got {self.episodes_per_shard}")
        if self.seed < 0:
            raise GenerationError(f"--seed must be >= 0, got {self.seed}")
        if not self.split or not self.split.replace("_", "").isalnum():
            raise GenerationError(f"--split must be a plain name (letters, digits, _), got {self.split!r}")
        valid = {d.value for d in Difficulty}
        diffs = tuple(self.difficulties)
        if not diffs or any(d not in valid for d in diffs) or len(set(diffs)) != len(diffs):
            raise GenerationError(f"--difficulties must be distinct names from easy,medium,hard, got {','.join(diffs)}")
        order = [d.value for d in Difficulty]
        self.difficulties = tuple(sorted(diffs, key=order.index))
        if self.rgb_codec not in ("png", "jpeg"):
            raise GenerationError(f"--rgb-codec must be png or jpeg, got {self.rgb_codec!r}")


def split_key(split: str) -> int:
    """A stable 32-bit integer for a split name, for seed keys."""
    return int.from_bytes(hashlib.sha256(split.encode()).digest()[:4], "little")


def attempt_rng(seed: int, split: str, shard: int, attempt: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(split_key(split), shard, attempt)))


def probe_rng(seed: int, scene_hash: str) -> np.random.Generator:
    key = int.from_bytes(bytes.fromhex(scene_hash[:8]), "little") if scene_hash else 0
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0x70726F62, key)))


# ---------------------------------------------------------------------------
# scene references on the wire (plan files, Ray tasks)


def ref_to_dict(ref: SceneRef) -> dict:
    return {"id": ref.id, "kind": ref.kind, "path": str(ref.path) if ref.path else None, "seed": ref.seed,
            "up": ref.up, "content_hash": ref.content_hash, "allow_untextured": ref.allow_untextured}


def ref_from_dict(d: dict) -> SceneRef:
    return SceneRef(id=d["id"], kind=d["kind"], path=Path(d["path"]) if d["path"] else None, seed=d["seed"],
                    up=d["up"], content_hash=d["content_hash"], allow_untextured=d.get("allow_untextured", False))


# ---------------------------------------------------------------------------
# per-process scene cache and threads


_CONTEXTS: dict = {}


def set_threads(n: int) -> None:
    """Give this process ``n`` compute threads (Open3D through the renderer, numba, torch if loaded)."""
    n = max(1, int(n))
    os.environ["OMP_NUM_THREADS"] = str(n)
    os.environ["NUMBA_NUM_THREADS"] = str(n)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(n)


def scene_context(ref: SceneRef, cfg: SimConfig, threads: int):
    """The SceneContext of one scene, loaded once per process and reused by the shards of that scene."""
    from .episodes import SceneContext

    key = (ref.id, ref.content_hash, cfg)
    if key not in _CONTEXTS:
        _CONTEXTS.clear()  # one scene at a time per process keeps memory bounded
        _CONTEXTS[key] = SceneContext.build(load_scene(ref), cfg, n_threads=threads)
    return _CONTEXTS[key]


# ---------------------------------------------------------------------------
# capacity probes


def probe_scene(ref_d: dict, cfg_d: dict, seed: int, difficulties: tuple[str, ...], threads: int = 1) -> dict:
    """Measure a scene's capacity: how many of PROBE_ATTEMPTS random starts have a goal candidate
    in each difficulty bin. Returns {"scene", "content_hash", "attempts", "accepted": {d: n}, "seconds"}."""
    from .episodes import sample_view

    set_threads(threads)
    t0 = time.perf_counter()
    ref, cfg = ref_from_dict(ref_d), SimConfig.from_dict(cfg_d)
    ctx = scene_context(ref, cfg, threads)
    rng = probe_rng(seed, ref.content_hash)
    top = max(Difficulty(d).bounds[1] for d in difficulties)
    accepted = {d: 0 for d in difficulties}
    for _ in range(PROBE_ATTEMPTS):
        view, _ = sample_view(ctx, rng, top)
        if view is not None:
            for d in difficulties:
                accepted[d] += int(len(view.in_bin(Difficulty(d))) > 0)
    return {"scene": ref.id, "content_hash": ref.content_hash, "attempts": PROBE_ATTEMPTS,
            "accepted": accepted, "seconds": time.perf_counter() - t0}


# ---------------------------------------------------------------------------
# the plan


@dataclass
class ShardPlan:
    """One unit of work: one scene, fixed quotas per difficulty, its own seed key."""

    index: int
    scene: dict
    quotas: dict

    @property
    def total(self) -> int:
        return sum(self.quotas.values())


@dataclass
class Plan:
    settings: dict
    config: dict
    scenes: list
    capacity: dict
    shards: list = field(default_factory=list)

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True, indent=1)

    @classmethod
    def from_json(cls, text: str) -> "Plan":
        d = json.loads(text)
        d["shards"] = [ShardPlan(**s) for s in d["shards"]]
        return cls(**d)


def difficulty_totals(n: int, difficulties: tuple[str, ...]) -> dict[str, int]:
    """N kept episodes as N/k per difficulty, the remainder (at most 1 each) to the first ones."""
    k = len(difficulties)
    return {d: n // k + (1 if i < n % k else 0) for i, d in enumerate(difficulties)}


def make_plan(settings: GenSettings, cfg: SimConfig, refs: list[SceneRef], probes: dict[str, dict]) -> Plan:
    """Shards round-robin over the scenes; each difficulty's total spread evenly over the shards
    whose scene can supply it. Raises GenerationError when no scene can supply a difficulty."""
    totals = difficulty_totals(settings.episodes, settings.difficulties)
    capacity = {}
    for ref in refs:
        p = probes[ref.id]
        capacity[ref.id] = {d: p["accepted"][d] / p["attempts"] for d in settings.difficulties}
    for d in settings.difficulties:
        if totals[d] and not any(capacity[r.id][d] >= MIN_CAPACITY for r in refs):
            names = ", ".join(r.id for r in refs[:5]) + (" …" if len(refs) > 5 else "")
            raise GenerationError(
                f"no scene of split {settings.split!r} can supply {d} episodes "
                f"({d}: l in {Difficulty(d).bounds} m was found in 0 of {PROBE_ATTEMPTS} probes of {names}); "
                f"add larger scenes or drop {d} from --difficulties")
    n_shards = max(1, math.ceil(settings.episodes / settings.episodes_per_shard))
    shards = [ShardPlan(index=i, scene=ref_to_dict(refs[i % len(refs)]), quotas={d: 0 for d in settings.difficulties})
              for i in range(n_shards)]
    for d in settings.difficulties:
        able = [s for s in shards if capacity[s.scene["id"]][d] >= MIN_CAPACITY]
        if not able:  # fewer shards than scenes and none of the chosen scenes supplies d
            able = _extra_shards(shards, refs, capacity, d, settings)
        q, rem = divmod(totals[d], len(able))
        for i, s in enumerate(able):
            s.quotas[d] += q + (1 if i < rem else 0)
    shards = [s for s in shards if s.total > 0]
    for i, s in enumerate(shards):
        s.index = i
    return Plan(settings=asdict(settings), config=cfg.to_dict(), scenes=[ref_to_dict(r) for r in refs],
                capacity=capacity, shards=shards)


def _extra_shards(shards, refs, capacity, d, settings) -> list[ShardPlan]:
    """Add one shard of the first scene able to supply ``d`` (when the round-robin missed it)."""
    ref = next(r for r in refs if capacity[r.id][d] >= MIN_CAPACITY)
    s = ShardPlan(index=len(shards), scene=ref_to_dict(ref), quotas={x: 0 for x in settings.difficulties})
    shards.append(s)
    return [s]


# ---------------------------------------------------------------------------
# one shard


def run_shard(shard_d: dict, plan_settings: dict, cfg_d: dict, out_dir: str, threads: int = 1,
              progress=None) -> dict:
    """Generate one shard and write it atomically; returns its info and rejection counts.

    ``progress``, when given, is a queue that receives 1 per kept episode.
    """
    from .episodes import Rejection, draft_episode, record_episode
    from .shards import shard_file, write_shard

    set_threads(threads)
    shard = ShardPlan(**shard_d)
    settings = GenSettings(**{**plan_settings, "difficulties": tuple(plan_settings["difficulties"])})
    cfg = SimConfig.from_dict(cfg_d)
    ref = ref_from_dict(shard.scene)
    t0 = time.perf_counter()
    ctx = scene_context(ref, cfg, threads)
    t_load = time.perf_counter() - t0
    need = {d: q for d, q in shard.quotas.items() if q > 0}
    rejections = {r.value: 0 for r in Rejection}
    records = []
    cap = ATTEMPT_CAP * shard.total
    attempt = 0
    while need:
        if attempt >= cap:
            missing = ", ".join(f"{d} ({n} of {shard.quotas[d]} missing)" for d, n in need.items())
            raise GenerationError(f"shard {shard.index} of split {settings.split!r}: scene {ref.id} gave too few "
                                  f"episodes after {attempt} attempts (cap {ATTEMPT_CAP} x quota): {missing}")
        rng = attempt_rng(settings.seed, settings.split, shard.index, attempt)
        draft, why = draft_episode(ctx, rng, [Difficulty(d) for d in need])
        if draft is None:
            rejections[why.value] += 1
        else:
            rec = record_episode(ctx, draft, split=settings.split, shard=shard.index, index=len(records),
                                 attempt=attempt)
            records.append(rec)
            need[draft.difficulty.value] -= 1
            if need[draft.difficulty.value] == 0:
                del need[draft.difficulty.value]
            if progress is not None:
                progress.put(1)
        attempt += 1
    t_gen = time.perf_counter() - t0
    path = Path(out_dir) / "shards" / shard_file(settings.split, shard.index)
    info = write_shard(path, records, cfg, rgb_codec=settings.rgb_codec)
    row = {**info.to_dict(), "entries": [e.to_dict() for e in info.entries]}
    return {"index": shard.index, "info": row, "rejections": rejections, "attempts": attempt,
            "seconds": time.perf_counter() - t0, "load_seconds": t_load, "generate_seconds": t_gen}


# ---------------------------------------------------------------------------
# disk and time projection


def free_bytes(path: Path) -> int:
    p = path
    while not p.exists():
        p = p.parent
    return shutil.disk_usage(p).free


def calibrate(plan: Plan, threads: int = 1) -> dict:
    """Generate a few episodes of the first shard's scene in memory and measure bytes and seconds per episode."""
    import tempfile

    from .episodes import draft_episode, record_episode
    from .shards import shard_file, write_shard

    cfg = SimConfig.from_dict(plan.config)
    settings = plan.settings
    shard = plan.shards[0]
    ref = ref_from_dict(shard.scene)
    ctx = scene_context(ref, cfg, threads)
    wanted = [Difficulty(d) for d, q in shard.quotas.items() if q > 0]
    records, t0, attempt = [], time.perf_counter(), 0
    while len(records) < CALIBRATION_EPISODES and attempt < ATTEMPT_CAP * CALIBRATION_EPISODES:
        rng = np.random.default_rng(np.random.SeedSequence(settings["seed"], spawn_key=(0xCA1B, attempt)))
        draft, _ = draft_episode(ctx, rng, wanted)
        if draft is not None:
            records.append(record_episode(ctx, draft, split=settings["split"], shard=0, index=len(records),
                                          attempt=attempt))
        attempt += 1
    if not records:
        raise GenerationError(f"calibration: scene {ref.id} gave no episode in {attempt} attempts")
    seconds = (time.perf_counter() - t0) / len(records)
    with tempfile.TemporaryDirectory(prefix="pixnav-calibration-") as tmp:
        nbytes = write_shard(Path(tmp) / shard_file(settings["split"], 0), records, cfg,
                             rgb_codec=settings["rgb_codec"]).bytes / len(records)
    frames = sum(r.num_steps for r in records) / len(records)
    return {"bytes_per_episode": nbytes, "seconds_per_episode": seconds, "frames_per_episode": frames}


def projection(plan: Plan, calib: dict, workers: int) -> dict:
    n = sum(s.total for s in plan.shards)
    return {"episodes": n, "shards": len(plan.shards),
            "bytes": int(n * calib["bytes_per_episode"] * DISK_MARGIN),
            "hours": n * calib["seconds_per_episode"] / max(1, workers) / 3600.0,
            "frames": int(n * calib["frames_per_episode"]), **calib}


def human_bytes(n: float) -> str:
    for unit in ("B", "KB", "MB", "GB", "TB"):
        if abs(n) < 1000 or unit == "TB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1000.0
    return f"{n:.1f} TB"


# ---------------------------------------------------------------------------
# the run


def work_dir(out: Path, split: str) -> Path:
    return out / ".work" / split


def _write_json(path: Path, obj) -> None:
    from .shards import atomic_write_bytes

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, (json.dumps(obj, sort_keys=True, indent=1) + "\n").encode())


def _shard_done(out: Path, split: str, shard: ShardPlan) -> dict | None:
    """The sidecar of a finished shard whose file is present and matches it, else None."""
    from .scenes import file_sha256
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
    return done


class _Executor:
    """Runs probes and shards on local processes or on Ray, always yielding results as they finish."""

    def __init__(self, kind: str, workers: int, ray_address: str | None = None):
        self.kind, self.workers = kind, max(1, workers)
        self.threads = max(1, (os.cpu_count() or 1) // self.workers)
        self._pool = None
        if kind == "ray":
            try:
                import ray
            except ImportError:
                raise GenerationError("--executor ray needs Ray: pip install '.[ray]'") from None
            if not ray.is_initialized():
                kw = {"address": ray_address} if ray_address else {"num_cpus": self.workers}
                ray.init(include_dashboard=False, log_to_driver=False, logging_level="ERROR", **kw)
            self._ray = ray
        elif kind != "local":
            raise GenerationError(f"--executor must be local or ray, got {kind!r}")

    def map(self, fn, arglists: list[tuple], progress_queue: bool = False):
        """Yield fn(*args) for each args, in completion order, as (position, result)."""
        if self.kind == "ray":
            remote = self._ray.remote(num_cpus=1)(fn)
            refs = {remote.remote(*a, self.threads): i for i, a in enumerate(arglists)}
            pending = list(refs)
            while pending:
                done, pending = self._ray.wait(pending, num_returns=1)
                for r in done:
                    yield refs[r], self._ray.get(r)
            return
        if self.workers == 1:
            for i, a in enumerate(arglists):
                yield i, fn(*a, self.threads)
            return
        import concurrent.futures as cf
        import multiprocessing as mp

        if self._pool is None:
            self._pool = cf.ProcessPoolExecutor(self.workers, mp_context=mp.get_context("spawn"),
                                                initializer=set_threads, initargs=(self.threads,))
        futs = {self._pool.submit(fn, *a, self.threads): i for i, a in enumerate(arglists)}
        try:
            for f in cf.as_completed(futs):
                yield futs[f], f.result()
        except BaseException:
            for f in futs:
                f.cancel()
            raise

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def generate(out: str | Path, refs: list[SceneRef], settings: GenSettings, cfg: SimConfig, *,
             workers: int | None = None, executor: str = "local", ray_address: str | None = None,
             resume: bool = False, dry_run: bool = False, progress: bool = True) -> dict:
    """Plan and run one split of a dataset into ``out``; returns a summary dict.

    Raises GenerationError (plan impossible, no disk, shard failed) and the
    package's other errors for bad scenes or manifests. Finished shards survive any
    failure; ``resume=True`` continues a stopped run from its saved plan.
    """
    from tqdm import tqdm

    from .manifest import add_split, load_manifest, manifest_path, new_manifest, write_manifest
    from .shards import EpisodeEntry, ShardInfo

    out = Path(out)
    workers = workers or os.cpu_count() or 1
    if not refs:
        raise GenerationError("no scenes to generate from")
    wdir = work_dir(out, settings.split)
    plan_file = wdir / "plan.json"
    have_manifest = manifest_path(out).is_file()
    manifest = load_manifest(out) if have_manifest else None
    if manifest is not None and settings.split in manifest["splits"]:
        if resume:
            _say(f"{out}: split {settings.split!r} is already complete")
            return {"complete": True, "episodes": manifest["splits"][settings.split]["episodes"]}
        raise GenerationError(f"{out}: split {settings.split!r} already exists; choose another --split or --out")
    if manifest is not None:
        taken = {s["id"]: n for n, sp in manifest["splits"].items() for s in sp["scenes"]}
        for r in refs:
            if r.id in taken:
                raise GenerationError(f"{out}: scene {r.id} of split {settings.split!r} is already in split "
                                      f"{taken[r.id]}; a scene may be in one split of a dataset only")
    if plan_file.is_file() and not resume and not dry_run:
        raise GenerationError(f"{out}: an unfinished run of split {settings.split!r} is there; "
                              f"pass --resume to continue it, or remove {wdir}")
    ex = _Executor(executor, workers, ray_address)
    try:
        if resume and plan_file.is_file():
            plan = Plan.from_json(plan_file.read_text())
            asked = {"settings": asdict(settings), "config": cfg.to_dict(), "scenes": [ref_to_dict(r) for r in refs]}
            if (plan.settings, plan.config, plan.scenes) != (asked["settings"], asked["config"], asked["scenes"]):
                raise GenerationError(f"{plan_file}: --resume with different settings or scenes than the run it "
                                      f"continues; repeat the original command with --resume")
        else:
            probes = _probe_all(ex, refs, cfg, settings, None if dry_run else wdir / "probes", progress)
            plan = make_plan(settings, cfg, refs, probes)
        calib = calibrate(plan, ex.threads)
        proj = projection(plan, calib, ex.workers)
        free = free_bytes(out)
        summary = {"plan": {"shards": len(plan.shards), "episodes": proj["episodes"], "scenes": len(refs),
                            "quotas": difficulty_totals(settings.episodes, settings.difficulties)},
                   "projection": proj, "free_bytes": free}
        if dry_run:
            return {"dry_run": True, **summary, "plan_detail": plan}
        if proj["bytes"] > free:
            raise GenerationError(f"{out}: the run needs about {human_bytes(proj['bytes'])} "
                                  f"({proj['episodes']} episodes x {human_bytes(calib['bytes_per_episode'])}) "
                                  f"but only {human_bytes(free)} is free; free space or use a smaller --episodes")
        (out / "shards").mkdir(parents=True, exist_ok=True)
        if not plan_file.is_file():
            _write_json(plan_file, json.loads(plan.to_json()))
        for stale in (out / "shards").glob(f".{settings.split}-*.tmp"):
            stale.unlink()
        results = {}
        todo = []
        for s in plan.shards:
            done = _shard_done(out, settings.split, s) if resume else None
            if done is not None:
                results[s.index] = done
            else:
                todo.append(s)
        bar = tqdm(total=proj["episodes"], desc=f"pixnav-gen {settings.split}", unit="ep",
                   disable=not progress, file=sys.stderr, dynamic_ncols=True)
        bar.update(sum(sum(s.quotas.values()) for s in plan.shards if s.index in results))
        written = sum(r["info"]["bytes"] for r in results.values())
        args = [(asdict(s), asdict(settings), cfg.to_dict(), str(out)) for s in todo]
        for pos, res in ex.map(run_shard, args):
            shard = todo[pos]
            _write_json(wdir / f"{shard.index:05d}.json", res)
            results[shard.index] = res
            written += res["info"]["bytes"]
            bar.update(shard.total)
            remaining = sum(s.total for s in plan.shards if s.index not in results)
            need = int(remaining * (written / max(1, sum(plan.shards[i].total for i in results))) * DISK_MARGIN)
            if need > free_bytes(out):
                raise GenerationError(f"{out}: stopping cleanly: the {remaining} episodes left need about "
                                      f"{human_bytes(need)}, more than the {human_bytes(free_bytes(out))} free; "
                                      f"{len(results)} of {len(plan.shards)} shards are done — free space and "
                                      f"rerun with --resume")
        bar.close()
    finally:
        ex.close()
    infos, rejections = [], {}
    for idx in sorted(results):
        res = results[idx]
        entries = [EpisodeEntry.from_dict(e) for e in res["info"]["entries"]]
        row = {k: v for k, v in res["info"].items() if k != "entries"}
        infos.append(ShardInfo(**row, entries=entries))
        for k, v in res["rejections"].items():
            rejections[k] = rejections.get(k, 0) + v
    generation = {"episodes": settings.episodes, "episodes_per_shard": settings.episodes_per_shard,
                  "difficulties": list(settings.difficulties), "rgb_codec": settings.rgb_codec,
                  "attempts": sum(r["attempts"] for r in results.values()),
                  "capacity": plan.capacity, "probe_attempts": PROBE_ATTEMPTS}
    base = manifest if manifest is not None else new_manifest(cfg, settings.rgb_codec)
    m = add_split(base, settings.split, cfg=cfg, seed=settings.seed,
                  scenes=[{"id": r.id, "content_hash": r.content_hash, "up": r.up} for r in refs],
                  shards=infos, difficulties=settings.difficulties, generation=generation,
                  rejections=rejections, where=manifest_path(out))
    write_manifest(out, m)
    shutil.rmtree(wdir, ignore_errors=True)
    if (out / ".work").is_dir() and not any((out / ".work").iterdir()):
        (out / ".work").rmdir()
    return {"complete": True, "episodes": m["splits"][settings.split]["episodes"],
            "difficulty_counts": m["splits"][settings.split]["difficulty_counts"], **summary}


def _probe_all(ex: _Executor, refs, cfg: SimConfig, settings: GenSettings, cache: Path | None, progress: bool) -> dict:
    """Capacity probes of every scene, in parallel; cached under ``cache`` (a run's work folder)."""
    from tqdm import tqdm

    probes, todo = {}, []
    for r in refs:
        f = cache / f"{r.content_hash[:16]}.json" if cache else None
        if f is not None and f.is_file():
            probes[r.id] = json.loads(f.read_text())
        else:
            todo.append(r)
    bar = tqdm(total=len(refs), initial=len(probes), desc="capacity probes", unit="scene",
               disable=not progress, file=sys.stderr, dynamic_ncols=True)
    args = [(ref_to_dict(r), cfg.to_dict(), settings.seed, settings.difficulties) for r in todo]
    for pos, res in ex.map(probe_scene, args):
        probes[todo[pos].id] = res
        if cache is not None:
            _write_json(cache / f"{todo[pos].content_hash[:16]}.json", res)
        bar.update(1)
    bar.close()
    return probes
