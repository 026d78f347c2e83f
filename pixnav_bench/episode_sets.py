"""Episode sets, the benchmark files of DESIGN §6: fixed episodes for rollout evaluation, made
with the generator's sampler, written atomically with a SHA-256 of their own
canonical JSON, and checked on load and again against the simulator at evaluation.

The file format (layout, keys and the document check) is ``benchmark_format``'s; its
names are re-exported here.

Twin goals (DESIGN §6; ``make-benchmark --twins``): an episode's twin shares its start pose and so
its goal image, byte for byte (the image is rendered from the start), and puts the mask on another
candidate pixel of that view: same difficulty as the episode, the two 8 x 8 masks disjoint, and
the two navigable goals at least ``TWIN_MIN_SEPARATION`` apart geodesically (``separation``: the
smaller of the two directions' distance fields). A policy that follows the mask goes to two places;
one that ignores it does the same thing in both and solves at most one (``metrics.twin_metrics``).
Files without twins are still written as format 1, byte for byte as before.

The goal image is not stored: it is re-rendered from the start pose at evaluation
(``check_episode``), which also recomputes l (within ``Tol.GEODESIC_MATCH``) and checks
that the stored goal pixel still shows the stored goal point.

Sampling (``sample_episodes``) is the generator's: ``draft_episode`` on one
``SceneContext`` per scene, attempt ``a`` of scene ``s`` seeded by
``SeedSequence(seed, spawn_key=(key(s), a))``, so the set depends only on (scenes, N,
seed). Balance: N/3 per difficulty overall, spread over the scenes; a scene that fails
``GIVE_UP`` attempts in a row drops the difficulties still asked of it, and their
shortfall goes to the scenes that can supply them.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from pixnav_core.errors import PixNavError
from pixnav_core.fileio import atomic_write_bytes, read_json
from pixnav_core.paths import shipped_or_path
from pixnav_data import GENERATOR_VERSION
from pixnav_data.sampler_stream import DEFAULT_STREAM, SamplerStream, generator_version, stream_entry, stream_of
from pixnav_data.sim import camera
from pixnav_data.sim.config import Difficulty, SimConfig, Tol
from pixnav_data.sim.scenes import SceneRef, find_scene

from .benchmark_format import (BENCHMARK_FORMAT, BENCHMARK_FORMAT_TWINS, EPISODE_KEYS, FILE_KEYS,  # noqa: F401
                               FORMATS, TWIN_KEYS, TWIN_MIN_SEPARATION, check_doc, masks_overlap)  # (re-exported)
from .errors import BenchConfigError, BenchmarkFileError, GeodesicMismatchError
from .metrics import DIFFICULTIES, TWIN_SUFFIX  # the id of an episode's twin: the episode's id with this suffix
from .paths import BENCHMARKS_DIR, shipped_benchmarks
from .results import canonical_json, self_hash

#: candidate pixels verified (one distance field each) before an episode is left without a twin
TWIN_TRIES = 16
DEFAULT_BENCHMARK = BENCHMARKS_DIR / "procedural-val-v2-90.json"
#: attempts without an episode of a difficulty after which a scene gives that difficulty up
#: (the draws are PixNav's plain rule, so a difficulty of capacity c takes 1 / c attempts on
#: average: 400 gives up a 1 % difficulty by chance 2 % of the time, a 2 % one 0.03 %)
GIVE_UP = 400
#: seed-key tag of the sampler's attempt streams
_SAMPLER_TAG = 0x62656E63
#: seed-key tag of the twin draws
_TWIN_TAG = 0x7477696E
#: samplers whose l came from a field from the start (checked that way, so their files still replay)
LEGACY_L_GENERATORS = frozenset({"pixnav-gen/0.1.0"})


@dataclass(frozen=True)
class Twin:
    """An episode's twin goal: another candidate pixel of the same start view (see the module doc)."""

    goal_pixel: tuple[int, int]
    goal_point: tuple[float, float, float]
    nav_goal: tuple[float, float, float]
    difficulty: str
    l: float
    separation: float
    """geodesic between the two navigable goals, metres (>= TWIN_MIN_SEPARATION)"""

    def to_dict(self) -> dict:
        return {"goal_pixel": list(self.goal_pixel), "goal_point": list(self.goal_point),
                "nav_goal": list(self.nav_goal), "difficulty": self.difficulty, "l": self.l,
                "separation": self.separation}

    @classmethod
    def from_dict(cls, d: dict) -> "Twin":
        return cls(goal_pixel=tuple(int(v) for v in d["goal_pixel"]),
                   goal_point=tuple(float(v) for v in d["goal_point"]),
                   nav_goal=tuple(float(v) for v in d["nav_goal"]), difficulty=d["difficulty"], l=float(d["l"]),
                   separation=float(d["separation"]))


@dataclass(frozen=True)
class BenchEpisode:
    """One benchmark episode; positions (3,) float64 metres, yaw radians, goal pixel (row, col)."""

    id: str
    scene: str
    scene_hash: str
    start_position: tuple[float, float, float]
    start_yaw: float
    goal_pixel: tuple[int, int]
    goal_point: tuple[float, float, float]
    nav_goal: tuple[float, float, float]
    difficulty: str
    l: float
    twin: Twin | None = None

    def to_dict(self) -> dict:
        d = {"id": self.id, "scene": self.scene, "scene_hash": self.scene_hash,
             "start_position": list(self.start_position), "start_yaw": self.start_yaw,
             "goal_pixel": list(self.goal_pixel), "goal_point": list(self.goal_point),
             "nav_goal": list(self.nav_goal), "difficulty": self.difficulty, "l": self.l}
        if self.twin is not None:
            d["twin"] = self.twin.to_dict()
        return d

    def twin_episode(self) -> "BenchEpisode":
        """The twin as an episode of its own: same id + TWIN_SUFFIX, scene, start pose (so the same
        goal image), the twin's pixel, goal point, navigable goal and l. ValueError without a twin."""
        t = self.twin
        if t is None:
            raise ValueError(f"episode {self.id} has no twin")
        return BenchEpisode(id=self.id + TWIN_SUFFIX, scene=self.scene, scene_hash=self.scene_hash,
                            start_position=self.start_position, start_yaw=self.start_yaw, goal_pixel=t.goal_pixel,
                            goal_point=t.goal_point, nav_goal=t.nav_goal, difficulty=t.difficulty, l=t.l)

    @classmethod
    def from_dict(cls, d: dict) -> "BenchEpisode":
        return cls(id=d["id"], scene=d["scene"], scene_hash=d["scene_hash"],
                   start_position=tuple(float(v) for v in d["start_position"]), start_yaw=float(d["start_yaw"]),
                   goal_pixel=tuple(int(v) for v in d["goal_pixel"]),
                   goal_point=tuple(float(v) for v in d["goal_point"]),
                   nav_goal=tuple(float(v) for v in d["nav_goal"]), difficulty=d["difficulty"], l=float(d["l"]),
                   twin=Twin.from_dict(d["twin"]) if d.get("twin") is not None else None)


@dataclass
class Benchmark:
    """A benchmark in memory: a loaded file, or episodes sampled on the fly (``path`` None)."""

    id: str
    version: int
    sim_config: SimConfig
    episodes: list[BenchEpisode]
    scenes: list[dict]
    sampler: dict
    notes: str = ""
    generator_version: str = GENERATOR_VERSION
    sha256: str = ""
    path: Path | None = None
    refs: dict[str, SceneRef] = field(default_factory=dict)
    """scene id -> SceneRef, known when sampled on the fly (``resolve_refs`` fills it for a file)"""

    @property
    def l_from(self) -> str:
        """Where this file's l was read: "start" for the pixnav-gen/0.1.0 sampler, else "goal"."""
        return "start" if self.generator_version in LEGACY_L_GENERATORS else "goal"

    @property
    def sampler_stream(self) -> SamplerStream:
        """The goal draw's random stream that sampled this file (full-view where it names none)."""
        return stream_of(self.sampler)

    @property
    def source(self) -> str:
        return str(self.path) if self.path is not None else "<sampled: " + " ".join(self.sampler["specs"]) + ">"

    @property
    def has_twins(self) -> bool:
        return any(e.twin is not None for e in self.episodes)

    def to_doc(self) -> dict:
        """The file's JSON object without its self-hash (format 2 only when an episode has a twin)."""
        return {"format": BENCHMARK_FORMAT_TWINS if self.has_twins else BENCHMARK_FORMAT, "id": self.id, "version": self.version,
                "generator_version": self.generator_version, "sim_config": self.sim_config.to_dict(),
                "sampler": self.sampler, "scenes": self.scenes, "notes": self.notes,
                "episodes": [e.to_dict() for e in self.episodes]}

    def subset(self, n: int | None) -> "Benchmark":
        """The first n episodes (the whole benchmark for None); the id says so when it is a subset."""
        if n is None or n >= len(self.episodes):
            return self
        if n < 1:
            raise BenchConfigError("--episodes", f"must be at least 1, got {n}")
        sub = Benchmark(**{**self.__dict__, "episodes": self.episodes[:n], "id": f"{self.id}:first-{n}"})
        return sub


def scene_entry(ref: SceneRef) -> dict:
    return {"id": ref.id, "content_hash": ref.content_hash, "kind": ref.kind, "up": ref.up,
            "allow_untextured": ref.allow_untextured}


def _scene_key(scene_id: str) -> int:
    return int.from_bytes(hashlib.sha256(scene_id.encode()).digest()[:4], "little")


def attempt_rng(seed: int, scene_id: str, attempt: int) -> np.random.Generator:
    """The random stream of one sampling attempt, keyed by (seed, scene, attempt)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_SAMPLER_TAG, _scene_key(scene_id),
                                                                          attempt)))


def spread_quotas(totals: dict[str, int], n_scenes: int) -> list[dict[str, int]]:
    """Each difficulty's total over the scenes, remainders rotating so scene totals stay even."""
    quotas = [{d: 0 for d in totals} for _ in range(n_scenes)]
    offset = 0
    for d, total in totals.items():
        base, rem = divmod(total, n_scenes)
        for s in range(n_scenes):
            quotas[s][d] = base
        for j in range(rem):
            quotas[(offset + j) % n_scenes][d] += 1
        offset = (offset + rem) % n_scenes
    return quotas


class _SceneSampler:
    """One scene's attempt stream: drafts episodes of the difficulties asked of it until it gives up."""

    def __init__(self, ref: SceneRef, ctx, seed: int, stream: SamplerStream = DEFAULT_STREAM):
        self.ref, self.ctx, self.seed, self.stream = ref, ctx, seed, stream
        self.attempt = 0
        self.gave_up: set[str] = set()
        self.found: list[tuple[int, object]] = []

    def fill(self, need: dict[str, int]) -> dict[str, int]:
        """Draft until ``need`` is met or the scene gives up every difficulty still missing
        (GIVE_UP attempts in a row without one of it); returns what is still missing."""
        from pixnav_data.episodes import draft_episode

        need = {d: n for d, n in need.items() if n > 0 and d not in self.gave_up}
        missing = {}
        since = {d: 0 for d in need}
        while need:
            rng = attempt_rng(self.seed, self.ref.id, self.attempt)
            draft, _ = draft_episode(self.ctx, rng, [Difficulty(d) for d in DIFFICULTIES if d in need],
                                     stream=self.stream)
            self.attempt += 1
            got = None if draft is None else draft.difficulty.value
            if got is not None:
                self.found.append((self.attempt - 1, draft))
                need[got] -= 1
                if need[got] == 0:
                    del need[got]
            for d in list(need):
                since[d] = 0 if d == got else since[d] + 1
                if since[d] >= GIVE_UP:
                    self.gave_up.add(d)
                    missing[d] = need.pop(d)
        return missing


def twin_rng(seed: int, scene_id: str, attempt: int) -> np.random.Generator:
    """The random stream of the twin draw of the episode found at ``attempt`` of a scene."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(_TWIN_TAG, _scene_key(scene_id), attempt)))


def draw_twin(ctx, ep: BenchEpisode, depth: np.ndarray, rng: np.random.Generator) -> Twin | None:
    """A twin goal for ``ep`` (DESIGN §6), or None when its view allows none.

    depth (H, W): the start view's depth. The candidates of the view (every pixel of
    PixNav's rule, ``goal_candidates``) are screened with one distance field from the
    episode's navigable goal (separation) and one from the start (l, the capacity probe's
    approximation); at most TWIN_TRIES of the survivors, in a random order (uniform over
    them), are then verified with a field from their own navigable goal, the field l and
    d_T are read from at evaluation: l in the episode's difficulty, separation (the
    smaller of the two directions) >= TWIN_MIN_SEPARATION. The first to pass is the twin.
    """
    from pixnav_data.episodes import MASK_HALF, bin_mask, goal_candidates

    d = Difficulty(ep.difficulty)
    hi = d.bounds[1]
    nav = ctx.navmesh
    start, own_goal = np.asarray(ep.start_position), np.asarray(ep.nav_goal)
    island = nav.island_of(start)
    pixels, points, goals = goal_candidates(ctx, start, ep.start_yaw, depth, island, max_l=hi)
    if len(pixels) == 0:
        return None
    reach = 2 * hi + 1.0  # two goals within hi of the start are within 2 hi of each other
    own = nav.distance_field(own_goal, max_distance=reach)
    from_start = nav.distance_field(start, max_distance=hi + ctx.cfg.cell_size)
    r0, c0 = ep.goal_pixel
    apart = (np.abs(pixels[:, 0] - r0) >= 2 * MASK_HALF) | (np.abs(pixels[:, 1] - c0) >= 2 * MASK_HALF)  # masks disjoint
    ok = apart & (own.distances(goals) >= TWIN_MIN_SEPARATION) & bin_mask(d, from_start.distances(goals))
    idx = np.flatnonzero(ok)
    for j in idx[rng.permutation(len(idx))][:TWIN_TRIES]:
        field_j = nav.distance_field(goals[j], max_distance=reach)
        l = float(field_j.distance(start))
        sep = min(float(field_j.distance(own_goal)), float(own.distance(goals[j])))
        if bin_mask(d, np.array([l]))[0] and math.isfinite(sep) and sep >= TWIN_MIN_SEPARATION:
            return Twin(goal_pixel=(int(pixels[j, 0]), int(pixels[j, 1])),
                        goal_point=tuple(float(v) for v in points[j]), nav_goal=tuple(float(v) for v in goals[j]),
                        difficulty=d.value, l=l, separation=sep)
    return None


def balanced_draw(refs: list[SceneRef], cfg: SimConfig, totals: dict[str, int], make: Callable,
                  cannot: Callable[[str, list], Exception], *, threads: int = 1, progress: bool = False,
                  rule: str = "") -> list:
    """A balanced draw over the scenes, in two rounds: each scene's share of ``totals``
    (``spread_quotas``) from its sampler ``make(ref, SceneContext)`` (``fill(quotas)`` returns what
    it missed, ``gave_up`` the kinds it cannot give); then each kind's shortfall, in ``totals``'
    order, one episode at a time from the scenes still able to give it. ``cannot(kind, samplers)``
    is raised when no scene is. Returns the samplers in scene order (``rule``: the progress lines'
    name of the draw rule)."""
    from pixnav_data.episodes import SceneContext
    from pixnav_data.sim.scenes import load_scene

    samplers, short = [], {k: 0 for k in totals}
    for ref, q in zip(refs, spread_quotas(totals, len(refs))):
        if progress:
            print(f"sampling {sum(q.values())} episodes in {ref.id}{rule}", file=sys.stderr, flush=True)
        s = make(ref, SceneContext.build(load_scene(ref), cfg, n_threads=threads))
        for k, missing in s.fill(q).items():
            short[k] += missing
        samplers.append(s)
    for k in short:
        while short[k] > 0:
            able = [s for s in samplers if k not in s.gave_up]
            if not able:
                raise cannot(k, samplers)
            for s in able:
                if short[k] == 0:
                    break
                short[k] -= 1 - s.fill({k: 1}).get(k, 0)
    return samplers


def sample_episodes(refs: list[SceneRef], cfg: SimConfig, n: int, seed: int, *, threads: int = 1,
                    progress: bool = False, difficulties=DIFFICULTIES, twins: bool = False,
                    stream: SamplerStream | str = DEFAULT_STREAM) -> tuple[list[BenchEpisode], dict[str, list[str]]]:
    """N balanced episodes over the scenes (N / k for each of the k ``difficulties``) with the
    generator's sampler; with ``twins``, each episode whose view allows it gets a twin
    (``draw_twin``, its own stream keyed by (seed, scene, attempt)). ``stream``: the goal draw's
    random stream (``pixnav_data.sampler_stream``).

    Returns (episodes grouped by scene in sampling order, {scene id: difficulties it gave up}).
    Raises BenchConfigError when no scene can supply a difficulty's share.
    """
    from pixnav_data.generate import difficulty_totals

    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise BenchConfigError("--episodes", f"must be an integer >= 1, got {n!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise BenchConfigError("--seed", f"must be an integer >= 0, got {seed!r}")
    difficulties = check_difficulties(difficulties)
    stream = SamplerStream(stream)
    totals = difficulty_totals(n, difficulties)

    def cannot(d: str, samplers: list) -> BenchConfigError:
        found = sum(x.difficulty.value == d for s in samplers for _, x in s.found)
        tried = sum(s.attempt for s in samplers)
        return BenchConfigError("--scenes", f"the scenes cannot supply {d} episodes ({Difficulty(d).interval}): "
                                            f"found {found} of {totals[d]} asked after {tried} attempts "
                                            f"(each scene gave up after {GIVE_UP} attempts in a row without one)")

    samplers = balanced_draw(refs, cfg, totals, lambda ref, ctx: _SceneSampler(ref, ctx, seed, stream), cannot,
                             threads=threads, progress=progress)
    episodes = []
    for s in samplers:
        if progress and twins:
            print(f"drawing twins in {s.ref.id}", file=sys.stderr, flush=True)
        for attempt, draft in sorted(s.found, key=lambda x: x[0]):
            ep = BenchEpisode(
                id=f"ep-{len(episodes):04d}", scene=s.ref.id, scene_hash=s.ref.content_hash,
                start_position=tuple(float(v) for v in draft.start), start_yaw=float(draft.yaw),
                goal_pixel=(int(draft.goal_pixel[0]), int(draft.goal_pixel[1])),
                goal_point=tuple(float(v) for v in draft.goal_point),
                nav_goal=tuple(float(v) for v in draft.nav_goal),
                difficulty=draft.difficulty.value, l=float(draft.geodesic))
            if twins:
                twin = draw_twin(s.ctx, ep, draft.goal_depth, twin_rng(seed, s.ref.id, attempt))
                ep = BenchEpisode(**{**ep.__dict__, "twin": twin})
            episodes.append(ep)
    return episodes, {s.ref.id: sorted(s.gave_up) for s in samplers if s.gave_up}


def check_difficulties(difficulties) -> tuple[str, ...]:
    """The difficulties asked for, in (easy, medium, hard) order; BenchConfigError for an unknown or repeated one."""
    asked = [d.value if isinstance(d, Difficulty) else str(d).strip() for d in difficulties]
    bad = [d for d in asked if d not in DIFFICULTIES]
    if bad or not asked or len(set(asked)) != len(asked):
        raise BenchConfigError("--difficulties", f"{','.join(asked)!r}: give distinct names among {', '.join(DIFFICULTIES)}")
    return tuple(d for d in DIFFICULTIES if d in asked)


def make_benchmark(refs: list[SceneRef], cfg: SimConfig, n: int, seed: int, *, bench_id: str,
                   version: int = 1, notes: str = "", specs: list[str] | None = None, threads: int = 1,
                   progress: bool = False, difficulties=DIFFICULTIES, twins: bool = False,
                   stream: SamplerStream | str = DEFAULT_STREAM) -> Benchmark:
    """Sample a benchmark with our sampler (DESIGN §4; PixNav's is ``pixnav_sampler.make_pixnav_benchmark``);
    the notes get a line per scene that could not supply a difficulty (and, with ``twins``, one on how
    many episodes got a twin). The file records the goal draw's ``stream`` (in its sampler and
    generator_version; the full-view stream as pixnav-gen/0.2.0 wrote it, so the shipped files
    regenerate byte for byte)."""
    stream = SamplerStream(stream)
    episodes, gave_up = sample_episodes(refs, cfg, n, seed, threads=threads, progress=progress,
                                        difficulties=difficulties, twins=twins, stream=stream)
    lines = [notes] if notes else []
    for sid, diffs in gave_up.items():
        lines.append(f"scene {sid} supplies no {', '.join(diffs)} episodes ({GIVE_UP} attempts in a row without one); "
                     f"the other scenes make up the share.")
    counts = {d: sum(e.difficulty == d for e in episodes) for d in DIFFICULTIES}
    sampler = {"specs": list(specs or [r.id for r in refs]), "seed": seed, "episodes": n, "difficulties": counts,
               **stream_entry(stream)}
    if twins:
        sampler["twins"], line = twins_entry(episodes, counts)
        lines.append(line)
    bench = Benchmark(id=bench_id, version=version, sim_config=cfg, episodes=episodes,
                      scenes=[scene_entry(r) for r in refs], sampler=sampler, notes=" ".join(lines),
                      refs={r.id: r for r in refs}, generator_version=generator_version(stream))
    bench.sha256 = self_hash(bench.to_doc())
    return bench


def twins_entry(episodes: list[BenchEpisode], counts: dict[str, int]) -> tuple[dict, str]:
    """A benchmark's twins as its sampler records them ({"min_separation", "tries", "made": {difficulty:
    n}}) and the notes' line on them; ``counts``: episodes per difficulty."""
    made = {d: sum(e.difficulty == d and e.twin is not None for e in episodes) for d in DIFFICULTIES}
    line = (f"twins: {sum(made.values())} of {len(episodes)} episodes have one "
            f"({', '.join(f'{d} {made[d]}/{counts[d]}' for d in DIFFICULTIES if counts[d])}).")
    return {"min_separation": TWIN_MIN_SEPARATION, "tries": TWIN_TRIES, "made": made}, line


def write_benchmark(path: str | os.PathLike, bench: Benchmark) -> Path:
    """Write a benchmark file atomically (temporary name, then rename) with its self-hash."""
    path = Path(path)
    doc = bench.to_doc()
    check_doc(path, doc)
    doc["sha256"] = self_hash(doc)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, (json.dumps(doc, sort_keys=True, indent=1, allow_nan=False) + "\n").encode())
    bench.sha256, bench.path = doc["sha256"], path
    return path


def benchmark_path(name: str | os.PathLike) -> Path:
    """A benchmark file's path: ``name`` itself when it is a file, else the shipped benchmark of that id
    (``heldout-300`` is ``manifests/benchmarks/heldout-300.json`` wherever the toolkit is installed)."""
    path, is_id = shipped_or_path(name, "benchmarks")
    if is_id and not path.is_file():
        raise BenchmarkFileError(name, f"no such file nor shipped benchmark; shipped: {', '.join(shipped_benchmarks())}")
    return path


def load_benchmark(path: str | os.PathLike) -> Benchmark:
    """Read and check a benchmark file (a path or a shipped id, see ``benchmark_path``): self-hash,
    schema, difficulties; BenchmarkFileError naming the file."""
    path = benchmark_path(path)
    doc = read_json(path, BenchmarkFileError, what="benchmark file")
    if not isinstance(doc, dict) or not isinstance(doc.get("sha256"), str):
        raise BenchmarkFileError(path, "missing its sha256 field")
    actual = hashlib.sha256(canonical_json({k: v for k, v in doc.items() if k != "sha256"})).hexdigest()
    if actual != doc["sha256"]:
        raise BenchmarkFileError(path, f"sha256 mismatch (stored {doc['sha256'][:12]}..., content {actual[:12]}...): "
                                       "the file was damaged or edited")
    check_doc(path, doc)
    return Benchmark(id=doc["id"], version=doc["version"], sim_config=SimConfig.from_dict(doc["sim_config"]),
                     episodes=[BenchEpisode.from_dict(e) for e in doc["episodes"]], scenes=doc["scenes"],
                     sampler=doc["sampler"], notes=doc["notes"], generator_version=doc["generator_version"],
                     sha256=doc["sha256"], path=path)


def resolve_refs(bench: Benchmark, scenes_root: str | os.PathLike | None,
                 allow_untextured: bool = False) -> dict[str, SceneRef]:
    """The SceneRef of every scene of a benchmark file, found under ``scenes_root`` and checked
    by content hash; BenchmarkFileError (one line) for a missing or changed scene."""
    if bench.refs:
        return bench.refs
    used = {e.scene for e in bench.episodes}
    refs = {}
    for s in bench.scenes:
        if s["id"] not in used:
            continue
        try:
            refs[s["id"]] = find_scene(s["id"], s["content_hash"], scenes_root, up=s["up"],
                                       allow_untextured=s["allow_untextured"] or allow_untextured)
        except PixNavError as exc:
            raise BenchmarkFileError(bench.source, f"scene {s['id']}: {exc}") from None
    bench.refs = refs
    return refs


def recompute_l(navmesh, ep: BenchEpisode, l_from: str = "goal") -> float:
    """l as the sampler computed it: since pixnav-gen/0.2.0 the distance field from the navigable
    goal read at the start, the field the rollout's d_T reads too (DESIGN §4 step 4); files of
    pixnav-gen/0.1.0 (``l_from="start"``) read a field from the start at the navigable goal."""
    start, goal = np.asarray(ep.start_position), np.asarray(ep.nav_goal)
    if l_from == "start":
        return float(navmesh.distance_field(start, max_distance=ep.l + 1.0).distance(goal))
    return float(navmesh.geodesic(start, goal))


def check_episode(ctx, ep: BenchEpisode, source: str, l_from: str = "goal") -> tuple[np.ndarray, np.ndarray]:
    """Hold one episode to the simulator and re-render its goal image.

    Raises GeodesicMismatchError when the recomputed l differs from the stored one by more
    than Tol.GEODESIC_MATCH, and BenchmarkFileError when the goal pixel of the re-rendered
    goal view no longer shows the stored goal point (within the same tolerance).
    Returns the goal view: rgb (H, W, 3) uint8, depth (H, W) float32.
    """
    from pixnav_data.episodes import eye_of

    cfg = ctx.cfg
    l = recompute_l(ctx.navmesh, ep, l_from)
    if not (math.isfinite(l) and abs(l - ep.l) <= Tol.GEODESIC_MATCH):
        raise GeodesicMismatchError(source, ep.id, ep.scene, ep.l, l, Tol.GEODESIC_MATCH)
    eye = eye_of(np.asarray(ep.start_position), cfg)
    rgb, depth = ctx.renderer.render_one(eye, ep.start_yaw, 0.0)
    r, c = ep.goal_pixel
    d = float(depth[r, c])
    off = math.inf
    if d > 0:
        point = camera.unproject(np.array([[r + 0.5, c + 0.5]]), np.array([d]), eye, ep.start_yaw, 0.0,
                                 cfg.height, cfg.width, cfg.hfov)[0]
        off = float(np.linalg.norm(point - np.asarray(ep.goal_point)))
    if not off <= Tol.GEODESIC_MATCH:
        raise BenchmarkFileError(source, f"scene {ep.scene}: the goal view re-rendered from the stored start no longer "
                                         f"shows the stored goal point at pixel ({r}, {c}) (off by {off:.4f} m; "
                                         "scene or renderer changed)", ep.id)
    return rgb, depth
