"""Procedural apartments and the box builders: determinism, layout ranges, doorways,
textures, connectivity of the walkable floor (rasterised from the boxes the mesh is
made of), the two-storey stair, and the small test rooms."""

from __future__ import annotations

import hashlib
import subprocess
import sys

import numpy as np
import pytest
from scipy import ndimage

from pixnav_data.sim.mesh import SceneMesh
from pixnav_data.sim.procgen.primitives import BOX_ROOM_COLORS, Material, MeshBuilder, add_wall, box_room, room_with_wall, step_scene
from pixnav_data.sim.procgen.v1 import (DOOR_WIDTH, STAIR_MAX_RISE, UPPER_FLOOR_Y, WALL, build_apartment,
                                 generate_apartment, procedural_hash)

SEEDS = range(8)
AGENT_RADIUS, AGENT_HEIGHT, MAX_CLIMB, CELL = 0.18, 0.88, 0.2, 0.05


@pytest.fixture(scope="module")
def apartments():
    return {s: build_apartment(s) for s in SEEDS}


@pytest.fixture(scope="module")
def two_storey():
    return [build_apartment(s, two_storey=True) for s in (0, 3)]


def digest(mesh: SceneMesh) -> str:
    h = hashlib.sha256()
    for a in (mesh.vertices, mesh.faces, mesh.corner_colors, mesh.face_texture, mesh.face_uv, *mesh.textures):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def box_faces(apt, role_prefix):
    """Face indices of the boxes whose role starts with ``role_prefix`` (12 faces per box, in order)."""
    idx = [i for i, b in enumerate(apt.boxes) if b.role.startswith(role_prefix)]
    return (np.array(idx)[:, None] * 12 + np.arange(12)).ravel()


# --- determinism -------------------------------------------------------------


def test_same_seed_same_arrays_across_processes():
    here = digest(generate_apartment(7))
    code = ("import hashlib, numpy as np; from pixnav_data.sim.procgen.v1 import generate_apartment as g; m = g(7); h = hashlib.sha256()\n"
            "for a in (m.vertices, m.faces, m.corner_colors, m.face_texture, m.face_uv, *m.textures):"
            " h.update(np.ascontiguousarray(a).tobytes())\nprint(h.hexdigest())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == here
    assert digest(generate_apartment(7)) == here
    assert digest(generate_apartment(8)) != here


def test_ids_and_hashes(apartments):
    m = apartments[3].mesh
    assert m.id == "procedural:1:3" and m.up == "y"
    assert m.content_hash == procedural_hash(3) != procedural_hash(4)
    assert generate_apartment(3, two_storey=True).content_hash not in (m.content_hash, "")


# --- layout ------------------------------------------------------------------


def test_footprint_rooms_ceiling_ranges(apartments):
    counts = []
    for apt in apartments.values():
        W, D = apt.size
        assert 10.0 <= W <= 16.0 and 8.0 <= D <= 12.0
        assert 2.5 <= apt.ceiling[0] <= 2.8
        n = len(apt.rooms_on(0))
        assert 3 <= n <= 8
        counts.append(n)
        assert any(r.kind == "corridor" for r in apt.rooms)
        lo, hi = apt.mesh.bounds
        assert lo[1] == pytest.approx(-0.1) and hi[1] == pytest.approx(apt.ceiling[0] + 0.1, abs=1e-5)
    assert len(set(counts)) > 1  # layouts vary with the seed


def test_floor_tops_at_zero_and_walls_closed_boxes(apartments):
    apt = apartments[0]
    floors = [b for b in apt.boxes if b.role == "floor"]
    assert floors and all(b.hi[1] == 0.0 for b in floors)
    walls = [b for b in apt.boxes if b.role == "wall"]
    thin = [min(b.hi[0] - b.lo[0], b.hi[2] - b.lo[2]) for b in walls]
    assert np.allclose(thin, WALL)
    # the mesh is the boxes: 12 outward-wound faces each, so the signed volume is the boxes' volume
    tri = apt.mesh.triangles.astype(np.float64)
    vol = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6
    assert vol == pytest.approx(sum(np.prod(b.hi - b.lo) for b in apt.boxes), rel=1e-4)
    assert apt.mesh.num_faces == 12 * len(apt.boxes)


def _free_interval(apt, door, y):
    """Width of the gap in the door's wall around its centre at height y, measured from the wall boxes."""
    along = 0 if door.along == "x" else 2
    across = 2 - along
    c = door.z if door.along == "x" else door.x
    centre = door.x if door.along == "x" else door.z
    lo, hi = -np.inf, np.inf
    for b in apt.boxes:
        if b.role != "wall" or not (b.lo[across] < c < b.hi[across]) or not (b.lo[1] < y < b.hi[1]):
            continue
        assert not (b.lo[along] < centre < b.hi[along]), "a wall box blocks a doorway"
        if b.hi[along] <= centre:
            lo = max(lo, b.hi[along])
        else:
            hi = min(hi, b.lo[along])
    return hi - lo


def test_doorways_are_open_and_in_range(apartments):
    for apt in apartments.values():
        assert len(apt.doors) >= len(apt.rooms_on(0)) - 1
        for d in apt.doors:
            assert DOOR_WIDTH[0] <= d.width <= DOOR_WIDTH[1]
            assert d.height >= 2.0
            for y in (0.1, 0.9, 1.9):
                assert _free_interval(apt, d, y) == pytest.approx(d.width, abs=1e-6)


def test_textures_on_floors_walls_and_furniture(apartments):
    for apt in list(apartments.values())[:3]:
        m = apt.mesh
        assert (m.face_texture[box_faces(apt, "floor")] >= 0).all()
        assert (m.face_texture[box_faces(apt, "wall")] >= 0).all()
        assert (m.face_texture[box_faces(apt, "ceiling")] >= 0).all()
        furn = box_faces(apt, "furniture")
        assert (m.face_texture[furn] >= 0).mean() > 0.5
        kinds = {b.role.split(":")[1] for b in apt.boxes if b.role.startswith("furniture:")}
        assert len(kinds) >= 6 and {"sofa", "shelf"} <= kinds
        assert len(m.textures) >= 15
        for t in m.textures:
            assert t.dtype == np.uint8 and t.shape in ((64, 64, 3), (128, 128, 3))
            assert t.std() > 2.0  # patterned, not flat
        floor_tex = {int(m.face_texture[f]) for f in box_faces(apt, "floor")}
        assert len(floor_tex) >= 2  # rooms differ
        assert m.face_uv is not None and m.face_uv.shape == (m.num_faces, 3, 2)


def test_uvs_are_in_metres(apartments):
    apt = apartments[1]
    i = next(i for i, b in enumerate(apt.boxes) if b.role == "floor")
    box = apt.boxes[i]
    faces = np.arange(12 * i, 12 * i + 12)
    tri = apt.mesh.triangles[faces]
    top = faces[np.all(np.isclose(tri[:, :, 1], box.hi[1]), axis=1)]
    uv, pos = apt.mesh.face_uv[top].reshape(-1, 2), apt.mesh.vertices[apt.mesh.faces[top]].reshape(-1, 3)
    span_uv = uv.max(0) - uv.min(0)
    span_xz = np.array([np.ptp(pos[:, 0]), np.ptp(pos[:, 2])])
    np.testing.assert_allclose(span_uv * box.material.scale, span_xz, rtol=1e-5)


# --- walkability ---------------------------------------------------------------


def _walk_grid(apt, level, W, D):
    """Free cells (agent disc fits, nothing in its body above max climb) of one storey, plus the grid origin."""
    fy = apt.floor_y[level]
    nx, nz = int(np.ceil(W / CELL)), int(np.ceil(D / CELL))
    occ = np.zeros((nx, nz), bool)
    xs = (np.arange(nx) + 0.5) * CELL
    zs = (np.arange(nz) + 0.5) * CELL
    for b in apt.boxes:
        if b.role in ("floor", "rug") or b.hi[1] <= fy + MAX_CLIMB or b.lo[1] >= fy + AGENT_HEIGHT:
            continue
        if level == 1 and b.role == "stair":
            continue
        ix = (xs > b.lo[0]) & (xs < b.hi[0])
        iz = (zs > b.lo[2]) & (zs < b.hi[2])
        occ[np.ix_(ix, iz)] = True
    inside = np.ones_like(occ)
    inside[[0, -1], :] = inside[:, [0, -1]] = False
    clear = ndimage.distance_transform_edt(~occ & inside) * CELL > AGENT_RADIUS
    return clear, xs, zs


def test_one_connected_island_reaching_every_room_and_long_paths(apartments):
    for apt in apartments.values():
        W, D = apt.size
        clear, xs, zs = _walk_grid(apt, 0, W, D)
        labels, n = ndimage.label(clear, structure=np.ones((3, 3)))
        sizes = np.bincount(labels.ravel())[1:]
        assert n == 1, f"seed {apt.seed}: {n} walkable components, sizes {sorted(sizes)[-5:]}"
        for r in apt.rooms_on(0):
            ix = (xs > r.x0) & (xs < r.x1)
            iz = (zs > r.z0) & (zs < r.z1)
            assert clear[np.ix_(ix, iz)].sum() * CELL**2 > 1.0, f"seed {apt.seed}: room {r.name} has no floor"
        for d in apt.doors:
            assert clear[int(d.x / CELL), int(d.z / CELL)], f"seed {apt.seed}: door at {d.x, d.z} blocked"
        # a geodesic is at least the straight distance: points >= 8 m apart mean 5-8 m paths exist
        px, pz = np.nonzero(clear)
        assert np.ptp(xs[px]) >= 8.0  # the two cells at the x extremes


def test_two_storey_stair_climbable_and_levels_connected(two_storey):
    for apt in two_storey:
        s = apt.stair
        assert s.rise <= STAIR_MAX_RISE and 0.25 <= s.tread <= 0.32
        assert s.rise * s.steps == pytest.approx(UPPER_FLOOR_Y)
        assert 2.6 <= UPPER_FLOOR_Y <= 3.0
        steps = sorted((b for b in apt.boxes if b.role == "stair"), key=lambda b: b.lo[2])
        heights = [0.0] + [b.hi[1] for b in steps] + [UPPER_FLOOR_Y]
        assert np.all(np.diff(heights) > 0) and np.diff(heights).max() <= STAIR_MAX_RISE + 1e-9
        for st in steps:  # headroom over every step: nothing but the stair within agent height above it
            for b in apt.boxes:
                if b is st or b.role == "stair":
                    continue
                overlap = (b.lo[0] < st.hi[0] and b.hi[0] > st.lo[0] and b.lo[2] < st.hi[2] and b.hi[2] > st.lo[2])
                assert not (overlap and b.lo[1] < st.hi[1] + AGENT_HEIGHT and b.hi[1] > st.hi[1]), b.role
        # the slab the last step climbs onto exists right after it
        top = [b for b in apt.boxes if b.role == "floor" and b.hi[1] == pytest.approx(UPPER_FLOOR_Y)
               and b.lo[0] <= s.x0 and b.hi[0] >= s.x1 and b.lo[2] <= s.z_top + 1e-9 < b.hi[2]]
        assert top
        W, D = apt.size
        for level, probe_z in ((0, s.z0 - 0.3), (1, s.z_top + 0.4)):
            clear, xs, zs = _walk_grid(apt, level, W, D)
            labels, n = ndimage.label(clear, structure=np.ones((3, 3)))
            assert n == 1, f"seed {apt.seed} level {level}: {n} components"
            assert clear[int((s.x0 + s.x1) / 2 / CELL), int(probe_z / CELL)]
        assert len(apt.rooms_on(1)) >= 3
        roof = max(b.hi[1] for b in apt.boxes if b.role == "ceiling")
        assert roof == pytest.approx(UPPER_FLOOR_Y + apt.ceiling[1] + 0.1)


def test_furniture_keeps_clear_of_doorways(apartments):
    for apt in apartments.values():
        for d in apt.doors:
            half = d.width / 2 + 0.25
            zone = ((d.x - half, d.z - 0.5, d.x + half, d.z + 0.5) if d.along == "x"
                    else (d.x - 0.5, d.z - half, d.x + 0.5, d.z + half))
            for b in apt.boxes:
                if b.role.startswith("furniture") and b.lo[1] < AGENT_HEIGHT:
                    assert (b.hi[0] <= zone[0] or b.lo[0] >= zone[2] or b.hi[2] <= zone[1] or b.lo[2] >= zone[3])


# --- builders ---------------------------------------------------------------------


def test_box_room_geometry_and_colours():
    m = box_room(4.0, 3.0, height=2.6)
    lo, hi = m.bounds
    np.testing.assert_allclose(lo, [-2.1, -0.1, -1.6], atol=1e-6)
    np.testing.assert_allclose(hi, [2.1, 2.7, 1.6], atol=1e-6)
    c = m.triangles.mean(1)
    up = np.cross(m.triangles[:, 1] - m.triangles[:, 0], m.triangles[:, 2] - m.triangles[:, 0])[:, 1] > 0
    floor_top = np.isclose(c[:, 1], 0.0) & up
    assert floor_top.sum() == 2
    np.testing.assert_allclose(m.corner_colors[floor_top][0, 0], BOX_ROOM_COLORS["floor"], atol=1e-6)
    minus_z = np.isclose(c[:, 2], -1.5) & (np.abs(c[:, 0]) < 2) & (c[:, 1] > 0)
    np.testing.assert_allclose(m.corner_colors[minus_z][0, 0], BOX_ROOM_COLORS["wall-z"], atol=1e-6)
    assert m.face_uv is None and (m.face_texture == -1).all()


def test_room_with_wall_gap_and_step_scene():
    for width in (0.3, 0.9):
        m = room_with_wall(width)
        c = m.triangles
        in_wall = (np.abs(c[..., 2]).max(1) <= 0.05 + 1e-6) & (c[..., 1].min(1) < 1.0)
        xs = np.abs(c[in_wall][..., 0])
        assert xs.min() == pytest.approx(width / 2, abs=1e-6)
    closed = room_with_wall(0.0)
    assert closed.num_faces == box_room(6.0, 4.0).num_faces + 12
    s = step_scene(0.15)
    tops = s.triangles[..., 1].max(1)
    assert np.isclose(tops, 0.15).any()
    plat = np.isclose(s.triangles[..., 1], 0.15).all(1)
    assert s.triangles[plat][..., 0].min() == pytest.approx(0.0) and s.triangles[plat][..., 0].max() == pytest.approx(3.0)


def test_mesh_builder_textures_uvs_and_bad_box():
    tex = np.zeros((4, 4, 3), np.uint8)
    tex[:2] = 255
    mat = Material(texture=tex, scale=0.5)
    b = MeshBuilder()
    b.add_box((0, 0, 0), (1, 1, 1), mat)
    b.add_box((2, 0, 0), (3, 2, 1), mat)
    b.add_box((0, 0, 2), (1, 1, 3), (0.2, 0.4, 0.6))
    m = b.build(id="t")
    assert m.id == "t" and len(m.textures) == 1 and m.num_faces == 36
    assert (m.face_texture[:24] == 0).all() and (m.face_texture[24:] == -1).all()
    np.testing.assert_allclose(m.corner_colors[30], 0 * m.corner_colors[30] + [0.2, 0.4, 0.6], atol=1e-6)
    assert m.face_uv[:12].max() == pytest.approx(2.0)  # 1 m over a 0.5 m repeat
    with pytest.raises(ValueError):
        b.add_box((0, 0, 0), (1, 0, 1))
    with pytest.raises(ValueError):
        MeshBuilder().build()
    openings = add_wall(MeshBuilder(), (0.0, 0.0), (4.0, 0.0), y0=0.0, height=2.5, thickness=0.1,
                        material=None, doors=[(1.0, 0.9, 2.0)])
    assert openings == [(1.0, 0.0, pytest.approx(0.9))]
