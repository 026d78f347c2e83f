"""Procedural furnished apartments, generator v1 (kept byte-identical; ``v2`` is the default).

Scenes named ``procedural:1:SEED`` in benchmark files, manifests and shipped
checkpoints' replays are these apartments; ``pixnav_data.sim.procgen.procedural`` maps
specs and ids to a generator version and is the only module that imports this one.
Do not change what this module builds.

``generate_apartment(seed)`` builds a deterministic multi-room apartment from
one integer seed: a rectangular footprint (10-16 m x 8-12 m) holding a living
room at the x = 0 end, a corridor along x with rooms on both sides, sometimes
an end room, 3 to 8 rooms in all, doorways 0.8-1.2 m wide, ceilings, and
furniture by room kind, all textured with procedural textures (UVs in metres).
``two_storey=True`` adds an upper storey over the whole footprint, reached by a
straight stair in the living room through a stairwell in the upper slab.

Plan frame: x in [0, W], z in [0, D] on wall centre lines; the ground floor
top is y = 0, the upper floor top y = ``UPPER_FLOOR_Y``. Walls are closed
boxes ``WALL`` thick, centred on their plan lines.

v1 stands alone: v2 and v3 share ``plan_parts``, which began as copies of this module's
helpers, and v1 keeps its own (and its own ``Room`` and ``Door``), so tuning a shared
piece for v2 cannot move a v1 apartment. Boxes, walls and the mesh builder come from
``primitives`` and the textures from ``textures``, the layer every version draws with: a
change there moves all versions' digests (``tests/test_procgen.py`` holds v1's).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

from pixnav_data.sim.mesh import SceneMesh
from pixnav_data.sim.procgen import textures as tx
from pixnav_data.sim.procgen.primitives import Box, Material, MeshBuilder, add_wall

__all__ = ["Apartment", "Door", "Room", "Stair", "build_apartment", "generate_apartment", "procedural_hash",
           "procedural_id"]

WALL = 0.10
"""wall thickness (m)"""
DOOR_WIDTH = (0.8, 1.2)
"""doorway width range (m)"""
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
HASH_VERSION = "pixnav-gen/0.1.0"
"""the generator string in v1's content hashes, frozen: the live GENERATOR_VERSION may move on,
v1 apartments (and the benchmark files and checkpoints that name them) may not"""


@dataclass
class Room:
    """One room (or the corridor) as a plan rectangle on wall centre lines."""

    name: str
    kind: str
    """living, corridor, bedroom, kitchen, office, bathroom, dining, hall"""
    x0: float
    z0: float
    x1: float
    z1: float
    level: int = 0

    def interior(self) -> tuple[float, float, float, float]:
        """(x0, z0, x1, z1) of the free floor inside the walls."""
        h = WALL / 2
        return self.x0 + h, self.z0 + h, self.x1 - h, self.z1 - h

    @property
    def area(self) -> float:
        x0, z0, x1, z1 = self.interior()
        return (x1 - x0) * (z1 - z0)


@dataclass
class Door:
    """A doorway: centre on its wall's centre line, opening width, and the wall's direction."""

    x: float
    z: float
    width: float
    height: float
    along: str
    """"x" for a wall running along x (constant z), "z" for one running along z"""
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
class Apartment:
    """Everything a generated apartment is made of; ``mesh`` is what the simulator uses."""

    seed: int
    two_storey: bool
    size: tuple[float, float]
    """footprint (W, D) in metres"""
    ceiling: list[float]
    """ceiling height of each storey above its floor (m)"""
    floor_y: list[float]
    """floor top of each storey (m)"""
    rooms: list[Room]
    doors: list[Door]
    boxes: list[Box]
    stair: Stair | None
    mesh: SceneMesh = field(repr=False, default=None)

    def rooms_on(self, level: int, corridor: bool = False) -> list[Room]:
        """Rooms of one storey (the corridor only if asked)."""
        return [r for r in self.rooms if r.level == level and (corridor or r.kind != "corridor")]


def generate_apartment(seed: int, two_storey: bool = False) -> SceneMesh:
    """The furnished apartment of ``seed`` as a SceneMesh (id ``procedural:1:SEED``)."""
    return build_apartment(seed, two_storey).mesh


def build_apartment(seed: int, two_storey: bool = False) -> Apartment:
    """Plan, furnish and mesh the apartment of ``seed``; same seed, same arrays, in any process."""
    seed = int(seed)
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    ss = np.random.SeedSequence([seed, 1 if two_storey else 0])
    s_layout, s_tex, s_furn, s_up = ss.spawn(4)
    rng = np.random.default_rng(s_layout)
    W = _q(rng.uniform(10.0, 16.0))
    D = _q(rng.uniform(8.0, 12.0))
    living_w = _q(rng.uniform(3.5, min(5.5, 0.4 * W)))
    mats = _Palette(np.random.default_rng(s_tex))
    b = MeshBuilder()

    if two_storey:
        ceilings = [LOWER_CEILING_TWO_STOREY, UPPER_CEILING]
        floors = [0.0, UPPER_FLOOR_Y]
    else:
        ceilings = [_q(rng.uniform(2.5, 2.8))]
        floors = [0.0]

    stair = None
    hole = None
    keepout: dict[int, list] = {0: [], 1: []}
    if two_storey:
        n = int(np.ceil(UPPER_FLOOR_Y / STAIR_MAX_RISE))
        run = (n - 1) * STAIR_TREAD
        z0 = _q(rng.uniform(1.0, D - WALL / 2 - run - 1.0))
        stair = Stair(x0=WALL / 2, x1=WALL / 2 + STAIR_WIDTH, z0=z0, rise=UPPER_FLOOR_Y / n, tread=STAIR_TREAD, steps=n)
        hole = (0.0, stair.z0, stair.x1, stair.z_top)
        keepout[0].append((0.0, stair.z0 - 1.0, stair.x1 + ITEM_GAP, stair.z_top + 0.1))
        keepout[1].append((0.0, stair.z0 - ITEM_GAP, stair.x1 + ITEM_GAP, stair.z_top + 1.0))

    rooms, doors = _plan_level(rng, W, D, living_w, level=0)
    if two_storey:
        up_rooms, up_doors = _plan_level(np.random.default_rng(s_up), W, D, living_w, level=1)
        up_rooms[0].kind, up_rooms[0].name = "hall", "hall-1"
        rooms += up_rooms
        doors += up_doors

    furn_rng = np.random.default_rng(s_furn)
    for level, (fy, ch) in enumerate(zip(floors, ceilings)):
        lv_rooms = [r for r in rooms if r.level == level]
        lv_doors = [d for d in doors if d.level == level]
        _build_shell(b, mats, W, D, lv_rooms, lv_doors, fy, ch, level, two_storey, hole)
        zones = keepout[level] + [_door_zone(d) for d in lv_doors]
        for room in lv_rooms:
            if room.kind != "corridor":
                _furnish(b, mats, furn_rng, room, fy, ch, zones)
    if stair is not None:
        _build_stair(b, mats, stair)

    apt = Apartment(seed=seed, two_storey=two_storey, size=(W, D), ceiling=ceilings, floor_y=floors,
                    rooms=rooms, doors=doors, boxes=b.boxes, stair=stair)
    apt.mesh = b.build(id=procedural_id(seed, two_storey), source=f"{HASH_VERSION} apartment seed {seed}",
                       content_hash=procedural_hash(seed, two_storey))
    return apt


def procedural_hash(seed: int, two_storey: bool = False) -> str:
    """Content hash of a v1 apartment: SHA-256 of the frozen ``HASH_VERSION`` and the seed."""
    key = f"{HASH_VERSION}|procedural|{int(seed)}" + ("|two-storey" if two_storey else "")
    return hashlib.sha256(key.encode()).hexdigest()


def procedural_id(seed: int, two_storey: bool = False) -> str:
    """Scene id of an apartment: ``procedural:1:SEED``, itself a spec that resolves to that one scene
    (the two-storey variant, which no spec names, gets ``:two-storey`` appended)."""
    return f"procedural:1:{int(seed)}" + (":two-storey" if two_storey else "")


def _q(v: float, step: float = 0.05) -> float:
    """Round a plan measure to 5 cm, so layouts are tidy and exact in float32."""
    return round(float(np.round(v / step) * step), 4)


# ---------------------------------------------------------------------------
# layout


def _plan_level(rng, W: float, D: float, living_w: float, level: int) -> tuple[list[Room], list[Door]]:
    """Rooms and doors of one storey: living/hall at x < living_w, corridor along x, rooms both sides."""
    cw = _q(rng.uniform(1.2, 1.6))
    zc0 = _q(rng.uniform(2.8, D - cw - 2.8))
    zc1 = zc0 + cw
    end_w = _q(rng.uniform(2.6, 4.0)) if rng.random() < 0.5 else 0.0
    if W - living_w - end_w < 2.6:
        end_w = 0.0
    xs, xe = living_w, W - end_w  # corridor span

    def door_w(limit=DOOR_WIDTH[1]):
        return _q(rng.uniform(DOOR_WIDTH[0], min(DOOR_WIDTH[1], limit)), 0.01)

    def door_h():
        return _q(rng.uniform(2.0, 2.1), 0.01)

    living = Room(f"{'living' if level == 0 else 'hall'}-{level}", "living", 0.0, 0.0, living_w, D, level)
    corridor = Room(f"corridor-{level}", "corridor", xs, zc0, xe, zc1, level)
    rooms = [living, corridor]
    doors = []
    cdw = door_w(cw - WALL - 0.2)
    doors.append(Door(xs, (zc0 + zc1) / 2, cdw, door_h(), "z", level, (living.name, corridor.name)))

    L = xe - xs
    k_min = max(1, int(np.ceil(L / 5.0)))
    k_max = max(k_min, int(np.floor(L / 2.6)))
    budget = 8 - 1 - (1 if end_w else 0)  # rooms left for the two strips
    kn = int(rng.integers(k_min, k_max + 1))
    ks = int(rng.integers(k_min, k_max + 1))
    while kn + ks > budget:
        if kn >= ks and kn > k_min:
            kn -= 1
        elif ks > k_min:
            ks -= 1
        else:
            break
    kinds = list(rng.permutation(["bedroom", "kitchen", "office", "bedroom", "bathroom", "dining", "bedroom"]))
    strips = [("n", 0.0, zc0, kn), ("s", zc1, D, ks)]
    for side, z0, z1, k in strips:
        base = min(2.6, L / k)  # rooms at least ~2.6 m wide, at most ~5 m
        widths = base + (L - base * k) * rng.dirichlet(np.ones(k))
        edges = [xs] + [_q(xs + c) for c in np.cumsum(widths)[:-1]] + [xe]
        prev = None
        for i in range(k):
            kind = kinds.pop() if kinds else "bedroom"
            room = Room(f"{kind}-{level}{side}{i}", kind, edges[i], z0, edges[i + 1], z1, level)
            if room.kind == "bathroom" and room.area > 12:  # a big room makes a poor bathroom
                room.kind, room.name = "bedroom", room.name.replace("bathroom", "bedroom")
            rooms.append(room)
            dw = door_w()
            lo, hi = room.x0 + WALL / 2 + 0.2 + dw / 2, room.x1 - WALL / 2 - 0.2 - dw / 2
            zw = z1 if side == "n" else z0
            doors.append(Door(_q(rng.uniform(lo, hi), 0.01), zw, dw, door_h(), "x", level, (room.name, corridor.name)))
            if prev is not None and rng.random() < 0.35:
                doors.append(_side_door(rng, room.x0, z0, z1, level, (prev.name, room.name), door_w(), door_h()))
            if i == 0 and rng.random() < 0.3:
                doors.append(_side_door(rng, room.x0, z0, z1, level, (living.name, room.name), door_w(), door_h()))
            prev = room
    if end_w:
        end = Room(f"end-{level}", str(rng.choice(["dining", "office", "bedroom"])), xe, 0.0, W, D, level)
        rooms.append(end)
        doors.append(Door(xe, (zc0 + zc1) / 2, door_w(cw - WALL - 0.2), door_h(), "z", level, (corridor.name, end.name)))
    return rooms, doors


def _side_door(rng, x: float, z0: float, z1: float, level: int, rooms, width: float, height: float) -> Door:
    """A door in the wall x = const between two rooms of a strip spanning z0..z1."""
    lo, hi = z0 + WALL / 2 + 0.3 + width / 2, z1 - WALL / 2 - 0.3 - width / 2
    return Door(x, _q(rng.uniform(lo, hi), 0.01), width, height, "z", level, rooms)


def _door_zone(d: Door) -> tuple[float, float, float, float]:
    """The plan rectangle kept free of furniture around a doorway (both sides of its wall)."""
    half = d.width / 2 + DOOR_SIDE_CLEAR
    if d.along == "x":
        return (d.x - half, d.z - DOOR_CLEAR, d.x + half, d.z + DOOR_CLEAR)
    return (d.x - DOOR_CLEAR, d.z - half, d.x + DOOR_CLEAR, d.z + half)


# ---------------------------------------------------------------------------
# shell: floors, walls, ceilings


def _minus(rect, hole):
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


def _build_shell(b: MeshBuilder, mats, W, D, rooms, doors, fy, ch, level, two_storey, hole) -> None:
    """Floor slabs per room, outer and inner walls with their doorways, and the ceiling/roof."""
    t, h = WALL, WALL / 2
    slab_hole = hole if level == 1 else None
    for room in rooms:
        floor = mats.floor_for(room)
        for x0, z0, x1, z1 in _minus((room.x0, room.z0, room.x1, room.z1), slab_hole):
            b.add_box((x0, fy - 0.1, z0), (x1, fy, z1), floor, "floor")
    ceiling_y = fy + ch
    for x0, z0, x1, z1 in _minus((-h, -h, W + h, D + h), hole if (two_storey and level == 0) else None):
        b.add_box((x0, ceiling_y, z0), (x1, ceiling_y + 0.1, z1), mats.ceiling, "ceiling")

    wall_mat = {r.name: mats.wall_for(r) for r in rooms}
    outer = mats.outer_wall
    by_line: dict = {}
    for d in doors:
        key = ("x", d.z) if d.along == "x" else ("z", d.x)
        by_line.setdefault(key, []).append(d)

    def wall(start, end, material):
        (x0, z0), (x1, z1) = start, end
        along = "x" if z0 == z1 else "z"
        c = z0 if along == "x" else x0
        a0 = min(x0, x1) if along == "x" else min(z0, z1)
        a1 = max(x0, x1) if along == "x" else max(z0, z1)
        ds = [d for d in by_line.get((along, c), []) if a0 < (d.x if along == "x" else d.z) < a1]
        openings = [((d.x if along == "x" else d.z) - a0, d.width, d.height) for d in ds]
        add_wall(b, start, end, y0=fy, height=ch, thickness=t, material=material, doors=openings)

    # outer walls: the z = const pair spans the corners, the x = const pair fits between them
    wall((-h, 0.0), (W + h, 0.0), outer)
    wall((-h, D), (W + h, D), outer)
    wall((0.0, h), (0.0, D - h), outer)
    wall((W, h), (W, D - h), outer)
    # inner walls: from centre line to centre line, so their ends hide inside the walls they meet
    living = rooms[0]
    corridor = rooms[1]
    wall((living.x1, 0.0), (living.x1, D), wall_mat[living.name])
    wall((corridor.x0, corridor.z0), (corridor.x1, corridor.z0), wall_mat[corridor.name])
    wall((corridor.x0, corridor.z1), (corridor.x1, corridor.z1), wall_mat[corridor.name])
    for room in rooms[2:]:
        if room.kind != "corridor" and room.x1 < W - 1e-6 and room.x1 != corridor.x1:
            wall((room.x1, room.z0), (room.x1, room.z1), wall_mat[room.name])
    if corridor.x1 < W - 1e-6:
        wall((corridor.x1, 0.0), (corridor.x1, D), wall_mat[corridor.name])


# ---------------------------------------------------------------------------
# stair


def _build_stair(b: MeshBuilder, mats, s: Stair) -> None:
    """Solid steps from the floor, and a balustrade round the stairwell on the upper floor."""
    for k in range(1, s.steps):
        b.add_box((s.x0, 0.0, s.z0 + (k - 1) * s.tread), (s.x1, k * s.rise, s.z0 + k * s.tread), mats.stair, "stair")
    y = UPPER_FLOOR_Y
    b.add_box((s.x1, y, s.z0 - 0.05), (s.x1 + 0.05, y + 1.0, s.z_top), mats.rail, "rail")
    b.add_box((s.x0, y, s.z0 - 0.05), (s.x1, y + 1.0, s.z0), mats.rail, "rail")


# ---------------------------------------------------------------------------
# materials


class _Palette:
    """The apartment's materials, drawn once from the texture stream (64x64 or 128x128 textures)."""

    def __init__(self, rng):
        self.rng = rng
        woods = [(0.62, 0.44, 0.28), (0.45, 0.30, 0.18), (0.78, 0.62, 0.42), (0.55, 0.38, 0.30)]
        self.floors_wood = [self._tex(tx.wood_planks(rng, self._jit(woods[i]), 128), 1.2) for i in range(3)]
        self.floors_tile = [self._tex(tx.tiles(rng, self._jit(c), size=128, n=2, checker=chk), _q(rng.uniform(0.6, 1.0)))
                            for c, chk in (((0.85, 0.84, 0.80), False), ((0.80, 0.78, 0.74), True),
                                           ((0.55, 0.62, 0.70), False))]
        self.floors_carpet = [self._tex(tx.carpet(rng, self._jit(c)), 0.5)
                              for c in ((0.55, 0.35, 0.35), (0.35, 0.45, 0.55), (0.60, 0.58, 0.50))]
        pastel = [(0.92, 0.88, 0.80), (0.80, 0.86, 0.90), (0.88, 0.82, 0.86), (0.84, 0.90, 0.80), (0.95, 0.93, 0.88)]
        self.walls = [self._tex(tx.plaster(rng, self._jit(c), 128), 1.5) for c in pastel]
        self.walls += [self._tex(tx.wallpaper_stripes(rng, self._jit(c), self._jit(np.array(c) * 0.85)), 1.0)
                       for c in pastel[:3]]
        self.outer_wall = self._tex(tx.plaster(rng, (0.90, 0.89, 0.85), 128), 2.0)
        self.ceiling = self._tex(tx.plaster(rng, (0.96, 0.96, 0.95)), 2.0)
        self.wood = [self._tex(tx.wood_planks(rng, self._jit(c), planks=8), 0.8) for c in woods]
        self.fabric = [self._tex(tx.fabric(rng, self._jit(c)), 0.4)
                       for c in ((0.30, 0.35, 0.55), (0.60, 0.25, 0.20), (0.35, 0.50, 0.35),
                                 (0.65, 0.60, 0.55), (0.25, 0.25, 0.28), (0.70, 0.55, 0.20))]
        self.painted = [self._tex(tx.plaster(rng, self._jit(c)), 0.8)
                        for c in ((0.95, 0.95, 0.93), (0.30, 0.35, 0.40), (0.75, 0.20, 0.20), (0.20, 0.45, 0.55))]
        self.counter = self._tex(tx.tiles(rng, (0.25, 0.25, 0.27), grout=(0.2, 0.2, 0.2), n=4), 0.6)
        self.bath_tile = self._tex(tx.tiles(rng, (0.92, 0.95, 0.97), n=4), 0.6)
        self.rugs = [self._tex(tx.carpet(rng, self._jit(c)), 0.4) for c in ((0.6, 0.2, 0.25), (0.2, 0.3, 0.5))]
        self.paintings = [tx.painting(rng) for _ in range(4)]
        self.binding = tx.fabric(rng, (0.9, 0.9, 0.9), threads=8)  # book covers: tinted per book
        self.stair = self.wood[1]
        self.rail = self.painted[1]
        self.metal = Material(color=(0.75, 0.76, 0.78))
        self.black = Material(color=(0.05, 0.05, 0.06))
        self.white = Material(color=(0.94, 0.94, 0.92))
        self.green = self._tex(tx.carpet(rng, (0.20, 0.45, 0.18)), 0.3)
        self.pot = Material(color=(0.55, 0.30, 0.20))
        self._room_floor: dict[str, Material] = {}
        self._room_wall: dict[str, Material] = {}

    def _jit(self, c) -> tuple[float, float, float]:
        return tuple(np.clip(np.asarray(c) * self.rng.uniform(0.9, 1.1, 3), 0, 1))

    @staticmethod
    def _tex(img, scale) -> Material:
        return Material(color=(1.0, 1.0, 1.0), texture=img, scale=scale)

    def pick(self, items):
        return items[int(self.rng.integers(len(items)))]

    def floor_for(self, room: Room) -> Material:
        if room.name not in self._room_floor:
            if room.kind in ("bathroom", "kitchen"):
                m = self.pick(self.floors_tile)
            elif room.kind in ("bedroom", "office"):
                m = self.pick(self.floors_carpet + self.floors_wood)
            else:
                m = self.pick(self.floors_wood + self.floors_tile[:1])
            self._room_floor[room.name] = m
        return self._room_floor[room.name]

    def wall_for(self, room: Room) -> Material:
        if room.name not in self._room_wall:
            self._room_wall[room.name] = self.bath_tile if room.kind == "bathroom" else self.pick(self.walls)
        return self._room_wall[room.name]

    def painting(self, w: float, h: float) -> Material:
        return Material(color=(1.0, 1.0, 1.0), texture=self.pick(self.paintings), scale=(w, h), anchored=True)


# ---------------------------------------------------------------------------
# furniture


@dataclass
class _Item:
    """A furniture piece in its local frame: u along its wall [0, w], v out from the wall [0, d], y up."""

    kind: str
    w: float
    d: float
    parts: list  # (u0, y0, v0, u1, y1, v1, material)
    place: str = "wall"
    """"wall": back against a wall; "center": free-standing, ITEM_GAP + 0.1 from every wall"""


def _item_library(kind: str, rng, m: _Palette) -> list[_Item]:
    """The pieces a room of this kind asks for, largest first (placement is greedy)."""
    items: list[_Item] = []
    if kind == "bedroom":
        items += [_bed(rng, m), _wardrobe(rng, m), _nightstand(m), _shelf(rng, m)]
        if rng.random() < 0.5:
            items.append(_plant(m))
    elif kind == "living":
        items += [_sofa(rng, m), _tv_stand(rng, m), _shelf(rng, m), _coffee_table(rng, m), _armchair(rng, m),
                  _plant(m)]
    elif kind == "hall":
        items += [_shelf(rng, m), _armchair(rng, m), _plant(m)]
    elif kind == "kitchen":
        items += [_counter(rng, m), _fridge(m), _dining_table(rng, m, chairs_per_side=1)]
    elif kind == "dining":
        items += [_dining_table(rng, m, chairs_per_side=2), _cabinet(rng, m), _shelf(rng, m), _plant(m)]
    elif kind == "office":
        items += [_desk(rng, m), _shelf(rng, m), _cabinet(rng, m), _armchair(rng, m)]
    elif kind == "bathroom":
        items += [_bathtub(rng, m), _sink(m), _toilet(m)]
    return items


def _bed(rng, m):
    w, d = _q(rng.uniform(1.4, 1.8)), _q(rng.uniform(1.95, 2.1))
    frame, cover = m.pick(m.wood), m.pick(m.fabric)
    return _Item("bed", w, d, [
        (0, 0, 0, w, 1.0, 0.08, frame),
        (0, 0, 0.08, w, 0.35, d, frame),
        (0.03, 0.35, 0.1, w - 0.03, 0.55, d - 0.03, m.white),
        (0.03, 0.55, 0.7, w - 0.03, 0.6, d - 0.02, cover),
        (0.1, 0.55, 0.12, w / 2 - 0.05, 0.68, 0.5, m.pick(m.fabric)),
        (w / 2 + 0.05, 0.55, 0.12, w - 0.1, 0.68, 0.5, m.pick(m.fabric)),
    ])


def _wardrobe(rng, m):
    w, h = _q(rng.uniform(1.0, 1.6)), _q(rng.uniform(1.9, 2.1))
    body = m.pick(m.wood + m.painted)
    return _Item("wardrobe", w, 0.6, [
        (0, 0, 0, w, h, 0.58, body),
        (w / 2 - 0.01, 0.05, 0.58, w / 2 + 0.01, h - 0.05, 0.6, m.black),
        (w / 2 - 0.08, 0.9, 0.58, w / 2 - 0.05, 1.2, 0.62, m.metal),
        (w / 2 + 0.05, 0.9, 0.58, w / 2 + 0.08, 1.2, 0.62, m.metal),
    ])


def _cabinet(rng, m):
    w, h = _q(rng.uniform(0.8, 1.4)), _q(rng.uniform(0.8, 1.1))
    body = m.pick(m.wood + m.painted)
    return _Item("cabinet", w, 0.45, [
        (0, 0, 0, w, h, 0.43, body),
        (0.05, h / 2 - 0.01, 0.43, w - 0.05, h / 2 + 0.01, 0.45, m.black),
        (w / 2 - 0.1, h * 0.75, 0.43, w / 2 + 0.1, h * 0.75 + 0.03, 0.47, m.metal),
    ])


def _nightstand(m):
    body = m.pick(m.wood)
    return _Item("nightstand", 0.45, 0.4, [(0, 0, 0, 0.45, 0.5, 0.4, body), (0.1, 0.35, 0.4, 0.35, 0.38, 0.42, m.metal)])


def _shelf(rng, m):
    w, h = _q(rng.uniform(0.8, 1.2)), _q(rng.uniform(1.6, 2.0))
    d, wood = 0.35, m.pick(m.wood)
    parts = [(0, 0, 0, 0.03, h, d, wood), (w - 0.03, 0, 0, w, h, d, wood), (0, 0, 0, w, h, 0.02, wood)]
    boards = int(rng.integers(4, 6))
    for i in range(boards + 1):
        y = i * (h - 0.03) / boards
        parts.append((0.03, y, 0.02, w - 0.03, y + 0.03, d, wood))
        if i == boards:
            break
        u0 = 0.05
        while u0 < w - 0.12 and rng.random() < 0.9:  # books
            bw, bh = rng.uniform(0.03, 0.07), rng.uniform(0.15, min(0.3, (h - 0.03) / boards - 0.05))
            parts.append((u0, y + 0.03, 0.05, u0 + bw, y + 0.03 + bh, d - 0.04,
                          Material(color=tuple(rng.uniform(0.1, 0.9, 3)), texture=m.binding, scale=0.3)))
            u0 += bw + 0.005
    return _Item("shelf", w, d, parts)


def _sofa(rng, m):
    w, d = _q(rng.uniform(1.8, 2.4)), _q(rng.uniform(0.85, 0.95))
    cloth = m.pick(m.fabric)
    n = 3 if w > 2.1 else 2
    parts = [(0, 0, 0, w, 0.42, d, cloth), (0, 0.42, 0, w, 0.85, 0.2, cloth),
             (0, 0.42, 0.2, 0.18, 0.62, d, cloth), (w - 0.18, 0.42, 0.2, w, 0.62, d, cloth)]
    cw = (w - 0.36) / n
    cushion = m.pick(m.fabric)
    for i in range(n):
        parts.append((0.18 + i * cw + 0.01, 0.42, 0.2, 0.18 + (i + 1) * cw - 0.01, 0.5, d - 0.02, cushion))
    return _Item("sofa", w, d, parts)


def _armchair(rng, m):
    cloth = m.pick(m.fabric)
    return _Item("armchair", 0.8, 0.8, [(0, 0, 0, 0.8, 0.42, 0.8, cloth), (0, 0.42, 0, 0.8, 0.85, 0.18, cloth),
                                        (0, 0.42, 0.18, 0.14, 0.6, 0.8, cloth), (0.66, 0.42, 0.18, 0.8, 0.6, 0.8, cloth)])


def _tv_stand(rng, m):
    w = _q(rng.uniform(1.2, 1.8))
    tw = _q(w * 0.8)
    th = rng.uniform(0.5, 0.7)
    return _Item("tv", w, 0.45, [(0, 0, 0, w, 0.5, 0.45, m.pick(m.wood + m.painted)),
                                 ((w - tw) / 2, 0.55, 0.15, (w + tw) / 2, 0.55 + th, 0.2, m.black),
                                 (w / 2 - 0.1, 0.5, 0.1, w / 2 + 0.1, 0.55, 0.3, m.black)])


def _coffee_table(rng, m):
    w, d = _q(rng.uniform(0.9, 1.2)), _q(rng.uniform(0.5, 0.7))
    return _Item("coffee_table", w, d, _table_parts(w, d, 0.42, m.pick(m.wood)), place="center")


def _table_parts(w, d, h, mat, leg=0.05):
    parts = [(0, h - 0.04, 0, w, h, d, mat)]
    for u0 in (0.02, w - 0.02 - leg):
        for v0 in (0.02, d - 0.02 - leg):
            parts.append((u0, 0, v0, u0 + leg, h - 0.04, v0 + leg, mat))
    return parts


def _chair(u0, v0, facing_v: int, mat, seat_mat):
    """A chair with its seat at (u0..u0+0.44, v0..v0+0.44); back on the side away from the table."""
    parts = [(u0, 0.42, v0, u0 + 0.44, 0.46, v0 + 0.44, seat_mat)]
    for du in (0.0, 0.40):
        for dv in (0.0, 0.40):
            parts.append((u0 + du, 0, v0 + dv, u0 + du + 0.04, 0.42, v0 + dv + 0.04, mat))
    bv = (v0 + 0.40, v0 + 0.44) if facing_v < 0 else (v0, v0 + 0.04)
    parts.append((u0, 0.46, bv[0], u0 + 0.44, 0.9, bv[1], mat))
    return parts


def _dining_table(rng, m, chairs_per_side: int):
    tw, td = _q(rng.uniform(1.2, 1.8)), _q(rng.uniform(0.8, 1.0))
    wood, seat = m.pick(m.wood), m.pick(m.fabric)
    margin = 0.5  # chairs stand half out from under the table
    w, d = tw, td + 2 * margin
    parts = [(a, y0, b + margin, c, y1, e + margin, mt) for a, y0, b, c, y1, e, mt in _table_parts(tw, td, 0.75, wood)]
    slots = [tw / 2 - 0.22] if chairs_per_side == 1 else [tw / 4 - 0.22, 3 * tw / 4 - 0.22]
    for u0 in slots:
        parts += _chair(u0, 0.0, +1, wood, seat)
        parts += _chair(u0, d - 0.44, -1, wood, seat)
    return _Item("dining_table", w, d, parts, place="center")


def _desk(rng, m):
    w, dd = _q(rng.uniform(1.2, 1.6)), _q(rng.uniform(0.6, 0.7))
    wood = m.pick(m.wood + m.painted)
    parts = _table_parts(w, dd, 0.75, wood)
    parts += [(w / 2 - 0.3, 0.75, 0.05, w / 2 + 0.3, 1.1, 0.08, m.black)]  # monitor
    parts += _chair(w / 2 - 0.22, dd + 0.05, -1, m.black, m.pick(m.fabric))
    return _Item("desk", w, dd + 0.5, parts)


def _counter(rng, m):
    w = _q(rng.uniform(1.8, 3.0))
    body = m.pick(m.painted + m.wood)
    parts = [(0, 0, 0, w, 0.88, 0.6, body), (0, 0.88, 0, w, 0.92, 0.62, m.counter),
             (0, 1.45, 0, w, 2.1, 0.35, body)]
    n = max(2, int(w / 0.6))
    for i in range(1, n):
        parts.append((i * w / n - 0.005, 0.05, 0.6, i * w / n + 0.005, 0.85, 0.61, m.black))
    sink_u = rng.uniform(0.2, w - 0.8)
    parts.append((sink_u, 0.92, 0.1, sink_u + 0.6, 0.93, 0.5, m.metal))
    return _Item("counter", w, 0.62, parts)


def _fridge(m):
    return _Item("fridge", 0.7, 0.7, [(0, 0, 0, 0.7, 1.8, 0.68, m.white), (0.6, 0.9, 0.68, 0.63, 1.5, 0.7, m.metal),
                                      (0.02, 1.2, 0.68, 0.68, 1.21, 0.69, m.black)])


def _bathtub(rng, m):
    w = _q(rng.uniform(1.5, 1.7))
    return _Item("bathtub", w, 0.75, [(0, 0, 0, w, 0.55, 0.75, m.white), (0.08, 0.55, 0.08, w - 0.08, 0.56, 0.67, m.metal)])


def _sink(m):
    return _Item("sink", 0.6, 0.45, [(0, 0, 0, 0.6, 0.85, 0.45, m.white), (0.1, 0.85, 0.1, 0.5, 0.86, 0.4, m.metal),
                                     (0.05, 1.2, 0, 0.55, 1.8, 0.02, m.metal)])


def _toilet(m):
    return _Item("toilet", 0.4, 0.65, [(0, 0, 0, 0.4, 0.8, 0.18, m.white), (0.03, 0, 0.18, 0.37, 0.42, 0.65, m.white)])


def _plant(m):
    return _Item("plant", 0.4, 0.4, [(0.05, 0, 0.05, 0.35, 0.35, 0.35, m.pot), (0, 0.35, 0, 0.4, 1.2, 0.4, m.green)])


def _rect_gap(a, b) -> float:
    """Chebyshev-free gap between two plan rectangles: max of the axis gaps (0 or less when they overlap)."""
    gx = max(a[0] - b[2], b[0] - a[2])
    gz = max(a[1] - b[3], b[1] - a[3])
    return max(gx, gz)


def _furnish(b: MeshBuilder, m: _Palette, rng, room: Room, fy: float, ch: float, zones) -> None:
    """Place the room's pieces greedily, keeping doorways, the stair and ITEM_GAP passages free."""
    ix0, iz0, ix1, iz1 = room.interior()
    placed: list[tuple] = []
    for item in _item_library(room.kind, rng, m):
        for _ in range(40):
            rect, rot = _try_place(rng, item, (ix0, iz0, ix1, iz1))
            if rect is None:
                continue
            if any(_rect_gap(rect, z) < 0.0 for z in zones):
                continue
            if any(_rect_gap(rect, p) < ITEM_GAP for p in placed):
                continue
            placed.append(rect)
            _emit(b, item, rect, rot, fy)
            break
    if room.kind in ("living", "bedroom", "hall") and room.area > 9:  # a rug: walkable, only 1 cm high
        rw, rd = min(2.2, (ix1 - ix0) * 0.5), min(1.6, (iz1 - iz0) * 0.4)
        cx, cz = (ix0 + ix1) / 2, (iz0 + iz1) / 2
        b.add_box((cx - rw / 2, fy, cz - rd / 2), (cx + rw / 2, fy + 0.01, cz + rd / 2), m.pick(m.rugs), "rug")
    for _ in range(int(rng.integers(1, 3))):  # wall art, above head height of the agent
        _hang_art(b, m, rng, room, fy, ch)


def _try_place(rng, item: _Item, interior):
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


def _emit(b: MeshBuilder, item: _Item, rect, rot: int, fy: float) -> None:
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


def _hang_art(b: MeshBuilder, m: _Palette, rng, room: Room, fy: float, ch: float) -> None:
    """A framed picture on a random interior wall, its bottom at 1.3 m or higher."""
    ix0, iz0, ix1, iz1 = room.interior()
    w, h = _q(rng.uniform(0.4, 0.9)), _q(rng.uniform(0.4, 0.7))
    y0 = fy + rng.uniform(1.3, max(1.31, ch - h - 0.3))
    side = int(rng.integers(4))
    mat = m.painting(w, h)
    if side in (0, 2):
        if ix1 - ix0 < w + 0.4:
            return
        x = rng.uniform(ix0 + 0.2, ix1 - 0.2 - w)
        z = iz0 if side == 0 else iz1 - 0.02
        b.add_box((x, y0, z), (x + w, y0 + h, z + 0.02), mat, "art")
    else:
        if iz1 - iz0 < w + 0.4:
            return
        z = rng.uniform(iz0 + 0.2, iz1 - 0.2 - w)
        x = ix0 if side == 3 else ix1 - 0.02
        mat = Material(color=mat.color, texture=mat.texture, scale=(w, h), anchored=True)
        b.add_box((x, y0, z), (x + 0.02, y0 + h, z + w), mat, "art")
