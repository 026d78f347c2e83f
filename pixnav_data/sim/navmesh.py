"""The walkable navmesh: a multi-level 2.5-D grid built from the scene mesh by
vertical ray casting, with islands, snapping, sampling, geodesic distance
fields (fast marching), shortest paths and clearance.

How it is built (DESIGN §3, §10):
1. A vertical ray per (x, z) column of ``cell_size`` crosses every surface
   (Open3D ``list_intersections``). Each up-facing hit with slope <= max slope
   is a candidate floor; it holds a node when the next surface above is at
   least ``agent_height`` higher (anything above blocks: table tops, sofa
   seats, ceilings, the underside of a stair).
2. Nodes in neighbouring columns are linked when their heights differ by at
   most ``max_climb`` and the shared gap holds the agent, so floors are never
   merged through a ceiling and a stair joins the levels it connects. A link
   is cut when a horizontal ray between the two cell centres, at heights from
   max_climb to agent_height above the floor, hits geometry (thin walls that
   no vertical ray can see).
3. Erosion, per level along the graph: a node survives when its centre is at
   least ``agent_radius + cell_size / 2`` from the nearest boundary edge
   (a missing or cut neighbour); the half cell covers where, inside the
   neighbour cell, the obstacle really begins, so no surviving centre is
   nearer than the agent radius to a wall.
4. Islands are connected components, largest first. Roof islands are
   dropped (see ``_roof_islands``).
5. Clearance: distance from each node to the edge of the eroded area.

Geodesics: horizontal path length (why: the shared scenes are one level, and
on stairs Recast's detail mesh is a ramp whose slope factor is small; the
agent's own path length p stays 3-D, as in Habitat).

Symbols: N nodes, C columns (nx * nz), K polyline points.
  node arrays (N,): ix, iz int32 (column), h float32 (floor height, m),
  island int32, clearance float32 (m); nbr (N, 4) int32 (-x, +x, -z, +z);
  col_start (C + 1,) int64 CSR over columns k = ix * nz + iz.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit

from . import geodesic as G
from .config import SimConfig
from .errors import NavmeshError
from .mesh import SceneMesh

#: a point counts as on a level when within this height of its floor (Habitat's is_navigable max_y_delta)
MAX_DY = 0.5
#: hits closer than this along a ray are one surface (triangle edges report twice)
_SAME_SURFACE = 1e-4
#: an island is a roof when this share of its nodes is open to the sky ...
ROOF_OPEN_SHARE = 0.9
#: ... and this share lies over another floor at least agent_height below
ROOF_STACKED_SHARE = 0.5
#: id of the largest island: ids are ranked by area, largest first (ties in component order)
MAIN_ISLAND = 0
#: height slack of the climb test (float32 heights: a 0.2 m step must pass a 0.2 m max climb)
_CLIMB_SLACK = 1e-4
#: radius (in cells) of exact Euclidean seeding around a goal
_SEED_CELLS = 6.0


class TopDownMap(NamedTuple):
    """Per-column view for plotting: (nz, nx) arrays, row = z index, col = x index."""

    island: np.ndarray
    """(nz, nx) int32 island id at the chosen level, -1 where not walkable"""
    height: np.ndarray
    """(nz, nx) float32 floor height, nan where not walkable"""
    origin: tuple[float, float]
    """(x0, z0) world position of the grid's corner"""
    cell_size: float


@njit(cache=True)
def _columns(splits, t_hit, ny, y_top, cos_slope, agent_height):
    """Candidate floors per column from sorted-by-ray hits.
    Returns per node: column, height, ceiling (next surface above, inf if none),
    stacked (an up-facing surface at least agent_height below)."""
    C = splits.shape[0] - 1
    M = t_hit.shape[0]
    col = np.empty(M, np.int64)
    hh = np.empty(M, np.float32)
    ceil = np.empty(M, np.float32)
    stacked = np.zeros(M, np.bool_)
    count = 0
    ys = np.empty(M)
    ups = np.empty(M, np.bool_)
    for k in range(C):
        a, b = splits[k], splits[k + 1]
        if a == b:
            continue
        order = np.argsort(t_hit[a:b])
        # merge coincident hits: one surface, up-facing if any part is
        s = 0
        last = -1e30
        for q in range(b - a):
            i = a + order[q]
            y = y_top - t_hit[i]
            up = ny[i] >= cos_slope
            if s > 0 and abs(last - y) < _SAME_SURFACE:
                ups[s - 1] = ups[s - 1] or up
                continue
            ys[s] = y
            ups[s] = up
            last = y
            s += 1
        lowest_up = 1e30
        for q in range(s - 1, -1, -1):
            if ups[q]:
                lowest_up = min(lowest_up, ys[q])
        first = count
        for q in range(s):  # top to bottom
            if not ups[q]:
                continue
            above = ys[q - 1] if q > 0 else np.inf
            # an up-facing surface next above means the floor is inside a closed solid
            # (a cabinet standing on it); a floor needs open space over it
            inside = q > 0 and ups[q - 1]
            if above - ys[q] >= agent_height and not inside:
                col[count] = k
                hh[count] = ys[q]
                ceil[count] = above
                # an up-facing surface far enough below: this floor sits over another level
                for r in range(q + 1, s):
                    if ups[r] and ys[q] - ys[r] >= agent_height:
                        stacked[count] = True
                        break
                count += 1
        # keep each column's nodes sorted by height (ascending)
        n = count - first
        for q in range(n // 2):
            u, v = first + q, count - 1 - q
            col[u], col[v] = col[v], col[u]
            hh[u], hh[v] = hh[v], hh[u]
            ceil[u], ceil[v] = ceil[v], ceil[u]
            stacked[u], stacked[v] = stacked[v], stacked[u]
    return col[:count], hh[:count], ceil[:count], stacked[:count]


@njit(cache=True)
def _link(col_start, h, ceil, nx, nz, max_climb, agent_height):
    """Mutual links between nodes of neighbouring columns whose heights differ
    by at most max_climb and whose shared gap holds the agent."""
    N = h.shape[0]
    want = np.full((N, 4), -1, np.int32)
    for i in range(nx):
        for j in range(nz):
            k = i * nz + j
            for n in range(col_start[k], col_start[k + 1]):
                for d in range(4):
                    ii = i + G.DIRS[d, 0]
                    jj = j + G.DIRS[d, 1]
                    if ii < 0 or jj < 0 or ii >= nx or jj >= nz:
                        continue
                    kk = ii * nz + jj
                    best = -1
                    bd = max_climb + _CLIMB_SLACK
                    for m in range(col_start[kk], col_start[kk + 1]):
                        dy = abs(h[m] - h[n])
                        gap = min(ceil[m], ceil[n]) - max(h[m], h[n])
                        if dy <= bd and gap >= agent_height:
                            bd = dy
                            best = m
                    want[n, d] = best
    nbr = np.full((N, 4), -1, np.int32)
    for n in range(N):
        for d in range(4):
            m = want[n, d]
            if m >= 0 and want[m, d ^ 1] == n:
                nbr[n, d] = m
    return nbr


@njit(cache=True)
def _field_values(T, pts, x0, z0, c, nx, nz, col_start, h, nbr, ix, iz):
    out = np.empty(pts.shape[0])
    for k in range(pts.shape[0]):
        n = G.locate(pts[k, 0], pts[k, 1], pts[k, 2], x0, z0, c, nx, nz, col_start, h, MAX_DY)
        out[k] = G.field_value(T, n, pts[k, 0], pts[k, 2], x0, z0, c, nbr, ix, iz)
    return out


def _subset(keep: np.ndarray, nbr: np.ndarray) -> np.ndarray:
    """Neighbour table restricted to the kept nodes, renumbered."""
    new = np.full(len(keep) + 1, -1, np.int32)
    new[:-1][keep] = np.arange(int(keep.sum()), dtype=np.int32)
    sub = nbr[keep]
    return new[np.where(sub >= 0, sub, len(keep))].astype(np.int32)


def _load_scene(mesh: SceneMesh):
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(mesh.vertices, np.float32)),
                        o3d.core.Tensor(np.ascontiguousarray(mesh.faces, np.uint32)))
    return scene


def _roof_islands(island: np.ndarray, open_sky: np.ndarray, stacked: np.ndarray) -> np.ndarray:
    """Ids of roof islands: at least ROOF_OPEN_SHARE of the nodes have nothing
    above and at least ROOF_STACKED_SHARE stand over another floor. The top of
    a ceiling slab (the fireplace room's is larger than its floor) is such an
    island; a real upper storey is either covered by its own ceiling or joined
    by stairs to the covered floor below, which keeps its open share low. A
    floor with no ceiling and no level below (the small house) is not stacked."""
    k = island.max() + 1
    n = np.bincount(island, minlength=k)
    open_share = np.bincount(island, weights=open_sky, minlength=k) / n
    stacked_share = np.bincount(island, weights=stacked, minlength=k) / n
    return np.flatnonzero((open_share >= ROOF_OPEN_SHARE) & (stacked_share >= ROOF_STACKED_SHARE))


@njit(cache=True)
def _fields_known(T, pts, x0, z0, c, nx, nz, col_start, h, nbr, ix, iz):
    """Whether ``_field_values`` reads only finite entries of T at every point (``geodesic.field_known``)."""
    for k in range(pts.shape[0]):
        n = G.locate(pts[k, 0], pts[k, 1], pts[k, 2], x0, z0, c, nx, nz, col_start, h, MAX_DY)
        if not G.field_known(T, n, pts[k, 0], pts[k, 2], x0, z0, c, nbr, ix, iz):
            return False
    return True


@dataclass
class DistanceField:
    """Geodesic distances to one goal over the navmesh, for a whole episode.
    ``values`` (N,) float64 per node, inf beyond ``max_distance`` or off the goal's island.

    A field from ``Marcher.field`` is still being marched: ``values`` holds the nodes fixed so
    far, and each read that touches a node not fixed yet advances the march (``extend``) until
    it does not, or the march is complete; every value read is the complete field's."""

    navmesh: "NavMesh"
    goal: np.ndarray
    values: np.ndarray
    max_distance: float
    marcher: "Marcher | None" = field(default=None, repr=False, compare=False)
    """the march still filling ``values`` (None: complete)"""

    @property
    def complete(self) -> bool:
        """Whether ``values`` is final everywhere (no march left to run)."""
        return self.marcher is None or self.marcher.complete

    def finish(self) -> "DistanceField":
        """March to the end and let go of the march's arrays but ``values`` (what an eager field
        holds: a field kept for long, e.g. one of many drafts, costs no more than one from
        ``NavMesh.distance_field``). Returns self."""
        if self.marcher is not None:
            self.marcher.advance(math.inf)
            self.marcher.detach()
            self.marcher = None
        return self

    def extend(self) -> None:
        """Advance the march MARCH_STEP metres past its front (nothing when complete)."""
        if not self.complete:
            self.marcher.advance(max(self.marcher.front, 0.0) + MARCH_STEP)

    def _settle(self, n: int, x: float, z: float) -> None:
        nm = self.navmesh
        while not self.complete and not G.field_known(self.values, n, x, z, nm.x0, nm.z0, nm.cell_size, nm.nbr,
                                                      nm.ix, nm.iz):
            self.extend()

    def distance(self, p) -> float:
        """Geodesic distance from continuous point p (3,) to the goal; inf
        when p is off the navmesh, on another island or beyond the band."""
        nm = self.navmesh
        p = nm._point(p, "p")
        n = nm._locate(p)
        if n < 0:
            return math.inf
        return self.node_distance(n, p[0], p[2])

    def distances(self, points) -> np.ndarray:
        """``distance`` for many points (K, 3): (K,) float64."""
        nm = self.navmesh
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if not np.isfinite(pts).all():
            raise NavmeshError(nm.scene_id, "points must be finite")
        args = (nm.x0, nm.z0, nm.cell_size, nm.nx, nm.nz, nm.col_start, nm.h, nm.nbr, nm.ix, nm.iz)
        while not self.complete and not _fields_known(self.values, pts, *args):
            self.extend()
        return _field_values(self.values, pts, *args)

    def node_distance(self, n: int, x: float, z: float) -> float:
        """As ``distance`` for a point already located on node n (fast path)."""
        nm = self.navmesh
        self._settle(n, x, z)
        return float(G.field_value(self.values, n, x, z, nm.x0, nm.z0, nm.cell_size, nm.nbr, nm.ix, nm.iz))


#: a field still being marched advances this far (metres) past its front when a read needs more
MARCH_STEP = 1.0


class _MarchSpace:
    """The arrays of one resumable march over N nodes (``geodesic.march_resume``), reused across
    marches (reset in O(nodes touched)) so a march that stops early costs what it marched."""

    def __init__(self, n_nodes: int):
        N = n_nodes
        self.T, self.P = np.full(N, np.inf), np.full(N, np.inf)
        self.state, self.fixed, self.is_target = np.zeros(N, np.int8), np.zeros(N, np.bool_), np.zeros(N, np.bool_)
        self.cap = 4 * N + _SEED_CAP + 1  # fast_march's 4 N + seeds + 1
        self.hk, self.hv = np.empty(self.cap), np.empty(self.cap, np.int32)
        self.touched = np.empty(N, np.int32)
        self.meta = np.array([0, 0, -1, 0], np.int64)  # heap size, touched, pending node, targets left


#: seeds a reused march space has room for (``disk_seeds`` gives about pi * _SEED_CELLS ** 2)
_SEED_CAP = 512


class Marcher:
    """``NavMesh.distance_field(goal, max_distance)`` marched in steps (``geodesic.march_resume``):
    ``geodesic_to`` is ``NavMesh.geodesic(a, goal, limit)`` on a fresh march, and ``field`` the
    complete field as a ``DistanceField`` that marches on only as far as it is read. Every value
    is the eager field's, bit for bit (tests hold it to ``geodesic.fast_march``). ``release``
    hands the arrays back to the navmesh for the next march (only when nothing reads them)."""

    def __init__(self, navmesh: "NavMesh", goal, max_distance: float | None):
        g, self.node, seeds, vals = navmesh._goal_seeds(goal)
        self.navmesh, self.goal = navmesh, g
        self.max_distance = math.inf if max_distance is None else float(max_distance)
        self.front = -math.inf
        """every node the complete field fixes at or below this value is fixed"""
        self.complete = False
        self._ws = navmesh._march_space(len(seeds))
        G.march_seed(self._ws.T, self._ws.state, self._ws.fixed, self._ws.hk, self._ws.hv, self._ws.touched,
                     self._ws.meta, seeds, vals)

    def advance(self, limit: float, targets: np.ndarray | None = None) -> None:
        """March on until every node whose value is at most ``limit`` (capped at max_distance) is
        fixed, or, with ``targets`` (node ids), until they all are, whichever comes first."""
        if self._ws is None:
            raise NavmeshError(self.navmesh.scene_id, "this march was released")
        if self.complete:
            return
        ws, nm = self._ws, self.navmesh
        limit = min(float(limit), self.max_distance)
        if targets is not None:
            targets = np.unique(np.asarray(targets, np.int64))
            ws.is_target[targets] = True
            ws.meta[3] = len(targets)
        empty = G.march_resume(nm.nbr, ws.T, ws.P, ws.state, ws.fixed, ws.is_target, ws.hk, ws.hv, ws.touched,
                               ws.meta, nm.cell_size, limit, True)
        if targets is not None:
            ws.is_target[targets] = False
            ws.meta[3] = 0
        if ws.meta[2] < 0:  # paused at the limit, not at a target
            self.front = max(self.front, limit)
            self.complete = bool(empty) or self.front >= self.max_distance
        else:
            self.front = max(self.front, float(ws.P[ws.meta[2]]))

    def geodesic_to(self, a, limit: float | None = None) -> float:
        """``NavMesh.geodesic(a, goal, limit)``: marches until a's nodes are fixed (or past
        ``limit``); the first call on a fresh march only."""
        nm = self.navmesh
        a = nm._point(a, "a")
        na = nm._locate(a)
        if not nm._same_island(na, self.node):
            return math.inf
        self.advance(math.inf if limit is None else limit, targets=nm._quad(na))
        return float(G.field_value(self._ws.P, na, a[0], a[2], nm.x0, nm.z0, nm.cell_size, nm.nbr, nm.ix, nm.iz))

    def field(self) -> DistanceField:
        """The field to max_distance, marched on as it is read; it holds this march's arrays (do not
        ``release`` while it is in use)."""
        return DistanceField(self.navmesh, self.goal, self._ws.P, self.max_distance, marcher=self)

    def detach(self) -> None:
        """Drop the arrays (a field from ``field`` keeps its values); the march is unusable afterwards."""
        self._ws = None

    def release(self) -> None:
        """Reset the arrays and hand them back to the navmesh; the march is unusable afterwards."""
        ws, self._ws = self._ws, None
        if ws is not None:
            G.march_reset(ws.T, ws.P, ws.state, ws.fixed, ws.touched, ws.meta)
            self.navmesh._spaces.append(ws)


class NavMesh:
    """Walkable multi-level grid of one scene; build with ``NavMesh.build``."""

    def __init__(self, *, x0, z0, cell_size, nx, nz, ix, iz, h, nbr, island, clearance,
                 scene_id, build_seconds=0.0, roofs_removed=0):
        self.x0, self.z0, self.cell_size = float(x0), float(z0), float(cell_size)
        self.nx, self.nz = int(nx), int(nz)
        self.ix = np.ascontiguousarray(ix, np.int32)
        self.iz = np.ascontiguousarray(iz, np.int32)
        self.h = np.ascontiguousarray(h, np.float32)
        self.nbr = np.ascontiguousarray(nbr, np.int32)
        self.island = np.ascontiguousarray(island, np.int32)
        self.clearance_values = np.ascontiguousarray(clearance, np.float32)
        self.scene_id = scene_id
        self.build_seconds = build_seconds
        self.roofs_removed = int(roofs_removed)
        col = self.ix.astype(np.int64) * self.nz + self.iz
        if len(col) and np.any(np.diff(col) < 0):
            raise NavmeshError(scene_id, "navmesh nodes are not sorted by column")
        self.col_start = np.searchsorted(col, np.arange(self.nx * self.nz + 1)).astype(np.int64)
        self.island_cells = np.bincount(self.island, minlength=int(self.island.max(initial=-1)) + 1)
        self._trees: dict = {}
        self._island_nodes: dict[int, np.ndarray] = {}
        self._spaces: list[_MarchSpace] = []  # released march arrays, for the next Marcher

    # ------------------------------------------------------------ building

    @classmethod
    def build(cls, mesh: SceneMesh, cfg: SimConfig) -> "NavMesh":
        """Build the navmesh of ``mesh`` for the agent of ``cfg``; NavmeshError
        naming the scene when nothing is walkable."""
        t0 = time.perf_counter()
        name = mesh.id or mesh.source or "scene"
        if mesh.num_faces == 0:
            raise NavmeshError(name, "mesh has no faces, so no walkable floor")
        c = cfg.cell_size
        lo, hi = mesh.bounds.astype(np.float64)
        nx = max(1, int(math.ceil((hi[0] - lo[0]) / c)))
        nz = max(1, int(math.ceil((hi[2] - lo[2]) / c)))
        x0, z0 = lo[0], lo[2]
        y_top = hi[1] + 1.0
        tri = mesh.triangles.astype(np.float64)
        fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        ny = fn[:, 1] / np.maximum(np.linalg.norm(fn, axis=1), 1e-20)
        scene = _load_scene(mesh)

        import open3d as o3d

        I, J = np.meshgrid(np.arange(nx), np.arange(nz), indexing="ij")
        rays = np.zeros((nx * nz, 6), np.float32)
        rays[:, 0] = x0 + (I.ravel() + 0.5) * c
        rays[:, 1] = y_top
        rays[:, 2] = z0 + (J.ravel() + 0.5) * c
        rays[:, 4] = -1.0
        r = scene.list_intersections(o3d.core.Tensor(rays))
        splits = r["ray_splits"].numpy().astype(np.int64)
        t_hit = r["t_hit"].numpy().astype(np.float64)
        hit_ny = ny[r["primitive_ids"].numpy().astype(np.int64)]
        col, h, ceil, stacked = _columns(splits, t_hit, hit_ny, y_top, math.cos(cfg.max_slope), cfg.agent_height)
        if len(h) == 0:
            raise NavmeshError(name, "no up-facing surface with room for the agent: no walkable floor")
        col_start = np.searchsorted(col, np.arange(nx * nz + 1)).astype(np.int64)
        nbr = _link(col_start, h, ceil, nx, nz, cfg.max_climb, cfg.agent_height)
        ix = (col // nz).astype(np.int32)
        iz = (col % nz).astype(np.int32)
        _cut_blocked_links(scene, nbr, ix, iz, h, x0, z0, c, cfg)

        # erosion by the agent radius, per level along the graph
        dist = G.boundary_distance(nbr, ix, iz, c, cfg.agent_radius + c)
        keep = dist >= cfg.agent_radius + 0.5 * c - 1e-9
        nbr = _subset(keep, nbr)
        ix, iz, h, ceil, stacked = ix[keep], iz[keep], h[keep], ceil[keep], stacked[keep]
        if len(h) == 0:
            raise NavmeshError(name, f"no floor wider than the agent (radius {cfg.agent_radius} m): no walkable floor")

        island = G.components(nbr)
        roofs = _roof_islands(island, ~np.isfinite(ceil), stacked)
        keep = ~np.isin(island, roofs)
        nbr = _subset(keep, nbr)
        ix, iz, h, island = ix[keep], iz[keep], h[keep], island[keep]
        if len(h) == 0:
            raise NavmeshError(name, "the only walkable surfaces are roofs: no walkable floor")
        # renumber islands largest first
        _, island = np.unique(island, return_inverse=True)
        sizes = np.bincount(island)
        rank = np.empty_like(sizes)
        rank[np.argsort(-sizes, kind="stable")] = np.arange(len(sizes))
        island = rank[island].astype(np.int32)

        clearance = G.boundary_distance(nbr, ix, iz, c, np.inf)
        return cls(x0=x0, z0=z0, cell_size=c, nx=nx, nz=nz, ix=ix, iz=iz, h=h, nbr=nbr, island=island,
                   clearance=clearance, scene_id=name, build_seconds=time.perf_counter() - t0,
                   roofs_removed=len(roofs))

    # ------------------------------------------------------------ caching

    _ARRAYS = ("ix", "iz", "h", "nbr", "island", "clearance_values")

    def to_arrays(self) -> dict:
        """Everything needed to rebuild this navmesh without the mesh (for np.savez)."""
        d = {k: getattr(self, k) for k in self._ARRAYS}
        d["grid"] = np.array([self.x0, self.z0, self.cell_size, self.nx, self.nz], np.float64)
        d["scene_id"] = np.array(self.scene_id)
        return d

    @classmethod
    def from_arrays(cls, d) -> "NavMesh":
        x0, z0, c, nx, nz = (float(v) for v in d["grid"])
        return cls(x0=x0, z0=z0, cell_size=c, nx=int(nx), nz=int(nz), ix=d["ix"], iz=d["iz"], h=d["h"],
                   nbr=d["nbr"], island=d["island"], clearance=d["clearance_values"], scene_id=str(d["scene_id"]))

    # ------------------------------------------------------------ queries

    @property
    def num_nodes(self) -> int:
        return int(len(self.h))

    @property
    def cell_area(self) -> float:
        return self.cell_size ** 2

    @property
    def islands(self) -> list[float]:
        """Area of each island in m², island 0 the largest."""
        return [float(n) * self.cell_area for n in self.island_cells]

    @property
    def walkable_area(self) -> float:
        """Total walkable area in m²."""
        return self.num_nodes * self.cell_area

    def node_position(self, n) -> np.ndarray:
        """(3,) or (K, 3) cell-centre positions of node(s) n, feet on the floor."""
        n = np.asarray(n)
        return np.stack([self.x0 + (self.ix[n] + 0.5) * self.cell_size, self.h[n].astype(np.float64),
                         self.z0 + (self.iz[n] + 0.5) * self.cell_size], axis=-1)

    def _check_island(self, island: int) -> None:
        """NavmeshError unless ``island`` is an island id of this navmesh."""
        if not 0 <= island < len(self.island_cells):
            raise NavmeshError(self.scene_id, f"island {island} does not exist ({len(self.island_cells)} islands)")

    def _same_island(self, na: int, nb: int) -> bool:
        """Whether nodes na and nb (-1: off the mesh) are both on the navmesh and on one island."""
        return na >= 0 and nb >= 0 and bool(self.island[na] == self.island[nb])

    def island_nodes(self, island: int) -> np.ndarray:
        """(K,) the node indices of one island, ascending (cached: a random start per attempt reads them)."""
        if island not in self._island_nodes:
            self._check_island(island)
            self._island_nodes[island] = np.flatnonzero(self.island == island)
        return self._island_nodes[island]

    def island_points(self, island: int) -> np.ndarray:
        """(K, 3) cell-centre positions of the nodes of one island."""
        self._check_island(island)
        return self.node_position(np.flatnonzero(self.island == island))

    def _point(self, p, what: str) -> np.ndarray:
        p = np.asarray(p, dtype=np.float64)
        if p.shape != (3,) or not np.isfinite(p).all():
            raise NavmeshError(self.scene_id, f"{what} must be a finite (3,) point, got {p!r}")
        return p

    def _locate(self, p: np.ndarray) -> int:
        return int(G.locate(p[0], p[1], p[2], self.x0, self.z0, self.cell_size, self.nx, self.nz,
                            self.col_start, self.h, MAX_DY))

    def node_of(self, p) -> int:
        """Node index under point p (3,), -1 when off the navmesh."""
        return self._locate(self._point(p, "p"))

    def is_navigable(self, p) -> bool:
        """Whether p (3,) lies on a walkable cell within MAX_DY of its floor."""
        return self.node_of(p) >= 0

    def island_of(self, p) -> int:
        """Island id of p (3,), -1 when off the navmesh."""
        n = self.node_of(p)
        return int(self.island[n]) if n >= 0 else -1

    def clearance(self, p) -> float:
        """Distance from p (3,) to the edge of the eroded walkable area (m), 0 off the mesh."""
        n = self.node_of(p)
        return float(self.clearance_values[n]) if n >= 0 else 0.0

    def _tree(self, island):
        from scipy.spatial import cKDTree

        if island not in self._trees:
            idx = np.arange(self.num_nodes) if island is None else np.flatnonzero(self.island == island)
            self._trees[island] = (cKDTree(self.node_position(idx)), idx)
        return self._trees[island]

    def snap(self, p, island: int | None = None) -> np.ndarray:
        """Nearest walkable point to p (3,), optionally on one island; feet on the floor."""
        p = self._point(p, "p")
        if island is not None:
            self._check_island(island)
        n = self._locate(p)
        if n < 0 or (island is not None and self.island[n] != island):
            tree, idx = self._tree(island)
            n = int(idx[tree.query(p)[1]])
        c = self.cell_size
        lo = np.array([self.x0 + self.ix[n] * c, self.z0 + self.iz[n] * c])
        xz = np.clip(p[[0, 2]], lo + 1e-6 * c, lo + c * (1 - 1e-6))
        return np.array([xz[0], float(self.h[n]), xz[1]])

    def sample(self, rng: np.random.Generator, island: int | None = None) -> np.ndarray:
        """Uniform random walkable point (3,) (area-weighted), optionally on one island."""
        if island is None:
            n = int(rng.integers(self.num_nodes))
        else:
            idx = self.island_nodes(island)
            n = int(idx[rng.integers(len(idx))])
        u = rng.random(2)
        c = self.cell_size
        return np.array([self.x0 + (self.ix[n] + u[0]) * c, float(self.h[n]), self.z0 + (self.iz[n] + u[1]) * c])

    def distance_field(self, goal, max_distance: float | None = None, *, _targets=None) -> DistanceField:
        """Geodesic distances to ``goal`` (3,) by second-order fast marching,
        bounded to ``max_distance`` metres (None: the whole island)."""
        g, _, seeds, vals = self._goal_seeds(goal)
        lim = math.inf if max_distance is None else float(max_distance)
        targets = np.zeros(0, np.int64) if _targets is None else np.asarray(_targets, np.int64)
        T = G.fast_march(self.nbr, seeds, vals, self.cell_size, lim, targets, True)
        return DistanceField(self, g, T, lim)

    def _goal_seeds(self, goal):
        """A march's start at ``goal`` (3,): the point, its node, and the seed nodes and exact values
        of the disk around it (``geodesic.disk_seeds``); NavmeshError when it is off the mesh."""
        g = self._point(goal, "goal")
        n = self._locate(g)
        if n < 0:
            raise NavmeshError(self.scene_id, f"goal {g.round(3).tolist()} is not on the navmesh")
        c = self.cell_size
        seeds, vals = G.disk_seeds(self.nbr, self.ix, self.iz, self.x0, self.z0, c, n, g[0], g[2], _SEED_CELLS * c)
        return g, n, seeds, vals

    def marcher(self, goal, max_distance: float | None = None) -> Marcher:
        """``distance_field(goal, max_distance)`` as a march run in steps (see ``Marcher``)."""
        return Marcher(self, goal, max_distance)

    def _march_space(self, n_seeds: int) -> _MarchSpace:
        """A reset march space (a released one when there is one)."""
        if n_seeds > _SEED_CAP:
            raise NavmeshError(self.scene_id, f"{n_seeds} goal seeds, more than the {_SEED_CAP} a march holds")
        try:
            return self._spaces.pop()
        except IndexError:
            return _MarchSpace(self.num_nodes)

    def _quad(self, n: int) -> np.ndarray:
        """Node n and its linked neighbours (the nodes a bilinear lookup may use)."""
        out = {n}
        for m in self.nbr[n].tolist():
            if m >= 0:
                out.add(m)
                out.update(q for q in self.nbr[m].tolist() if q >= 0)
        return np.array(sorted(out), dtype=np.int64)  # what np.unique of the list gives

    def geodesic(self, a, b, max_distance: float | None = None) -> float:
        """Geodesic distance from a (3,) to b (3,): the field from b read at a, marched only until
        a is reached (or past ``max_distance``: inf); inf across islands or off the mesh. The same
        number as ``distance_field(b, ...).distance(a)`` for any bound that reaches a."""
        a, b = self._point(a, "a"), self._point(b, "b")
        na, nb = self._locate(a), self._locate(b)
        if not self._same_island(na, nb):
            return math.inf
        f = self.distance_field(b, max_distance, _targets=self._quad(na))
        return f.node_distance(na, a[0], a[2])

    def shortest_path(self, a, b) -> np.ndarray:
        """Shortest walkable polyline (K, 3) from a to b: steepest descent of
        the distance field, then string-pulled; empty (0, 3) across islands."""
        a, b = self._point(a, "a"), self._point(b, "b")
        na, nb = self._locate(a), self._locate(b)
        if not self._same_island(na, nb):
            return np.zeros((0, 3))
        f = self.distance_field(b, _targets=self._quad(na))
        c = self.cell_size
        chain = G.descend(f.values, na, self.nbr, _SEED_CELLS * c, 10 * self.num_nodes)
        pts = [a] + [self.node_position(int(n)) for n in chain[1:]] + [np.array([b[0], self.h[nb], b[2]])]
        nodes = [na] + [int(n) for n in chain[1:]] + [nb]
        # string pulling: from each kept point jump to the farthest point in straight view
        out, i = [pts[0]], 0
        while i < len(pts) - 1:
            j = len(pts) - 1
            while j > i + 1 and G.line_clear(nodes[i], pts[i][0], pts[i][2], pts[j][0], pts[j][2], self.x0,
                                             self.z0, c, self.nbr, self.ix, self.iz) != nodes[j]:
                j -= 1
            out.append(pts[j])
            i = j
        return np.array(out)

    def top_down_map(self, level_y: float | None = None) -> TopDownMap:
        """Island ids and floor heights per column; at each column the level
        nearest ``level_y`` (None: the lowest level)."""
        isl = np.full((self.nz, self.nx), -1, np.int32)
        hgt = np.full((self.nz, self.nx), np.nan, np.float32)
        order = np.arange(self.num_nodes)[::-1] if level_y is None else np.argsort(-np.abs(self.h - level_y))
        # later writes win: lowest level last, or the nearest level last
        isl[self.iz[order], self.ix[order]] = self.island[order]
        hgt[self.iz[order], self.ix[order]] = self.h[order]
        return TopDownMap(isl, hgt, (self.x0, self.z0), self.cell_size)


def _cut_blocked_links(scene, nbr, ix, iz, h, x0, z0, c, cfg: SimConfig) -> None:
    """Cut links (in place) whose straight segment between the two cell
    centres hits geometry between max_climb and agent_height above the floor."""
    import open3d as o3d

    for d, (dx, dz) in ((1, (1, 0)), (3, (0, 1))):
        a = np.flatnonzero(nbr[:, d] >= 0)
        if len(a) == 0:
            continue
        b = nbr[a, d]
        base = np.maximum(h[a], h[b]).astype(np.float64)
        lo_h = cfg.max_climb + 0.02
        hi_h = max(lo_h, cfg.agent_height - 0.02)
        blocked = np.zeros(len(a), bool)
        for off in (lo_h, 0.5 * (lo_h + hi_h), hi_h):
            rays = np.zeros((len(a), 6), np.float32)
            rays[:, 0] = x0 + (ix[a] + 0.5) * c
            rays[:, 1] = base + off
            rays[:, 2] = z0 + (iz[a] + 0.5) * c
            rays[:, 3], rays[:, 5] = dx, dz
            t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
            blocked |= t <= c
        nbr[a[blocked], d] = -1
        nbr[b[blocked], d ^ 1] = -1
