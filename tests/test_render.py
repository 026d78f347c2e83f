"""Camera geometry (pixnav_data.sim.camera) and RGB-D rendering (pixnav_data.sim.render).

Scenes are built by hand where the expected image follows from geometry alone
(a fronto-parallel wall, a floor, a textured quad, a colour-per-corner
triangle); one shared scene checks real textures come through."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pixnav_data.sim import camera
from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.errors import ConfigError, SceneError
from pixnav_data.sim.mesh import SceneMesh
from pixnav_data.sim.render import Renderer, shade_reference
from pixnav_data.sim.scenes import load_mesh

H, W = SimConfig().height, SimConfig().width
HFOV = SimConfig().hfov
F = camera.focal_length(W, HFOV)


def quad(corners, texture=None, uv=None, color=(1.0, 1.0, 1.0)) -> SceneMesh:
    """A two-triangle quad over corners (4, 3) in order; uv (4, 2) per corner if textured."""
    v = np.asarray(corners, dtype=np.float32)
    faces = np.array([[0, 1, 2], [0, 2, 3]])
    cc = np.broadcast_to(np.asarray(color, np.float32), (2, 3, 3)).copy()
    if texture is None:
        return SceneMesh(v, faces, cc, np.full(2, -1))
    return SceneMesh(v, faces, cc, np.zeros(2), np.asarray(uv, np.float32)[faces], [texture])


def wall(z: float = -3.0, half: float = 50.0) -> SceneMesh:
    """A large untextured grey wall in the plane z facing +Z."""
    return quad([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]], color=(0.5, 0.5, 0.5))


def pixel_centres(height=H, width=W) -> np.ndarray:
    """(H*W, 2) continuous (row, col) of every pixel centre, row-major."""
    r, c = np.meshgrid(np.arange(height) + 0.5, np.arange(width) + 0.5, indexing="ij")
    return np.stack([r.ravel(), c.ravel()], 1)


# -- camera ------------------------------------------------------------------


def test_intrinsics_from_hfov():
    K = camera.intrinsics(H, W, HFOV)
    assert K[0, 0] == pytest.approx((W / 2) / math.tan(HFOV / 2))
    assert K[1, 1] == K[0, 0]
    assert (K[0, 2], K[1, 2]) == (W / 2, H / 2)
    with pytest.raises(ConfigError, match="hfov"):
        camera.intrinsics(H, W, math.pi)
    with pytest.raises(ConfigError, match="width"):
        camera.intrinsics(H, 0, HFOV)


def test_rotation_is_proper_and_batched():
    yaws, pitches = np.array([0.3, -2.0, 1.0]), np.array([0.5, -0.2, 0.0])
    R = camera.rotation(yaws, pitches)
    assert R.shape == (3, 3, 3)
    for i in range(3):
        np.testing.assert_allclose(R[i] @ R[i].T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R[i]) == pytest.approx(1.0)
        np.testing.assert_allclose(R[i], camera.rotation(yaws[i], pitches[i]))
    # Camera +X (right) never tilts: pitch is about the camera's own horizontal axis.
    assert np.all(R[:, 1, 0] == 0)


@pytest.mark.parametrize("yaw, point", [(0.0, (0, 0, -5)), (math.pi / 2, (-5, 0, 0)),
                                        (-math.pi / 2, (5, 0, 0)), (math.pi, (0, 0, 5))])
def test_yaw_convention_centres_the_point(yaw, point):
    eye = np.array([1.0, 0.88, 2.0])
    rc, z = camera.project(np.array([point]) + eye, eye, yaw, 0.0, H, W, HFOV)
    np.testing.assert_allclose(rc[0], (H / 2, W / 2), atol=1e-9)
    assert z[0] == pytest.approx(5.0)


def test_positive_yaw_turns_left():
    # A point 45 deg to the left is left of centre; a 45 deg left (positive) turn centres it.
    eye = np.zeros(3)
    p = np.array([[-1.0, 0.0, -1.0]])
    rc0, _ = camera.project(p, eye, 0.0, 0.0, H, W, HFOV)
    rc1, _ = camera.project(p, eye, math.pi / 4, 0.0, H, W, HFOV)
    assert rc0[0, 1] < W / 2
    assert rc1[0, 1] == pytest.approx(W / 2)


def test_fov_edge_lands_on_image_border():
    eye = np.array([0.0, 1.0, 0.0])
    t = math.tan(HFOV / 2)
    pts = eye + np.array([[-t * 4, 0, -4], [t * 4, 0, -4]])
    rc, _ = camera.project(pts, eye, 0.0, 0.0, H, W, HFOV)
    np.testing.assert_allclose(rc[:, 1], [0.0, W], atol=1e-9)
    np.testing.assert_allclose(rc[:, 0], [H / 2, H / 2], atol=1e-9)
    # The first and last columns of rays pass through pixel centres, half a pixel inside the edge.
    d = camera.ray_directions(H, W, HFOV)
    assert d[0, 0, 0] == pytest.approx(-(W / 2 - 0.5) / F) and d[0, -1, 0] == pytest.approx((W / 2 - 0.5) / F)


def test_pitch_moves_point_by_expected_rows():
    eye = np.zeros(3)
    p = np.array([[0.0, 0.0, -5.0]])
    pitch = math.radians(30)
    rc, z = camera.project(p, eye, 0.0, pitch, H, W, HFOV)
    # Looking up by 30 deg puts a straight-ahead point fy * tan(30 deg) rows below the centre.
    assert rc[0, 0] - H / 2 == pytest.approx(F * math.tan(pitch))
    assert rc[0, 1] == pytest.approx(W / 2)
    assert z[0] == pytest.approx(5.0 * math.cos(pitch))
    up = np.array([[0.0, 5.0 * math.tan(pitch), -5.0]])
    rc_up, _ = camera.project(up, eye, 0.0, pitch, H, W, HFOV)
    np.testing.assert_allclose(rc_up[0], (H / 2, W / 2), atol=1e-9)
    rc_down, _ = camera.project(up, eye, 0.0, -pitch, H, W, HFOV)
    assert H / 2 - rc_down[0, 0] == pytest.approx(F * math.tan(2 * pitch))


def test_project_unproject_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(5):
        eye, yaw, pitch = rng.uniform(-5, 5, 3), rng.uniform(-math.pi, math.pi), rng.uniform(-1.0, 1.0)
        rc = rng.uniform([0, 0], [H, W], (50, 2))
        depth = rng.uniform(0.1, 20, 50)
        pts = camera.unproject(rc, depth, eye, yaw, pitch, H, W, HFOV)
        rc2, z2 = camera.project(pts, eye, yaw, pitch, H, W, HFOV)
        np.testing.assert_allclose(rc2, rc, atol=1e-9)
        np.testing.assert_allclose(z2, depth, rtol=1e-12)


def test_ray_directions_hit_their_pixel_centres():
    d = camera.ray_directions(H, W, HFOV).reshape(-1, 3).astype(np.float64)
    assert np.all(d[:, 2] == -1.0)
    rc, z = camera.project(d, np.zeros(3), 0.0, 0.0, H, W, HFOV)
    np.testing.assert_allclose(rc, pixel_centres(), atol=1e-4)


# -- depth -------------------------------------------------------------------


def test_fronto_parallel_wall_depth_is_constant_z():
    r = Renderer(wall(-3.0), n_threads=1)
    _, depth = r.render_one([0.0, 0.0, 0.0], 0.0, 0.0)
    assert depth.shape == (H, W) and depth.dtype == np.float32
    assert abs(depth[H // 2, W // 2] - 3.0) < 1e-3
    # z-depth, not ray length: the corners are as deep as the centre.
    np.testing.assert_allclose(depth, 3.0, atol=1e-3)
    # The same wall seen after a quarter turn to the left, from 2 m in front of it.
    r2 = Renderer(quad([[-4, -50, -50], [-4, -50, 50], [-4, 50, 50], [-4, 50, -50]]), n_threads=1)
    _, d2 = r2.render_one([-2.0, 0.0, 7.0], math.pi / 2, 0.0)
    np.testing.assert_allclose(d2, 2.0, atol=1e-3)


def test_floor_depth_follows_pinhole_formula():
    floor = quad([[-500, 0, 500], [500, 0, 500], [500, 0, -500], [-500, 0, -500]])
    r = Renderer(floor, n_threads=1)
    _, depth = r.render_one([0.0, 0.88, 0.0], 0.0, 0.0)
    rows = np.arange(H) + 0.5 - H / 2
    below = rows > 0
    expected = np.where(below, 0.88 * F / np.where(below, rows, 1.0), 0.0)  # (H,)
    # The row just below the horizon sees the floor 170 m away, where float32 keeps ~1e-5 relative.
    np.testing.assert_allclose(depth, np.broadcast_to(expected[:, None], (H, W)), atol=1e-3, rtol=1e-5)
    # Unprojecting the depth map puts every hit back on the floor.
    hit = depth.ravel() > 0
    pts = camera.unproject(pixel_centres()[hit], depth.ravel()[hit], [0, 0.88, 0], 0.0, 0.0, H, W, HFOV)
    np.testing.assert_allclose(pts[:, 1], 0.0, atol=1e-4)


# -- colour ------------------------------------------------------------------


def test_textured_quad_pixels_match_texture():
    rng = np.random.default_rng(1)
    tex = rng.integers(0, 256, (6, 9, 3), dtype=np.uint8)  # not square, so a u/v swap shows
    # Quad in the plane z = -2 spanning x in [-1, 1], y in [-0.5, 1]; UVs run 0..2 across x
    # (the texture repeats twice) and 0..1 up y.
    x0, x1, y0, y1, zq = -1.0, 1.0, -0.5, 1.0, -2.0
    uv = [[0, 0], [2, 0], [2, 1], [0, 1]]
    colour = (1.0, 0.5, 0.25)
    scene = quad([[x0, y0, zq], [x1, y0, zq], [x1, y1, zq], [x0, y1, zq]], tex, uv, colour)
    rgb, depth = Renderer(scene, n_threads=1).render_one([0.0, 0.0, 0.0], 0.0, 0.0)
    p = camera.unproject(pixel_centres(), np.full(H * W, 2.0), np.zeros(3), 0.0, 0.0, H, W, HFOV)
    inside = (p[:, 0] > x0) & (p[:, 0] < x1) & (p[:, 1] > y0) & (p[:, 1] < y1)
    u = 2 * (p[:, 0] - x0) / (x1 - x0)
    v = (p[:, 1] - y0) / (y1 - y0)
    cu, rv = (u % 1) * tex.shape[1], (1 - v) * tex.shape[0]
    # Leave out pixels within 1e-3 texel of a texel edge, where rounding may go either way.
    clear = inside & (np.abs(cu - np.round(cu)) > 1e-3) & (np.abs(rv - np.round(rv)) > 1e-3)
    assert clear.sum() > 1000
    texel = tex[rv[clear].astype(int), cu[clear].astype(int)].astype(np.float64)
    expected = np.floor(texel * np.array(colour) + 0.5)
    np.testing.assert_array_equal(rgb.reshape(-1, 3)[clear], expected)
    # Both repeats of the texture appear: the left and right halves of the quad agree.
    assert len(np.unique(rgb.reshape(-1, 3)[clear], axis=0)) > 20
    # No hit outside the quad: black and depth 0.
    outside = ~inside
    assert outside.sum() > 1000
    assert np.all(rgb.reshape(-1, 3)[outside] == 0) and np.all(depth.ravel()[outside] == 0)
    np.testing.assert_allclose(depth.ravel()[inside], 2.0, atol=1e-3)


def test_untextured_corner_colours_interpolate():
    corners = np.array([[-1, -1, -2], [1, -1, -2], [0, 1, -2]], np.float32)
    cc = np.array([[[1, 0, 0], [0, 1, 0], [0, 0, 1]]], np.float32)
    scene = SceneMesh(corners, np.array([[0, 1, 2]]), cc, np.array([-1]))
    rgb, depth = Renderer(scene, n_threads=1).render_one([0.0, 0.0, 0.0], 0.0, 0.0)
    p = camera.unproject(pixel_centres(), np.full(H * W, 2.0), np.zeros(3), 0.0, 0.0, H, W, HFOV)[:, :2]
    # Barycentric weights of each pixel's hit point in the triangle.
    a, b, c = corners[:, :2].astype(np.float64)
    T = np.stack([b - a, c - a], 1)  # (2, 2)
    w12 = np.linalg.solve(T, (p - a).T).T  # (HW, 2)
    w = np.concatenate([1 - w12.sum(1, keepdims=True), w12], 1)  # (HW, 3)
    inside = np.all(w > 1e-3, axis=1)
    assert inside.sum() > 1000
    np.testing.assert_allclose(rgb.reshape(-1, 3)[inside], 255 * w[inside], atol=1.0)
    outside = w.min(1) < -1e-3
    assert outside.sum() > 1000
    assert np.all(depth.ravel()[outside] == 0) and np.all(rgb.reshape(-1, 3)[outside] == 0)


def test_nothing_hit_is_black_and_zero_depth():
    r = Renderer(wall(-3.0), n_threads=1)
    rgb, depth = r.render_one([0.0, 0.0, 0.0], math.pi, 0.0)  # facing away from the wall
    assert np.all(rgb == 0) and np.all(depth == 0)
    t, fid = r.cast(np.zeros((2, 3)), np.array([[0, 0, 1.0], [0, 0, -2.0]]))
    assert np.isinf(t[0]) and fid[0] == -1
    assert t[1] == pytest.approx(1.5) and fid[1] in (0, 1)  # t in units of the direction's length


# -- batching, resolution, pixel hits ------------------------------------------


@pytest.mark.shared
def test_batched_render_equals_one_by_one(small_house):
    r = Renderer(small_house, n_threads=1)
    eyes, yaws, pitches = house_poses(small_house, 5)
    rgb, depth = r.render(eyes, yaws, pitches)
    assert rgb.shape == (5, H, W, 3) and depth.shape == (5, H, W)
    for i in range(5):
        rgb1, depth1 = r.render_one(eyes[i], yaws[i], pitches[i])
        np.testing.assert_array_equal(rgb1, rgb[i])
        np.testing.assert_array_equal(depth1, depth[i])


def test_resolution_and_fov_from_config():
    cfg = SimConfig(height=30, width=50, hfov_deg=60.0)
    r = Renderer(wall(-3.0), cfg, n_threads=1)
    rgb, depth = r.render_one([0.0, 0.0, 0.0], 0.0, 0.0)
    assert rgb.shape == (30, 50, 3) and depth.shape == (30, 50)
    # A 0.1 m-wide white post at x = 1 on a black background lands where the 60 deg camera puts it.
    post = quad([[0.95, -5, -3], [1.05, -5, -3], [1.05, 5, -3], [0.95, 5, -3]])
    rgb, _ = Renderer(post, cfg, n_threads=1).render_one([0.0, 0.0, 0.0], 0.0, 0.0)
    col = camera.project(np.array([[1.0, 0.0, -3.0]]), np.zeros(3), 0.0, 0.0, 30, 50, math.radians(60))[0][0, 1]
    lit = np.flatnonzero(rgb[15, :, 0])
    assert lit.min() <= col <= lit.max() + 1
    assert col == pytest.approx(25 + (25 / math.tan(math.radians(30))) / 3)


def test_pixel_hits_agree_with_depth_map():
    floor = quad([[-50, 0, 50], [50, 0, 50], [50, 0, -50], [-50, 0, -50]])
    r = Renderer(floor, n_threads=1)
    eye, yaw, pitch = np.array([1.0, 0.88, -2.0]), 0.7, -0.4
    _, depth = r.render_one(eye, yaw, pitch)
    rows, cols = np.array([40, 60, 119, 0]), np.array([3, 80, 159, 80])
    rc = np.stack([rows + 0.5, cols + 0.5], 1)
    pts, d, fid = r.pixel_hits(eye, yaw, pitch, rc)
    np.testing.assert_allclose(d, depth[rows, cols], atol=1e-5)
    hit = depth[rows, cols] > 0
    assert hit[:3].all() and not hit[3]  # row 0 looks above the horizon
    np.testing.assert_allclose(pts[hit, 1], 0.0, atol=1e-4)
    assert np.isnan(pts[~hit]).all() and np.all(fid[~hit] == -1)


# -- real scene --------------------------------------------------------------


def house_poses(scene: SceneMesh, n: int, seed: int = 0):
    """n poses at 0.88 m over the floor, inside the middle of the scene's footprint."""
    rng = np.random.default_rng(seed)
    lo, hi = scene.bounds
    mid, span = (lo + hi) / 2, (hi - lo) / 4
    eyes = np.stack([rng.uniform(mid[0] - span[0], mid[0] + span[0], n), np.full(n, lo[1] + 0.88),
                     rng.uniform(mid[2] - span[2], mid[2] + span[2], n)], 1)
    return eyes, rng.uniform(-math.pi, math.pi, n), rng.uniform(-0.5, 0.5, n)


@pytest.fixture(scope="module")
def small_house(scenes_dir) -> SceneMesh:
    return load_mesh(scenes_dir / "aws_small_house_nodoors.glb")


@pytest.mark.shared
def test_shared_scene_renders_textures(small_house):
    assert small_house.num_textured_faces > 0
    r = Renderer(small_house, n_threads=1)
    eyes, yaws, pitches = house_poses(small_house, 4)
    rgb, depth = r.render(eyes, yaws, pitches)
    hit = depth > 0
    assert hit.mean() > 0.5
    flat = SceneMesh(small_house.vertices, small_house.faces, small_house.corner_colors,
                     np.full(small_house.num_faces, -1))
    rgb_flat, depth_flat = Renderer(flat, n_threads=1).render(eyes, yaws, pitches)
    np.testing.assert_array_equal(depth_flat, depth)
    # Textures change what is seen: many pixels differ from the material colours alone, and
    # the textured frames have far more distinct colours.
    changed = np.any(rgb != rgb_flat, axis=-1) & hit
    assert changed.mean() > 0.2
    n_tex = len(np.unique(rgb[hit], axis=0))
    n_flat = len(np.unique(rgb_flat[hit], axis=0))
    assert n_tex > 3 * n_flat and n_tex > 1000


@pytest.mark.shared
def test_scene_and_renderer_share_one_copy_of_the_textures(scenes_dir):
    scene = load_mesh(scenes_dir / "aws_hospital_partial.glb")
    before = [t.copy() for t in scene.textures]
    r = Renderer(scene, n_threads=1)
    used = set(np.unique(scene.face_texture[scene.face_texture >= 0]).tolist())
    assert used and all(np.shares_memory(scene.textures[t], r.tables.texels) for t in used)
    assert all(np.array_equal(a, b) for a, b in zip(before, scene.textures))
    own = sum(t.nbytes for t in {id(t): t for t in before}.values())
    assert r.tables.texels.nbytes <= own + 3  # packed once (shared images too), plus the white texel
    rgb, _ = Renderer(scene, n_threads=1).render(*house_poses(scene, 2))  # a second renderer of the rebound scene
    np.testing.assert_array_equal(rgb, r.render(*house_poses(scene, 2))[0])


@pytest.mark.shared
def test_fast_shading_matches_reference(small_house):
    r = Renderer(small_house, n_threads=1)
    eyes, yaws, pitches = house_poses(small_house, 3, seed=1)
    rgb, depth = r.render(eyes, yaws, pitches)
    t_hit, face_id, bary = r.cast_rays(r.rays(eyes, yaws, pitches).reshape(-1, 6))
    rgb_ref, depth_ref = shade_reference(r.tables, t_hit, face_id, bary)
    np.testing.assert_array_equal(depth.ravel(), depth_ref)
    # Floating-point order differs between the two, which may flip a texel on an edge.
    differ = np.any(rgb.reshape(-1, 3) != rgb_ref, axis=1)
    assert differ.mean() < 1e-3
    assert (face_id >= 0).mean() > 0.5


# -- errors ------------------------------------------------------------------


def test_bad_input_raises_named_errors(monkeypatch):
    r = Renderer(wall(), n_threads=1)
    with pytest.raises(ConfigError, match="eyes"):
        r.render(np.zeros((2, 2)), np.zeros(2), np.zeros(2))
    with pytest.raises(ConfigError, match="eyes"):
        r.render(np.full((1, 3), np.nan), np.zeros(1), np.zeros(1))
    with pytest.raises(ConfigError, match="yaws/pitches"):
        r.render(np.zeros((2, 3)), np.zeros(3), np.zeros(2))
    with pytest.raises(ConfigError, match="yaw/pitch"):
        r.render(np.zeros((1, 3)), [np.inf], [0.0])
    with pytest.raises(ConfigError, match="n_threads"):
        Renderer(wall(), n_threads=-1)
    monkeypatch.setenv("OMP_NUM_THREADS", "two")
    with pytest.raises(ConfigError, match="OMP_NUM_THREADS"):
        Renderer(wall())
    monkeypatch.setenv("OMP_NUM_THREADS", "3")
    assert Renderer(wall()).n_threads == 3
    monkeypatch.delenv("OMP_NUM_THREADS")
    assert Renderer(wall()).n_threads == 0
    no_uv = quad([[-1, -1, -2], [1, -1, -2], [1, 1, -2], [-1, 1, -2]], np.zeros((2, 2, 3), np.uint8),
                 [[0, 0], [1, 0], [1, 1], [0, 1]])
    no_uv.face_uv = None
    with pytest.raises(SceneError, match="face_uv"):
        Renderer(no_uv)
    empty = SceneMesh(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros(0), source="empty.glb")
    with pytest.raises(SceneError, match="empty.glb"):
        Renderer(empty)
