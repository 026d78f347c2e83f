"""Navmesh and geodesics: walkability rules (clearance, erosion, climb, roofs,
holes), islands, and fast-marching accuracy against analytic paths and an
independent solver (scikit-fmm)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from nav_scenes import SHARED_AREAS, cast, raycaster, shared_scene
from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.errors import NavmeshError
from pixnav_data.sim.mesh import SceneMesh
from pixnav_data.sim.navmesh import MAIN_ISLAND, NavMesh
from pixnav_data.sim.procgen.primitives import MeshBuilder, box_room, room_with_wall, step_scene
from pixnav_data.sim.procgen.v1 import build_apartment, generate_apartment

CFG = SimConfig()
ERODE = CFG.agent_radius + CFG.cell_size / 2  # documented erosion distance to a boundary edge


@pytest.fixture(scope="module")
def room():
    return NavMesh.build(box_room(10.0, 10.0), CFG)


@pytest.fixture(scope="module")
def door_room():
    return NavMesh.build(room_with_wall(0.8), CFG)


@pytest.fixture(scope="module")
def two_storey():
    apt = build_apartment(3, two_storey=True)
    return apt, NavMesh.build(apt.mesh, CFG)


# ---------------------------------------------------------------- geodesics


@pytest.mark.parametrize("r", [1.5, 4.0])
def test_open_floor_geodesic_is_euclidean(room, r):
    centre = np.array([0.0, 0.0, 0.0])
    for deg in range(0, 360, 15):
        b = centre + r * np.array([math.cos(math.radians(deg)), 0.0, math.sin(math.radians(deg))])
        g = room.geodesic(centre, b)
        assert abs(g - r) / r < 0.02, (deg, g)
    corner_a, corner_b = np.array([-4.5, 0.0, -4.5]), np.array([4.5, 0.0, 4.5])
    assert room.geodesic(corner_a, corner_b) == pytest.approx(9 * math.sqrt(2), rel=0.02)
    path = room.shortest_path(corner_a, corner_b)
    assert len(path) == 2  # open floor: one straight segment after string pulling
    assert np.allclose(path[[0, -1]], [corner_a, corner_b], atol=1e-5)


def _tangent_path(a, b, q1, q2, e):
    """Length of the shortest path from a to b round the right end of a jamb:
    corners q1 (z < 0) and q2 (z > 0) on the line x = q1.x, inflated by e,
    passed with the jamb on the left (a below the wall, b above it)."""
    ab = q1 - a
    beta = math.atan2(ab[1], ab[0])
    alpha = math.asin(e / np.linalg.norm(ab))
    qb = b - q2
    gamma = math.atan2(qb[1], qb[0])
    alpha2 = math.asin(e / np.linalg.norm(qb))
    arc1 = math.pi / 2 - (beta - alpha)
    arc2 = (gamma + alpha2) - math.pi / 2
    assert arc1 > 0 and arc2 > 0  # the path really bends round both corners
    return (math.sqrt(ab @ ab - e * e) + e * arc1 + (q2[1] - q1[1]) + e * arc2 + math.sqrt(qb @ qb - e * e))


def test_doorway_geodesic_matches_tangent_path(door_room):
    a, b = np.array([-2.0, 0.0, -1.5]), np.array([-1.0, 0.0, 1.5])
    q1, q2 = np.array([-0.4, -0.05]), np.array([-0.4, 0.05])  # left jamb ends of the 0.8 m doorway
    expected = _tangent_path(a[[0, 2]], b[[0, 2]], q1, q2, ERODE)
    assert expected > np.linalg.norm(a - b) + 0.05  # not a straight line
    assert door_room.geodesic(a, b) == pytest.approx(expected, rel=0.03)
    path = door_room.shortest_path(a, b)
    assert np.linalg.norm(np.diff(path, axis=0), axis=1).sum() == pytest.approx(expected, rel=0.03)
    assert np.all([door_room.is_navigable(p) for p in path])


def test_fast_marching_matches_scikit_fmm(door_room):
    """The reference: scikit-fmm's second-order solver on the same single-level mask."""
    skfmm = pytest.importorskip("skfmm")
    nm = door_room
    goal = np.array([1.0, 0.0, -1.2])
    ours = nm.distance_field(goal).values
    mask = np.ones((nm.nx, nm.nz), bool)
    mask[nm.ix, nm.iz] = False
    X = nm.x0 + (np.arange(nm.nx)[:, None] + 0.5) * nm.cell_size
    Z = nm.z0 + (np.arange(nm.nz)[None, :] + 0.5) * nm.cell_size
    r0 = 0.2
    phi = np.ma.MaskedArray(np.hypot(X - goal[0], Z - goal[2]) - r0, mask)
    ref = np.ma.filled(skfmm.distance(phi, dx=nm.cell_size, order=2), np.inf)[nm.ix, nm.iz] + r0
    far = ours > 1.0
    assert far.sum() > 1000
    rel = np.abs(ours[far] - ref[far]) / ref[far]
    assert np.percentile(rel, 99) < 0.005 and rel.max() < 0.01


def test_islands_are_infinitely_far():
    nm = NavMesh.build(room_with_wall(0.0), CFG)
    assert len(nm.islands) == 2
    a, b = np.array([0.0, 0.0, -1.0]), np.array([0.0, 0.0, 1.0])
    assert nm.island_of(a) != nm.island_of(b) and nm.island_of(a) >= 0
    assert nm.geodesic(a, b) == math.inf
    assert nm.distance_field(a).distance(b) == math.inf
    assert nm.shortest_path(a, b).shape == (0, 3)
    assert nm.islands[MAIN_ISLAND] == max(nm.islands)
    for bad in (-1, 2):  # one island check for every method that takes an island id
        for call in (lambda: nm.island_points(bad), lambda: nm.snap(a, island=bad),
                     lambda: nm.sample(np.random.default_rng(0), island=bad)):
            with pytest.raises(NavmeshError, match=f"island {bad} does not exist \\(2 islands\\)"):
                call()


def test_two_storey_floors_joined_by_the_stair(two_storey):
    apt, nm = two_storey
    s = apt.stair
    W, D = apt.size
    lower = nm.snap(np.array([W - 2.0, 0.0, D / 2]))
    upper = nm.snap(np.array([W - 2.0, apt.floor_y[1], D / 2]))
    assert lower[1] == pytest.approx(0.0, abs=1e-3) and upper[1] == pytest.approx(apt.floor_y[1], abs=1e-3)
    assert nm.island_of(lower) == nm.island_of(upper) == 0
    # the stair cells carry the intermediate heights
    x = nm.node_position(np.arange(nm.num_nodes))[:, 0]
    on_stair = (x > s.x0) & (x < s.x1)
    mid = on_stair & (nm.h > 0.5) & (nm.h < apt.floor_y[1] - 0.5)
    assert mid.sum() > 50
    g = nm.geodesic(lower, upper)
    path = nm.shortest_path(lower, upper)
    length = np.linalg.norm(np.diff(path[:, [0, 2]], axis=0), axis=1).sum()
    assert length == pytest.approx(g, rel=0.03)
    # the path climbs the stair: it has points over the stair footprint at mid heights
    dense = np.concatenate([np.linspace(p, q, 20) for p, q in zip(path[:-1], path[1:])])
    over = (dense[:, 0] > s.x0) & (dense[:, 0] < s.x1) & (dense[:, 2] > s.z0) & (dense[:, 2] < s.z_top)
    assert over.sum() > 0
    # and is at least as long as going straight to the stair foot, up its run, and on to the goal
    foot, top = np.array([0.5 * (s.x0 + s.x1), s.z0]), np.array([0.5 * (s.x0 + s.x1), s.z_top])
    bound = np.linalg.norm(lower[[0, 2]] - foot) + (s.z_top - s.z0) + np.linalg.norm(top - upper[[0, 2]])
    assert bound - 2 * (s.x1 - s.x0) <= g <= 1.3 * bound


# ---------------------------------------------------------------- walkability


def _wall_distance(mesh, nm: NavMesh) -> np.ndarray:
    """Horizontal distance from every walkable cell centre to the mesh, by rays
    in 32 directions at three heights between max climb and agent height."""
    scene = raycaster(mesh)
    P = nm.node_position(np.arange(nm.num_nodes))
    out = np.full(len(P), np.inf)
    for a in np.linspace(0, 2 * np.pi, 32, endpoint=False):
        d = np.tile([math.cos(a), 0.0, math.sin(a)], (len(P), 1))
        for lift in (CFG.max_climb + 0.02, 0.5, CFG.agent_height - 0.02):
            out = np.minimum(out, cast(scene, P + [0.0, lift, 0.0], d))
    return out


def test_no_walkable_cell_closer_to_a_wall_than_the_radius():
    mesh = generate_apartment(2)
    nm = NavMesh.build(mesh, CFG)
    d = _wall_distance(mesh, nm)
    assert d.min() >= CFG.agent_radius - 1e-4
    # and erosion is not wildly conservative: many cells sit right at the radius
    assert (d < CFG.agent_radius + 2 * CFG.cell_size).sum() > 500


def test_shared_scene_cells_keep_the_radius(scenes_dir):
    mesh, nm = shared_scene(scenes_dir, "rendu_fireplace_room.glb")
    d = _wall_distance(mesh, nm)
    assert np.mean(d >= CFG.agent_radius - 1e-3) > 0.999


def test_doorway_passes_and_gap_does_not(door_room):
    a, b = np.array([0.0, 0.0, -1.0]), np.array([0.0, 0.0, 1.0])
    assert len(door_room.islands) == 1
    assert door_room.geodesic(a, b) == pytest.approx(2.0, rel=0.02)
    gap = NavMesh.build(room_with_wall(0.3), CFG)
    assert len(gap.islands) == 2 and gap.geodesic(a, b) == math.inf
    assert not gap.is_navigable(np.array([0.0, 0.0, 0.0]))


@pytest.mark.parametrize("height,joined", [(0.4, False), (0.15, True), (CFG.max_climb, True), (0.25, False)])
def test_steps_up_to_max_climb_join(height, joined):
    nm = NavMesh.build(step_scene(height), CFG)
    low, high = np.array([-1.5, 0.0, 0.0]), np.array([1.5, height, 0.0])
    assert nm.is_navigable(low) and nm.is_navigable(high)
    assert nm.snap(high)[1] == pytest.approx(height, abs=1e-4)
    assert (nm.island_of(low) == nm.island_of(high)) == joined
    if not joined:  # a ledge is a boundary: both sides are eroded away from it
        assert not nm.is_navigable(np.array([-0.1, 0.0, 0.0])) and not nm.is_navigable(np.array([0.1, height, 0.0]))


def test_ceiling_top_is_never_a_start(room):
    assert room.roofs_removed >= 1  # the ceiling slab's top was found and dropped
    assert np.all(np.abs(room.h) < 1e-3)
    rng = np.random.default_rng(0)
    assert all(abs(room.sample(rng)[1]) < 1e-3 for _ in range(200))
    assert not room.is_navigable(np.array([0.0, 2.6, 0.0]))


def test_fireplace_room_has_its_floor_not_its_ceiling(scenes_dir):
    _, nm = shared_scene(scenes_dir, "rendu_fireplace_room.glb")
    assert nm.roofs_removed >= 1
    assert nm.h.max() < 1.5  # nothing walkable near the 3 m ceiling
    rng = np.random.default_rng(0)
    assert max(nm.sample(rng)[1] for _ in range(200)) < 1.5


@pytest.mark.parametrize("name", sorted(SHARED_AREAS))
def test_shared_scene_walkable_area(scenes_dir, name):
    _, nm = shared_scene(scenes_dir, name)
    area, tol = SHARED_AREAS[name]
    assert nm.islands[0] == pytest.approx(area, rel=tol)
    assert nm.islands == sorted(nm.islands, reverse=True)
    assert abs(np.median(nm.h)) < 0.1  # all three are single-level at y ~ 0


def test_hole_in_the_floor_is_not_walkable():
    b = MeshBuilder()
    b.add_box((-3.0, -0.1, -2.0), (-0.5, 0.0, 2.0))  # two floor slabs, a 1 m hole between them
    b.add_box((0.5, -0.1, -2.0), (3.0, 0.0, 2.0))
    b.add_box((-3.0, -0.1, 1.5), (3.0, 0.0, 2.0))  # a bridge along one side
    nm = NavMesh.build(b.build(id="hole"), CFG)
    assert not nm.is_navigable(np.array([0.0, 0.0, 0.0]))
    assert len(nm.islands) == 1
    a, c = np.array([-1.5, 0.0, 0.0]), np.array([1.5, 0.0, 0.0])
    assert nm.geodesic(a, c) > 3.0  # round the hole over the bridge, not across it


def test_thin_wall_no_vertical_ray_sees_cuts_the_floor():
    """A zero-thickness wall (one vertical quad) is invisible to vertical rays;
    the horizontal link test must still split the floor and erode along it."""
    floor = MeshBuilder()
    floor.add_box((-3.0, -0.1, -2.0), (3.0, 0.0, 2.0))
    m = floor.build(id="thin-wall")
    quad_v = np.array([[-3.0, 0.0, 0.013], [3.0, 0.0, 0.013], [3.0, 2.0, 0.013], [-3.0, 2.0, 0.013]], np.float32)
    V = np.concatenate([m.vertices, quad_v])
    F = np.concatenate([m.faces, len(m.vertices) + np.array([[0, 1, 2], [0, 2, 3]])])
    mesh = SceneMesh(V, F, np.zeros((len(F), 3, 3), np.float32), np.full(len(F), -1, np.int32), id="thin-wall")
    nm = NavMesh.build(mesh, CFG)
    a, b = np.array([0.0, 0.0, -1.0]), np.array([0.0, 0.0, 1.0])
    assert nm.is_navigable(a) and nm.is_navigable(b) and nm.island_of(a) != nm.island_of(b)
    near = [z for z in np.arange(-0.5, 0.5, 0.01) if nm.is_navigable(np.array([0.0, 0.0, z]))]
    assert min(abs(z - 0.013) for z in near) >= CFG.agent_radius


def test_no_floor_raises_naming_the_scene():
    b = MeshBuilder()
    b.add_box((0.0, 0.0, 0.0), (0.1, 2.0, 3.0))  # a lone wall: its top is too narrow once eroded
    with pytest.raises(NavmeshError, match="lone-wall"):
        NavMesh.build(b.build(id="lone-wall"), CFG)


def test_furniture_blocks_and_low_clearance_excludes():
    b = MeshBuilder()
    b.add_box((-3.0, -0.1, -3.0), (3.0, 0.0, 3.0))
    b.add_box((-0.5, 0.7, -0.5), (0.5, 0.75, 0.5))  # a table top on no legs: too low to stand under
    b.add_box((1.5, 0.0, 1.5), (2.0, 1.0, 2.0))  # a cabinet
    nm = NavMesh.build(b.build(id="furniture"), CFG)
    assert not nm.is_navigable(np.array([0.0, 0.0, 0.0]))
    assert not nm.is_navigable(np.array([1.75, 0.0, 1.75]))
    assert not nm.is_navigable(np.array([0.0, 0.0, 0.6]))  # within the radius of the table's edge
    assert nm.is_navigable(np.array([0.0, 0.0, 0.75]))
    assert nm.is_navigable(np.array([0.0, 0.75, 0.0]))  # the table top itself has headroom (no ceiling)


# ---------------------------------------------------------------- queries


def test_snap_island_of_and_sample(door_room):
    nm = door_room
    inside_wall = np.array([2.0, 0.0, 0.0])
    p = nm.snap(inside_wall)
    assert nm.is_navigable(p) and np.linalg.norm(p - inside_wall) < ERODE + 0.06
    assert nm.island_of(np.array([50.0, 0.0, 0.0])) == -1 and not nm.is_navigable(np.array([0.0, 1.2, -1.0]))
    gap = NavMesh.build(room_with_wall(0.0), CFG)
    far_side = 1 - gap.island_of(np.array([0.0, 0.0, 1.0]))
    q = gap.snap(np.array([0.0, 0.0, 1.0]), island=far_side)
    assert gap.island_of(q) == far_side and q[2] < 0
    rng = np.random.default_rng(0)
    pts = np.array([gap.sample(rng, island=far_side) for _ in range(300)])
    assert all(gap.island_of(p) == far_side for p in pts)
    assert pts[:, 0].std() > 1.0  # spread over the island, not one spot
    with pytest.raises(NavmeshError):
        gap.snap(np.array([np.nan, 0.0, 0.0]))


def test_bounded_field_equals_full_field_inside_band(door_room):
    goal = np.array([1.0, 0.0, -1.2])
    full = door_room.distance_field(goal)
    band = door_room.distance_field(goal, max_distance=2.0)
    inside = full.values <= 2.0 - 1e-9
    assert np.allclose(band.values[inside], full.values[inside])
    assert np.all(np.isinf(band.values[full.values > 2.0 + 0.1]))
    p = np.array([-2.0, 0.0, 1.5])
    assert band.distance(p) == math.inf and math.isfinite(full.distance(p))
    pts = np.array([[0.3, 0.0, -1.0], [-2.0, 0.0, 1.5], [9.0, 0.0, 9.0]])
    assert np.allclose(full.distances(pts), [full.distance(q) for q in pts])


def test_clearance_is_distance_to_eroded_edge(room):
    edge = 5.0 - ERODE  # eroded walkable area of the 10 m room: |x|, |z| <= edge
    assert room.clearance(np.array([0.0, 0.0, 0.0])) == pytest.approx(edge, abs=room.cell_size)
    assert room.clearance(np.array([edge - 0.5, 0.0, 0.0])) == pytest.approx(0.5, abs=room.cell_size)
    assert room.clearance(np.array([edge - 0.01, 0.0, edge - 0.01])) < room.cell_size
    assert room.clearance(np.array([7.0, 0.0, 0.0])) == 0.0


def test_cache_roundtrip_and_top_down_map(door_room, tmp_path):
    f = tmp_path / "nav.npz"
    np.savez(f, **door_room.to_arrays())
    back = NavMesh.from_arrays(np.load(f))
    a, b = np.array([-2.0, 0.0, -1.5]), np.array([-1.0, 0.0, 1.5])
    assert back.geodesic(a, b) == door_room.geodesic(a, b)
    assert np.array_equal(back.clearance_values, door_room.clearance_values)
    m = door_room.top_down_map()
    assert m.island.shape == (door_room.nz, door_room.nx)
    assert (m.island >= 0).sum() == door_room.num_nodes  # one level: every node shows
    assert np.isnan(m.height[m.island < 0]).all()
