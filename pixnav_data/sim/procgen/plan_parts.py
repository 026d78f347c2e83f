"""The plan pieces generators v2 and v3 share: measures, rooms, openings, the stair, and
furniture items with their placement rules.

Plan frame: x in [0, W], z in [0, D] on wall centre lines, the ground floor top is
y = 0, the upper floor top ``UPPER_FLOOR_Y``. The code here began as v1's (``v1``) and
still builds what v1 builds, but v1 does not import it: v1 is frozen and keeps its own
copies (its own ``Room`` and ``Door``, too, which differ from these), so tuning a piece
here for v2 or v3 cannot move v1's apartments. Change anything here and v2's and v3's
digests move with it (``tests/test_procgen_v2.py``, ``tests/test_procgen_v3.py``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pixnav_data.sim.procgen.primitives import MeshBuilder
from pixnav_data.sim.procgen.room_kinds import RoomKind

WALL = 0.10
"""wall thickness (m)"""
DOOR_CLEAR = 0.8
"""furniture keeps this far from a doorway, on both sides of its wall (m)"""
DOOR_SIDE_CLEAR = 0.3
"""... and this far beyond each side of the opening along the wall (m)"""
ITEM_GAP = 0.6
"""least gap between two furniture items, or an item and a wall it does not touch (m):
above the agent's 0.36 m diameter plus grid slack, so furniture never splits a room"""
UPPER_FLOOR_Y = 2.8
"""top of the upper storey's floor slab (m)"""
LOWER_CEILING_TWO_STOREY = 2.6
"""ceiling height of the ground floor under the upper slab (m)"""
UPPER_CEILING = 2.5
"""ceiling height of the upper storey (m)"""
STAIR_WIDTH = 1.0
STAIR_TREAD = 0.28
STAIR_MAX_RISE = 0.17


def snap(v: float, step: float = 0.05) -> float:
    """Round a plan measure to 5 cm (or ``step``), so layouts are tidy and exact in float32."""
    return round(float(np.round(v / step) * step), 4)


@dataclass
class Room:
    """One plan rectangle on wall centre lines; rooms of one ``group`` are one open-plan space."""

    name: str
    kind: RoomKind
    x0: float
    z0: float
    x1: float
    z1: float
    level: int = 0
    group: int = -1
    ceiling: float = 2.6

    def interior(self):
        h = WALL / 2
        return self.x0 + h, self.z0 + h, self.x1 - h, self.z1 - h

    @property
    def area(self) -> float:
        x0, z0, x1, z1 = self.interior()
        return (x1 - x0) * (z1 - z0)


@dataclass
class Door:
    """An opening on a wall centre line: "door", "wide" (no leaf, up to 3 m) or "open" (no wall at all)."""

    x: float
    z: float
    width: float
    height: float
    along: str
    kind: str = "door"
    level: int = 0
    rooms: tuple[str, str] = ("", "")


@dataclass
class Stair:
    """A straight stair up +z against the x = 0 wall; steps k = 1..n-1 are boxes, the top is the slab."""

    x0: float
    x1: float
    z0: float
    rise: float
    tread: float
    steps: int
    """number of risers (the last one climbs onto the upper slab)"""

    @property
    def z_top(self) -> float:
        return self.z0 + (self.steps - 1) * self.tread


@dataclass
class Item:
    """A furniture piece in its local frame: u along its wall [0, w], v out from the wall [0, d], y up."""

    kind: str
    w: float
    d: float
    parts: list  # (u0, y0, v0, u1, y1, v1, material)
    place: str = "wall"
    """"wall": back against a wall; "center": free-standing, ITEM_GAP + 0.1 from every wall"""


def rect_minus(rect, hole):
    """Rectangle ``rect`` minus ``hole`` (both (x0, z0, x1, z1)) as up to four rectangles."""
    x0, z0, x1, z1 = rect
    if hole is None:
        return [rect]
    hx0, hz0, hx1, hz1 = hole
    if hx0 >= x1 or hx1 <= x0 or hz0 >= z1 or hz1 <= z0:
        return [rect]
    out = [(x0, z0, x1, max(z0, hz0)), (x0, min(z1, hz1), x1, z1),
           (x0, max(z0, hz0), max(x0, hx0), min(z1, hz1)), (min(x1, hx1), max(z0, hz0), x1, min(z1, hz1))]
    return [r for r in out if r[2] - r[0] > 1e-6 and r[3] - r[1] > 1e-6]


def rect_gap(a, b) -> float:
    """Chebyshev-free gap between two plan rectangles: max of the axis gaps (0 or less when they overlap)."""
    gx = max(a[0] - b[2], b[0] - a[2])
    gz = max(a[1] - b[3], b[1] - a[3])
    return max(gx, gz)


def try_place(rng, item: Item, interior):
    """A candidate plan rectangle and rotation (0: back to -z wall, 1: +x, 2: +z, 3: -x), or (None, 0)."""
    ix0, iz0, ix1, iz1 = interior
    gap = 0.02
    if item.place == "center":
        rot = int(rng.integers(2))  # 0, or 1: a quarter turn
        w, d = (item.w, item.d) if rot == 0 else (item.d, item.w)
        m = ITEM_GAP + 0.1
        if ix1 - ix0 - 2 * m < w + 1e-6 or iz1 - iz0 - 2 * m < d + 1e-6:
            return None, 0
        x0 = rng.uniform(ix0 + m, ix1 - m - w)
        z0 = rng.uniform(iz0 + m, iz1 - m - d)
        return (x0, z0, x0 + w, z0 + d), rot
    rot = int(rng.integers(4))
    w, d = (item.w, item.d) if rot in (0, 2) else (item.d, item.w)
    if ix1 - ix0 < w + 2 * gap + 1e-6 or iz1 - iz0 < d + 2 * gap + 1e-6:
        return None, 0
    if rot in (0, 2):
        x0 = rng.uniform(ix0 + gap, ix1 - gap - w)
        z0 = iz0 + gap if rot == 0 else iz1 - gap - d
    else:
        z0 = rng.uniform(iz0 + gap, iz1 - gap - d)
        x0 = ix1 - gap - w if rot == 1 else ix0 + gap
    rect = [x0, z0, x0 + w, z0 + d]
    # walls it does not lean on: snap into the corner when close, else keep a passable gap
    for lo_i, hi_i, lo_w, hi_w in ((0, 2, ix0, ix1), (1, 3, iz0, iz1)):
        g_lo, g_hi = rect[lo_i] - lo_w, hi_w - rect[hi_i]
        if gap + 1e-9 < g_lo < ITEM_GAP:
            shift = g_lo - gap
            rect[lo_i] -= shift
            rect[hi_i] -= shift
        elif gap + 1e-9 < g_hi < ITEM_GAP:
            shift = g_hi - gap
            rect[lo_i] += shift
            rect[hi_i] += shift
        g_lo, g_hi = rect[lo_i] - lo_w, hi_w - rect[hi_i]
        for g in (g_lo, g_hi):
            if gap + 1e-9 < g < ITEM_GAP:
                return None, 0
    return tuple(rect), rot


def emit_item(b: MeshBuilder, item: Item, rect, rot: int, fy: float) -> None:
    """Turn the item's local parts into world boxes inside ``rect`` (rot: which wall its back is on)."""
    x0, z0, x1, z1 = rect
    for u0, y0, v0, u1, y1, v1, mat in item.parts:
        if rot == 0:  # back on the -z wall: u -> +x, v -> +z
            bx, bz = (x0 + u0, x0 + u1), (z0 + v0, z0 + v1)
        elif rot == 2:  # back on the +z wall: u -> -x, v -> -z
            bx, bz = (x1 - u1, x1 - u0), (z1 - v1, z1 - v0)
        elif rot == 1:  # back on the +x wall: u -> +z, v -> -x
            bx, bz = (x1 - v1, x1 - v0), (z0 + u0, z0 + u1)
        else:  # back on the -x wall: u -> -z, v -> +x
            bx, bz = (x0 + v0, x0 + v1), (z1 - u1, z1 - u0)
        b.add_box((bx[0], fy + y0, bz[0]), (bx[1], fy + y1, bz[1]), mat, f"furniture:{item.kind}")
