"""Where a goal may lie (DESIGN §4 step 3): PixNav's height band around the start's floor, the
camera's eye, and the snap of surface points to the navmesh. Shared by the full-view draw
(``episodes``) and the lazy one (``lazy_draw``), which must agree to the bit."""

from __future__ import annotations

import numpy as np

from .sim.config import SimConfig

#: PixNav's candidate rule: goal surface between floor - 0.2 m and floor + 1.0 m ...
GOAL_BELOW_FLOOR = 0.2
GOAL_ABOVE_FLOOR = 1.0
#: ... with a navigable point within this horizontal distance
GOAL_SNAP_RADIUS = 1.0


def eye_of(position: np.ndarray, cfg: SimConfig) -> np.ndarray:
    """Camera position of an agent standing at ``position`` (feet)."""
    return np.asarray(position, dtype=np.float64) + np.array([0.0, cfg.camera_height, 0.0])


def snap_goals(ctx, island: int, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Navigable goals (K, 3) of surface points (K, 3) on ``island`` and which are candidates (K,):
    the nearest walkable cell in 3-D (never a floor above or below), within GOAL_SNAP_RADIUS
    horizontally. ``ctx`` is an ``episodes.SceneContext`` (its ``island_tree``)."""
    tree, cells = ctx.island_tree(island)
    _, near = tree.query(pts)
    nav = cells[near]
    return nav, np.hypot(nav[:, 0] - pts[:, 0], nav[:, 2] - pts[:, 2]) <= GOAL_SNAP_RADIUS
