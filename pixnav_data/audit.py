"""``pixnav-gen audit``: what a dataset holds and how good its labels are, before training on it.

Per split, and within it per difficulty and per scene: episodes, the oracle success rate
(DESIGN §4 step 7, the paper's dataset-quality metric), histograms of l, of the episode
length and of the path/geodesic ratio, the goal's height above the start's floor and the
kind of surface it lies on, the share of goals whose nearest navigable point (any island, as
Habitat's ``findNearestPoly`` snaps it) lies on another island than the start (a goal on a
table top or a shelf), the fraction of steps whose goal is visible per distance bin,
the action histogram and collisions per episode; per split the rejections by reason (from
the manifest). ``--recheck N`` re-derives the visibility of N sampled steps with a ray cast
of its own and reports the agreement with the stored ``tracked_visible``.

Only the labels are read (the ``/episode`` and ``/step`` JSON messages of each episode,
found by its time range through ``ShardReader``, episode checksum checked); images stay
undecoded, so auditing costs a fraction of reading the dataset (``pixnav-gen verify``
decodes everything).

Scenes are needed for the goal surfaces and islands and for ``--recheck``: procedural scenes are
rebuilt from their spec, file scenes are found under ``--scenes-root`` (SceneError when
one is missing or its hash differs). Without ``--scenes-root`` the surfaces of file scenes
are counted as ``unknown``, and ``--recheck`` on them is an error.

The result is one JSON-serialisable dict; its keys are documented in the README
("Auditing a dataset"). Symbols: S steps of an episode, N sampled steps.
"""

from __future__ import annotations

import json
import math
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .sim.agent import heading_vector
from .sim.config import Action, Difficulty, SimConfig, Tol
from .errors import ManifestError, ShardError
from .sim.errors import PixNavDataError, SceneError
from .manifest import load_manifest, manifest_path, shard_path
from .shards import DECODE_ERRORS, EpisodeEntry, ShardReader, episode_checksum

#: distance-label bins of the visibility table, metres: [0, 1), [1, 2), [2, 4), [4, 6), [6, 8), [8, inf)
DISTANCE_EDGES = (0.0, 1.0, 2.0, 4.0, 6.0, 8.0)
DISTANCE_BINS = ("0-1", "1-2", "2-4", "4-6", "6-8", ">8")
#: histogram edges (values beyond the last edge count in the last bin, below the first in the first)
GEODESIC_EDGES = tuple(round(0.5 * i, 3) for i in range(18))  # 0 .. 8.5 m
#: path / l: below 1 is normal (the oracle stops within goal_radius of the navigable goal)
RATIO_EDGES = tuple(round(0.1 * i, 3) for i in range(31))  # 0 .. 3.0
HEIGHT_EDGES = tuple(round(-0.3 + 0.1 * i, 3) for i in range(15))  # goal y - start y, -0.3 .. 1.1 m
COLLISION_BINS = ("0", "1", "2", "3", "4", "5+")
#: goal surfaces: |normal . up| at least this is horizontal (within 30 degrees) ...
HORIZONTAL_COS = math.cos(math.radians(30.0))
#: ... at most this is vertical, a wall (within 30 degrees)
VERTICAL_COS = math.sin(math.radians(30.0))
SURFACES = ("floor", "wall", "other", "unknown")
#: the step sample of --recheck comes from this seed, so the same dataset gives the same sample
RECHECK_SEED = 0
#: --recheck: the first hit may fall short of the goal point by max(RECHECK_TOL, RECHECK_TOL_PER_M * distance)
RECHECK_TOL = 0.05
RECHECK_TOL_PER_M = 0.01
ACTION_NAMES = tuple(a.name.lower() for a in Action)


# ---------------------------------------------------------------------------
# reading the labels


@dataclass(frozen=True)
class EpisodeLabels:
    """One episode's metadata and per-step labels, without its images (S steps)."""

    id: str
    split: str
    scene: str
    """scene id"""
    scene_hash: str
    difficulty: str
    geodesic: float
    """l, metres"""
    oracle_success: bool
    path_length: float
    """metres walked"""
    start_position: np.ndarray
    """(3,) feet at the start"""
    goal_point: np.ndarray
    """(3,) surface point behind the goal pixel"""
    action: np.ndarray
    """(S,) int64"""
    distance: np.ndarray
    """(S,) float64 distance label, metres"""
    position: np.ndarray
    """(S, 3) feet"""
    yaw: np.ndarray
    """(S,) radians"""
    pitch: np.ndarray
    """(S,) radians"""
    tracked_visible: np.ndarray
    """(S,) bool"""
    executed: np.ndarray | None = None
    """(S,) int64 the actions taken where they may differ from the oracle's labels (closed-loop
    rounds' ``executed_action``); None when the oracle's were taken"""

    @property
    def num_steps(self) -> int:
        return int(len(self.action))


def read_labels(reader: ShardReader, entry: EpisodeEntry) -> EpisodeLabels:
    """The labels of one episode: its messages read by time range, checksum checked, and only
    the ``/episode`` and ``/step`` JSON messages decoded. ShardError on any damage."""
    messages = reader.episode_messages(entry)
    if episode_checksum(messages) != entry.checksum:
        raise ShardError(reader.name, "episode checksum mismatch (content changed)", entry.id)
    try:
        meta = next(json.loads(d) for t, _, d in messages if t == "/episode")
        steps = [json.loads(d) for t, _, d in messages if t == "/step"]
        if [s["step"] for s in steps] != list(range(int(meta["num_steps"]))) or not steps:
            raise ValueError(f"/step messages are not steps 0..{meta['num_steps'] - 1}")
        return EpisodeLabels(
            id=meta["episode_id"], split=meta["split"], scene=meta["scene_id"], scene_hash=meta["scene_hash"],
            difficulty=meta["difficulty"], geodesic=float(meta["geodesic"]),
            oracle_success=bool(meta["oracle_success"]), path_length=float(meta["path_length"]),
            start_position=np.array(meta["start_position"], np.float64),
            goal_point=np.array(meta["goal_point"], np.float64),
            action=np.array([s["action"] for s in steps], np.int64),
            distance=np.array([s["distance"] for s in steps], np.float64),
            position=np.array([s["position"] for s in steps], np.float64).reshape(-1, 3),
            yaw=np.array([s["yaw"] for s in steps], np.float64),
            pitch=np.array([s["pitch"] for s in steps], np.float64),
            tracked_visible=np.array([s["tracked_visible"] for s in steps], bool),
            executed=(np.array([s["executed_action"] for s in steps], np.int64)
                      if all("executed_action" in s for s in steps) else None))
    except (StopIteration, *DECODE_ERRORS) as e:
        raise ShardError(reader.name, f"unreadable labels ({type(e).__name__}: {e})", entry.id) from None


# ---------------------------------------------------------------------------
# per-episode quantities (each written out plainly: the test recomputes them from full records)


def distance_bin(d) -> np.ndarray:
    """Index into DISTANCE_BINS of each distance label: [0, 1) -> 0, ..., [8, inf) -> 5."""
    return np.searchsorted(np.asarray(DISTANCE_EDGES[1:]), np.asarray(d, np.float64), side="right")


def collisions(ep: EpisodeLabels, cfg: SimConfig) -> tuple[int, int]:
    """(forward moves judged, collisions) of one episode, from its positions: a move_forward at
    step t collided when it got less far than asked, by Habitat's test (DESIGN §3)
    ``|p[t+1] - p[t]|² + 1e-5 < |forward_step · heading(yaw[t])|²``. A forward move at the last
    recorded step has no recorded end and is not judged. The actions judged are those taken
    (``executed`` where the episode records it, else the oracle's labels)."""
    taken = ep.action if ep.executed is None else ep.executed
    moves = hits = 0
    for t in range(ep.num_steps - 1):
        if taken[t] != Action.MOVE_FORWARD:
            continue
        moves += 1
        asked = cfg.forward_step * heading_vector(float(ep.yaw[t]))
        got = ep.position[t + 1] - ep.position[t]
        hits += float(np.sum(got ** 2)) + Tol.COLLISION_EPS < float(np.sum(asked ** 2))
    return moves, int(hits)


def surface_kind(normal: np.ndarray, height: float, cfg: SimConfig) -> str:
    """floor: a horizontal surface (normal within 30° of vertical, either side) at the start's
    floor level (|goal y - start y| <= max_climb); wall: a vertical one (normal within 30° of
    horizontal); other: the rest (furniture tops, slopes, steps)."""
    ny = abs(float(normal[1])) / max(float(np.linalg.norm(normal)), 1e-12)
    if ny >= HORIZONTAL_COS:
        return "floor" if abs(height) <= cfg.max_climb + 1e-9 else "other"
    return "wall" if ny <= VERTICAL_COS else "other"


def _hist(values, edges) -> dict:
    v = np.clip(np.asarray(values, np.float64), edges[0], edges[-1])
    counts = np.histogram(v, bins=np.asarray(edges, np.float64))[0] if len(v) else np.zeros(len(edges) - 1, int)
    out = {"edges": list(edges), "counts": [int(c) for c in counts]}
    arr = np.asarray(values, np.float64)
    out.update({k: (float(f(arr)) if len(arr) else None) for k, f in
                (("mean", np.mean), ("median", np.median), ("min", np.min), ("max", np.max))})
    return out


def group_stats(eps: list[EpisodeLabels], surfaces: dict[str, str], cfg: SimConfig,
                off_island: dict[str, bool] | None = None) -> dict:
    """The audit's numbers over one group of episodes (a split, a difficulty, a scene);
    ``off_island`` ({episode id: goal off the start's island}, ``goal_off_island``) covers the
    episodes whose scene was loaded."""
    off_island = off_island or {}
    known = [off_island[e.id] for e in eps if e.id in off_island]
    n = len(eps)
    k = sum(e.oracle_success for e in eps)
    step_edges = tuple(range(0, cfg.max_steps + 1, 4)) if cfg.max_steps >= 8 else (0, cfg.max_steps)
    vis_steps, vis_hits = np.zeros(len(DISTANCE_BINS), int), np.zeros(len(DISTANCE_BINS), int)
    actions = np.zeros(len(Action), int)
    per_ep, moves = [], 0
    surf = {s: 0 for s in SURFACES}
    for e in eps:
        b = distance_bin(e.distance)
        np.add.at(vis_steps, b, 1)
        np.add.at(vis_hits, b[e.tracked_visible], 1)
        actions += np.bincount(e.action, minlength=len(Action))[:len(Action)]
        m, c = collisions(e, cfg)
        moves += m
        per_ep.append(c)
        surf[surfaces.get(e.id, "unknown")] += 1
    steps = int(vis_steps.sum())
    coll_hist = np.bincount(np.minimum(per_ep, len(COLLISION_BINS) - 1), minlength=len(COLLISION_BINS)) \
        if per_ep else np.zeros(len(COLLISION_BINS), int)
    return {
        "episodes": n, "steps": steps,
        "oracle_successes": int(k), "oracle_success": k / n if n else None,
        "geodesic": _hist([e.geodesic for e in eps], GEODESIC_EDGES),
        "episode_steps": _hist([e.num_steps for e in eps], step_edges),
        "path_ratio": _hist([e.path_length / e.geodesic for e in eps], RATIO_EDGES),
        "goal_height": _hist([e.goal_point[1] - e.start_position[1] for e in eps], HEIGHT_EDGES),
        "goal_surface": surf,
        "goal_off_island": {"episodes": len(known), "off": int(sum(known)),
                            "share": sum(known) / len(known) if known else None},
        "visibility": {"bins": list(DISTANCE_BINS), "steps": vis_steps.tolist(), "visible": vis_hits.tolist(),
                       "fraction": [h / s if s else None for h, s in zip(vis_hits.tolist(), vis_steps.tolist())]},
        "actions": {"counts": {a: int(c) for a, c in zip(ACTION_NAMES, actions)},
                    "fraction": {a: (int(c) / steps if steps else None) for a, c in zip(ACTION_NAMES, actions)}},
        "collisions": {"forward_moves": moves, "total": int(sum(per_ep)),
                       "per_episode_mean": float(np.mean(per_ep)) if per_ep else None,
                       "episodes_with_collision": int(sum(c > 0 for c in per_ep)),
                       "histogram": {b: int(c) for b, c in zip(COLLISION_BINS, coll_hist)}},
    }


# ---------------------------------------------------------------------------
# scenes: goal surfaces and the independent visibility ray cast


def _raycaster(mesh):
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(mesh.vertices, np.float32)),
                        o3d.core.Tensor(np.ascontiguousarray(mesh.faces, np.uint32)))
    return scene


def goal_normals(scene, mesh, points: np.ndarray) -> np.ndarray:
    """(N, 3) geometric normal of the triangle closest to each of ``points`` (N, 3)."""
    import open3d as o3d

    if not len(points):
        return np.zeros((0, 3))
    res = scene.compute_closest_points(o3d.core.Tensor(np.ascontiguousarray(points, np.float32)))
    tri = np.asarray(mesh.vertices, np.float64)[np.asarray(mesh.faces)[res["primitive_ids"].numpy().astype(np.int64)]]
    return np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])


def goal_surfaces(scene, mesh, eps: list[EpisodeLabels], cfg: SimConfig) -> dict[str, str]:
    """Episode id -> kind of surface its goal point lies on (``surface_kind`` of the closest triangle)."""
    normals = goal_normals(scene, mesh, np.array([e.goal_point for e in eps]).reshape(-1, 3))
    return {e.id: surface_kind(n, float(e.goal_point[1] - e.start_position[1]), cfg) for e, n in zip(eps, normals)}


def goal_off_island(nm, eps: list[EpisodeLabels]) -> dict[str, bool]:
    """{episode id: whether the goal point's nearest navigable point, searched on every island as
    Habitat's ``findNearestPoly`` does, lies on another island than the start} on navmesh ``nm``."""
    return {e.id: nm.island_of(nm.snap(e.goal_point)) != nm.island_of(e.start_position) for e in eps}


def ray_visibility(scene, eyes: np.ndarray, yaws: np.ndarray, pitches: np.ndarray, goals: np.ndarray,
                   cfg: SimConfig) -> np.ndarray:
    """The goal's visibility at N camera poses by one ray each, written apart from the generator's
    tracker so it can check it: the goal projects inside the image in front of the camera, and the
    first surface a ray from the eye towards it meets lies no nearer than the goal less
    max(RECHECK_TOL, RECHECK_TOL_PER_M * distance) (the goal point lies on its own surface).

    eyes (N, 3) camera positions (feet + camera_height), yaws/pitches (N,) radians, goals (N, 3).
    Returns (N,) bool."""
    import open3d as o3d

    n = len(eyes)
    if n == 0:
        return np.zeros(0, bool)
    cy, sy, cp, sp = np.cos(yaws), np.sin(yaws), np.cos(pitches), np.sin(pitches)
    one, zero = np.ones(n), np.zeros(n)
    ry = np.stack([np.stack([cy, zero, sy], -1), np.stack([zero, one, zero], -1),
                   np.stack([-sy, zero, cy], -1)], 1)  # (N, 3, 3) about +Y, positive turns left
    rx = np.stack([np.stack([one, zero, zero], -1), np.stack([zero, cp, -sp], -1),
                   np.stack([zero, sp, cp], -1)], 1)  # (N, 3, 3) about +X, positive looks up
    cam_to_world = ry @ rx  # (N, 3, 3)
    d = goals - eyes  # (N, 3)
    cam = np.einsum("ni,nij->nj", d, cam_to_world)  # (N, 3) world -> camera (x right, y up, looks along -z)
    z = -cam[:, 2]
    f = (cfg.width / 2.0) / math.tan(cfg.hfov / 2.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        col = cfg.width / 2.0 + f * cam[:, 0] / z
        row = cfg.height / 2.0 - f * cam[:, 1] / z
    in_image = (z > 0) & (row >= 0) & (row < cfg.height) & (col >= 0) & (col < cfg.width)
    dist = np.linalg.norm(d, axis=1)
    dirs = d / np.maximum(dist, 1e-12)[:, None]
    rays = np.ascontiguousarray(np.concatenate([eyes, dirs], 1), np.float32)
    t_hit = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)
    tol = np.maximum(RECHECK_TOL, RECHECK_TOL_PER_M * dist)
    return in_image & (t_hit >= dist - tol)  # no hit at all (inf) is unobstructed too


def recheck_sample(eps: list[EpisodeLabels], n: int) -> list[tuple[int, int]]:
    """N (episode index, step) pairs drawn without replacement from every step of ``eps``, from
    RECHECK_SEED: the same dataset and N give the same sample. Sorted."""
    sizes = np.array([e.num_steps for e in eps], np.int64)
    total = int(sizes.sum())
    n = min(n, total)
    if n <= 0:
        return []
    flat = np.sort(np.random.default_rng(RECHECK_SEED).choice(total, size=n, replace=False))
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    ei = np.searchsorted(starts, flat, side="right") - 1
    return [(int(i), int(f - starts[i])) for i, f in zip(ei, flat)]


def _agreement(stored: np.ndarray, derived: np.ndarray) -> dict:
    n = int(len(stored))
    agree = int((stored == derived).sum())
    return {"steps": n, "agree": agree, "agreement": agree / n if n else None,
            "stored_visible": int(stored.sum()), "recheck_visible": int(derived.sum()),
            "stored_hidden_ray_visible": int((~stored & derived).sum()),
            "stored_visible_ray_hidden": int((stored & ~derived).sum())}


def recheck_summary(stored: np.ndarray, derived: np.ndarray, distance: np.ndarray, scenes: list[str]) -> dict:
    """Agreement of N stored and re-derived visibilities, overall, per distance bin and per scene."""
    out = _agreement(stored, derived)
    b = distance_bin(distance)
    out["by_distance_bin"] = {name: _agreement(stored[b == i], derived[b == i]) for i, name in enumerate(DISTANCE_BINS)}
    sc = np.array(scenes, dtype=object)
    out["by_scene"] = {s: _agreement(stored[sc == s], derived[sc == s]) for s in sorted(set(scenes))}
    out["seed"], out["tolerance_m"] = RECHECK_SEED, f"max({RECHECK_TOL}, {RECHECK_TOL_PER_M} * distance)"
    return out


# ---------------------------------------------------------------------------
# the audit


def _is_procedural(scene_id: str) -> bool:
    """A procedural scene id (``procedural:1:S``, ``procedural-v2:1:S``): rebuilt, never looked up as a file."""
    return scene_id.startswith("procedural")


def _bar(progress: bool, **kw):
    from tqdm import tqdm

    return tqdm(disable=not progress, file=sys.stderr, dynamic_ncols=True, **kw)


def audit_dataset(root: str | Path, split: str | None = None, scenes_root: str | Path | None = None,
                  recheck: int = 0, progress: bool = True) -> dict:
    """The audit of one dataset folder (every split, or ``split``), as a JSON-ready dict.

    ``scenes_root``: where the dataset's mesh files are (procedural scenes need none);
    ``recheck``: how many sampled steps to re-derive the visibility of (0: none).
    Raises ManifestError (no dataset, no such split), SceneError (a scene the audit needs
    cannot be found, or --recheck on file scenes without ``scenes_root``), ShardError."""
    root = Path(root)
    if not root.is_dir():
        raise ManifestError(str(root), "no such dataset folder")
    if scenes_root is not None and not Path(scenes_root).is_dir():
        raise SceneError(str(scenes_root), "--scenes-root is not a folder")
    if recheck < 0:
        raise PixNavDataError(f"--recheck must be >= 0, got {recheck}")
    m = load_manifest(root)
    if split is not None and split not in m["splits"]:
        raise ManifestError(str(manifest_path(root)), f"no split {split!r} (has {', '.join(sorted(m['splits']))})")
    cfg = SimConfig.from_dict(m["config"]["sim"])
    names = [split] if split is not None else list(m["splits"])
    eps = _read_labels(root, m, names, progress)

    # Steps to recheck, sampled over every audited split together.
    flat = [e for s in names for e in eps[s]]
    sample = recheck_sample(flat, recheck) if recheck else []
    scene_rows = {s["id"]: s for sp in (m["splits"][n] for n in names) for s in sp["scenes"]}
    surfaces, off_island, derived = _scan_scenes(flat, sample, scene_rows, scenes_root, cfg, progress)

    out_splits = {}
    offset = 0
    for name in names:
        mine = eps[name]
        picks = [(i, t) for i, t in sample if offset <= i < offset + len(mine)]
        out_splits[name] = _split_audit(m["splits"][name], mine, surfaces, cfg, off_island)
        if recheck:
            out_splits[name]["recheck"] = _recheck_of(flat, picks, derived)
        offset += len(mine)
    return {"dataset": str(root), "format_version": m["format_version"],
            "generator_version": m["generator_version"],
            "scenes_root": str(scenes_root) if scenes_root is not None else None,
            "config": {"max_steps": cfg.max_steps, "forward_step": cfg.forward_step,
                       "success_distance": cfg.success_distance, "camera_height": cfg.camera_height},
            "splits": out_splits,
            "recheck": _recheck_of(flat, sample, derived) if recheck else None}


def _read_labels(root: Path, m: dict, names: list[str], progress: bool) -> dict[str, list[EpisodeLabels]]:
    """{split: the labels of its episodes, in manifest order} for the splits in ``names``."""
    eps: dict[str, list[EpisodeLabels]] = {s: [] for s in names}
    rows = [r for r in m["episodes"] if r["split"] in eps]
    readers: dict[str, ShardReader] = {}
    try:
        with _bar(progress, total=len(rows), desc="audit: labels", unit="ep") as bar:
            for row in rows:
                entry = EpisodeEntry.from_dict(row)
                reader = readers.get(entry.shard)
                if reader is None:
                    reader = readers[entry.shard] = ShardReader(shard_path(root, entry.shard))
                eps[entry.split].append(read_labels(reader, entry))
                bar.update()
    finally:
        for r in readers.values():
            r.close()
    return eps


def _scan_scenes(flat: list[EpisodeLabels], sample: list[tuple[int, int]], scene_rows: dict, scenes_root,
                 cfg: SimConfig, progress: bool) -> tuple[dict[str, str], dict[str, bool],
                                                          dict[tuple[int, int], bool]]:
    """Each scene the episodes use, loaded once (procedural ones rebuilt, file scenes when
    ``scenes_root`` is given): the goal surfaces and islands of its episodes and the ray-cast
    visibility of the sampled steps in it. Returns (surfaces by episode, goal off the start's
    island by episode, {(episode, step): visible})."""
    from .sim.navmesh import NavMesh
    from .sim.scenes import find_scene, load_scene

    by_scene_sample: dict[str, list[tuple[int, int]]] = {}
    for i, t in sample:
        by_scene_sample.setdefault(flat[i].scene, []).append((i, t))
    used = sorted({e.scene for e in flat})
    surfaces: dict[str, str] = {}
    off_island: dict[str, bool] = {}
    derived: dict[tuple[int, int], bool] = {}
    for sid in used:
        if not _is_procedural(sid) and scenes_root is None:
            if sid in by_scene_sample:
                raise SceneError(sid, "--recheck needs the scene's mesh file: give --scenes-root DIR")
    with _bar(progress, total=len(used), desc="audit: scenes", unit="scene") as bar:
        for sid in used:
            bar.set_postfix_str(sid[-40:])
            if _is_procedural(sid) or scenes_root is not None:
                row = scene_rows.get(sid, {})
                ref = find_scene(sid, row.get("content_hash", ""), scenes_root, up=row.get("up", "y"),
                                 allow_untextured=True)
                with warnings.catch_warnings():  # geometry is all the audit uses: textures may be missing
                    warnings.simplefilter("ignore", UserWarning)
                    mesh = load_scene(ref)
                scene = _raycaster(mesh)
                mine = [e for e in flat if e.scene == sid]
                surfaces.update(goal_surfaces(scene, mesh, mine, cfg))
                off_island.update(goal_off_island(NavMesh.build(mesh, cfg), mine))
                picks = by_scene_sample.get(sid, [])
                if picks:
                    eyes = np.array([flat[i].position[t] for i, t in picks]) + np.array([0.0, cfg.camera_height, 0.0])
                    vis = ray_visibility(scene, eyes, np.array([flat[i].yaw[t] for i, t in picks]),
                                         np.array([flat[i].pitch[t] for i, t in picks]),
                                         np.array([flat[i].goal_point for i, _ in picks]), cfg)
                    derived.update({p: bool(v) for p, v in zip(picks, vis)})
                del scene, mesh
            bar.update()
    return surfaces, off_island, derived


def _split_audit(sp: dict, mine: list[EpisodeLabels], surfaces: dict[str, str], cfg: SimConfig,
                 off_island: dict[str, bool] | None = None) -> dict:
    """One split's part of the audit (its ``recheck`` left None for the caller to fill)."""
    rej = {k: int(v) for k, v in sp["statistics"]["rejections"].items()}
    return {"episodes": len(mine), "steps": int(sum(e.num_steps for e in mine)),
            "scenes": sorted({e.scene for e in mine}),
            "rejections": rej, "attempts": len(mine) + sum(rej.values()),
            "all": group_stats(mine, surfaces, cfg, off_island),
            "by_difficulty": {d.value: group_stats([e for e in mine if e.difficulty == d.value], surfaces, cfg,
                                                   off_island)
                              for d in Difficulty},
            "by_scene": {s: group_stats([e for e in mine if e.scene == s], surfaces, cfg, off_island)
                         for s in sorted({e.scene for e in mine})},
            "recheck": None}


def _recheck_of(flat: list[EpisodeLabels], picks: list[tuple[int, int]], derived: dict) -> dict:
    stored = np.array([bool(flat[i].tracked_visible[t]) for i, t in picks], bool)
    got = np.array([derived[(i, t)] for i, t in picks], bool)
    dist = np.array([flat[i].distance[t] for i, t in picks], np.float64)
    return recheck_summary(stored, got, dist, [flat[i].scene for i, _ in picks])


# ---------------------------------------------------------------------------
# text and figures


def _pct(v) -> str:
    return f"{100 * v:5.1f}%" if v is not None else "    -"


def _num(v, fmt="{:5.2f}") -> str:
    return fmt.format(v) if v is not None else "    -"


def report_audit(res: dict) -> str:
    """The audit as text (what ``pixnav-gen audit`` prints without --json)."""
    lines = [f"dataset {res['dataset']} (format {res['format_version']}, {res['generator_version']})"]
    head = (f"  {'group':<28} {'eps':>5} {'oracle SR':>9} {'l mean':>6} {'steps':>5} {'p/l':>5} "
            f"{'coll/ep':>7} {'goal h':>6}  floor/wall/other/unknown")

    def row(label: str, g: dict) -> str:
        s = g["goal_surface"]
        return (f"  {label[:28]:<28} {g['episodes']:>5} {_pct(g['oracle_success']):>9} {_num(g['geodesic']['mean']):>6} "
                f"{_num(g['episode_steps']['mean'], '{:5.1f}'):>5} {_num(g['path_ratio']['mean']):>5} "
                f"{_num(g['collisions']['per_episode_mean']):>7} {_num(g['goal_height']['mean']):>6}  "
                f"{s['floor']}/{s['wall']}/{s['other']}/{s['unknown']}")

    for name, sp in res["splits"].items():
        lines.append(f"split {name}: {sp['episodes']} episodes, {sp['steps']} steps, {len(sp['scenes'])} scenes, "
                     f"{sp['attempts']} attempts; rejections: "
                     + (", ".join(f"{k} {v}" for k, v in sp["rejections"].items()) or "none"))
        lines.append(head)
        lines.append(row("all", sp["all"]))
        lines += [row(d, g) for d, g in sp["by_difficulty"].items() if g["episodes"]]
        lines += [row(s, g) for s, g in sp["by_scene"].items()]
        v = sp["all"]["visibility"]
        lines.append("  goal visible by distance label: " + ", ".join(
            f"{b} m {_pct(f).strip()} of {n}" for b, f, n in zip(v["bins"], v["fraction"], v["steps"]) if n))
        o = sp["all"]["goal_off_island"]
        lines.append(f"  goals whose nearest navigable point is on another island than the start: "
                     + (f"{_pct(o['share']).strip()} ({o['off']} of {o['episodes']})" if o["episodes"] else
                        "unknown (no scene loaded: --scenes-root DIR for file scenes)"))
        a = sp["all"]["actions"]["fraction"]
        lines.append("  actions: " + ", ".join(f"{k} {_pct(f).strip()}" for k, f in a.items() if f))
        if sp["recheck"] is not None:
            lines.append("  recheck: " + _recheck_line(sp["recheck"]))
    return "\n".join(lines)


def _recheck_line(r: dict) -> str:
    if not r["steps"]:
        return "no steps sampled"
    far = [r["by_distance_bin"][b] for b in ("4-6", "6-8", ">8")]
    n_far, a_far = sum(x["steps"] for x in far), sum(x["agree"] for x in far)
    text = (f"{r['agree']}/{r['steps']} sampled steps agree ({_pct(r['agreement']).strip()}); stored hidden but ray "
            f"visible {r['stored_hidden_ray_visible']}, stored visible but ray hidden {r['stored_visible_ray_hidden']}")
    if n_far:
        text += f"; at 4 m or more {a_far}/{n_far} ({_pct(a_far / n_far).strip()})"
    return text


DIFF_COLORS = {"easy": "tab:green", "medium": "tab:orange", "hard": "tab:red"}


def plot_audit(res: dict, path: str | Path) -> Path:
    """The audit's figures in one PNG: per split two rows of five panels (l, episode length,
    path/l, goal height, goal surface; visibility by distance, actions, collisions, oracle
    success, rejections), each by difficulty."""
    from .viz import plt

    path = Path(path)
    if not path.parent.is_dir():
        raise PixNavDataError(f"--plot {path}: folder {path.parent} does not exist")
    splits = res["splits"]
    fig, axes = plt.subplots(2 * len(splits), 5, figsize=(22, 7.6 * len(splits)), squeeze=False)
    for k, (name, sp) in enumerate(splits.items()):
        ax = axes[2 * k:2 * k + 2].ravel()
        diffs = [(d, g) for d, g in sp["by_difficulty"].items() if g["episodes"]]
        for i, (key, title) in enumerate((("geodesic", "l (m)"), ("episode_steps", "steps per episode"),
                                          ("path_ratio", "path length / l"), ("goal_height", "goal y - start y (m)"))):
            bottom = None
            for d, g in diffs:
                h = g[key]
                e = np.asarray(h["edges"], float)
                c = np.asarray(h["counts"], float)
                ax[i].bar(e[:-1], c, width=np.diff(e), align="edge", bottom=bottom, color=DIFF_COLORS[d],
                          edgecolor="k", lw=0.3, label=d)
                bottom = c if bottom is None else bottom + c
            ax[i].set_ylim(0, 1.1 * max(1.0, float(bottom.max()) if bottom is not None else 1.0))
            ax[i].set_title(f"{name}: {title}")
            ax[i].set_ylabel("episodes (stacked by difficulty)")
            if diffs:
                ax[i].legend(fontsize=8)
        _grouped(ax[4], diffs, lambda g: [g["goal_surface"][s] for s in SURFACES], SURFACES,
                 f"{name}: goal surface", "episodes")
        _grouped(ax[5], diffs, lambda g: [np.nan if f is None else f for f in g["visibility"]["fraction"]],
                 DISTANCE_BINS, f"{name}: goal visible, by distance label (m)", "fraction of steps")
        ax[5].set_ylim(0, 1.05)
        _grouped(ax[6], diffs, lambda g: [g["actions"]["fraction"][a] or 0.0 for a in ACTION_NAMES],
                 [a.replace("_", "\n") for a in ACTION_NAMES], f"{name}: actions", "fraction of steps")
        _grouped(ax[7], diffs, lambda g: [g["collisions"]["histogram"][b] for b in COLLISION_BINS], COLLISION_BINS,
                 f"{name}: collisions per episode", "episodes")
        groups = [("all", sp["all"])] + diffs
        rates = [g["oracle_success"] or 0.0 for _, g in groups]
        ax[8].bar(range(len(groups)), rates, color=[DIFF_COLORS.get(d, "tab:blue") for d, _ in groups], edgecolor="k")
        for j, ((d, g), r) in enumerate(zip(groups, rates)):
            ax[8].text(j, r + 0.02, f"{100 * r:.1f}%\n({g['episodes']})", ha="center", fontsize=8)
        ax[8].set_xticks(range(len(groups)))
        ax[8].set_xticklabels([d for d, _ in groups])
        ax[8].set_ylim(0, 1.2)
        ax[8].set_title(f"{name}: oracle success (DESIGN §4 step 7)")
        ax[8].set_ylabel("rate (episodes)")
        rej = sp["rejections"]
        ax[9].barh(list(rej) or ["none"], list(rej.values()) or [0], color="tab:gray")
        ax[9].set_title(f"{name}: rejections of {sp['attempts']} attempts")
        if sp["recheck"] is not None and sp["recheck"]["steps"]:
            ax[5].text(0.02, 0.02, "recheck: " + _pct(sp["recheck"]["agreement"]).strip() + " agree of "
                       f"{sp['recheck']['steps']}", transform=ax[5].transAxes, fontsize=8)
    fig.suptitle(f"pixnav-gen audit {res['dataset']}")
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.3 / (7.6 * len(splits))))
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def _grouped(ax, groups, values, labels, title, ylabel) -> None:
    """Bars of several groups side by side at each label."""
    x = np.arange(len(labels))
    w = 0.8 / max(1, len(groups))
    for j, (d, g) in enumerate(groups):
        ax.bar(x + (j - (len(groups) - 1) / 2) * w, values(g), width=w, color=DIFF_COLORS.get(d, "tab:blue"),
               edgecolor="k", lw=0.3, label=d)
    ax.set_xticks(x)
    ax.set_xticklabels(labels, fontsize=8)
    ax.set_title(title)
    ax.set_ylabel(ylabel)
    if groups:
        ax.legend(fontsize=8)
