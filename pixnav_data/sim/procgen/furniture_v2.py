"""Furniture of generator v2: more kinds, sizes and colours per room kind, and small clutter on top.

Each builder returns a ``plan_parts.Item`` (local frame: u along its wall [0, w], v out
from the wall [0, d], y up; parts ``(u0, y0, v0, u1, y1, v1, material)``);
placement is ``plan_parts.try_place`` / ``emit_item``, v1's rules, so the passage rules are
the same. Clutter (books, vases, boxes, a laptop) sits on tops and shelves,
above the agent's max climb, so it never changes the walkable floor.
"""

from __future__ import annotations

from pixnav_data.sim.procgen.palette_v2 import Palette
from pixnav_data.sim.procgen.plan_parts import Item, snap
from pixnav_data.sim.procgen.room_kinds import RoomKind


def _clutter(rng, m: Palette, parts: list, u0: float, u1: float, v0: float, v1: float, y: float, n: int) -> None:
    """Up to ``n`` small objects on the surface [u0, u1] x [v0, v1] at height ``y``."""
    for _ in range(n):
        w, d, h = rng.uniform(0.06, 0.3), rng.uniform(0.06, 0.25), rng.uniform(0.03, 0.3)
        if u1 - u0 < w + 0.04 or v1 - v0 < d + 0.04:
            continue
        a, b = rng.uniform(u0 + 0.02, u1 - w - 0.02), rng.uniform(v0 + 0.02, v1 - d - 0.02)
        mat = m.flat() if rng.random() < 0.7 else m.flat(m.neutral((0.1, 0.95)))
        parts.append((a, y, b, a + w, y + h, b + d, mat))


def _legs_table(w, d, h, top, leg, thick=0.04, inset=0.02):
    parts = [(0, h - thick, 0, w, h, d, top)]
    for u0 in (inset, w - inset - 0.05):
        for v0 in (inset, d - inset - 0.05):
            parts.append((u0, 0, v0, u0 + 0.05, h - thick, v0 + 0.05, leg))
    return parts


def chair(u0, v0, back_at_high_v: bool, frame, seat, s=0.44):
    """A chair with its seat at (u0..u0+s, v0..v0+s); back on the high-v side when asked."""
    parts = [(u0, 0.42, v0, u0 + s, 0.47, v0 + s, seat)]
    for du in (0.0, s - 0.04):
        for dv in (0.0, s - 0.04):
            parts.append((u0 + du, 0, v0 + dv, u0 + du + 0.04, 0.42, v0 + dv + 0.04, frame))
    bv = (v0 + s - 0.05, v0 + s) if back_at_high_v else (v0, v0 + 0.05)
    parts.append((u0, 0.47, bv[0], u0 + s, 0.92, bv[1], seat))
    return parts


def bed(rng, m):
    w = snap(rng.choice([rng.uniform(0.9, 1.1), rng.uniform(1.4, 1.9)]))
    d = snap(rng.uniform(1.95, 2.15))
    frame, cover, sheet = m.furniture(), m.upholstery(), m.flat(m.neutral((0.7, 0.97)))
    head = rng.uniform(0.8, 1.2)
    parts = [(0, 0, 0, w, head, 0.08, frame), (0, 0, 0.08, w, rng.uniform(0.25, 0.4), d, frame),
             (0.03, 0.3, 0.1, w - 0.03, 0.52, d - 0.03, sheet), (0.02, 0.52, rng.uniform(0.5, 0.9), w - 0.02, 0.58, d, cover)]
    pillows = 1 if w < 1.2 else 2
    pw = (w - 0.2) / pillows
    for i in range(pillows):
        parts.append((0.1 + i * pw, 0.52, 0.12, 0.1 + (i + 1) * pw - 0.05, 0.66, 0.45, m.upholstery()))
    return Item("bed", w, d, parts)


def wardrobe(rng, m):
    w, h, d = snap(rng.uniform(0.8, 2.0)), snap(rng.uniform(1.8, 2.3)), snap(rng.uniform(0.5, 0.65))
    body, handle = m.furniture(), m.metal if rng.random() < 0.7 else m.black
    doors = max(1, int(w / 0.5))
    parts = [(0, 0, 0, w, h, d - 0.02, body)]
    for i in range(1, doors):
        parts.append((i * w / doors - 0.005, 0.05, d - 0.02, i * w / doors + 0.005, h - 0.05, d, m.black))
    for i in range(doors):
        u = (i + 0.5) * w / doors + (0.15 if i % 2 else -0.15) * (w / doors)
        parts.append((u - 0.015, 0.9, d - 0.02, u + 0.015, 1.2, d + 0.02, handle))
    return Item("wardrobe", w, d, parts)


def dresser(rng, m):
    w, h = snap(rng.uniform(0.8, 1.6)), snap(rng.uniform(0.7, 1.2))
    body = m.furniture()
    parts = [(0, 0, 0, w, h, 0.45, body)]
    rows = int(rng.integers(2, 5))
    for i in range(1, rows):
        y = i * h / rows
        parts.append((0.03, y - 0.006, 0.45, w - 0.03, y + 0.006, 0.46, m.black))
    _clutter(rng, m, parts, 0, w, 0, 0.45, h, int(rng.integers(0, 4)))
    return Item("dresser", w, 0.46, parts)


def cabinet(rng, m, kind="cabinet"):
    w, h, d = snap(rng.uniform(0.6, 1.6)), snap(rng.uniform(0.6, 1.3)), snap(rng.uniform(0.35, 0.55))
    parts = [(0, 0, 0, w, h, d, m.furniture())]
    parts.append((0.05, h / 2 - 0.006, d, w - 0.05, h / 2 + 0.006, d + 0.01, m.black))
    _clutter(rng, m, parts, 0, w, 0, d, h, int(rng.integers(0, 4)))
    return Item(kind, w, d + 0.01, parts)


def filing_cabinet(rng, m):
    w, h = 0.45, snap(rng.uniform(0.7, 1.35))
    body = m.flat(m.neutral((0.3, 0.85), (0.0, 0.1)))
    parts = [(0, 0, 0, w, h, 0.6, body)]
    for i in range(1, int(h / 0.33) + 1):
        parts.append((0.15, i * 0.33 - 0.1, 0.6, 0.3, i * 0.33 - 0.08, 0.62, m.metal))
    return Item("filing_cabinet", w, 0.62, parts)


def nightstand(rng, m):
    w = snap(rng.uniform(0.4, 0.55))
    parts = [(0, 0, 0, w, 0.5, 0.4, m.furniture())]
    if rng.random() < 0.7:  # a lamp
        parts += [(w / 2 - 0.02, 0.5, 0.18, w / 2 + 0.02, 0.75, 0.22, m.metal),
                  (w / 2 - 0.12, 0.75, 0.08, w / 2 + 0.12, 0.92, 0.32, m.flat(m.neutral((0.7, 0.97))))]
    return Item("nightstand", w, 0.4, parts)


def shelf(rng, m, kind="shelf"):
    w, h, d = snap(rng.uniform(0.6, 1.6)), snap(rng.uniform(1.0, 2.2)), snap(rng.uniform(0.28, 0.45))
    mat = m.furniture()
    parts = [(0, 0, 0, 0.03, h, d, mat), (w - 0.03, 0, 0, w, h, d, mat), (0, 0, 0, w, h, 0.02, mat)]
    boards = max(2, int(h / rng.uniform(0.3, 0.45)))
    fill = rng.uniform(0.3, 0.95)
    for i in range(boards + 1):
        y = i * (h - 0.03) / boards
        parts.append((0.03, y, 0.02, w - 0.03, y + 0.03, d, mat))
        if i == boards:
            break
        u0 = 0.05
        while u0 < w - 0.12:
            if rng.random() > fill:
                u0 += rng.uniform(0.1, 0.3)
                continue
            bw = rng.uniform(0.02, 0.07)
            bh = rng.uniform(0.12, max(0.13, min(0.32, (h - 0.03) / boards - 0.05)))
            parts.append((u0, y + 0.03, 0.05, u0 + bw, y + 0.03 + bh, d - rng.uniform(0.02, 0.1), m.flat()))
            u0 += bw + 0.004
    return Item(kind, w, d, parts)


def sofa(rng, m):
    w, d = snap(rng.uniform(1.5, 2.8)), snap(rng.uniform(0.8, 1.0))
    cloth = m.upholstery()
    arm, seat_h, back_h = rng.uniform(0.1, 0.25), rng.uniform(0.38, 0.46), rng.uniform(0.7, 0.95)
    parts = [(0, 0, 0, w, seat_h, d, cloth), (0, seat_h, 0, w, back_h, 0.2, cloth),
             (0, seat_h, 0.2, arm, seat_h + 0.2, d, cloth), (w - arm, seat_h, 0.2, w, seat_h + 0.2, d, cloth)]
    n = max(1, int((w - 2 * arm) / 0.6))
    cw = (w - 2 * arm) / n
    cushion = cloth if rng.random() < 0.5 else m.upholstery()
    for i in range(n):
        parts.append((arm + i * cw + 0.01, seat_h, 0.2, arm + (i + 1) * cw - 0.01, seat_h + 0.08, d - 0.02, cushion))
    if rng.random() < 0.5:
        parts.append((arm + 0.05, seat_h + 0.08, 0.2, arm + 0.45, seat_h + 0.45, 0.35, m.upholstery()))
    return Item("sofa", w, d, parts)


def armchair(rng, m):
    s = snap(rng.uniform(0.7, 0.95))
    cloth = m.upholstery()
    return Item("armchair", s, s, [(0, 0, 0, s, 0.42, s, cloth), (0, 0.42, 0, s, rng.uniform(0.75, 1.0), 0.18, cloth),
                                   (0, 0.42, 0.18, 0.14, 0.62, s, cloth), (s - 0.14, 0.42, 0.18, s, 0.62, s, cloth)])


def tv_stand(rng, m):
    w = snap(rng.uniform(1.0, 2.0))
    tw = snap(min(w, rng.uniform(0.8, 1.6)))
    th = tw * 0.58
    parts = [(0, 0, 0, w, rng.uniform(0.4, 0.6), 0.45, m.furniture()),
             ((w - tw) / 2, 0.62, 0.15, (w + tw) / 2, 0.62 + th, 0.2, m.black),
             (w / 2 - 0.1, 0.55, 0.1, w / 2 + 0.1, 0.62, 0.3, m.black)]
    return Item("tv", w, 0.45, parts)


def coffee_table(rng, m):
    w, d = snap(rng.uniform(0.6, 1.3)), snap(rng.uniform(0.45, 0.8))
    mat = m.furniture(("wood", "paint", "stone"))
    parts = _legs_table(w, d, rng.uniform(0.35, 0.48), mat, mat)
    _clutter(rng, m, parts, 0, w, 0, d, parts[0][4], int(rng.integers(0, 4)))
    return Item("coffee_table", w, d, parts, place="center")


def side_table(rng, m):
    s = snap(rng.uniform(0.35, 0.55))
    mat = m.furniture()
    parts = _legs_table(s, s, rng.uniform(0.45, 0.65), mat, mat)
    _clutter(rng, m, parts, 0, s, 0, s, parts[0][4], int(rng.integers(0, 3)))
    return Item("side_table", s, s, parts)


def floor_lamp(rng, m):
    h = rng.uniform(1.4, 1.8)
    shade = m.flat(m.neutral((0.6, 0.97)))
    return Item("lamp", 0.4, 0.4, [(0.12, 0, 0.12, 0.28, 0.03, 0.28, m.black), (0.19, 0.03, 0.19, 0.21, h, 0.21, m.metal),
                                   (0.02, h, 0.02, 0.38, h + 0.3, 0.38, shade)])


def dining_table(rng, m, seats: int):
    per_side = max(1, seats // 2)
    tw, td = snap(max(0.8, per_side * rng.uniform(0.55, 0.7))), snap(rng.uniform(0.75, 1.05))
    top, seat = m.furniture(("wood", "paint", "stone", "laminate")), m.upholstery()
    frame = m.furniture()
    margin = 0.5
    parts = [(a, y0, b + margin, c, y1, e + margin, mt) for a, y0, b, c, y1, e, mt in _legs_table(tw, td, 0.75, top, frame)]
    _clutter(rng, m, parts, 0.1, tw - 0.1, margin + 0.1, margin + td - 0.1, 0.75, int(rng.integers(0, 4)))
    for i in range(per_side):
        u0 = (i + 0.5) * tw / per_side - 0.22
        parts += chair(u0, 0.0, False, frame, seat)
        parts += chair(u0, td + 2 * margin - 0.44, True, frame, seat)
    return Item("dining_table", tw, td + 2 * margin, parts, place="center")


def desk(rng, m, kind="desk"):
    w, dd = snap(rng.uniform(1.0, 1.8)), snap(rng.uniform(0.6, 0.8))
    top = m.furniture()
    parts = _legs_table(w, dd, 0.74, top, m.furniture(("paint",)))
    if rng.random() < 0.8:
        mw = rng.uniform(0.4, 0.65)
        parts.append((w / 2 - mw / 2, 0.74, 0.05, w / 2 + mw / 2, 0.74 + mw * 0.6, 0.08, m.black))
    _clutter(rng, m, parts, 0, w, 0.15, dd, 0.74, int(rng.integers(1, 5)))
    parts += chair(w / 2 - 0.24, dd + 0.05, True, m.black, m.upholstery(), s=0.48)
    return Item(kind, w, dd + 0.55, parts)


def office_desks(rng, m):
    """A block of two to four desks face to face, with chairs: the unit of an open-plan office."""
    n = int(rng.integers(1, 3))
    dw, dd = snap(rng.uniform(1.2, 1.6)), snap(rng.uniform(0.7, 0.8))
    top, leg = m.furniture(("laminate", "paint", "wood")), m.flat(m.neutral((0.2, 0.8), (0, 0.05)))
    w, d = n * dw, 2 * dd + 2 * 0.55
    parts = []
    for i in range(n):
        for side in (0, 1):
            v0 = 0.55 if side == 0 else 0.55 + dd
            parts += [(a + i * dw, y0, b + v0, c + i * dw, y1, e + v0, mt) for a, y0, b, c, y1, e, mt in
                      _legs_table(dw - 0.02, dd, 0.74, top, leg)]
            _clutter(rng, m, parts, i * dw, (i + 1) * dw - 0.02, v0, v0 + dd, 0.74, int(rng.integers(1, 4)))
            parts += chair(i * dw + dw / 2 - 0.24, 0.0 if side == 0 else d - 0.48, side == 1, m.black, m.upholstery(), s=0.48)
    parts.append((0, 0.74, 0.55 + dd - 0.01, w - 0.02, 1.1, 0.55 + dd + 0.01, m.flat(m.neutral())))  # screen
    return Item("office_desks", w, d, parts, place="center")


def meeting_table(rng, m, per_side: int):
    """A long table with ``per_side`` chairs on each side (a dining table by another name)."""
    it = dining_table(rng, m, 2 * per_side)
    it.kind = "meeting_table"
    return it


def counter(rng, m):
    w = snap(rng.uniform(1.6, 3.6))
    body, top = m.furniture(("paint", "wood", "laminate")), m.furniture(("stone", "paint", "wood", "concrete"))
    parts = [(0, 0, 0, w, 0.88, 0.6, body), (0, 0.88, 0, w, 0.92, 0.62, top)]
    if rng.random() < 0.7:
        parts.append((0, rng.uniform(1.4, 1.55), 0, w, 2.1, 0.35, body))  # wall units
    n = max(2, int(w / 0.6))
    for i in range(1, n):
        parts.append((i * w / n - 0.005, 0.05, 0.6, i * w / n + 0.005, 0.85, 0.61, m.black))
    su = rng.uniform(0.1, w - 0.7)
    parts.append((su, 0.92, 0.1, su + 0.6, 0.93, 0.5, m.metal))
    hob = (su + 0.8) if su + 1.4 < w else max(0.0, su - 0.8)
    parts.append((hob, 0.92, 0.05, hob + 0.6, 0.935, 0.55, m.black))
    _clutter(rng, m, parts, 0, w, 0.05, 0.55, 0.92, int(rng.integers(1, 5)))
    return Item("counter", w, 0.62, parts)


def kitchen_island(rng, m):
    w, d = snap(rng.uniform(1.2, 2.0)), snap(rng.uniform(0.7, 1.0))
    parts = [(0, 0, 0, w, 0.88, d, m.furniture(("paint", "wood"))), (0, 0.88, 0, w, 0.92, d, m.furniture(("stone", "wood")))]
    _clutter(rng, m, parts, 0, w, 0, d, 0.92, int(rng.integers(0, 4)))
    return Item("island", w, d, parts, place="center")


def fridge(rng, m):
    w = snap(rng.uniform(0.6, 0.9))
    body = m.white if rng.random() < 0.5 else m.flat(m.neutral((0.4, 0.9), (0, 0.05)))
    return Item("fridge", w, 0.7, [(0, 0, 0, w, rng.uniform(1.5, 2.0), 0.68, body),
                                   (w - 0.1, 0.9, 0.68, w - 0.07, 1.5, 0.7, m.metal)])


def bathtub(rng, m):
    if rng.random() < 0.4:  # a shower tray with a glass screen
        s = snap(rng.uniform(0.8, 1.0))
        return Item("shower", s, s, [(0, 0, 0, s, 0.06, s, m.white), (0, 0.06, s - 0.02, s, 2.0, s, m.flat((0.8, 0.86, 0.88)))])
    w = snap(rng.uniform(1.4, 1.8))
    return Item("bathtub", w, 0.75, [(0, 0, 0, w, 0.55, 0.75, m.white), (0.08, 0.55, 0.08, w - 0.08, 0.56, 0.67, m.metal)])


def sink(rng, m):
    w = snap(rng.uniform(0.5, 1.0))
    parts = [(0, 0, 0, w, 0.85, 0.45, m.white if rng.random() < 0.5 else m.furniture()),
             (0.08, 0.85, 0.08, w - 0.08, 0.86, 0.4, m.metal), (0.05, 1.15, 0, w - 0.05, 1.8, 0.02, m.flat((0.78, 0.82, 0.85)))]
    return Item("sink", w, 0.45, parts)


def toilet(rng, m):
    return Item("toilet", 0.4, 0.65, [(0, 0, 0, 0.4, 0.8, 0.18, m.white), (0.03, 0, 0.18, 0.37, 0.42, 0.65, m.white)])


def plant(rng, m):
    s, h = snap(rng.uniform(0.3, 0.6)), rng.uniform(0.5, 1.6)
    leaf = m.flat((rng.uniform(0.1, 0.3), rng.uniform(0.3, 0.55), rng.uniform(0.1, 0.25)))
    return Item("plant", s, s, [(0.05, 0, 0.05, s - 0.05, 0.3, s - 0.05, m.flat()), (0, 0.3, 0, s, h, s, leaf)])


def bin_box(rng, m):
    s = snap(rng.uniform(0.3, 0.5))
    return Item("clutter", s, s, [(0, 0, 0, s, rng.uniform(0.3, 0.6), s, m.flat())])


def boxes(rng, m):
    w = snap(rng.uniform(0.4, 1.0))
    parts, u = [], 0.0
    card = m.flat((rng.uniform(0.5, 0.7), rng.uniform(0.4, 0.5), rng.uniform(0.25, 0.35)))
    while u < w - 0.25:
        bw = min(w - u, rng.uniform(0.25, 0.5))
        h = rng.uniform(0.25, 0.6)
        parts.append((u, 0, 0, u + bw - 0.01, h, 0.4, card))
        if rng.random() < 0.4:
            parts.append((u + 0.02, h, 0.02, u + bw - 0.03, h + rng.uniform(0.2, 0.4), 0.38, card))
        u += bw
    return Item("boxes", w, 0.4, parts or [(0, 0, 0, w, 0.4, 0.4, card)])


def bench(rng, m):
    w = snap(rng.uniform(0.8, 1.6))
    mat = m.furniture()
    return Item("bench", w, 0.4, _legs_table(w, 0.4, 0.45, mat, mat))


def coat_rack(rng, m):
    return Item("coat_rack", 0.4, 0.4, [(0.1, 0, 0.1, 0.3, 0.03, 0.3, m.black), (0.18, 0, 0.18, 0.22, 1.75, 0.22, m.furniture()),
                                        (0.05, 1.3, 0.05, 0.35, 1.7, 0.35, m.upholstery())])


def piano(rng, m):
    body = m.black if rng.random() < 0.6 else m.furniture(("wood",))
    return Item("piano", 1.5, 0.6, [(0, 0, 0, 1.5, 1.25, 0.35, body), (0, 0.65, 0.35, 1.5, 0.75, 0.6, body),
                                    (0.05, 0.75, 0.35, 1.45, 0.78, 0.55, m.white), (0, 0, 0.35, 0.06, 0.65, 0.6, body),
                                    (1.44, 0, 0.35, 1.5, 0.65, 0.6, body)])


def library(kind: RoomKind, rng, m: Palette) -> list[Item]:
    """The pieces a room of ``kind`` asks for, largest first (placement is greedy), randomly thinned."""
    r = rng.random
    items: list[Item] = []
    if kind == RoomKind.BEDROOM:
        items += [bed(rng, m), wardrobe(rng, m)]
        items += [nightstand(rng, m) for _ in range(int(rng.integers(1, 3)))]
        items += [dresser(rng, m)] if r() < 0.5 else []
        items += [desk(rng, m)] if r() < 0.3 else []
        items += [shelf(rng, m)] if r() < 0.5 else []
        items += [armchair(rng, m)] if r() < 0.25 else []
    elif kind == RoomKind.LIVING:
        items += [sofa(rng, m), tv_stand(rng, m)]
        items += [shelf(rng, m) for _ in range(int(rng.integers(0, 3)))]
        items += [coffee_table(rng, m)] if r() < 0.8 else []
        items += [armchair(rng, m) for _ in range(int(rng.integers(0, 3)))]
        items += [piano(rng, m)] if r() < 0.1 else []
        items += [cabinet(rng, m)] if r() < 0.4 else []
        items += [side_table(rng, m)] if r() < 0.5 else []
        items += [floor_lamp(rng, m)] if r() < 0.5 else []
    elif kind == RoomKind.HALL:
        items += [cabinet(rng, m, "shoe_cabinet")] if r() < 0.6 else []
        items += [bench(rng, m)] if r() < 0.4 else []
        items += [coat_rack(rng, m)] if r() < 0.5 else []
        items += [shelf(rng, m)] if r() < 0.3 else []
    elif kind == RoomKind.KITCHEN:
        items += [counter(rng, m), fridge(rng, m)]
        items += [counter(rng, m)] if r() < 0.4 else []
        items += [kitchen_island(rng, m)] if r() < 0.3 else [dining_table(rng, m, int(rng.choice([2, 4])))] if r() < 0.6 else []
        items += [bin_box(rng, m)] if r() < 0.6 else []
    elif kind == RoomKind.DINING:
        items += [dining_table(rng, m, int(rng.choice([4, 6, 8]))), cabinet(rng, m, "sideboard")]
        items += [shelf(rng, m)] if r() < 0.5 else []
    elif kind == RoomKind.OFFICE:
        items += [desk(rng, m), shelf(rng, m)]
        items += [filing_cabinet(rng, m) for _ in range(int(rng.integers(0, 3)))]
        items += [armchair(rng, m)] if r() < 0.3 else []
        items += [shelf(rng, m)] if r() < 0.4 else []
    elif kind == RoomKind.OPEN_OFFICE:
        items += [office_desks(rng, m) for _ in range(int(rng.integers(2, 6)))]
        items += [filing_cabinet(rng, m) for _ in range(int(rng.integers(1, 4)))]
        items += [shelf(rng, m)] if r() < 0.6 else []
        items += [cabinet(rng, m, "printer")] if r() < 0.5 else []
    elif kind == RoomKind.MEETING:
        items += [meeting_table(rng, m, int(rng.integers(2, 5))), cabinet(rng, m)]
    elif kind == RoomKind.BATHROOM:
        items += [bathtub(rng, m), sink(rng, m), toilet(rng, m)]
        items += [cabinet(rng, m)] if r() < 0.3 else []
    elif kind == RoomKind.STORAGE:
        items += [shelf(rng, m) for _ in range(int(rng.integers(1, 4)))]
        items += [boxes(rng, m) for _ in range(int(rng.integers(1, 3)))]
    if kind not in (RoomKind.BATHROOM, RoomKind.STORAGE) and r() < 0.6:
        items += [plant(rng, m) for _ in range(int(rng.integers(1, 3)))]
    if kind != RoomKind.BATHROOM and r() < 0.5:
        items += [bin_box(rng, m) if r() < 0.5 else boxes(rng, m)]
    return items
