"""Materials of generator v3: v2's families, drawn in the looks real interiors have.

Measured against the real train and val scenes with ``benchmarks/appearance.py``,
v2's apartments were too colourful and too evenly textured: a real interior has
one coherent look, mostly large plain surfaces (white, grey or tan walls) over
one kind of floor, with a few very busy surfaces (flecked carpet, full shelves,
fine wood grain) among plain ones, and often no ceiling in the scan. v3 draws a
*look* per apartment — clinical, warm office, home, shop, or v2's free mix —
which sets the family weights, the colour ranges, how busy the textures are and
how likely the apartment is open-topped; every surface still draws its own
material within the look.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from pixnav_data.sim.procgen import palette_v2
from pixnav_data.sim.procgen import textures as tx
from pixnav_data.sim.procgen.palette_v2 import hsv
from pixnav_data.sim.procgen.primitives import Material

FAMILIES = palette_v2.FAMILIES


@dataclass(frozen=True)
class Look:
    """One kind of interior: its share, family weights per surface, colour ranges (h, s, v) and busyness."""

    share: float
    open_top: float
    """probability that a single-storey apartment of this look has no ceiling"""
    wall: dict
    floor: dict
    ceiling: dict
    wall_hsv: tuple
    """(share, (h0, h1), (s0, s1), (v0, v1)) rows: the wall paint colours"""
    floor_hsv: tuple
    fine: float = 1.0
    """texture repeat scale factor (< 1: finer, busier textures)"""
    archetypes: dict | None = None
    """plan archetype weights (None: the planner's shares)"""
    open_plan: float = 0.0
    """probability that any link (no bathroom) is left open: large open spaces"""


_WHITE = (0.55, (0.05, 0.6), (0.0, 0.04), (0.82, 0.97))
_TAN = (0.5, (0.095, 0.12), (0.19, 0.25), (0.56, 0.63))
LOOKS = {
    "clinical": Look(0.2, 0.5, {"paint": 0.85, "plaster": 0.1, "tile": 0.05},
                     {"tile": 0.4, "paint": 0.4, "concrete": 0.1, "stone": 0.1},
                     {"tile": 0.6, "paint": 0.4},
                     (_WHITE, (0.3, (0.05, 0.15), (0.02, 0.08), (0.78, 0.88)),
                      (0.15, (0.0, 1.0), (0.1, 0.3), (0.6, 0.85))),
                     ((0.7, (0.05, 0.6), (0.0, 0.05), (0.8, 0.97)), (0.3, (0.0, 1.0), (0.0, 0.1), (0.36, 0.5)))),
    "office": Look(0.2, 1.0, {"paint": 0.9, "plaster": 0.05, "concrete": 0.05},
                   {"carpet": 0.85, "paint": 0.05, "concrete": 0.1},
                   {"tile": 0.5, "paint": 0.5},
                   ((0.65, *_TAN[1:]), (0.25, (0.06, 0.12), (0.08, 0.2), (0.85, 1.0)), _WHITE),
                   ((1.0, (0.0, 1.0), (0.0, 0.06), (0.3, 0.48)),),
                   archetypes={"office": 0.6, "large": 0.3, "flat": 0.1}, open_plan=0.8),
    "home": Look(0.2, 0.75, {"paint": 0.8, "plaster": 0.1, "wallpaper": 0.1},
                 {"wood": 0.6, "laminate": 0.2, "carpet": 0.1, "tile": 0.1},
                 {"paint": 0.9, "plaster": 0.1},
                 ((0.45, (0.0, 1.0), (0.0, 0.04), (0.38, 0.5)), _WHITE, (0.3, *_TAN[1:]),
                  (0.1, (0.0, 1.0), (0.15, 0.4), (0.4, 0.75))),
                 ((1.0, (0.05, 0.1), (0.2, 0.4), (0.45, 0.8)),), fine=0.7),
    "shop": Look(0.2, 1.0, {"paint": 0.45, "wallpaper": 0.45, "tile": 0.1},
                 {"wood": 0.7, "laminate": 0.2, "tile": 0.1},
                 {"paint": 1.0},
                 (_WHITE, (0.45, (0.05, 0.12), (0.05, 0.2), (0.8, 0.95))),
                 ((1.0, (0.07, 0.11), (0.12, 0.3), (0.7, 0.92)),), fine=0.25,
                 archetypes={"large": 0.5, "office": 0.3, "studio": 0.2}, open_plan=0.9),
    "mixed": Look(0.1, 0.75, {}, {}, {}, (), ()),
}
"""the looks v3 draws from; "mixed" is v2's free mix (its tables and colours)"""


class Palette(palette_v2.Palette):
    """v2's palette drawing within one ``Look`` per apartment."""

    def __init__(self, rng: np.random.Generator):
        super().__init__(rng)
        names = list(LOOKS)
        p = np.array([LOOKS[n].share for n in names])
        self.look_name = names[int(rng.choice(len(names), p=p / p.sum()))]
        self.look = LOOKS[self.look_name]
        self.open_top, self.archetypes, self.open_plan = self.look.open_top, self.look.archetypes, self.look.open_plan
        pale = hsv(rng.uniform(0.55, 0.6), rng.uniform(0.05, 0.2), rng.uniform(0.85, 1.0))
        self.glass = self._keep(Material(color=pale), "paint")
        if self.look_name == "shop":
            self.plain, self.contrast = 0.0, float(rng.uniform(1.6, 2.4))
        elif self.look_name != "mixed":
            self.plain = float(rng.uniform(0.6, 1.0))

    def tables(self, surface: str, wet: bool) -> dict:
        """The look's family weights of ``surface``; v2's for wet rooms and for the mixed look."""
        table = getattr(self.look, surface)
        return table if table and not wet else super().tables(surface, wet)

    def _from(self, rows) -> tuple[float, float, float]:
        """One colour from (share, hue, saturation, value range) rows."""
        r = self.rng
        p = np.array([row[0] for row in rows])
        _, h, s, v = rows[int(r.choice(len(rows), p=p / p.sum()))]
        return hsv(r.uniform(*h), r.uniform(*s), r.uniform(*v))

    def wood_tone(self) -> tuple[float, float, float]:
        """Paler, less saturated wood than v2's; in homes half of it rich hardwood."""
        if self.look_name == "mixed":
            return super().wood_tone()
        r = self.rng
        if self.look_name == "home" and r.random() < 0.5:  # rich, orange-brown hardwood
            return hsv(r.uniform(0.06, 0.09), r.uniform(0.5, 0.72), r.uniform(0.55, 0.75))
        return hsv(r.uniform(0.06, 0.1), r.uniform(0.2, 0.45), r.uniform(0.45, 0.9))

    def accent(self) -> tuple[float, float, float]:
        """A muted colour, warm hues twice as likely (furnishings, books, art)."""
        r = self.rng
        h = r.uniform(0.05, 0.12) if r.random() < 0.5 else r.random()
        return hsv(h, r.uniform(0.1, 0.4), r.uniform(0.3, 0.8))

    def neutral(self, v=(0.78, 1.0), s=(0.0, 0.08)) -> tuple[float, float, float]:
        """A whitish, grey or beige colour with a warm or cool tint (few greens), half of those in the
        light-grey band (0.52-0.74) moved to its nearer edge: real surfaces are white or a darker grey
        far more often than in between."""
        r = self.rng
        warm = r.random() < 0.7
        h = r.uniform(0.05, 0.15) if warm else r.uniform(0.5, 0.65)  # warm or cool tints, few greens
        sat, val = r.uniform(*s) * (1.0 if warm else 0.4), r.uniform(*v)
        if 0.52 < val < 0.74 and r.random() < 0.5:
            val = 0.5 if val < 0.63 else 0.78
        return hsv(h, sat, val)

    def family(self, family: str, surface: str = "wall") -> Material:
        """v2's families, with the look's paint colours, speckled carpet, shelving walls in shops and
        finer textures where the look asks."""
        r = self.rng
        floor = surface == "floor"
        if self.look_name != "mixed" and family == "paint" and surface in ("wall", "floor"):
            return self._keep(Material(color=self._from(self.look.floor_hsv if floor else self.look.wall_hsv)), family)
        if family == "carpet" and floor and (self.look_name == "office" or r.random() < 0.3):
            tex = tx.speckle(r, size=64, density=r.uniform(0.6, 0.9), contrast=r.uniform(0.8, 1.0))
            c = hsv(r.uniform(0.0, 1.0), r.uniform(0.0, 0.06), r.uniform(0.6, 0.85))
            return self._keep(Material(c, tex, float(r.uniform(0.15, 0.35))), family)
        if family == "wallpaper" and self.look_name == "shop" and r.random() < 0.6:
            tex = tx.book_spines(r, size=128, rows=int(r.integers(3, 6)))
            return self._keep(Material((1, 1, 1), tex, float(r.uniform(1.2, 2.0))), family)
        m = super().family(family, surface)
        if self.look.fine < 1.0 and m.texture is not None and family in ("wood", "laminate", "wallpaper", "tile"):
            k = self.look.fine * r.uniform(0.8, 1.25)
            self.family_of.pop(id(m))
            m = self._keep(replace(m, scale=tuple(float(x) * k for x in np.broadcast_to(m.scale, 2))), family)
        return m

    def art(self, rng: np.random.Generator) -> Material:
        """A picture (a painted texture: busy) or, less often, v2's flat panel."""
        if rng.random() < 0.6:
            return self._keep(Material((1, 1, 1), tx.painting(self.rng), 1.0, anchored=True), "paint")
        return super().art(rng)
