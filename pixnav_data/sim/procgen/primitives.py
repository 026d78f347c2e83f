"""Box geometry for procedural scenes and for tests: a mesh builder and small test rooms.

Every builder here returns a ``SceneMesh`` in the world frame (Y up, metres).
Floor surfaces are exact: the top of a ground floor slab is y = 0. Boxes are
closed (12 triangles, outward-facing, counter-clockwise seen from outside) and
carry UVs in metres divided by the material's scale, so a texture tiles at a
real-world size. Symbols: F faces.
"""

from __future__ import annotations

import builtins
from dataclasses import dataclass

import numpy as np

from pixnav_data.sim.mesh import SceneMesh


@dataclass(frozen=True, eq=False)
class Material:
    """Appearance of a box: a flat colour, or a texture tinted by that colour."""

    color: tuple[float, float, float] = (0.7, 0.7, 0.7)
    """RGB in [0, 1]; multiplies the texture when there is one"""
    texture: np.ndarray | None = None
    """(h, w, 3) uint8 RGB, row 0 at the top, or None for a flat colour"""
    scale: float | tuple[float, float] = 1.0
    """metres covered by one texture repeat (u, v)"""
    anchored: bool = False
    """UVs measured from the box's min corner (one picture per face) instead of world origin"""


GREY = Material()


@dataclass(frozen=True, eq=False)
class Box:
    """One axis-aligned box as added to a builder (kept for tests and for the planners)."""

    lo: np.ndarray
    """(3,) min corner"""
    hi: np.ndarray
    """(3,) max corner"""
    material: Material
    role: str
    """what it is: "floor", "wall", "ceiling", "stair", "furniture:bed", ..."""


def _box_template() -> tuple[np.ndarray, np.ndarray]:
    """Unit-cube corners (8, 3) and outward-wound triangles (12, 3) with their face axis (12,)."""
    corners = np.array([[(i >> 0) & 1, (i >> 1) & 1, (i >> 2) & 1] for i in range(8)], dtype=np.float64)
    tris, axes = [], []
    for axis in range(3):
        for side in (0, 1):
            quad = [i for i in range(8) if corners[i, axis] == side]  # 4 corners of this face
            a, b, c, d = quad  # bit order: the two free axes vary as (0,0), (1,0), (0,1), (1,1)
            for t in ((a, b, d), (a, d, c)):
                n = np.cross(corners[t[1]] - corners[t[0]], corners[t[2]] - corners[t[0]])
                out = np.zeros(3)
                out[axis] = 1 if side else -1
                tris.append(t if n @ out > 0 else (t[0], t[2], t[1]))
                axes.append(axis)
    return corners, np.array(tris, dtype=np.int64), np.array(axes, dtype=np.int64)


_CORNERS, _TRIS, _AXES = _box_template()
_UV_AXES = {0: (2, 1), 1: (0, 2), 2: (0, 1)}  # face normal axis -> (u axis, v axis); v is up on walls


class MeshBuilder:
    """Collects textured boxes and builds one SceneMesh from them."""

    def __init__(self):
        self.boxes: list[Box] = []

    def add_box(self, min_xyz, max_xyz, material: Material | tuple | None = None, role: str = "") -> Box:
        """Add a closed box from ``min_xyz`` to ``max_xyz`` (metres); ``material`` a Material or an RGB tuple."""
        lo, hi = np.asarray(min_xyz, dtype=np.float64), np.asarray(max_xyz, dtype=np.float64)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(hi > lo) or not np.all(np.isfinite(lo + hi)):
            raise ValueError(f"box needs finite min < max on every axis, got {lo} .. {hi}")
        if material is None:
            material = GREY
        elif not isinstance(material, Material):
            material = Material(color=tuple(float(c) for c in material))
        box = Box(lo, hi, material, role)
        self.boxes.append(box)
        return box

    def extend(self, boxes) -> None:
        """Add boxes already made (e.g. another builder's ``boxes``)."""
        self.boxes.extend(boxes)

    def build(self, id: str = "", source: str = "", content_hash: str = "") -> SceneMesh:
        """All boxes as one SceneMesh: 8 vertices and 12 faces per box, in insertion order."""
        n = len(self.boxes)
        if n == 0:
            raise ValueError("MeshBuilder.build: no boxes added")
        lo = np.array([b.lo for b in self.boxes])  # (n, 3)
        hi = np.array([b.hi for b in self.boxes])
        verts = lo[:, None, :] + _CORNERS[None] * (hi - lo)[:, None, :]  # (n, 8, 3)
        faces = (_TRIS[None] + 8 * np.arange(n)[:, None, None]).reshape(-1, 3)  # (12n, 3)
        tri_pos = verts[:, _TRIS]  # (n, 12, 3, 3)

        textures, tex_of = [], {}
        face_tex = np.full((n, 12), -1, dtype=np.int32)
        colors = np.empty((n, 12, 3, 3), dtype=np.float32)
        uv = np.zeros((n, 12, 3, 2), dtype=np.float64)
        for i, b in enumerate(self.boxes):
            m = b.material
            colors[i] = np.asarray(m.color, dtype=np.float32)
            if m.texture is None:
                continue
            key = builtins.id(m.texture)  # `id` is this method's scene-id argument
            t = tex_of.get(key)
            if t is None:
                t = tex_of[key] = len(textures)
                textures.append(np.ascontiguousarray(m.texture, dtype=np.uint8))
            face_tex[i] = t
            su, sv = (m.scale, m.scale) if np.isscalar(m.scale) else m.scale
            origin = b.lo if m.anchored else np.zeros(3)
            p = tri_pos[i] - origin  # (12, 3, 3)
            for axis, (ua, va) in _UV_AXES.items():
                sel = _AXES == axis
                uv[i, sel, :, 0] = p[sel, :, ua] / su
                uv[i, sel, :, 1] = p[sel, :, va] / sv
        return SceneMesh(
            vertices=verts.reshape(-1, 3),
            faces=faces,
            corner_colors=colors.reshape(-1, 3, 3),
            face_texture=face_tex.reshape(-1),
            face_uv=uv.reshape(-1, 3, 2) if textures else None,
            textures=textures,
            id=id,
            source=source or id,
            content_hash=content_hash,
        )


def add_wall(builder: MeshBuilder, start, end, *, y0: float, height: float, thickness: float,
             material, doors=(), role: str = "wall") -> list[tuple[float, float, float]]:
    """Add an axis-aligned wall between plan points ``start`` and ``end`` ((x, z), on its centre line).

    ``doors``: (centre offset from ``start`` along the wall, width, door height)
    openings, cut through the full thickness with a lintel above. Returns the
    openings as (x, z) centres plus width: [(x, z, width), ...].
    """
    (x0, z0), (x1, z1) = start, end
    if (x0 != x1) == (z0 != z1):
        raise ValueError(f"wall must be axis-aligned with length > 0: {start} -> {end}")
    along = 0 if z0 == z1 else 2  # the axis the wall runs along
    a0, a1 = (min(x0, x1), max(x0, x1)) if along == 0 else (min(z0, z1), max(z0, z1))
    c = z0 if along == 0 else x0  # centre line coordinate across the wall
    h = thickness / 2

    def box(s0, s1, y_lo, y_hi):
        if s1 - s0 <= 1e-6 or y_hi - y_lo <= 1e-6:
            return
        if along == 0:
            builder.add_box((s0, y_lo, c - h), (s1, y_hi, c + h), material, role)
        else:
            builder.add_box((c - h, y_lo, s0), (c + h, y_hi, s1), material, role)

    cuts = sorted((a0 + off - w / 2, a0 + off + w / 2, dh) for off, w, dh in doors)
    pos, openings = a0, []
    for d0, d1, dh in cuts:
        if d0 < pos - 1e-9 or d1 > a1 + 1e-9:
            raise ValueError(f"door {d0:.2f}..{d1:.2f} does not fit the wall {a0:.2f}..{a1:.2f} or overlaps another")
        box(pos, d0, y0, y0 + height)
        box(d0, d1, y0 + dh, y0 + height)  # lintel
        mid = (d0 + d1) / 2
        openings.append((mid, c, d1 - d0) if along == 0 else (c, mid, d1 - d0))
        pos = d1
    box(pos, a1, y0, y0 + height)
    return openings


BOX_ROOM_COLORS = {
    "floor": (0.55, 0.42, 0.30),
    "ceiling": (0.95, 0.95, 0.95),
    "wall-z": (0.80, 0.30, 0.30),
    "wall+z": (0.30, 0.70, 0.35),
    "wall-x": (0.30, 0.40, 0.80),
    "wall+x": (0.85, 0.80, 0.30),
}
"""Flat colours of ``box_room``: each wall its own, so a test can tell which way a camera looks
(at yaw 0 the agent looks along -Z, at the "wall-z" colour)."""


def _box_room_builder(width: float, depth: float, height: float, wall: float) -> MeshBuilder:
    if min(width, depth, height, wall) <= 0:
        raise ValueError(f"box_room needs positive sizes, got {width}, {depth}, {height}, {wall}")
    b = MeshBuilder()
    hw, hd, t = width / 2, depth / 2, wall
    c = BOX_ROOM_COLORS
    b.add_box((-hw - t, -t, -hd - t), (hw + t, 0.0, hd + t), c["floor"], "floor")
    b.add_box((-hw - t, height, -hd - t), (hw + t, height + t, hd + t), c["ceiling"], "ceiling")
    b.add_box((-hw - t, 0.0, -hd - t), (hw + t, height, -hd), c["wall-z"], "wall")
    b.add_box((-hw - t, 0.0, hd), (hw + t, height, hd + t), c["wall+z"], "wall")
    b.add_box((-hw - t, 0.0, -hd), (-hw, height, hd), c["wall-x"], "wall")
    b.add_box((hw, 0.0, -hd), (hw + t, height, hd), c["wall+x"], "wall")
    return b


def box_room(width: float, depth: float, height: float = 2.5, wall: float = 0.1) -> SceneMesh:
    """An empty closed room: interior x in [-width/2, width/2], z in [-depth/2, depth/2],
    floor top at y = 0, ceiling underside at y = height, walls ``wall`` thick outside that."""
    return _box_room_builder(width, depth, height, wall).build(id=f"box_room:{width}x{depth}x{height}")


def room_with_wall(door_width: float, width: float = 6.0, depth: float = 4.0, height: float = 2.5,
                   wall: float = 0.1, door_height: float = 2.0, door_offset: float = 0.0) -> SceneMesh:
    """A ``box_room`` split by a wall across it at z = 0 with one doorway of ``door_width``
    centred at x = ``door_offset`` (``door_width`` 0: no doorway, two closed rooms).
    The dividing wall spans z in [-wall/2, wall/2]; for doorway and gap tests."""
    b = _box_room_builder(width, depth, height, wall)
    doors = []
    if door_width > 0:
        if abs(door_offset) + door_width / 2 > width / 2:
            raise ValueError(f"doorway {door_width} at x={door_offset} does not fit a {width} m wall")
        doors = [(width / 2 + door_offset, door_width, door_height)]
    add_wall(b, (-width / 2, 0.0), (width / 2, 0.0), y0=0.0, height=height, thickness=wall,
             material=(0.75, 0.75, 0.70), doors=doors)
    return b.build(id=f"room_with_wall:{door_width}")


def step_scene(step_height: float, width: float = 6.0, depth: float = 4.0, height: float = 2.5,
               wall: float = 0.1) -> SceneMesh:
    """A ``box_room`` whose +x half (x in [0, width/2], the full depth) is a platform of
    ``step_height``: floor top y = 0 for x < 0 and y = ``step_height`` for x > 0."""
    if not 0 < step_height < height:
        raise ValueError(f"step_height must be in (0, {height}), got {step_height}")
    b = _box_room_builder(width, depth, height, wall)
    b.add_box((0.0, 0.0, -depth / 2), (width / 2, step_height, depth / 2), (0.45, 0.45, 0.50), "floor")
    return b.build(id=f"step_scene:{step_height}")
