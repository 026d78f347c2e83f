"""Episode sampling and recording (DESIGN §4): one pixel-goal episode from a
random start, its goal image and mask, and the SPF oracle's trajectory with the
tracked goal at every step.

A ``SceneContext`` holds one scene loaded once (mesh, navmesh, renderer); a
shard draws all its episodes from one context. Every random choice comes from
the numpy Generator handed in, so an episode is a pure function of
(scene, settings, seed key).

Symbols: M candidate goal pixels, S recorded steps, H x W the image size.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from .goal_band import GOAL_ABOVE_FLOOR, GOAL_BELOW_FLOOR, GOAL_SNAP_RADIUS, eye_of, snap_goals  # noqa: F401 (episodes' names)
from .pcg_permutation import permutation
from .records import CameraIntrinsics, EpisodeRecord, episode_id
from .sampler_stream import SamplerStream, parse_stream
from .sim import camera
from .sim.agent import AgentState
from .sim.config import Action, Difficulty, SimConfig
from .sim.mesh import SceneMesh
from .sim.navmesh import DistanceField, NavMesh
from .sim.simulator import Simulator

#: half-width of the goal mask: rows r-4 .. r+3, columns c-4 .. c+3 (8 x 8)
MASK_HALF = 4
#: a tracked goal is visible when the ray towards it stops no more than
#: VISIBLE_SLACK + VISIBLE_SLACK_PER_M x distance short of it (see visibility_tolerance)
VISIBLE_SLACK = 0.02
VISIBLE_SLACK_PER_M = 0.01
#: the goal's distance field reaches this far beyond the largest l asked for (the oracle rarely strays further)
FIELD_MARGIN = 3.0
#: goal pixels tested per start view (a uniform random subset beyond this; see goal_candidates)
MAX_CANDIDATE_PIXELS = 2048
#: height-band pixels tested at a time when drawing one uniform candidate
DRAW_BATCH = 64


class Rejection(str, enum.Enum):
    """Why an attempt kept no episode (counted in the manifest)."""

    NO_CANDIDATE = "no_candidate_pixel"
    UNREACHABLE = "unreachable"
    OUTSIDE_BINS = "outside_difficulty_bins"


@dataclass
class SceneContext:
    """One scene loaded once (a ``Simulator``: mesh, navmesh, renderer) and per-island point
    indexes for the goal sampler."""

    sim: Simulator
    _trees: dict = field(default_factory=dict)
    _factors: np.ndarray | None = None

    @classmethod
    def build(cls, mesh: SceneMesh, cfg: SimConfig, n_threads: int | None = None) -> "SceneContext":
        return cls(Simulator(mesh, cfg, n_threads=n_threads))

    @property
    def mesh(self) -> SceneMesh:
        return self.sim.mesh

    @property
    def cfg(self) -> SimConfig:
        return self.sim.cfg

    @property
    def navmesh(self) -> NavMesh:
        return self.sim.navmesh

    @property
    def renderer(self):
        return self.sim.renderer

    def sample_start(self, rng: np.random.Generator) -> np.ndarray:
        """A random start (3,), uniform over the area of the start islands."""
        return self.sim.sample_start(rng)

    @property
    def pixel_factors(self) -> np.ndarray:
        """(H*W, 3) float64 per pixel centre, row-major: the factors ``camera.unproject`` multiplies
        a z-depth by to get the camera-frame point, ((c + 0.5 - W/2) / f, -(r + 0.5 - H/2) / f, -1)
        evaluated as it evaluates them (computed once per scene)."""
        if self._factors is None:
            cfg = self.cfg
            f = camera.focal_length(cfg.width, cfg.hfov)
            rows, cols = np.nonzero(np.ones((cfg.height, cfg.width), dtype=bool))
            rc = np.stack([rows + 0.5, cols + 0.5], axis=1)
            self._factors = np.stack([(rc[:, 1] - cfg.width / 2.0) / f, -(rc[:, 0] - cfg.height / 2.0) / f,
                                      np.full(len(rc), -1.0)], axis=1)
        return self._factors

    def island_tree(self, island: int) -> tuple[cKDTree, np.ndarray]:
        """A KD-tree over the walkable cell centres (x, y, z) of one island."""
        if island not in self._trees:
            pts = self.navmesh.island_points(island)
            self._trees[island] = (cKDTree(pts), pts)
        return self._trees[island]


def goal_mask(r: int, c: int, height: int, width: int) -> np.ndarray:
    """The (H, W) uint8 8 x 8 window at rows r-4 .. r+3, columns c-4 .. c+3, clipped at the border."""
    m = np.zeros((height, width), dtype=np.uint8)
    m[max(r - MASK_HALF, 0):max(r + MASK_HALF, 0), max(c - MASK_HALF, 0):max(c + MASK_HALF, 0)] = 1
    return m


def goal_candidates(ctx: SceneContext, start: np.ndarray, yaw: float, depth: np.ndarray, island: int,
                    rng: np.random.Generator | None = None, max_l: float = math.inf):
    """Candidate goal pixels of a start view (DESIGN §4 step 3).

    depth (H, W) of the start view. Returns pixels (M, 2) int (r, c), points (M, 3)
    surface points behind them and nav_goals (M, 3) their nearest walkable points on
    ``island``, in row-major pixel order. Pixels whose point is more than ``max_l`` +
    GOAL_SNAP_RADIUS away horizontally are left out (their l exceeds ``max_l``). With
    ``rng``, at most MAX_CANDIDATE_PIXELS pixels, drawn uniformly, are tested.
    """
    cfg = ctx.cfg
    none = np.zeros((0, 2), int), np.zeros((0, 3)), np.zeros((0, 3))
    rows, cols, pts, keep = band_points(ctx, start, yaw, depth)
    if len(rows) == 0:
        return none
    if math.isfinite(max_l):
        # l >= |nav - start| >= |p - start|_xz - GOAL_SNAP_RADIUS (two cells of slack for the field's error)
        reach = max_l + GOAL_SNAP_RADIUS + 2 * cfg.cell_size
        keep &= np.hypot(pts[:, 0] - start[0], pts[:, 2] - start[2]) <= reach
    idx = np.flatnonzero(keep)
    if rng is not None and len(idx) > MAX_CANDIDATE_PIXELS:
        # Why a subset: the 3-D nearest-cell query costs ~4 us a pixel (10k pixels, 40 ms on the
        # hospital's 440k cells, several renders' worth). PixNav itself draws one pixel at random
        # and tests it; a uniform random subset draws from the same distribution of candidates
        # and only thins bins that hold a handful of pixels in this view.
        idx = np.sort(rng.choice(len(idx), MAX_CANDIDATE_PIXELS, replace=False))
        idx = np.flatnonzero(keep)[idx]
    rows, cols, pts = rows[idx], cols[idx], pts[idx]
    if len(pts) == 0:
        return none
    nav, ok = snap_goals(ctx, island, pts)
    return np.stack([rows[ok], cols[ok]], axis=1), pts[ok], nav[ok]


def band_points(ctx: SceneContext, start: np.ndarray, yaw: float, depth: np.ndarray):
    """The pixels of a start view that hit a surface, rows (K,) and cols (K,) in row-major order,
    their points (K, 3) and which lie in PixNav's height band (K,) bool (DESIGN §4 step 3).

    ``BandView`` with every point asked for: the bits of ``camera.unproject`` of the pixel
    centres (``band_points_reference``; a test holds the two together)."""
    view = BandView(ctx, start, yaw, depth)
    return view.rows, view.cols, view.points(np.arange(len(view.rows))), view.in_band


def band_points_reference(ctx: SceneContext, start: np.ndarray, yaw: float, depth: np.ndarray):
    """``band_points`` through ``camera.unproject`` itself (the readable reference)."""
    cfg = ctx.cfg
    rows, cols = np.nonzero(depth > 0)
    rc = np.stack([rows + 0.5, cols + 0.5], axis=1)
    pts = camera.unproject(rc, depth[rows, cols].astype(np.float64), eye_of(start, cfg), yaw, 0.0,
                           cfg.height, cfg.width, cfg.hfov)
    floor = start[1]
    return rows, cols, pts, (pts[:, 1] >= floor - GOAL_BELOW_FLOOR) & (pts[:, 1] <= floor + GOAL_ABOVE_FLOOR)


def visibility_tolerance(distance) -> np.ndarray:
    """How far short of the goal point (metres) a ray's first hit may stop and still count as
    reaching it: VISIBLE_SLACK + VISIBLE_SLACK_PER_M x distance, for the point lying on its own
    surface (float32 hits, a surface met at a grazing angle)."""
    return VISIBLE_SLACK + VISIBLE_SLACK_PER_M * np.asarray(distance, dtype=np.float64)


def goal_in_view(goal_point: np.ndarray, eyes: np.ndarray, yaws: np.ndarray, pitches: np.ndarray,
                 cfg: SimConfig) -> tuple[np.ndarray, np.ndarray]:
    """The goal point's pixel in each camera: eyes (S, 3), yaws/pitches (S,). Returns
    rc (S, 2) int (row, col) and inside (S,) bool: in front of the camera and inside the image.

    ``camera.project`` of all S cameras at once: the S rotations in one call and each camera-frame
    point by the same (1, 3) @ (3, 3) product (numpy's matmul runs that product per stacked
    item), so the bits of ``goal_in_view_reference``, one projection a step (a test holds them)."""
    S = len(eyes)
    rc = np.full((S, 2), -1, dtype=np.int64)
    inside = np.zeros(S, dtype=bool)
    if S == 0:
        return rc, inside
    rot = camera.rotation(np.asarray(yaws, dtype=np.float64), np.asarray(pitches, dtype=np.float64))  # (S, 3, 3)
    cam = ((goal_point[None] - np.asarray(eyes, dtype=np.float64))[:, None, :] @ rot)[:, 0]  # (S, 3)
    z = -cam[:, 2]
    f = camera.focal_length(cfg.width, cfg.hfov)
    with np.errstate(divide="ignore", invalid="ignore"):
        col = cfg.width / 2.0 + f * cam[:, 0] / z
        row = cfg.height / 2.0 - f * cam[:, 1] / z
        inside = (z > 0) & (0 <= row) & (row < cfg.height) & (0 <= col) & (col < cfg.width)
    rc[inside, 0], rc[inside, 1] = row[inside].astype(np.int64), col[inside].astype(np.int64)
    return rc, inside


def goal_in_view_reference(goal_point: np.ndarray, eyes: np.ndarray, yaws: np.ndarray, pitches: np.ndarray,
                           cfg: SimConfig) -> tuple[np.ndarray, np.ndarray]:
    """``goal_in_view`` by ``camera.project``, one camera at a time (the readable reference)."""
    S = len(eyes)
    rc = np.full((S, 2), -1, dtype=np.int64)
    inside = np.zeros(S, dtype=bool)
    for t in range(S):
        p, z = camera.project(goal_point[None], eyes[t], yaws[t], pitches[t], cfg.height, cfg.width, cfg.hfov)
        if z[0] > 0 and 0 <= p[0, 0] < cfg.height and 0 <= p[0, 1] < cfg.width:
            rc[t] = (int(p[0, 0]), int(p[0, 1]))
            inside[t] = True
    return rc, inside


def track_goal(ctx: SceneContext, goal_point: np.ndarray, positions: np.ndarray, yaws: np.ndarray,
               pitches: np.ndarray):
    """The goal point in each recorded camera (DESIGN §4 step 6).

    positions (S, 3) feet, yaws/pitches (S,) radians. Returns pixels (S, 2) int32
    ((-1, -1) when not visible), visible (S,) bool and masks (S, H, W) uint8. Visible:
    the goal point projects inside the image in front of the camera, and the ray from the
    camera centre towards it meets no surface more than ``visibility_tolerance`` before
    it. The rays of all the steps are cast in one call.
    """
    cfg = ctx.cfg
    S = len(positions)
    goal_point = np.asarray(goal_point, dtype=np.float64)
    eyes = eye_of(positions, cfg)
    pixels = np.full((S, 2), -1, dtype=np.int32)
    visible = np.zeros(S, dtype=bool)
    masks = np.zeros((S, cfg.height, cfg.width), dtype=np.uint8)
    rc, inside = goal_in_view(goal_point, eyes, yaws, pitches, cfg)
    idx = np.flatnonzero(inside)
    if len(idx) == 0:
        return pixels, visible, masks
    ray = goal_point - eyes[idx]  # (K, 3): t = 1 at the goal point
    dist = np.linalg.norm(ray, axis=1)
    t_hit, _ = ctx.renderer.cast(eyes[idx], ray)
    reach = np.where(np.isfinite(t_hit), t_hit.astype(np.float64), np.inf) * dist
    seen = idx[reach >= dist - visibility_tolerance(dist)]
    visible[seen] = True
    pixels[seen] = rc[seen]
    for t in seen:
        masks[t] = goal_mask(int(rc[t, 0]), int(rc[t, 1]), cfg.height, cfg.width)
    return pixels, visible, masks


@dataclass
class Draft:
    """A start and goal chosen for an episode, before the oracle runs. ``field`` is the one
    distance field from the navigable goal that l, the labels, d_T and success all read."""

    start: np.ndarray
    yaw: float
    island: int
    goal_pixel: tuple[int, int]
    goal_point: np.ndarray
    nav_goal: np.ndarray
    geodesic: float
    difficulty: Difficulty
    goal_rgb: np.ndarray
    goal_depth: np.ndarray
    field: DistanceField


@dataclass
class View:
    """A random start, its rendered view and every goal candidate with its geodesic l
    (read from one field from the start: the capacity probe's approximation)."""

    start: np.ndarray
    yaw: float
    island: int
    rgb: np.ndarray
    depth: np.ndarray
    pixels: np.ndarray
    points: np.ndarray
    nav_goals: np.ndarray
    l: np.ndarray

    def in_bin(self, d: Difficulty) -> np.ndarray:
        """Indices of the candidates whose l falls in difficulty d."""
        return np.flatnonzero(bin_mask(d, self.l))


def bin_mask(d: Difficulty, l: np.ndarray) -> np.ndarray:
    """(M,) bool: which geodesics ``l`` (M,) fall in difficulty ``d``; vectorised ``Difficulty.contains``
    (easy 1 < l < 3, medium 3 <= l < 5, hard 5 <= l <= 8; inf falls in none)."""
    lo, hi = d.bounds
    l = np.asarray(l, dtype=np.float64)
    above = l > lo if d is Difficulty.EASY else l >= lo
    below = l <= hi if d is Difficulty.HARD else l < hi
    return above & below


def sample_view(ctx: SceneContext, rng: np.random.Generator,
                max_l: float) -> tuple[View | None, Rejection | None]:
    """Sample a start and yaw, render the view, find all its candidates (a uniform subset of
    at most MAX_CANDIDATE_PIXELS) and their l up to ``max_l`` (inf beyond), for the capacity
    probe: the share of a view's candidates in a bin is the chance the plain rule keeps it."""
    cfg = ctx.cfg
    nav = ctx.navmesh
    start, yaw, island, view = _random_view(ctx, rng)
    rgb, depth = view.rgb(), view.depth
    pixels, points, goals = goal_candidates(ctx, start, yaw, depth, island, rng=rng)
    if len(pixels) == 0:
        return None, Rejection.NO_CANDIDATE
    field = nav.distance_field(start, max_distance=max_l + cfg.cell_size)
    l = np.asarray(field.distances(goals), dtype=np.float64)
    if not np.isfinite(l).any():
        return None, Rejection.UNREACHABLE
    return View(start, yaw, island, rgb, depth, pixels, points, goals, l), None


def _random_view(ctx: SceneContext, rng: np.random.Generator):
    """A random start (area-uniform over the start islands), a uniform yaw and the view there
    (a ``render.CastView``: most start views are rejected on their depth, so RGB is shaded
    only when asked)."""
    start, yaw, island = _random_pose(ctx, rng)
    return start, yaw, island, ctx.renderer.cast_view(eye_of(start, ctx.cfg), yaw, 0.0)


def _random_pose(ctx: SceneContext, rng: np.random.Generator):
    """``_random_view``'s start, yaw and island, drawn the same way, with nothing cast."""
    start = ctx.sample_start(rng)
    island = ctx.navmesh.island_of(start)
    yaw = float(rng.uniform(-math.pi, math.pi))
    return start, yaw, island


def draw_candidate(ctx: SceneContext, start: np.ndarray, yaw: float, depth: np.ndarray, island: int,
                   rng: np.random.Generator):
    """One candidate goal pixel of a view, uniform over all its candidates (DESIGN §4 steps 3-4).

    Pixels in the height band are visited in a random order and the first whose point has a
    walkable point on ``island`` within GOAL_SNAP_RADIUS horizontally is taken: the first
    success of a uniform permutation is uniform over the successes. Returns ((r, c), point
    (3,), nav_goal (3,)) or None when the view has no candidate.
    """
    view = BandView(ctx, start, yaw, depth)
    band = np.flatnonzero(view.in_band)
    if len(band) == 0:
        return None
    order = band[permutation(rng, len(band))]  # rng.permutation, compiled
    for lo in range(0, len(order), DRAW_BATCH):
        chunk = order[lo:lo + DRAW_BATCH]
        pts = view.points(chunk)
        nav, good = snap_goals(ctx, island, pts)
        ok = np.flatnonzero(good)
        if len(ok):
            j, k = int(chunk[ok[0]]), int(ok[0])
            return (int(view.rows[j]), int(view.cols[j])), pts[k], nav[k]
    return None


class BandView:
    """``band_points`` of a start view (pitch 0) with the points computed only for the pixels
    asked for: a draw tests one or two batches of DRAW_BATCH pixels, not all H x W.

    Why the same bits: at pitch 0 the camera's world rotation has the row (0, 1, -0) for y, so
    the band test's y is the camera-frame y plus the eye's, exactly, whatever the matrix
    product's order of operations; and ``points`` multiplies the selected rows by the same
    matrix in the same way, which gives each row the bits of the full product (BLAS computes a
    row from that row alone; tests hold both against ``band_points_reference``).

    rows, cols (K,) the hit pixels in row-major order; in_band (K,) bool."""

    def __init__(self, ctx: SceneContext, start: np.ndarray, yaw: float, depth: np.ndarray):
        hit = depth > 0
        self.rows, self.cols = np.nonzero(hit)
        self._flat = np.flatnonzero(hit)  # (K,) row-major pixel index
        self._d = depth[hit].astype(np.float64)  # (K,)
        self._factors = ctx.pixel_factors
        self._eye = eye_of(start, ctx.cfg)
        self._rt = camera.rotation(yaw, 0.0).T
        y = self._factors[self._flat, 1] * self._d + self._eye[1]  # (K,) the points' world y
        floor = start[1]
        self.in_band = (y >= floor - GOAL_BELOW_FLOOR) & (y <= floor + GOAL_ABOVE_FLOOR)

    def points(self, sel: np.ndarray) -> np.ndarray:
        """World points (len(sel), 3) of the hits ``sel`` (indices into rows/cols)."""
        cam = self._factors[self._flat[sel]] * self._d[sel, None]  # (M, 3) camera frame
        return cam @ self._rt + self._eye


def draft_episode(ctx: SceneContext, rng: np.random.Generator, wanted: list[Difficulty], *,
                  lazy_field: bool = False,
                  stream: SamplerStream | str = SamplerStream.FULL_VIEW) -> tuple[Draft | None, Rejection | None]:
    """PixNav's plain rule: a random start view, one of its candidate pixels drawn uniformly,
    kept when its l falls in one of the ``wanted`` difficulties.

    Conditioned on the bin every (view, candidate) pair is equally likely, so a view with
    few pixels in a bin is not over-represented (DESIGN §4); a quota is filled by calling
    this until it is met. l is read from the distance field from the navigable goal, the
    field the oracle, the labels and d_T use too. With ``lazy_field`` the draft's field is still
    being marched and marches on as it is read (the generator records a draft at once, and its
    oracle reads a band around the path); without, it is complete (what a caller that keeps
    many drafts wants: it holds no march arrays). The values are the same either way.

    ``stream`` picks the goal pixel's random stream (``sampler_stream``): ``full-view`` casts the
    whole start view first (``draw_candidate``); ``lazy`` casts pixels only until one is a
    candidate (``lazy_draw``) and the whole view only for a kept draft, its goal image.
    """
    order = list(Difficulty)
    wanted = sorted(set(wanted), key=order.index)  # the draw must not depend on the caller's order
    max_l = max(d.bounds[1] for d in wanted)
    if parse_stream(stream) is SamplerStream.LAZY:
        from .lazy_draw import draw_candidate_lazy

        start, yaw, island = _random_pose(ctx, rng)
        view = None
        cand = draw_candidate_lazy(ctx, start, yaw, island, rng)
    else:
        start, yaw, island, view = _random_view(ctx, rng)
        cand = draw_candidate(ctx, start, yaw, view.depth, island, rng)
    if cand is None:
        return None, Rejection.NO_CANDIDATE
    (r, c), point, nav_goal = cand
    # l >= |nav_goal - start| in the plane: a candidate that far cannot fall in any bin (two cells of slack)
    if math.hypot(nav_goal[0] - start[0], nav_goal[2] - start[2]) > max_l + 2 * ctx.cfg.cell_size:
        return None, Rejection.OUTSIDE_BINS
    # the bin from a march that stops at the start (cheap for the near candidates most rejections
    # are), then the oracle's field; fast marching fixes a node's value when it reaches it, so both
    # read the same l (checked again on the full field). One march serves both: the field to
    # max_l + FIELD_MARGIN continues the march that stopped at the start, and marches on only as
    # far as the oracle and the labels read it (``navmesh.Marcher``: the same values as marching
    # the whole field up front, which ``navmesh.geodesic`` then ``distance_field`` did).
    march = ctx.navmesh.marcher(nav_goal, max_distance=max_l + FIELD_MARGIN)
    quick = march.geodesic_to(start, limit=max_l + 2 * ctx.cfg.cell_size)
    if not any(d.contains(quick) for d in wanted):  # bin_mask of one value
        march.release()
        return None, Rejection.OUTSIDE_BINS
    field = march.field()
    l = field.distance(start)  # the goal is on the start's island: inf only beyond the field's reach
    diff = next((d for d in wanted if d.contains(l)), None)
    if diff is None:
        march.release()
        return None, Rejection.OUTSIDE_BINS
    if not lazy_field:
        field.finish()
    if view is None:  # the lazy stream: the goal image of the one kept view
        view = ctx.renderer.cast_view(eye_of(start, ctx.cfg), yaw, 0.0)
    return Draft(start=start, yaw=yaw, island=island, goal_pixel=(r, c), goal_point=point, nav_goal=nav_goal,
                 geodesic=float(l), difficulty=diff, goal_rgb=view.rgb(), goal_depth=view.depth, field=field), None


def render_frames(ctx: SceneContext, draft: Draft, positions: np.ndarray, yaws: np.ndarray,
                  pitches: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The recorded frames of an episode, rgb (S, H, W, 3) uint8 and depth (S, H, W) float32: the
    same pixels as ``Simulator.render_poses`` of the S poses (``render_frames_reference``).

    Why frame 0 is not rendered: it is the draft's goal view, the same pose (the start, its yaw,
    pitch 0) cast and shaded the same way (``Renderer.cast_view``; Open3D casts each ray alone),
    so only the later frames are rendered."""
    S = len(positions)
    same = np.array_equal(positions[0], draft.start) and yaws[0] == draft.yaw and pitches[0] == 0.0
    if not same:
        return render_frames_reference(ctx, positions, yaws, pitches)
    cfg = ctx.cfg
    rgb = np.empty((S, cfg.height, cfg.width, 3), dtype=np.uint8)
    depth = np.empty((S, cfg.height, cfg.width), dtype=np.float32)
    rgb[0], depth[0] = draft.goal_rgb, draft.goal_depth
    if S > 1:
        rgb[1:], depth[1:] = ctx.sim.render_poses(positions[1:], yaws[1:], pitches[1:])
    return rgb, depth


def render_frames_reference(ctx: SceneContext, positions: np.ndarray, yaws: np.ndarray, pitches: np.ndarray):
    """``render_frames`` with every pose rendered (the readable reference)."""
    return ctx.sim.render_poses(positions, yaws, pitches)


def record_episode(ctx: SceneContext, draft: Draft, *, split: str, shard: int, index: int,
                   attempt: int) -> EpisodeRecord:
    """Drive the SPF oracle from the draft's start for at most max_steps and record every step.

    Step t records the observation before action t; the oracle's stop is the last
    recorded action. Poses are known before rendering, so all frames are cast together.
    Oracle success is Habitat's: the oracle called STOP within the success distance
    (a run cut at max_steps near the goal is a failure).
    """
    cfg = ctx.cfg
    field = draft.field
    sim = ctx.sim.fork()
    sim.place(AgentState(position=draft.start, yaw=draft.yaw, pitch=0.0))
    positions, yaws, pitches, actions = [], [], [], []
    path_length = 0.0
    for _ in range(cfg.max_steps):
        state = sim.agent_state
        positions.append(np.array(state.position, dtype=np.float64))
        yaws.append(state.yaw)
        pitches.append(state.pitch)
        action = sim.oracle_action(draft.nav_goal, field=field)
        actions.append(int(action))
        if action == Action.STOP:
            break
        sim.move(action)
        path_length += float(np.linalg.norm(np.asarray(sim.agent_state.position) - np.asarray(state.position)))
    state = sim.agent_state
    positions_a = np.array(positions)
    yaws_a, pitches_a = np.array(yaws), np.array(pitches)
    rgb, depth = render_frames(ctx, draft, positions_a, yaws_a, pitches_a)
    pixels, visible, masks = track_goal(ctx, draft.goal_point, positions_a, yaws_a, pitches_a)
    distance = field.distances(positions_a).astype(np.float32)
    d_end = field.distance(np.asarray(state.position))
    r, c = draft.goal_pixel
    return EpisodeRecord(
        episode_id=episode_id(split, shard, index), split=split, shard=shard, index_in_shard=index,
        scene_id=ctx.mesh.id, scene_hash=ctx.mesh.content_hash, difficulty=draft.difficulty.value,
        attempt=attempt, start_position=draft.start, start_yaw=draft.yaw, goal_pixel=(r, c),
        goal_point=draft.goal_point, nav_goal=draft.nav_goal, geodesic=draft.geodesic,
        goal_rgb=draft.goal_rgb, goal_depth=draft.goal_depth,
        goal_mask=goal_mask(r, c, cfg.height, cfg.width),
        rgb=rgb, depth=depth, action=np.array(actions), distance=distance,
        position=positions_a, yaw=yaws_a, pitch=pitches_a,
        tracked_pixel=pixels, tracked_visible=visible, tracked_mask=masks,
        oracle_success=bool(actions[-1] == Action.STOP and np.isfinite(d_end) and d_end <= cfg.success_distance),
        path_length=path_length, intrinsics=CameraIntrinsics.from_config(cfg))
