"""Procedural furnished apartments, generator v2 (the default of ``procedural:N[:SEED]``).

``build_apartment(seed)`` draws an archetype (studio, flat, large flat, small
office), a room count it must reach (2-12) and a footprint (30-400 m²), then
partitions the footprint: a corridor strip with rooms on both sides and a head
room (and sometimes an end room), or a guillotine split; rooms are split
further until the count is reached. Rooms are joined along a random spanning
tree of their adjacency (plus a few extra links) by doorways, wide openings or
no wall at all (open plan: two rectangles sharing part of a side make an
L-shaped space). Walls are two half-thickness boxes, one per side, so each
room's face has its own material; every surface draws its own material from
``palette_v2`` (families and flat colours), ceilings vary per room group (or
are left off), and door frames, skirting, windows and furniture with clutter
(``furniture_v2``) are added. ``two_storey=True`` stacks an upper storey
reached by v1's straight stair in the head room. Baked shading (each face's
colour times a fixed light term of its orientation, ``shading=True``) is off:
measured with ``benchmarks/appearance.py`` it moved the colour and brightness
statistics away from the real scenes (rgb 0.42 -> 0.50, value 0.06 -> 0.09, 200 views).

Plan frame and units as v1's: x in [0, W], z in [0, D] on wall centre lines, ground
floor top y = 0; rooms, openings, the stair and furniture placement come from
``plan_parts`` (shared with v3, not with v1). Ids ``procedural-v2:1:SEED``.
"""

from __future__ import annotations

import hashlib
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from pixnav_data.sim.mesh import SceneMesh
from pixnav_data.sim.procgen import furniture_v2 as fu
from pixnav_data.sim.procgen.palette_v2 import Palette
from pixnav_data.sim.procgen.plan_parts import (DOOR_CLEAR, DOOR_SIDE_CLEAR, ITEM_GAP, LOWER_CEILING_TWO_STOREY,
                                                STAIR_MAX_RISE, STAIR_TREAD, STAIR_WIDTH, UPPER_CEILING, UPPER_FLOOR_Y,
                                                WALL, Door, Room, Stair, emit_item, rect_gap, rect_minus, snap,
                                                try_place)
from pixnav_data.sim.procgen.primitives import Box, MeshBuilder, add_wall
from pixnav_data.sim.procgen.room_kinds import HOME_ROOMS, OFFICE_ROOMS, OPEN_KINDS, RUG_KINDS, WINDOWLESS_KINDS, RoomKind

HASH_VERSION = "pixnav-gen/procgen-v2.0"
"""generator string in v2's content hashes: bump it whenever v2's output changes"""
DOOR_WIDTH = (0.8, 1.1)
WIDE_WIDTH = (1.4, 3.0)
MIN_SIDE = 2.0
"""least room side (m) when splitting"""
ARCHETYPES = {  # name: (probability, rooms range, area range m²)
    "studio": (0.15, (2, 3), (30.0, 60.0)),
    "flat": (0.45, (3, 8), (50.0, 160.0)),
    "large": (0.15, (7, 12), (150.0, 400.0)),
    "office": (0.25, (4, 12), (80.0, 400.0)),
}
SHADING = {1: 1.0, -1: 0.8, 0: 0.95, 2: 0.88}
"""baked light term per face normal: +y (floor tops), -y (ceilings), ±x, ±z"""


@dataclass(frozen=True)
class Style:
    """What a generator version built on this planner draws its own way: ids, hash string, seeds, look.

    v2 is ``V2``; a later version (``v3``) is a new ``Style`` with the same plan
    code, so v2's apartments stay byte-identical while the next one changes its look.
    """

    prefix: str
    """id prefix: ids are ``PREFIX:1:SEED``"""
    hash_version: str
    """generator string in content hashes: bump it whenever the version's output changes"""
    seed_key: int
    """second entry of the apartment's ``SeedSequence`` (the version's own random streams)"""
    palette: type = Palette
    """material draws (``palette_v2.Palette`` or a subclass)"""
    ceiling: tuple[float, float] = (2.4, 3.0)
    """base ceiling height range (m) of a home"""
    office_ceiling: tuple[float, float] = (2.6, 3.4)
    """the same for an office"""


V2 = Style("procedural-v2", HASH_VERSION, 2)


@dataclass
class Apartment:
    """A generated v2 apartment; ``mesh`` is what the simulator uses."""

    seed: int
    two_storey: bool
    archetype: str
    rooms_asked: int
    size: tuple[float, float]
    floor_y: list[float]
    rooms: list[Room]
    doors: list[Door]
    boxes: list[Box]
    stair: Stair | None
    open_top: bool
    look: str = "mixed"
    """the palette's look (v3; v2 draws everything from one free mix)"""
    family_of: dict = field(repr=False, default_factory=dict)
    mesh: SceneMesh = field(repr=False, default=None)

    def rooms_on(self, level: int, corridor: bool = False) -> list[Room]:
        return [r for r in self.rooms if r.level == level and (corridor or r.kind != RoomKind.CORRIDOR)]

    def families(self, role_prefix: str = "") -> Counter:
        """How many boxes (with a role starting ``role_prefix``) use each material family."""
        return Counter(self.family_of.get(id(b.material), "other") for b in self.boxes if b.role.startswith(role_prefix))


def generate_apartment(seed: int, two_storey: bool = False, style: Style = V2) -> SceneMesh:
    """The apartment of ``seed`` as a SceneMesh (id ``procedural-v2:1:SEED`` for v2)."""
    return build_apartment(seed, two_storey, style=style).mesh


def procedural_id(seed: int, two_storey: bool = False, style: Style = V2) -> str:
    return f"{style.prefix}:1:{int(seed)}" + (":two-storey" if two_storey else "")


def procedural_hash(seed: int, two_storey: bool = False, style: Style = V2) -> str:
    """SHA-256 of the style's frozen ``hash_version`` and the seed."""
    key = f"{style.hash_version}|procedural|{int(seed)}" + ("|two-storey" if two_storey else "")
    return hashlib.sha256(key.encode()).hexdigest()


def build_apartment(seed: int, two_storey: bool = False, shading: bool = False, style: Style = V2) -> Apartment:
    """Plan, furnish and mesh the apartment of ``seed`` in ``style``; same seed, same arrays, in any process."""
    seed = int(seed)
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    s_layout, s_tex, s_furn, s_up = np.random.SeedSequence([seed, style.seed_key, 1 if two_storey else 0]).spawn(4)
    rng = np.random.default_rng(s_layout)
    pal = style.palette(np.random.default_rng(s_tex))
    arch, asked, W, D = _draw_footprint(rng, two_storey, pal.archetypes)
    head_w = snap(rng.uniform(STAIR_WIDTH + 2.0, min(5.5, 0.45 * W))) if two_storey else None
    levels = 2 if two_storey else 1
    open_top = (not two_storey) and rng.random() < pal.open_top
    floors = [0.0, UPPER_FLOOR_Y][:levels]
    rooms, doors = [], []
    for level in range(levels):
        lrng = rng if level == 0 else np.random.default_rng(s_up)
        r, d = _plan_level(lrng, arch, asked, W, D, level, head_w, style, pal.open_plan)
        if two_storey:
            for room in r:
                room.ceiling = LOWER_CEILING_TWO_STOREY if level == 0 else UPPER_CEILING
        rooms += r
        doors += d
    stair, hole, keepout = None, None, {0: [], 1: []}
    if two_storey:
        n = int(np.ceil(UPPER_FLOOR_Y / STAIR_MAX_RISE))
        run = (n - 1) * STAIR_TREAD
        z0 = snap(rng.uniform(1.0, D - WALL / 2 - run - 1.0))
        stair = Stair(x0=WALL / 2, x1=WALL / 2 + STAIR_WIDTH, z0=z0, rise=UPPER_FLOOR_Y / n, tread=STAIR_TREAD, steps=n)
        hole = (0.0, stair.z0, stair.x1, stair.z_top)
        keepout[0].append((0.0, stair.z0 - 1.0, stair.x1 + ITEM_GAP, stair.z_top + 0.1))
        keepout[1].append((0.0, stair.z0 - ITEM_GAP, stair.x1 + ITEM_GAP, stair.z_top + 1.0))

    b = MeshBuilder()
    frng = np.random.default_rng(s_furn)
    for level, fy in enumerate(floors):
        lv_rooms = [r for r in rooms if r.level == level]
        lv_doors = [d for d in doors if d.level == level]
        mats = _room_materials(pal, lv_rooms)
        _build_floors_ceilings(b, mats, lv_rooms, fy, hole, level, two_storey, open_top)
        _build_walls(b, pal, mats, lv_rooms, lv_doors, fy, frng)
        zones = keepout[level] + [_door_zone(d, lv_rooms) for d in lv_doors]
        placed: list = []
        for room in lv_rooms:
            if room.kind != RoomKind.CORRIDOR:
                _furnish(b, pal, frng, room, fy, zones, placed)
    if stair is not None:
        _build_stair(b, pal, stair)
    apt = Apartment(seed=seed, two_storey=two_storey, archetype=arch, rooms_asked=asked, size=(W, D), floor_y=floors,
                    rooms=rooms, doors=doors, boxes=b.boxes, stair=stair, open_top=open_top, family_of=pal.family_of,
                    look=pal.look_name)
    mesh = b.build(id=procedural_id(seed, two_storey, style), source=f"{style.hash_version} apartment seed {seed}",
                   content_hash=procedural_hash(seed, two_storey, style))
    if shading:
        bake_shading(mesh)
    apt.mesh = mesh
    return apt


def bake_shading(mesh: SceneMesh) -> None:
    """Multiply each face's corner colours by ``SHADING`` of its normal (a fixed light, as scans carry)."""
    tri = mesh.vertices[mesh.faces].astype(np.float64)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    axis = np.argmax(np.abs(n), axis=1)
    k = np.where(axis == 1, np.where(n[:, 1] > 0, SHADING[1], SHADING[-1]), np.where(axis == 0, SHADING[0], SHADING[2]))
    mesh.corner_colors = (mesh.corner_colors * k[:, None, None]).astype(np.float32)


# ---------------------------------------------------------------------------
# layout


def _draw_footprint(rng, two_storey: bool, weights: dict | None = None):
    """(archetype, rooms asked, W, D); ``weights`` (archetype -> weight) replaces ``ARCHETYPES``' shares."""
    names = list(ARCHETYPES)
    p = np.array([ARCHETYPES[n][0] for n in names] if weights is None else [weights.get(n, 0.0) for n in names])
    arch = "flat" if two_storey else names[int(rng.choice(len(names), p=p / p.sum()))]
    _, (r0, r1), (a0, a1) = ARCHETYPES[arch]
    asked = int(rng.integers(r0, r1 + 1))
    area = float(np.clip(rng.uniform(a0, a1), 15.0 * asked, max(a0, 35.0 * asked)))
    aspect = rng.uniform(1.15, 2.0)
    W = max(9.0, np.sqrt(area * aspect))
    D = area / W
    if two_storey:
        D = max(D, 7.2)
    return arch, asked, snap(W), snap(max(D, 4.2))


def _plan_level(rng, arch, asked, W, D, level, head_w, style: Style = V2, open_plan: float = 0.0):
    """Rooms (kinds, groups, ceilings) and openings of one storey."""
    corridor = head_w is not None or (asked >= 4 and D >= 7.0 and rng.random() < (0.6 if arch == "flat" and asked < 5 else 0.85))
    if corridor:
        rooms = _corridor_rooms(rng, arch, asked, W, D, level, head_w)
    else:
        rooms = [Room("r", RoomKind.UNASSIGNED, 0.0, 0.0, W, D, level)]
    ends = ["lo", "hi"] if arch == "studio" else []  # a studio's bathroom and kitchen: small, at the two ends
    while len([r for r in rooms if r.kind != RoomKind.CORRIDOR]) < asked:
        if not _split_largest(rng, rooms, protect=rooms[0] if head_w is not None else None,
                              small_end=ends.pop(0) if ends else None):
            break
    _assign_kinds(rng, arch, rooms, level)
    doors = _connect(rng, rooms, level, open_share=1.0 if arch == "studio" else 0.5, any_open=open_plan)
    _ceilings(rng, rooms, style.office_ceiling if arch == "office" else style.ceiling)
    return rooms, doors


def _corridor_rooms(rng, arch, asked, W, D, level, head_w):
    cw = snap(rng.uniform(1.2, 1.8) if arch != "office" else rng.uniform(1.5, 2.4))
    head = head_w if head_w is not None else snap(rng.uniform(2.8, min(6.0, 0.4 * W)))
    zc0 = snap(rng.uniform(2.4, max(2.45, D - cw - 2.4)))
    zc1 = zc0 + cw
    end = snap(rng.uniform(2.6, 4.5)) if rng.random() < 0.4 and W - head > 8.0 else 0.0
    xs, xe = head, W - end
    rooms = [Room("head", RoomKind.UNASSIGNED, 0.0, 0.0, head, D, level),
             Room("corridor", RoomKind.CORRIDOR, xs, zc0, xe, zc1, level)]
    left = max(2, asked - 1 - (1 if end else 0))
    L = xe - xs
    kmax = max(1, int(L // 2.2))
    kn = int(np.clip(int(rng.integers(1, kmax + 1)), 1, max(1, left - 1)))
    ks = int(np.clip(left - kn, 1, kmax))
    for side, z0, z1, k in (("n", 0.0, zc0, kn), ("s", zc1, D, ks)):
        base = min(2.2, L / k)
        widths = base + (L - base * k) * rng.dirichlet(np.ones(k))
        edges = [xs] + [snap(xs + c) for c in np.cumsum(widths)[:-1]] + [xe]
        for i in range(k):
            rooms.append(Room(f"{side}{i}", RoomKind.UNASSIGNED, edges[i], z0, edges[i + 1], z1, level))
    if end:
        rooms.append(Room("end", RoomKind.UNASSIGNED, xe, 0.0, W, D, level))
    return rooms


def _split_largest(rng, rooms, protect=None, small_end: str | None = None) -> bool:
    """Cut the largest splittable room in two across its longer side (``small_end`` "lo"/"hi": a 2-2.6 m
    piece off that end); False when none can be cut."""
    cand = [r for r in rooms
            if r.kind != RoomKind.CORRIDOR and r is not protect and max(r.x1 - r.x0, r.z1 - r.z0) >= 2 * MIN_SIDE]
    if not cand:
        return False
    r = max(cand, key=lambda q: (q.x1 - q.x0) * (q.z1 - q.z0))
    along_x = (r.x1 - r.x0) >= (r.z1 - r.z0)
    lo, hi = (r.x0, r.x1) if along_x else (r.z0, r.z1)
    cut = snap(rng.uniform(lo + MIN_SIDE, hi - MIN_SIDE) if hi - lo > 2 * MIN_SIDE else (lo + hi) / 2)
    if small_end is not None and hi - lo > 2 * 2.6:
        piece = rng.uniform(MIN_SIDE, 2.6)
        cut = snap(lo + piece if small_end == "lo" else hi - piece)
    if along_x:
        new = Room(r.name + "b", RoomKind.UNASSIGNED, cut, r.z0, r.x1, r.z1, r.level)
        r.x1 = cut
    else:
        new = Room(r.name + "b", RoomKind.UNASSIGNED, r.x0, cut, r.x1, r.z1, r.level)
        r.z1 = cut
    r.name += "a"
    rooms.append(new)
    return True


def _assign_kinds(rng, arch, rooms, level):
    """Largest room first: living / open office, then kitchen, bathroom for the smallest, the rest by archetype."""
    free = sorted((r for r in rooms if r.kind != RoomKind.CORRIDOR), key=lambda r: -r.area)
    if arch == "office":
        first, rest = RoomKind.OPEN_OFFICE, list(OFFICE_ROOMS)
    else:
        first = RoomKind.LIVING if level == 0 else RoomKind.HALL
        rest = list(HOME_ROOMS)
    rest = [rest[0]] + [RoomKind(str(k)) for k in rng.permutation(rest[1:])]  # numpy permutes the values as strings
    free[0].kind = first
    if len(free) >= 2:
        free[-1].kind = RoomKind.BATHROOM
    for r in free[1:-1] if len(free) >= 3 else []:
        r.kind = rest.pop(0) if rest else RoomKind.BEDROOM
        if r.kind == RoomKind.STORAGE and r.area > 10:
            r.kind = RoomKind.OFFICE if arch == "office" else RoomKind.BEDROOM
    if len(free) == 2 and arch != "office":
        free[0].kind = RoomKind.LIVING
    for i, r in enumerate(rooms):
        r.name = f"{r.kind}-{level}-{i}"


def _shared(a: Room, b: Room):
    """(along, c, lo, hi) of the wall segment two rooms share, or None."""
    for along, ca, cb, (a0, a1), (b0, b1) in (
            ("z", (a.x0, a.x1), (b.x0, b.x1), (a.z0, a.z1), (b.z0, b.z1)),
            ("x", (a.z0, a.z1), (b.z0, b.z1), (a.x0, a.x1), (b.x0, b.x1))):
        for c in set(ca) & set(cb):
            if (c == ca[1] and c == cb[0]) or (c == ca[0] and c == cb[1]):
                lo, hi = max(a0, b0), min(a1, b1)
                if hi - lo > 1e-6:
                    return along, c, lo, hi
    return None


def _connect(rng, rooms, level, open_share: float, any_open: float = 0.0) -> list[Door]:
    """A random spanning tree of the adjacency (corridor links first), a few extra links; groups from open links.

    Links between two open kinds are open with probability ``open_share``, any link without a
    bathroom with probability ``any_open`` (open-plan offices and shops)."""
    n = len(rooms)
    links = {}
    for i in range(n):
        for j in range(i + 1, n):
            s = _shared(rooms[i], rooms[j])
            if s is not None and s[3] - s[2] >= 1.2:
                links[(i, j)] = s
    hub = next((i for i, r in enumerate(rooms) if r.kind == RoomKind.CORRIDOR), 0)
    seen, tree = {hub}, []
    while len(seen) < n:
        frontier = [(k, v) for k, v in links.items() if (k[0] in seen) != (k[1] in seen)]
        if not frontier:
            break
        weight = np.array([3.0 if hub in k else 1.0 for k, _ in frontier])
        k, s = frontier[int(rng.choice(len(frontier), p=weight / weight.sum()))]
        tree.append((k, s))
        seen |= set(k)
    if len(seen) < n:
        raise RuntimeError(f"generator v2: rooms {sorted(set(range(n)) - seen)} cannot be reached")
    extra = [(k, v) for k, v in links.items() if (k, v) not in tree and rng.random() < 0.2]
    parent = list(range(n))

    def root(i):
        while parent[i] != i:
            i = parent[i]
        return i

    doors = []
    for (i, j), (along, c, lo, hi) in tree + extra:
        a, b = rooms[i], rooms[j]
        L = hi - lo
        both_open = a.kind in OPEN_KINDS and b.kind in OPEN_KINDS
        u = rng.random()
        if (both_open and u < open_share) or (u < any_open and RoomKind.BATHROOM not in (a.kind, b.kind)):
            kind, width = "open", L
        elif u < 0.7 and L >= WIDE_WIDTH[0] + 0.4 and RoomKind.BATHROOM not in (a.kind, b.kind) and \
                (both_open or rng.random() < 0.3):
            kind, width = "wide", snap(rng.uniform(WIDE_WIDTH[0], min(WIDE_WIDTH[1], L - 0.4)), 0.01)
        else:
            kind, width = "door", snap(rng.uniform(DOOR_WIDTH[0], min(DOOR_WIDTH[1], L - 0.4)), 0.01)
        width = min(width, round(L - 0.4, 2)) if kind != "open" else width
        mid = (lo + hi) / 2 if kind == "open" else \
            snap(rng.uniform(lo + 0.2 + width / 2, max(lo + 0.2 + width / 2, hi - 0.2 - width / 2)), 0.01)
        height = snap(rng.uniform(2.0, 2.1), 0.01) if kind == "door" else snap(rng.uniform(2.1, 2.4), 0.01)
        x, z = (c, mid) if along == "z" else (mid, c)
        doors.append(Door(x, z, width, height, along, kind, level, (a.name, b.name)))
        if kind == "open":
            parent[root(i)] = root(j)
    for i, r in enumerate(rooms):
        r.group = root(i)
    return doors


def _ceilings(rng, rooms, span):
    """One ceiling height per open-plan group: a base in ``span`` (m), some groups lower or higher."""
    base = rng.uniform(*span)
    per_group = {}
    for r in rooms:
        if r.group not in per_group:
            per_group[r.group] = snap(base + (rng.uniform(-0.3, 0.4) if rng.random() < 0.3 else 0.0))
        r.ceiling = max(2.3, per_group[r.group])


def _door_zone(d: Door, rooms) -> tuple[float, float, float, float]:
    """Plan rectangle kept free of furniture around an opening (the whole shared side for open links)."""
    half = d.width / 2 + DOOR_SIDE_CLEAR
    if d.along == "x":
        return (d.x - half, d.z - DOOR_CLEAR, d.x + half, d.z + DOOR_CLEAR)
    return (d.x - DOOR_CLEAR, d.z - half, d.x + DOOR_CLEAR, d.z + half)


# ---------------------------------------------------------------------------
# shell


def _room_materials(pal: Palette, rooms) -> dict:
    """Per room its floor, per group its walls and ceiling: every surface its own draw."""
    out, group_wall, group_ceiling = {}, {}, {}
    for r in rooms:
        if r.group not in group_wall:
            group_wall[r.group] = pal.draw("wall", r.kind)
            group_ceiling[r.group] = pal.draw("ceiling", r.kind)
        floor = pal.draw("floor", r.kind) if r.kind != RoomKind.CORRIDOR or r.group not in out else out[r.group]
        out[r.name] = {"floor": floor, "wall": group_wall[r.group], "ceiling": group_ceiling[r.group]}
        out.setdefault(r.group, floor)
    out["outer"] = pal.family("paint")
    out["skirting"] = pal.flat(pal.neutral((0.1, 0.95))) if pal.rng.random() < 0.7 else pal.furniture(("wood",))
    out["frame"] = pal.flat(pal.neutral((0.15, 0.97)))
    return out


def _build_floors_ceilings(b, mats, rooms, fy, hole, level, two_storey, open_top) -> None:
    for r in rooms:
        for x0, z0, x1, z1 in rect_minus((r.x0, r.z0, r.x1, r.z1), hole if level == 1 else None):
            b.add_box((x0, fy - 0.1, z0), (x1, fy, z1), mats[r.name]["floor"], "floor")
        if open_top:
            continue
        y = fy + r.ceiling
        for x0, z0, x1, z1 in rect_minus((r.x0 - WALL / 2, r.z0 - WALL / 2, r.x1 + WALL / 2, r.z1 + WALL / 2),
                                         hole if (two_storey and level == 0) else None):
            b.add_box((x0, y, z0), (x1, y + 0.1, z1), mats[r.name]["ceiling"], "ceiling")


def _side_room(rooms, along, c, m, side):
    """The room on ``side`` (-1 low, +1 high) of the line (along, c) at position m, or None."""
    for r in rooms:
        if along == "x":
            if r.x0 < m < r.x1 and ((side < 0 and abs(r.z1 - c) < 1e-6) or (side > 0 and abs(r.z0 - c) < 1e-6)):
                return r
        elif r.z0 < m < r.z1 and ((side < 0 and abs(r.x1 - c) < 1e-6) or (side > 0 and abs(r.x0 - c) < 1e-6)):
            return r
    return None


def _build_walls(b, pal, mats, rooms, doors, fy, rng) -> None:
    """Half-thickness wall boxes per side of every wall line, with openings, skirting, frames and windows."""
    lines: dict = {}
    for r in rooms:
        for key, iv in ((("x", r.z0), (r.x0, r.x1)), (("x", r.z1), (r.x0, r.x1)),
                        (("z", r.x0), (r.z0, r.z1)), (("z", r.x1), (r.z0, r.z1))):
            lines.setdefault(key, set()).update(iv)
    h = WALL / 2
    skirt_h = snap(rng.uniform(0.06, 0.14), 0.01) if rng.random() < 0.75 else 0.0
    for (along, c), pts in sorted(lines.items()):
        pts = sorted(pts)
        runs = {-1: [], 1: []}  # side -> [(a0, a1, room, height)]
        for p0, p1 in zip(pts[:-1], pts[1:]):
            m = (p0 + p1) / 2
            lo, hi = _side_room(rooms, along, c, m, -1), _side_room(rooms, along, c, m, 1)
            if lo is None and hi is None:
                continue
            if lo is not None and hi is not None and lo.group == hi.group:
                continue
            height = max(r.ceiling for r in (lo, hi) if r is not None)
            for side, r in ((-1, lo), (1, hi)):
                key = r.group if r is not None else None
                run = runs[side]
                if run and abs(run[-1][1] - p0) < 1e-6 and run[-1][2] == key and run[-1][3] == height:
                    run[-1] = (run[-1][0], p1, key, height, run[-1][4])
                else:
                    run.append((p0, p1, key, height, r))
        on_line = [d for d in doors if d.kind != "open" and d.along == along and abs((d.z if along == "x" else d.x) - c) < 1e-6]
        for side, run in runs.items():
            for a0, a1, key, height, room in run:
                a0e, a1e = a0 - h, a1 + h
                ops = [((d.x if along == "x" else d.z) - a0e, d.width, min(d.height, height)) for d in on_line
                       if a0 < (d.x if along == "x" else d.z) < a1]
                mat = mats[room.name]["wall"] if room is not None else mats["outer"]
                off = c + side * h / 2
                start, end = ((a0e, off), (a1e, off)) if along == "x" else ((off, a0e), (off, a1e))
                add_wall(b, start, end, y0=fy, height=height, thickness=h, material=mat, doors=ops)
                if room is None:
                    continue
                face = c + side * h
                if skirt_h:
                    so = face + side * 0.006
                    s, e = ((a0e, so), (a1e, so)) if along == "x" else ((so, a0e), (so, a1e))
                    add_wall(b, s, e, y0=fy, height=skirt_h, thickness=0.012, material=mats["skirting"],
                             doors=[(o, w, height) for o, w, _ in ops], role="skirting")
                for o, w, dh in ops:
                    _frame(b, along, face, side, a0e + o, w, fy, dh, height, mats["frame"])
                if key is not None and _side_room(rooms, along, c, (a0 + a1) / 2, -side) is None:
                    _windows(b, rng, pal, along, face, side, a0, a1, fy, height, room, ops, a0e)


def _frame(b, along, face, side, centre, width, fy, dh, height, mat) -> None:
    """A casing round an opening on one wall face: two jambs and a head, 6 cm wide, 1.5 cm proud."""
    t0, t1 = sorted((face, face + side * 0.015))
    parts = [(centre - width / 2 - 0.06, centre - width / 2, 0.0, dh), (centre + width / 2, centre + width / 2 + 0.06, 0.0, dh)]
    if dh + 0.06 <= height:
        parts.append((centre - width / 2 - 0.06, centre + width / 2 + 0.06, dh, dh + 0.06))
    for u0, u1, y0, y1 in parts:
        lo, hi = ((u0, fy + y0, t0), (u1, fy + y1, t1)) if along == "x" else ((t0, fy + y0, u0), (t1, fy + y1, u1))
        b.add_box(lo, hi, mat, "trim")


def _windows(b, rng, pal, along, face, side, a0, a1, fy, height, room, ops, a0e) -> None:
    """Zero to two windows on an outer wall: a sky panel in a frame, on the inner face (no hole)."""
    if room.kind in WINDOWLESS_KINDS or a1 - a0 < 1.6 or rng.random() < 0.35:
        return
    for _ in range(int(rng.integers(1, 3))):
        w = rng.uniform(0.8, min(2.4, a1 - a0 - 0.6))
        u = rng.uniform(a0 + 0.3, a1 - 0.3 - w)
        if any(abs(u + w / 2 - (a0e + o)) < (w + ow) / 2 + 0.2 for o, ow, _ in ops):
            continue
        sill = rng.uniform(0.5, 1.0)
        top = min(height - 0.25, sill + rng.uniform(1.0, 1.7))
        if top - sill < 0.5:
            continue
        t0, t1 = sorted((face, face + side * 0.02))
        f0, f1 = sorted((face, face + side * 0.035))
        for uu0, uu1, y0, y1, mat, (q0, q1) in ((u, u + w, sill, top, pal.glass, (t0, t1)),
                                                (u - 0.05, u + w + 0.05, sill - 0.05, sill, pal.white, (f0, f1)),
                                                (u - 0.05, u + w + 0.05, top, top + 0.05, pal.white, (f0, f1)),
                                                (u - 0.05, u, sill, top, pal.white, (f0, f1)),
                                                (u + w, u + w + 0.05, sill, top, pal.white, (f0, f1))):
            lo, hi = ((uu0, fy + y0, q0), (uu1, fy + y1, q1)) if along == "x" else ((q0, fy + y0, uu0), (q1, fy + y1, uu1))
            b.add_box(lo, hi, mat, "window")


def _build_stair(b, pal, s: Stair) -> None:
    """v1's stair: solid steps and a balustrade round the stairwell."""
    tread, rail = pal.furniture(("wood", "stone", "paint")), pal.flat(pal.neutral((0.1, 0.9)))
    for k in range(1, s.steps):
        b.add_box((s.x0, 0.0, s.z0 + (k - 1) * s.tread), (s.x1, k * s.rise, s.z0 + k * s.tread), tread, "stair")
    y = UPPER_FLOOR_Y
    b.add_box((s.x1, y, s.z0 - 0.05), (s.x1 + 0.05, y + 1.0, s.z_top), rail, "rail")
    b.add_box((s.x0, y, s.z0 - 0.05), (s.x1, y + 1.0, s.z0), rail, "rail")


# ---------------------------------------------------------------------------
# furniture


def _furnish(b, pal, rng, room: Room, fy: float, zones, placed: list) -> None:
    """v1's greedy placement with the v2 library; ``placed`` is shared by the rooms of a storey."""
    ix0, iz0, ix1, iz1 = room.interior()
    for item in fu.library(room.kind, rng, pal):
        for _ in range(30):
            rect, rot = try_place(rng, item, (ix0, iz0, ix1, iz1))
            if rect is None:
                continue
            if any(rect_gap(rect, z) < 0.0 for z in zones) or any(rect_gap(rect, p) < ITEM_GAP for p in placed):
                continue
            placed.append(rect)
            emit_item(b, item, rect, rot, fy)
            break
    if room.kind in RUG_KINDS and room.area > 8 and rng.random() < 0.6:
        rw, rd = min(2.4, (ix1 - ix0) * rng.uniform(0.3, 0.6)), min(1.8, (iz1 - iz0) * rng.uniform(0.3, 0.5))
        cx, cz = (ix0 + ix1) / 2, (iz0 + iz1) / 2
        rug = pal.family("carpet" if rng.random() < 0.6 else "fabric", "floor")
        b.add_box((cx - rw / 2, fy, cz - rd / 2), (cx + rw / 2, fy + 0.01, cz + rd / 2), rug, "rug")
    for _ in range(int(rng.integers(0, 3))):
        _hang(b, pal, rng, room, fy)


def _hang(b, pal, rng, room: Room, fy: float) -> None:
    """A picture, mirror or whiteboard on an interior wall face, above 1.2 m."""
    ix0, iz0, ix1, iz1 = room.interior()
    w, hh = snap(rng.uniform(0.3, 1.2)), snap(rng.uniform(0.3, 0.9))
    y0 = fy + rng.uniform(1.2, max(1.21, room.ceiling - hh - 0.25))
    side = int(rng.integers(4))
    mat = pal.art(rng)
    span = (ix0, ix1) if side in (0, 2) else (iz0, iz1)
    if span[1] - span[0] < w + 0.4:
        return
    a = rng.uniform(span[0] + 0.2, span[1] - 0.2 - w)
    if side in (0, 2):
        z = iz0 if side == 0 else iz1 - 0.02
        b.add_box((a, y0, z), (a + w, y0 + hh, z + 0.02), mat, "art")
    else:
        x = ix0 if side == 3 else ix1 - 0.02
        b.add_box((x, y0, a), (x + 0.02, y0 + hh, a + w), mat, "art")
