"""Helpers for the navmesh, agent and oracle tests: random start/goal pairs on
one island, and checks of agent positions against the mesh itself (not the
navmesh). Shapes: positions (3,), trajectories (K, 3)."""

from __future__ import annotations

import numpy as np
import open3d as o3d

from pixnav_data.sim.agent import AgentState
from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.mesh import SceneMesh
from pixnav_data.sim.navmesh import NavMesh


def raycaster(mesh: SceneMesh) -> o3d.t.geometry.RaycastingScene:
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(mesh.vertices), o3d.core.Tensor(mesh.faces.astype(np.uint32)))
    return scene


def cast(scene, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """First-hit distances (K,) of rays from origins (K, 3) along unit dirs (K, 3); inf on a miss."""
    rays = np.concatenate([origins, dirs], axis=1).astype(np.float32)
    return scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()


def random_pairs(nm: NavMesh, rng: np.random.Generator, n: int, lo: float = 1.0, hi: float = 8.0, island: int = 0):
    """n (start state, goal, field) triples on one island with geodesic in [lo, hi];
    the field is the goal's, bounded at hi + 1 m as the generator bounds it."""
    out = []
    while len(out) < n:
        goal = nm.sample(rng, island)
        field = nm.distance_field(goal, hi + 1.0)
        cand = np.flatnonzero((field.values >= lo) & (field.values <= hi))
        if len(cand) == 0:
            continue
        n_start = cand[rng.integers(len(cand))]
        start = nm.node_position(n_start)
        out.append((AgentState(start, float(rng.uniform(-np.pi, np.pi))), goal, field))
    return out


def mesh_violations(scene, positions: np.ndarray, cfg: SimConfig) -> list[str]:
    """Problems of a trajectory (K, 3) judged by the mesh: a position with no
    floor within max climb of its feet, or a straight segment between
    consecutive positions that crosses geometry 0.1 m or 0.5 m above the
    higher of its two floors (the mesh's floors under the two ends: on a stair
    the navmesh height is the cell centre's, up to one riser off)."""
    P = np.asarray(positions, np.float64)
    bad = []
    down = np.tile([0.0, -1.0, 0.0], (len(P), 1))
    top = P + [0.0, cfg.max_climb + 1e-3, 0.0]
    t = cast(scene, top, down)
    floor_y = top[:, 1] - t
    for k in np.flatnonzero(~(np.abs(floor_y - P[:, 1]) <= cfg.max_climb + 1e-3)):
        bad.append(f"position {k} {P[k].round(3).tolist()}: floor at {floor_y[k]:.3f}")
    floor_y = np.where(np.isfinite(floor_y), floor_y, P[:, 1])
    a, b = P[:-1], P[1:]
    seg = b - a
    seg[:, 1] = 0.0
    L = np.linalg.norm(seg, axis=1)
    moved = L > 1e-6
    base = np.maximum(floor_y[:-1], floor_y[1:])[moved]
    a, b, seg, L = a[moved], b[moved], seg[moved], L[moved]
    d = seg / L[:, None]
    for lift in (0.1, 0.5):
        o = a.copy()
        o[:, 1] = base + lift
        t = cast(scene, o, d)
        for k in np.flatnonzero(t < L):
            if lift < cfg.max_climb and _climbable(scene, o[k] + d[k] * (t[k] + 0.01), base[k], cfg):
                continue  # a step within max climb crossed between two floors (a stair's first riser)
            bad.append(f"segment {a[k].round(3).tolist()} -> {b[k].round(3).tolist()} hits geometry at {lift} m")
    return bad


def _climbable(scene, point: np.ndarray, base: float, cfg: SimConfig) -> bool:
    """Whether the surface just past a hit is a top no higher than max climb above ``base``."""
    top = np.array([[point[0], base + cfg.max_climb + 1e-3, point[2]]])
    t = cast(scene, top, np.array([[0.0, -1.0, 0.0]]))[0]
    return bool(np.isfinite(t)) and top[0, 1] - t <= base + cfg.max_climb + 1e-3


SHARED_AREAS = {  # walkable floor (m²) an agent of radius 0.18 m can use (scenes/ATTRIBUTION.md), with a tolerance
    "aws_small_house_nodoors.glb": (115.0, 0.15),
    "aws_hospital_partial.glb": (1100.0, 0.1),
    "rendu_fireplace_room.glb": (12.0, 0.15),
}

_CACHE: dict = {}


def shared_scene(scenes_dir, name: str, cfg: SimConfig | None = None):
    """(mesh, navmesh) of a shared scene, loaded and built once per test process."""
    from pixnav_data.sim.scenes import load_mesh

    cfg = cfg or SimConfig()
    key = (name, cfg)
    if key not in _CACHE:
        mesh = load_mesh(scenes_dir / name)
        _CACHE[key] = (mesh, NavMesh.build(mesh, cfg))
    return _CACHE[key]


def rotate_by_quaternion(q, v) -> np.ndarray:
    """v (3,) rotated by the unit quaternion q = (x, y, z, w): the tests' own reference."""
    x, y, z, w = q
    u = np.array([x, y, z])
    v = np.asarray(v, float)
    return v + 2 * np.cross(u, np.cross(u, v) + w * v)
