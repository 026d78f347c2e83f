"""Materials of generator v2: one draw per surface from the families real interiors have.

``Palette.draw(surface, kind)`` returns a fresh ``Material`` for one surface
(a room's floor, walls or ceiling; a furniture part), drawn from the family
weights of that surface and room kind, at a random colour, scale and contrast;
flat colours (no texture) are a family of their own ("paint"), as in the real
scenes whose walls and floors are plain. ``family_of`` remembers each drawn
material's family, so tests and reports can count them.
"""

from __future__ import annotations

import colorsys

import numpy as np

from pixnav_data.sim.procgen import textures as tx
from pixnav_data.sim.procgen.primitives import Material
from pixnav_data.sim.procgen.room_kinds import WET_KINDS, RoomKind

FAMILIES = ("wood", "laminate", "tile", "carpet", "plaster", "paint", "brick", "wallpaper", "concrete", "stone",
            "fabric")
"""every family v2 draws from; "paint" is a flat colour without texture"""

_FLOOR = {"wood": 0.20, "laminate": 0.14, "tile": 0.14, "carpet": 0.14, "paint": 0.22, "concrete": 0.08, "stone": 0.08}
_FLOOR_WET = {"tile": 0.5, "stone": 0.2, "paint": 0.2, "concrete": 0.1}  # bathrooms, kitchens
_WALL = {"paint": 0.52, "plaster": 0.16, "wallpaper": 0.1, "brick": 0.07, "concrete": 0.06, "wood": 0.04, "tile": 0.05}
_WALL_WET = {"tile": 0.5, "paint": 0.35, "plaster": 0.15}
_CEILING = {"paint": 0.75, "plaster": 0.15, "tile": 0.1}


def hsv(h: float, s: float, v: float) -> tuple[float, float, float]:
    """An RGB colour from hue (wrapped into [0, 1)), saturation and value (clipped to [0, 1])."""
    return tuple(float(c) for c in colorsys.hsv_to_rgb(h % 1.0, min(max(s, 0), 1), min(max(v, 0), 1)))


class Palette:
    """Draws the materials of one apartment from its texture stream."""

    open_top = 0.5
    """share of single-storey apartments built without a ceiling (as several real scans)"""
    archetypes: dict | None = None
    """archetype weights of the apartment's plan (None: the planner's own shares)"""
    open_plan = 0.0
    """probability that a link between any two rooms (no bathroom) is left open"""
    look_name = "mixed"
    """v2 draws every apartment from one free mix (v3 draws a look per apartment)"""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng
        self.plain = float(rng.random())
        """the apartment's style, 0 busy (textures everywhere) .. 1 plain (mostly flat colours)"""
        self.contrast = float(rng.uniform(0.8, 2.2))
        """how strongly its textures are patterned"""
        self.family_of: dict[int, str] = {}
        self.black = self._keep(Material(color=(0.06, 0.06, 0.07)), "paint")
        self.metal = self._keep(Material(color=(0.70, 0.71, 0.73)), "paint")
        self.white = self._keep(Material(color=(0.93, 0.93, 0.91)), "paint")
        self.glass = self._keep(Material(color=(1.0, 1.0, 1.0), texture=tx.sky(rng), scale=(1.5, 1.5), anchored=True),
                                "paint")

    def _c(self, img: np.ndarray, k: float) -> np.ndarray:
        """``img`` at contrast ``k`` times the apartment's."""
        return _contrast(img, k * self.contrast)

    def _keep(self, m: Material, family: str) -> Material:
        self.family_of[id(m)] = family
        return m

    def _pick(self, weights: dict) -> str:
        names = list(weights)
        p = np.array([weights[n] for n in names], dtype=np.float64)
        return names[int(self.rng.choice(len(names), p=p / p.sum()))]

    def neutral(self, v=(0.78, 1.0), s=(0.0, 0.08)) -> tuple[float, float, float]:
        """A whitish, grey or beige colour: most real walls, ceilings and many floors."""
        r = self.rng
        return hsv(r.uniform(0.05, 0.6), r.uniform(*s), r.uniform(*v))

    def accent(self) -> tuple[float, float, float]:
        """Any hue at moderate saturation (accent walls, upholstery, plastic)."""
        r = self.rng
        return hsv(r.random(), r.uniform(0.2, 0.6), r.uniform(0.3, 0.85))

    def wood_tone(self) -> tuple[float, float, float]:
        r = self.rng
        return hsv(r.uniform(0.05, 0.1), r.uniform(0.3, 0.65), r.uniform(0.3, 0.85))

    def tables(self, surface: str, wet: bool) -> dict:
        """Family weights of ``surface`` ("floor", "wall", "ceiling"), of a wet room or not."""
        return {"floor": _FLOOR_WET if wet else _FLOOR, "wall": _WALL_WET if wet else _WALL, "ceiling": _CEILING}[surface]

    def draw(self, surface: str, kind: RoomKind = RoomKind.UNASSIGNED) -> Material:
        """A material for ``surface`` ("floor", "wall", "ceiling") of a room of ``kind``."""
        table = dict(self.tables(surface, kind in WET_KINDS))
        table["paint"] = table.get("paint", 0.0) * (0.3 + 2.5 * self.plain)
        family = self._pick(table)
        if surface == "ceiling" and family == "tile":
            tex = tx.ceiling_tiles(self.rng, self.neutral((0.75, 0.95)), n=2)
            return self._keep(Material((1, 1, 1), tex, float(self.rng.choice([1.2, 1.8, 2.4]))), "tile")
        if family == "paint" and surface == "ceiling":
            return self._keep(Material(color=self.neutral((0.7, 0.97), (0.0, 0.05))), "paint")
        return self.family(family, surface)

    def family(self, family: str, surface: str = "wall") -> Material:
        """One material of a named family, for a floor, wall or furniture part."""
        r = self.rng
        floor = surface == "floor"
        if family == "paint":
            c = self.neutral() if r.random() < 0.75 else self.accent()
            if floor:
                c = self.neutral((0.3, 0.75), (0.0, 0.2))
            return self._keep(Material(color=c), family)
        if family in ("wood", "laminate"):
            contrast = r.uniform(0.4, 1.0) if family == "wood" else r.uniform(0.1, 0.35)
            tex = tx.wood_planks(r, (1, 1, 1), 128, planks=int(r.integers(3, 7)))
            tex = self._c(tex, contrast)
            scale = r.uniform(0.8, 2.0) if floor else r.uniform(0.5, 1.2)
            return self._keep(Material(self.wood_tone(), tex, float(scale)), family)
        if family == "tile":
            c = self.neutral((0.45, 0.95)) if r.random() < 0.7 else self.accent()
            grout = np.clip(np.asarray(c) * r.uniform(0.6, 1.2), 0, 1)
            tex = tx.tiles(r, (1, 1, 1), grout=tuple(grout / np.maximum(c, 1e-3)), size=128,
                           n=int(r.choice([1, 2, 4])), checker=bool(r.random() < 0.12))
            scale = r.uniform(0.3, 1.2) if floor else r.uniform(0.2, 0.8)
            return self._keep(Material(c, self._c(tex, r.uniform(0.3, 1.0)), float(scale)), family)
        if family == "carpet":
            c = self.neutral((0.25, 0.7), (0.0, 0.3)) if r.random() < 0.7 else self.accent()
            return self._keep(Material(c, self._c(tx.carpet(r, (1, 1, 1)), r.uniform(0.2, 0.7)),
                                       float(r.uniform(0.3, 1.0))), family)
        if family == "plaster":
            return self._keep(Material(self.neutral((0.65, 0.95)), self._c(tx.plaster(r, (1, 1, 1), 128),
                                                                               r.uniform(0.2, 0.8)),
                                       float(r.uniform(1.0, 3.0))), family)
        if family == "brick":
            base = hsv(r.uniform(0.0, 0.08), r.uniform(0.1, 0.6), r.uniform(0.35, 0.9))
            mortar = np.clip(np.asarray(self.neutral((0.5, 0.9))) / np.maximum(base, 1e-3), 0, 3)
            tex = tx.bricks(r, (1, 1, 1), mortar=tuple(np.clip(mortar, 0, 1)), size=128, rows=int(r.integers(4, 9)))
            return self._keep(Material(base, tex, float(r.uniform(0.5, 1.3))), family)
        if family == "wallpaper":
            c = self.neutral((0.6, 0.95), (0.0, 0.3))
            c2 = np.clip(np.asarray(c) * r.uniform(0.7, 0.92), 0, 1) if r.random() < 0.7 else self.accent()
            kind = str(r.choice(["stripes", "dots", "diamonds", "leaves"]))
            tex = (tx.wallpaper_stripes(r, c, c2, stripes=int(r.integers(2, 8))) if kind == "stripes"
                   else tx.wallpaper_pattern(r, c, c2, motifs=int(r.integers(2, 7)), kind=kind))
            return self._keep(Material((1, 1, 1), tex, float(r.uniform(0.5, 1.5))), family)
        if family == "concrete":
            c = self.neutral((0.4, 0.8), (0.0, 0.06))
            tex = tx.concrete(r, (1, 1, 1), 128, speckle=r.uniform(0.0, 0.1), seams=int(r.choice([0, 0, 1, 2])))
            return self._keep(Material(c, self._c(tex, r.uniform(0.3, 1.0)), float(r.uniform(1.0, 3.0))), family)
        if family == "stone":
            if r.random() < 0.5:
                c = self.neutral((0.6, 0.95), (0.0, 0.1))
                tex = tx.marble(r, (1, 1, 1), vein=tuple(np.full(3, r.uniform(0.3, 0.7))), size=128,
                                veins=r.uniform(1.5, 4.0))
            else:
                c = self.neutral((0.3, 0.7), (0.0, 0.25))
                tex = tx.flagstone(r, (1, 1, 1), size=128, n=int(r.integers(2, 5)))
            return self._keep(Material(c, tex, float(r.uniform(0.8, 2.0))), family)
        if family == "fabric":
            c = self.accent() if r.random() < 0.5 else self.neutral((0.2, 0.85), (0.0, 0.25))
            tex = self._c(tx.fabric(r, (1, 1, 1), threads=int(r.choice([8, 16]))), r.uniform(0.15, 0.6))
            return self._keep(Material(c, tex, float(r.uniform(0.2, 0.6))), family)
        raise ValueError(f"family: unknown material family {family!r} (known: {', '.join(FAMILIES)})")

    def furniture(self, kinds=("wood", "paint", "laminate")) -> Material:
        """A body material for a furniture piece: wood, a flat paint or laminate, at random (plainer styles: paint)."""
        if "paint" in kinds and self.rng.random() < self.plain * 0.6:
            return self.family("paint", "furniture")
        return self.family(str(self.rng.choice(list(kinds))), "furniture")

    def upholstery(self) -> Material:
        """Fabric, or a flat colour for leather and vinyl."""
        return self.family("fabric" if self.rng.random() < 0.6 else "paint", "furniture")

    def art(self, rng: np.random.Generator) -> Material:
        """A picture, mirror or whiteboard: a flat accent or neutral (``rng`` the caller's stream picks)."""
        return self.flat() if rng.random() < 0.5 else self.flat(self.neutral((0.1, 0.97)))

    def flat(self, color=None) -> Material:
        """A flat colour (given, or an accent)."""
        return self._keep(Material(color=tuple(color) if color is not None else self.accent()), "paint")


def _contrast(img: np.ndarray, k: float) -> np.ndarray:
    """``img`` with its deviation from the mean scaled by ``k`` (k < 1: a calmer texture)."""
    f = img.astype(np.float64)
    mean = f.mean(axis=(0, 1), keepdims=True)
    return np.ascontiguousarray(np.clip(mean + k * (f - mean), 0, 255).astype(np.uint8))
