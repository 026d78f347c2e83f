"""Habitat's snap of an arbitrary point to the navmesh, on our grid navmesh: the nearest
navigable point that ``PathFinder::findPath`` and ``snapPoint`` use for a goal anywhere.

habitat-sim (``esp/nav/PathFinder.cpp``, ``projectToPoly``) asks Detour's
``findNearestPoly`` with half-extents ``polyPickExt = {2, 4, 2}``: every polygon whose box
overlaps [x +- 2] x [y +- 4] x [z +- 2] is a candidate, on any island. Of these, Detour keeps
the one whose closest point is nearest: for a point directly above (or below) a polygon, the
vertical gap less the agent's max climb (0 when within it), squared; otherwise the squared
3-D distance to the polygon's closest point. No candidate: the snap fails (the geodesic is
infinite and the follower errors).

On our navmesh a walkable cell (``cell_size`` square at its floor height) stands for a
polygon: a cell is a candidate when its square overlaps the box horizontally and its floor
lies within the vertical half-extent. Ties go to the first cell in node order (Detour's
polygon order is its own; ties need two cells at exactly the same distance).
"""

from __future__ import annotations

import math

import numpy as np

from .navmesh import NavMesh

#: ``polyPickExt`` of habitat-sim's ``projectToPoly``: half-extents (x, y, z) of the search box, metres
HABITAT_HALF_EXTENTS = (2.0, 4.0, 2.0)


def habitat_snap(navmesh: NavMesh, point, max_climb: float,
                 half_extents: tuple[float, float, float] = HABITAT_HALF_EXTENTS) -> tuple[np.ndarray, int] | None:
    """Detour's ``findNearestPoly`` on our cells: (the nearest navigable point (3,), its node), or
    None when no walkable cell lies in the search box around ``point`` (3,). The point is the
    cell's closest point to ``point``: its x, z clamped into the cell's square, y the cell's floor.
    ``max_climb``: the navmesh's walkable climb (``SimConfig.max_climb``), Detour's allowance for a
    point above a polygon."""
    p = np.asarray(point, dtype=np.float64)
    ex, ey, ez = (float(v) for v in half_extents)
    c = navmesh.cell_size
    nodes = _box_nodes(navmesh, p, ex, ez)
    if len(nodes) == 0:
        return None
    h = navmesh.h[nodes].astype(np.float64)
    nodes, h = nodes[np.abs(h - p[1]) <= ey], h[np.abs(h - p[1]) <= ey]
    if len(nodes) == 0:
        return None
    lo_x = navmesh.x0 + navmesh.ix[nodes] * c  # (K,) each cell's square [lo, lo + c]
    lo_z = navmesh.z0 + navmesh.iz[nodes] * c
    over = (lo_x <= p[0]) & (p[0] <= lo_x + c) & (lo_z <= p[2]) & (p[2] <= lo_z + c)  # above or below the square
    eps = 1e-6 * c  # strictly inside the square, so the point locates to this cell (as NavMesh.snap)
    qx = np.clip(p[0], lo_x + eps, lo_x + c - eps)
    qz = np.clip(p[2], lo_z + eps, lo_z + c - eps)
    gap = np.maximum(np.abs(p[1] - h) - max_climb, 0.0)
    d = np.where(over, gap ** 2, (qx - p[0]) ** 2 + (h - p[1]) ** 2 + (qz - p[2]) ** 2)  # (K,)
    k = int(np.argmin(d))
    return np.array([qx[k], h[k], qz[k]]), int(nodes[k])


def _box_nodes(navmesh: NavMesh, p: np.ndarray, ex: float, ez: float) -> np.ndarray:
    """(K,) the nodes whose cell square overlaps [x - ex, x + ex] x [z - ez, z + ez], ascending."""
    c = navmesh.cell_size
    ix0 = max(math.floor((p[0] - ex - navmesh.x0) / c), 0)
    ix1 = min(math.floor((p[0] + ex - navmesh.x0) / c), navmesh.nx - 1)
    iz0 = max(math.floor((p[2] - ez - navmesh.z0) / c), 0)
    iz1 = min(math.floor((p[2] + ez - navmesh.z0) / c), navmesh.nz - 1)
    if ix0 > ix1 or iz0 > iz1:
        return np.zeros(0, np.int64)
    cs = navmesh.col_start
    parts = [np.arange(cs[ix * navmesh.nz + iz0], cs[ix * navmesh.nz + iz1 + 1]) for ix in range(ix0, ix1 + 1)]
    return np.concatenate(parts).astype(np.int64)
