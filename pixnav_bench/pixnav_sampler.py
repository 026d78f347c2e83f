"""PixNav's own episode rule (``make-benchmark --sampler pixnav``), beside ours (``episode_sets``).

wzcai99/Pixel-Navigator ``evaluate_policy.py`` (``random_pixel_goal``, lines 26-61, and the loop,
lines 110-146), rebuilt on our simulator:

1. the difficulty comes first: its **camera depth** band, easy 1-3 m, medium 3-5 m (upstream) and
   hard 5-8 m (ours: upstream has none; the paper's Table 2 bounds);
2. a random start (area-uniform over the start islands) and yaw; of its view (pitch 0), one pixel
   drawn uniformly among those whose world point lies strictly between the robot's base - 0.2 m
   and base + 1.0 m and whose depth lies strictly inside the band (lines 38-40, 49);
3. the goal point's height is set to the robot's (line 59), and Habitat snaps it for the geodesic
   (``sim.habitat_snap``: +-2 m horizontally, +-4 m vertically, any island);
4. skipped, and counted: no pixel in the bands (``goal_flag`` False), goals with no navigable point
   in the search box or on another island than the start (Habitat's geodesic is infinite, its
   follower errors and answers stop), episodes whose oracle's first action is stop (line 115), and
   episodes outside every geodesic bin (upstream drops them from its metrics, lines 136-146);
5. binned by the geodesic l from the start: easy l < 3 m, medium 3 < l < 5 m (upstream's), hard
   5 < l < 8 m (ours, open like upstream's medium); l exactly 3, 5 or >= 8 m is in no bin.

What a file of this sampler stores is a benchmark file as any other (DESIGN §6): ``goal_point`` is
the surface point behind the pixel (the re-rendered goal view is checked against it), ``nav_goal``
the snapped point, ``l`` the geodesic to it; ``sampler`` says ``"name": "pixnav"`` and
``"binning": "pixnav"`` and holds the skip counts. The success rule that goes with it is
``success_rules.SuccessRule.PIXNAV``.

Balance: ``episodes`` / k per depth band (the difficulty drawn first), spread over the scenes as
ours; a scene that fails ``GIVE_UP`` attempts in a row for a band gives it up and the other scenes
make up the share. The resulting geodesic bins are whatever the bands give (``sampler.drawn``
counts band by bin).

Twins (``--twins``, ``draw_pixnav_twin``): another pixel of the same view and depth band by the same
rule, in the same geodesic bin, its mask disjoint and its navigable goal >= 2 m from the episode's.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field, replace

import numpy as np

from pixnav_data.sim.agent import AgentState
from pixnav_data.sim.config import DIFFICULTIES
from pixnav_data.sim.habitat_snap import HABITAT_HALF_EXTENTS, habitat_snap

from .errors import BenchConfigError
from .pixnav_bins import ABOVE_BASE, BELOW_BASE, DEPTH_BANDS, GEODESIC_BINS, pixnav_difficulty

#: the sampler's name in a benchmark file (``sampler.name``; files without it are ours, "toolkit")
PIXNAV_SAMPLER = "pixnav"
#: attempts in a row without an episode of a band after which a scene gives that band up
GIVE_UP = 400
#: the oracle's distance field reaches this far beyond l (as the generator's)
FIELD_MARGIN = 3.0
#: skip reasons, in the order an attempt meets them
SKIPS = ("no_pixel", "unreachable", "stop_first", "outside_bins")
_TAG, _TWIN_TAG = 0x70786E76, 0x70787477


@dataclass(frozen=True)
class PixNavDraft:
    """One kept episode of PixNav's rule: positions (3,) metres, yaw radians, pixel (row, col)."""

    start: np.ndarray
    yaw: float
    goal_pixel: tuple[int, int]
    goal_point: np.ndarray
    """the surface point behind the pixel"""
    nav_goal: np.ndarray
    """Habitat's snap of the goal point at the robot's height"""
    l: float
    band: str
    """the depth band it was drawn for"""
    difficulty: str
    """its geodesic bin"""
    depth: np.ndarray | None = None
    """(H, W) the start view's depth, kept until the twin is drawn"""
    twin: object = None
    """its ``episode_sets.Twin``, or None"""


def band_pixels(ctx, start: np.ndarray, yaw: float, depth: np.ndarray, band: str):
    """The pixels of a view that PixNav's rule may draw for ``band``: rows (M,), cols (M,) and their
    world points (M, 3), row-major. depth (H, W) z-depth metres, 0 where nothing was hit."""
    from pixnav_data.episodes import BandView

    view = BandView(ctx, start, yaw, depth)
    pts = view.points(np.arange(len(view.rows)))
    d = depth[view.rows, view.cols]
    lo, hi = DEPTH_BANDS[band]
    y = pts[:, 1]
    ok = (y < start[1] + ABOVE_BASE) & (y > start[1] - BELOW_BASE) & (d > lo) & (d < hi)
    return view.rows[ok], view.cols[ok], pts[ok]


def draw_pixnav(ctx, rng: np.random.Generator, band: str) -> tuple[PixNavDraft | None, str | None]:
    """One attempt of PixNav's rule for ``band``: (draft, None) or (None, the skip reason)."""
    from pixnav_data.episodes import eye_of

    cfg, nav = ctx.cfg, ctx.navmesh
    start = ctx.sample_start(rng)
    island = nav.island_of(start)
    yaw = float(rng.uniform(-math.pi, math.pi))
    depth = ctx.renderer.cast_view(eye_of(start, cfg), yaw, 0.0).depth
    rows, cols, pts = band_pixels(ctx, start, yaw, depth, band)
    if len(rows) == 0:
        return None, "no_pixel"
    k = int(rng.integers(len(rows)))
    point = pts[k]
    at_robot = np.array([point[0], start[1], point[2]])
    snap = habitat_snap(nav, at_robot, cfg.max_climb)
    if snap is None or int(nav.island[snap[1]]) != island:
        return None, "unreachable"
    nav_goal = snap[0]
    l = float(nav.geodesic(start, nav_goal))
    if not math.isfinite(l):
        return None, "unreachable"
    diff = pixnav_difficulty(l)
    if diff is None:  # dropped from the metrics upstream whatever the oracle does
        return None, "outside_bins"
    if _stops_first(ctx, start, yaw, nav_goal, l):
        return None, "stop_first"
    return PixNavDraft(start=start, yaw=yaw, goal_pixel=(int(rows[k]), int(cols[k])), goal_point=point,
                       nav_goal=nav_goal, l=l, band=band, difficulty=diff, depth=depth), None


def _stops_first(ctx, start: np.ndarray, yaw: float, nav_goal: np.ndarray, l: float) -> bool:
    """Whether the SPF oracle's first action from the start pose is stop (evaluate_policy.py line 115)."""
    from pixnav_data.sim.config import Action
    from pixnav_data.sim.oracle import ShortestPathFollower

    follower = ShortestPathFollower(ctx.navmesh, ctx.cfg, nav_goal, max_distance=l + FIELD_MARGIN)
    return follower.next_action(AgentState(start, yaw, 0.0)) == Action.STOP


def draw_pixnav_twin(ctx, x: PixNavDraft, rng: np.random.Generator):
    """A twin for draft ``x`` by PixNav's rule, or None when its view allows none (DESIGN §6's twin: the
    same start and goal image, the mask on another pixel).

    The view's pixels of the draft's depth band are visited in a random order (the first that passes
    is uniform over those that pass); one passes when its mask is disjoint from the draft's, its goal at
    the robot's height snaps (Habitat's extents) onto the start's island, its l falls in the draft's
    geodesic bin, the oracle does not stop first, and its navigable goal lies at least
    TWIN_MIN_SEPARATION from the draft's (the smaller of the two directions). At most TWIN_TRIES
    pixels reach the geodesic tests."""
    from .benchmark_format import TWIN_MIN_SEPARATION, masks_overlap
    from .episode_sets import TWIN_TRIES, Twin

    nav, cfg = ctx.navmesh, ctx.cfg
    rows, cols, pts = band_pixels(ctx, x.start, x.yaw, x.depth, x.band)
    island = nav.island_of(x.start)
    reach = 2 * GEODESIC_BINS["hard"][1] + 1.0
    own = nav.distance_field(x.nav_goal, max_distance=reach)
    tries = 0
    for j in rng.permutation(len(rows)):
        pixel = (int(rows[j]), int(cols[j]))
        if masks_overlap(pixel, x.goal_pixel):
            continue
        snap = habitat_snap(nav, np.array([pts[j, 0], x.start[1], pts[j, 2]]), cfg.max_climb)
        if snap is None or int(nav.island[snap[1]]) != island:
            continue
        if tries >= TWIN_TRIES:
            return None
        tries += 1
        goal = snap[0]
        if own.distance(goal) < TWIN_MIN_SEPARATION:  # the cheap direction first
            continue
        l = float(nav.geodesic(x.start, goal))
        if pixnav_difficulty(l) != x.difficulty:
            continue
        sep = min(float(own.distance(goal)), float(nav.geodesic(x.nav_goal, goal, max_distance=reach)))
        if not (math.isfinite(sep) and sep >= TWIN_MIN_SEPARATION) or _stops_first(ctx, x.start, x.yaw, goal, l):
            continue
        return Twin(goal_pixel=pixel, goal_point=tuple(float(v) for v in pts[j]),
                    nav_goal=tuple(float(v) for v in goal), difficulty=x.difficulty, l=l, separation=sep)
    return None


def _scene_key(scene_id: str) -> int:
    return int.from_bytes(hashlib.sha256(scene_id.encode()).digest()[:4], "little")


def attempt_rng(seed: int, scene_id: str, attempt: int, tag: int = _TAG) -> np.random.Generator:
    """The random stream of one attempt (``tag`` _TWIN_TAG: of its twin), keyed by (seed, scene, attempt)."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(tag, _scene_key(scene_id), attempt)))


@dataclass
class _Scene:
    """One scene's attempt stream: bands filled one after the other (the difficulty first)."""

    ref: object
    ctx: object
    seed: int
    twins: bool = False
    attempt: int = 0
    gave_up: set = field(default_factory=set)
    found: list = field(default_factory=list)
    skipped: dict = field(default_factory=lambda: {s: 0 for s in SKIPS})

    def fill(self, need: dict[str, int]) -> dict[str, int]:
        """Attempt until each band's need is met or given up; returns what is still missing."""
        missing = {}
        for band in DIFFICULTIES:
            n = need.get(band, 0)
            if n <= 0:
                continue
            if band in self.gave_up:
                missing[band] = n
                continue
            since = 0
            while n > 0:
                draft, why = draw_pixnav(self.ctx, attempt_rng(self.seed, self.ref.id, self.attempt), band)
                self.attempt += 1
                if draft is None:
                    self.skipped[why] += 1
                    since += 1
                    if since >= GIVE_UP:
                        self.gave_up.add(band)
                        missing[band] = n
                        break
                    continue
                twin = None
                if self.twins:
                    twin = draw_pixnav_twin(self.ctx, draft, attempt_rng(self.seed, self.ref.id, self.attempt - 1,
                                                                         _TWIN_TAG))
                self.found.append(replace(draft, depth=None, twin=twin))
                n, since = n - 1, 0
        return missing


def sample_pixnav(refs, cfg, n: int, seed: int, *, threads: int = 1, progress: bool = False,
                  bands=DIFFICULTIES, twins: bool = False) -> tuple[list[tuple[object, PixNavDraft]], dict]:
    """N episodes of PixNav's rule, N / k per depth band of ``bands``, spread over the scenes; with
    ``twins``, each gets a twin where its view allows (``draw_pixnav_twin``, its own stream).

    Returns ([(scene ref, draft)] grouped by scene in sampling order, the sampler's record:
    {"attempts", "skipped" {reason: count}, "drawn" {band: {bin: count}}, "gave_up" {scene: [bands]}}).
    BenchConfigError when the scenes cannot supply a band's share."""
    from pixnav_data.planning import difficulty_totals

    from .episode_sets import balanced_draw

    scenes = balanced_draw(
        refs, cfg, difficulty_totals(n, tuple(bands)), lambda ref, ctx: _Scene(ref, ctx, seed, twins),
        lambda b, _: BenchConfigError("--scenes", f"the scenes cannot supply {b} episodes (camera depth "
                                                  f"{DEPTH_BANDS[b][0]:g}-{DEPTH_BANDS[b][1]:g} m) by PixNav's rule: "
                                                  f"each gave up after {GIVE_UP} attempts in a row without one"),
        threads=threads, progress=progress, rule=" (PixNav's rule)")
    drawn = {b: {d: 0 for d in DIFFICULTIES} for b in bands}
    for s in scenes:
        for x in s.found:
            drawn[x.band][x.difficulty] += 1
    record = {"attempts": sum(s.attempt for s in scenes),
              "skipped": {k: sum(s.skipped[k] for s in scenes) for k in SKIPS},
              "drawn": drawn, "gave_up": {s.ref.id: sorted(s.gave_up) for s in scenes if s.gave_up},
              "depth_bands": {b: list(DEPTH_BANDS[b]) for b in bands},
              "geodesic_bins": {d: [None if math.isinf(lo) else lo, hi] for d, (lo, hi) in GEODESIC_BINS.items()},
              "height_band": [-BELOW_BASE, ABOVE_BASE], "search_half_extents": list(HABITAT_HALF_EXTENTS)}
    return [(s.ref, x) for s in scenes for x in s.found], record


def make_pixnav_benchmark(refs, cfg, n: int, seed: int, *, bench_id: str, version: int = 1, notes: str = "",
                          specs: list[str] | None = None, threads: int = 1, progress: bool = False,
                          difficulties=DIFFICULTIES, twins: bool = False):
    """A benchmark (``episode_sets.Benchmark``) of PixNav's rule: the file's sampler says so, with its skip
    counts; the notes say what was skipped (and, with ``twins``, how many episodes got a twin)."""
    from .episode_sets import BenchEpisode, Benchmark, check_difficulties, scene_entry, twins_entry
    from .results import self_hash

    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise BenchConfigError("--episodes", f"must be an integer >= 1, got {n!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise BenchConfigError("--seed", f"must be an integer >= 0, got {seed!r}")
    drafts, record = sample_pixnav(refs, cfg, n, seed, threads=threads, progress=progress,
                                   bands=check_difficulties(difficulties), twins=twins)
    episodes = [BenchEpisode(id=f"ep-{i:04d}", scene=ref.id, scene_hash=ref.content_hash,
                             start_position=tuple(float(v) for v in x.start), start_yaw=float(x.yaw),
                             goal_pixel=x.goal_pixel, goal_point=tuple(float(v) for v in x.goal_point),
                             nav_goal=tuple(float(v) for v in x.nav_goal), difficulty=x.difficulty, l=float(x.l),
                             twin=x.twin)
                for i, (ref, x) in enumerate(drafts)]
    counts = {d: sum(e.difficulty == d for e in episodes) for d in DIFFICULTIES}
    sk = record["skipped"]
    lines = [notes] if notes else []
    lines.append(f"PixNav's rule (evaluate_policy.py): {len(episodes)} episodes in {record['attempts']} attempts; "
                 f"skipped {sk['no_pixel']} without a pixel in the bands, {sk['unreachable']} unreachable, "
                 f"{sk['stop_first']} stop-first, {sk['outside_bins']} outside the geodesic bins.")
    for sid, bands in record["gave_up"].items():
        lines.append(f"scene {sid} supplies no {', '.join(bands)} episodes by PixNav's rule; the other scenes "
                     "make up the share.")
    meta = {"name": PIXNAV_SAMPLER, "binning": PIXNAV_SAMPLER, "specs": list(specs or [r.id for r in refs]),
            "seed": seed, "episodes": n, "difficulties": counts, **record}
    if twins:
        meta["twins"], line = twins_entry(episodes, counts)
        lines.append(line)
    bench = Benchmark(id=bench_id, version=version, sim_config=cfg, episodes=episodes,
                      scenes=[scene_entry(r) for r in refs], sampler=meta, notes=" ".join(lines),
                      refs={r.id: r for r in refs})
    bench.sha256 = self_hash(bench.to_doc())
    return bench
