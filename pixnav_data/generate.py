"""Dataset generation: planning, shard work units, executors, resume (DESIGN §4–5).

A run writes one split of a dataset folder::

    DIR/
      manifest.json                 written last, when every shard of the run is done
      shards/<split>-NNNNN.mcap     one scene each, renamed into place when complete
      shards/.<split>-NNNNN.mcap.tmp  a shard being written (removed by the next run)
      .work/<split>/plan.json       the plan, fixed when the run starts (resume reuses it)
      .work/<split>/NNNNN.json      a finished shard's index and rejection counts
      .work/<split>/probes/*.json   capacity probes per scene (cached for resume)

``.work/<split>`` is removed once the manifest holds the split, so a finished
dataset is exactly the manifest plus its shards.

Determinism: every random choice flows from ``numpy.random.SeedSequence(seed,
spawn_key=(split key, shard, attempt))`` (and ``("probe", scene hash)`` for the
capacity probes), never from worker identity or completion order, so the same
seed gives the same bytes whatever the executor or number of workers. Progress
(episodes, from every worker, through a queue) goes to stderr only.

Threads: with W workers on C cores each worker gives Open3D, numba and torch
max(1, C // W) threads (DESIGN §10: processes times threads must not exceed cores).
"""

from __future__ import annotations

import hashlib
import json
import os
import math
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .sim.config import Difficulty, SimConfig
from .errors import GenerationError
from .executor import Executor, available_cores, set_threads
from .sim.scenes import SceneRef, load_scene

#: start views drawn per scene to measure its capacity per difficulty
PROBE_ATTEMPTS = 64
#: a difficulty with under this share of a scene's probe start/goal pairs gets no quota in that scene
MIN_CAPACITY = 0.01
#: scenes probed at a time beyond the first ceil(N / E) while a difficulty lacks a capable scene
PROBE_STEP = 8
#: a shard fails after this many attempts per episode of its quota ...
ATTEMPT_CAP = 50
#: ... or, for a difficulty its scene supplies rarely, this many times the attempts the plain
#: rule needs on average (1 / capacity an episode): exact draws keep 1 % capacity = 100 attempts
ATTEMPT_MARGIN = 5.0
#: episodes drawn for the disk and time calibration
CALIBRATION_EPISODES = 3
#: head-room on the disk projection
DISK_MARGIN = 1.05


@dataclass
class GenSettings:
    """What a generation run was asked for; recorded in the plan and the manifest."""

    episodes: int
    """episodes to keep, N/k per difficulty"""
    split: str = "train"
    """split name (letters, digits, _)"""
    seed: int = 0
    """dataset seed, root of every random choice"""
    episodes_per_shard: int = 100
    """shard size; the plan has ceil(episodes / episodes_per_shard) shards"""
    difficulties: tuple[str, ...] = ("easy", "medium", "hard")
    """difficulties to generate, stored in easy/medium/hard order"""
    rgb_codec: str = "png"
    """png (lossless) or jpeg"""

    def __post_init__(self):
        if isinstance(self.episodes, bool) or not isinstance(self.episodes, int) or self.episodes < 1:
            raise GenerationError(f"--episodes must be an integer >= 1, got {self.episodes!r}")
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

    @classmethod
    def from_dict(cls, d: dict) -> "GenSettings":
        return cls(**{**d, "difficulties": tuple(d["difficulties"])})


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
# scene references on the wire (plan files, worker tasks)


def ref_to_dict(ref: SceneRef) -> dict:
    return {"id": ref.id, "kind": ref.kind, "path": str(ref.path) if ref.path else None, "seed": ref.seed,
            "up": ref.up, "content_hash": ref.content_hash, "allow_untextured": ref.allow_untextured}


def ref_from_dict(d: dict) -> SceneRef:
    return SceneRef(id=d["id"], kind=d["kind"], path=Path(d["path"]) if d["path"] else None, seed=d["seed"],
                    up=d["up"], content_hash=d["content_hash"], allow_untextured=d.get("allow_untextured", False))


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


def probe_scene(ref_d: dict, cfg_d: dict, seed: int, difficulties: tuple[str, ...], threads: int = 1,
                progress=None) -> dict:
    """Measure a scene's capacity per difficulty on a fixed sample of start/goal pairs: every
    goal candidate of PROBE_ATTEMPTS random start views. A difficulty's capacity is the chance
    that a random start and a random candidate of its view fall in the difficulty's bin (the
    mean over views of the share of the view's candidates in the bin; 0 for a view without
    candidates) -- what PixNav's draw-and-check accepts. Returns {"scene", "content_hash",
    "attempts", "capacity": {d: share}, "views": {d: views with a candidate in d}, "seconds"}.
    ``progress`` is unused (executor symmetry)."""
    from .episodes import bin_mask, sample_view

    set_threads(threads, env=False)
    t0 = time.perf_counter()
    ref, cfg = ref_from_dict(ref_d), SimConfig.from_dict(cfg_d)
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
# the plan


@dataclass
class ShardPlan:
    """One unit of work: one scene, fixed quotas per difficulty, its own seed key (its index)."""

    index: int
    scene: dict
    quotas: dict
    capacity: dict = field(default_factory=dict)
    """{difficulty: the scene's probed capacity}, which sets the attempt cap"""

    @property
    def total(self) -> int:
        return sum(self.quotas.values())

    @property
    def attempt_cap(self) -> int:
        """Attempts after which the shard fails: per episode ATTEMPT_CAP, or ATTEMPT_MARGIN times
        the plain rule's expected 1 / capacity where that is more."""
        per = {d: max(ATTEMPT_CAP, ATTEMPT_MARGIN / max(self.capacity.get(d, 0.0), MIN_CAPACITY))
               for d in self.quotas}
        return int(math.ceil(sum(q * per[d] for d, q in self.quotas.items())))


@dataclass
class Plan:
    """Every shard of a run, fixed before the first episode; saved so --resume continues it."""

    settings: dict
    config: dict
    scenes: list
    capacity: dict
    """{scene id: {difficulty: share of probes with a candidate}}"""
    shards: list = field(default_factory=list)

    @property
    def episodes(self) -> int:
        return sum(s.total for s in self.shards)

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


def capacities(refs: list[SceneRef], probes: dict[str, dict], difficulties) -> dict[str, dict[str, float]]:
    """{scene id: {difficulty: share of probe pairs in the difficulty's bin}} from the probes."""
    return {r.id: {d: float(probes[r.id]["capacity"][d]) for d in difficulties} for r in refs}


def make_plan(settings: GenSettings, cfg: SimConfig, refs: list[SceneRef], probes: dict[str, dict]) -> Plan:
    """ceil(N / episodes_per_shard) shards dealt over the scenes as evenly as possible, a
    scene's shards consecutive (so a worker loads each scene about once); each difficulty's
    total spread over the shards whose scene can supply it (capacity >= MIN_CAPACITY), the
    remainders to the shards with the fewest episodes so far. Raises GenerationError, naming
    the scenes and the difficulty, when no scene can supply a difficulty asked for."""
    totals = difficulty_totals(settings.episodes, settings.difficulties)
    listed = refs
    refs = [r for r in refs if r.id in probes]  # a prefix of the scenes: see probe_needed
    capacity = capacities(refs, probes, settings.difficulties)
    for d in settings.difficulties:
        if totals[d] and not any(capacity[r.id][d] >= MIN_CAPACITY for r in refs):
            names = ", ".join(r.id for r in refs[:5]) + (" …" if len(refs) > 5 else "")
            best = max(capacity[r.id][d] for r in refs)
            raise GenerationError(
                f"scene{'s' if len(refs) > 1 else ''} {names} of split {settings.split!r} cannot supply {d} "
                f"episodes: {Difficulty(d).interval} in {best:.2%} of the start/goal pairs of {PROBE_ATTEMPTS} "
                f"probe views{' at best' if len(refs) > 1 else ''}, under the {MIN_CAPACITY:.0%} needed; "
                f"add larger scenes or drop {d} from --difficulties")
    n_shards = max(1, math.ceil(settings.episodes / settings.episodes_per_shard))
    per_scene = [n_shards // len(refs) + (1 if i < n_shards % len(refs) else 0) for i in range(len(refs))]
    shards = [ShardPlan(index=0, scene=ref_to_dict(r), quotas={d: 0 for d in settings.difficulties},
                        capacity=capacity[r.id])
              for r, k in zip(refs, per_scene) for _ in range(k)]
    for d in settings.difficulties:
        able = [s for s in shards if capacity[s.scene["id"]][d] >= MIN_CAPACITY]
        if not able:  # fewer shards than scenes, and none of the scenes that got one supplies d
            capable = [r for r in refs if capacity[r.id][d] >= MIN_CAPACITY]
            able = [ShardPlan(index=0, scene=ref_to_dict(capable[i % len(capable)]),
                              quotas={x: 0 for x in settings.difficulties},
                              capacity=capacity[capable[i % len(capable)].id])
                    for i in range(_extra_shards(totals[d], settings.episodes_per_shard))]
            shards.extend(able)
        q, rem = divmod(totals[d], len(able))
        extra = set(sorted(range(len(able)), key=lambda i: (able[i].total, i))[:rem])
        for i, s in enumerate(able):
            s.quotas[d] += q + (1 if i in extra else 0)
    order = {r.id: i for i, r in enumerate(refs)}
    shards = sorted((s for s in shards if s.total > 0), key=lambda s: order[s.scene["id"]])
    for i, s in enumerate(shards):
        s.index = i
    return Plan(settings=asdict(settings), config=cfg.to_dict(), scenes=[ref_to_dict(r) for r in listed],
                capacity=capacity, shards=shards)


def _extra_shards(total: int, episodes_per_shard: int) -> int:
    """Shards added for a difficulty none of the shard-holding scenes can supply: enough to keep
    each within episodes_per_shard, dealt one a scene over the first capable scenes."""
    return max(1, math.ceil(total / episodes_per_shard))


def probe_needed(settings: GenSettings, refs: list[SceneRef], probes: dict[str, dict]) -> int:
    """How many leading scenes the plan needs probed, given the probes so far (0: enough).

    With fewer shards than scenes only the first ceil(N / E) scenes get shards, so probing
    the rest would change nothing; more are probed only while some difficulty asked for has
    no capable scene among those and fewer capable ones probed than the extra shards it needs
    (``_extra_shards``). The plan is the one probing every scene would give."""
    n_shards = max(1, math.ceil(settings.episodes / settings.episodes_per_shard))
    have = 0
    while have < len(refs) and refs[have].id in probes:
        have += 1
    want = min(len(refs), n_shards)
    if have < want:
        return want
    totals = difficulty_totals(settings.episodes, settings.difficulties)
    probed = refs[:have]
    capacity = capacities(probed, probes, settings.difficulties)
    holders = probed[:want]
    short = [d for d in settings.difficulties
             if totals[d] and not any(capacity[r.id][d] >= MIN_CAPACITY for r in holders)
             and sum(capacity[r.id][d] >= MIN_CAPACITY for r in probed)
             < _extra_shards(totals[d], settings.episodes_per_shard)]
    if not short or have == len(refs):
        return 0
    return min(len(refs), have + PROBE_STEP)


# ---------------------------------------------------------------------------
# one shard


def run_shard(shard_d: dict, plan_settings: dict, cfg_d: dict, out_dir: str, threads: int = 1,
              progress=None) -> dict:
    """Generate one shard and stream it to ``out_dir/shards`` (renamed into place when
    complete); returns its index row, rejection counts, attempts and seconds.

    ``progress``, when given, has ``put(n)`` and receives 1 per kept episode.
    Raises GenerationError when ``shard.attempt_cap`` attempts leave a quota unmet.
    """
    from .episodes import Rejection, draft_episode, record_episode
    from .shards import ShardWriter, shard_file

    set_threads(threads, env=False)
    shard = ShardPlan(**shard_d)
    settings = GenSettings.from_dict(plan_settings)
    cfg = SimConfig.from_dict(cfg_d)
    ref = ref_from_dict(shard.scene)
    t0 = time.perf_counter()
    ctx = scene_context(ref, cfg, threads)
    t_load = time.perf_counter() - t0
    # in the settings' (easy, medium, hard) order, never the dict's: a plan read back from
    # plan.json has its keys sorted, and the order of the wanted bins steers the draws
    need = {d: shard.quotas[d] for d in settings.difficulties if shard.quotas.get(d, 0) > 0}
    rejections = {r.value: 0 for r in Rejection}
    cap = shard.attempt_cap
    attempt = kept = 0
    path = Path(out_dir) / "shards" / shard_file(settings.split, shard.index)
    with ShardWriter(path, cfg, settings.rgb_codec) as writer:
        while need:
            if attempt >= cap:
                missing = ", ".join(f"{d} ({n} of {shard.quotas[d]} missing)" for d, n in need.items())
                raise GenerationError(f"shard {shard.index} of split {settings.split!r}: scene {ref.id} gave too "
                                      f"few episodes after {attempt} attempts (the cap: {ATTEMPT_CAP} a quota episode, or "
                                      f"{ATTEMPT_MARGIN:g} / capacity for a rare difficulty): {missing}")
            rng = attempt_rng(settings.seed, settings.split, shard.index, attempt)
            draft, why = draft_episode(ctx, rng, [Difficulty(d) for d in need])
            if draft is None:
                rejections[why.value] += 1
            else:
                writer.add(record_episode(ctx, draft, split=settings.split, shard=shard.index, index=kept,
                                          attempt=attempt))
                kept += 1
                need[draft.difficulty.value] -= 1
                if need[draft.difficulty.value] == 0:
                    del need[draft.difficulty.value]
                if progress is not None:
                    progress.put(1)
            attempt += 1
    info = writer.info
    row = {**info.to_dict(), "entries": [e.to_dict() for e in info.entries]}
    return {"index": shard.index, "info": row, "rejections": rejections, "attempts": attempt,
            "seconds": time.perf_counter() - t0, "load_seconds": t_load}


# ---------------------------------------------------------------------------
# disk and time projection


#: test hook: when set, the free bytes every disk check sees (a small disk without filling one)
FREE_BYTES_ENV = "PIXNAV_FREE_BYTES"


def free_bytes(path: Path) -> int:
    """Free bytes on the file system that holds ``path`` (or its nearest existing parent), or the
    value of the FREE_BYTES_ENV test hook."""
    if os.environ.get(FREE_BYTES_ENV):
        return int(os.environ[FREE_BYTES_ENV])
    p = Path(path).absolute()
    while not p.exists():
        p = p.parent
    return shutil.disk_usage(p).free


def calibrate(shard_d: dict, plan_settings: dict, cfg_d: dict, threads: int = 1, progress=None) -> dict:
    """Generate CALIBRATION_EPISODES episodes of a shard's scene from a stream of their own
    (not the dataset's) and measure bytes, seconds and frames per episode, in memory."""
    import tempfile

    from .episodes import draft_episode, record_episode
    from .shards import shard_file, write_shard

    set_threads(threads, env=False)
    cfg = SimConfig.from_dict(cfg_d)
    settings = GenSettings.from_dict(plan_settings)
    shard = ShardPlan(**shard_d)
    ref = ref_from_dict(shard.scene)
    t_load = time.perf_counter()
    ctx = scene_context(ref, cfg, threads)
    t0 = time.perf_counter()
    t_load = t0 - t_load
    wanted = [Difficulty(d) for d in settings.difficulties if shard.quotas.get(d, 0) > 0]
    records, attempt = [], 0
    while len(records) < CALIBRATION_EPISODES and attempt < ATTEMPT_CAP * CALIBRATION_EPISODES:
        rng = np.random.default_rng(np.random.SeedSequence(settings.seed, spawn_key=(0xCA1B, attempt)))
        draft, _ = draft_episode(ctx, rng, wanted)
        if draft is not None:
            records.append(record_episode(ctx, draft, split=settings.split, shard=0, index=len(records),
                                          attempt=attempt))
        attempt += 1
    if not records:
        raise GenerationError(f"calibration: scene {ref.id} gave no episode in {attempt} attempts")
    with tempfile.TemporaryDirectory(prefix="pixnav-calibration-") as tmp:
        nbytes = write_shard(Path(tmp) / shard_file(settings.split, 0), records, cfg,
                             rgb_codec=settings.rgb_codec).bytes / len(records)
    seconds = (time.perf_counter() - t0) / len(records)
    frames = sum(r.num_steps for r in records) / len(records)
    return {"bytes_per_episode": nbytes, "seconds_per_episode": seconds, "frames_per_episode": frames,
            "load_seconds": t_load}


def projection(episodes: int, shards: int, calib: dict, workers: int) -> dict:
    """Projected bytes (with DISK_MARGIN), frames and hours of ``episodes`` on ``workers`` workers."""
    return {"episodes": episodes, "shards": shards,
            "bytes": int(episodes * calib["bytes_per_episode"] * DISK_MARGIN),
            "hours": episodes * calib["seconds_per_episode"] / max(1, workers) / 3600.0,
            "frames": int(episodes * calib["frames_per_episode"]), **calib}


def human_bytes(n: float) -> str:
    """1234567 -> '1.2 MB' (decimal units)."""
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
    from .fileio import atomic_write_bytes

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, (json.dumps(obj, sort_keys=True, indent=1) + "\n").encode())


def _shard_done(out: Path, split: str, shard: ShardPlan) -> dict | None:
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
    return done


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
             resume: bool = False, dry_run: bool = False, progress: bool = True) -> dict:
    """Plan and run one split of a dataset into ``out``; returns a summary dict.

    ``dry_run`` probes and calibrates (nothing is written to ``out``) and returns the plan
    as ``plan_detail``. Raises GenerationError (plan impossible, not enough disk, a shard
    failed) and the package's other errors for bad scenes or manifests. Finished shards
    survive any failure; ``resume=True`` continues a stopped run from its saved plan.
    """
    from tqdm import tqdm

    out = Path(out)
    workers = workers or available_cores()
    if not refs:
        raise GenerationError("no scenes to generate from")
    manifest = _check_dataset(out, settings, cfg, refs, resume)
    if manifest is not None and settings.split in manifest["splits"]:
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
    ex = Executor(executor, workers, ray_address)
    try:
        if resume and plan_file.is_file():
            plan = Plan.from_json(plan_file.read_text())
            asked = json.loads(json.dumps([asdict(settings), cfg.to_dict(), [ref_to_dict(r) for r in refs]]))
            if [plan.settings, plan.config, plan.scenes] != asked:
                raise GenerationError(f"{plan_file}: --resume with other settings or scenes than the run it "
                                      f"continues; repeat the original command with --resume")
        else:
            probes: dict[str, dict] = {}
            while (k := probe_needed(settings, refs, probes)):
                probes = _probe_all(ex, refs[:k], cfg, settings, None if dry_run else wdir / "probes",
                                    progress, done=probes)
            plan = make_plan(settings, cfg, refs, probes)
        results = {}
        if resume:
            for s in plan.shards:
                done = _shard_done(out, settings.split, s)
                if done is not None:
                    results[s.index] = done
        todo = [s for s in plan.shards if s.index not in results]
        args_of = lambda s: (asdict(s), asdict(settings), cfg.to_dict())  # noqa: E731
        calib = [r for _, r in ex.map(calibrate, [args_of(todo[0] if todo else plan.shards[0])])][0]
        left = sum(s.total for s in todo)
        proj = projection(plan.episodes, len(plan.shards), calib, ex.workers)
        need = int(left * calib["bytes_per_episode"] * DISK_MARGIN)
        free = free_bytes(out)
        summary = {"plan": {"shards": len(plan.shards), "episodes": plan.episodes, "scenes": len(refs),
                            "quotas": difficulty_totals(settings.episodes, settings.difficulties)},
                   "projection": proj, "free_bytes": free, "need_bytes": need, "fits": need <= free,
                   "workers": ex.workers, "threads": ex.threads}
        if dry_run:
            return {"dry_run": True, **summary, "plan_detail": plan}
        if need > free:
            raise GenerationError(f"{out}: the run needs about {human_bytes(need)} ({left} episodes x "
                                  f"{human_bytes(calib['bytes_per_episode'])}) but only {human_bytes(free)} is "
                                  f"free; free space or ask for fewer --episodes")
        fresh = False
        (out / "shards").mkdir(parents=True, exist_ok=True)
        if not plan_file.is_file():
            _write_json(plan_file, json.loads(plan.to_json()))
        for stale in (out / "shards").glob(f".{settings.split}-*.tmp"):
            stale.unlink()
        bar = tqdm(total=plan.episodes, initial=plan.episodes - left, desc=f"pixnav-gen {settings.split}",
                   unit="ep", disable=not progress, file=sys.stderr, dynamic_ncols=True, smoothing=0.1)
        written = sum(r["info"]["bytes"] for r in results.values())
        try:
            for pos, res in ex.map(run_shard, [(*args_of(s), str(out)) for s in todo], on_progress=bar.update):
                shard = todo[pos]
                _write_json(wdir / f"{shard.index:05d}.json", res)
                results[shard.index] = res
                written += res["info"]["bytes"]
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
        finally:
            bar.close()
    except BaseException:
        if fresh:  # refused before the first shard: leave nothing behind
            _tidy(out, wdir, existed)
        raise
    finally:
        ex.close()
    m = _finish_split(out, plan, results, settings, cfg, refs, manifest)
    shutil.rmtree(wdir, ignore_errors=True)
    if (out / ".work").is_dir() and not any((out / ".work").iterdir()):
        (out / ".work").rmdir()
    sp = m["splits"][settings.split]
    return {"complete": True, "episodes": sp["episodes"], "difficulty_counts": sp["difficulty_counts"],
            "attempts": sp["generation"]["attempts"], **summary}


def _tidy(out: Path, wdir: Path, keep_out: bool) -> None:
    """Remove a run's work folder, and ``out`` itself when this run created it and it is empty."""
    shutil.rmtree(wdir, ignore_errors=True)
    for d in ([out / ".work"] + ([] if keep_out else [out])):
        if d.is_dir() and not any(d.iterdir()):
            d.rmdir()


def _finish_split(out: Path, plan: Plan, results: dict, settings: GenSettings, cfg: SimConfig,
                  refs: list[SceneRef], manifest: dict | None) -> dict:
    """Add the split made of ``results`` (every shard of ``plan``) to the manifest and write it."""
    from .manifest import add_split, manifest_path, new_manifest, write_manifest
    from .shards import EpisodeEntry, ShardInfo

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
                  "capacity": plan.capacity, "probe_attempts": PROBE_ATTEMPTS,
                  "quotas": {f"{s.index:05d}": s.quotas for s in plan.shards}}
    base = manifest if manifest is not None else new_manifest(cfg, settings.rgb_codec)
    m = add_split(base, settings.split, cfg=cfg, seed=settings.seed,
                  scenes=[{"id": r.id, "content_hash": r.content_hash, "up": r.up} for r in refs],
                  shards=infos, difficulties=settings.difficulties, generation=generation,
                  rejections=rejections, where=manifest_path(out))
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
    args = [(ref_to_dict(r), cfg.to_dict(), settings.seed, settings.difficulties) for r in todo]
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
