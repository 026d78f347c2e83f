"""RGB-D rendering on the CPU: Open3D ray casting plus a per-hit texture lookup.

One ray per pixel centre (``camera.ray_directions``) is cast into an Open3D
``RaycastingScene``; each hit is shaded from its triangle: the UV is the
barycentric interpolation of the face's corner UVs (``SceneMesh.face_uv``),
wrapped (repeat) and looked up with **nearest-texel** sampling in trimesh's
convention (v up, texel row = floor((1 - v) * h)); the texel is multiplied by
the barycentric-interpolated ``corner_colors``. Untextured faces take the
corner colours alone. Depth is Habitat's: z-depth along the optical axis in
metres, 0 where nothing was hit; RGB is black there.

Why nearest and not Habitat's filtered lookup: Habitat renders with OpenGL
(linear filtering with mipmaps). At 120 x 160 one pixel covers many texels, so
plain bilinear is no closer to a mipmapped lookup than nearest, and nearest is
one gather per pixel, which is what keeps a frame within 1.5 x the bare cast.

Speed (DESIGN §10): per-face tables (UV origin and edges, colour origin and
edges, texture offset and size) are built once; all textures are packed into
one flat texel array (a white 1 x 1 texel serves untextured faces, so every hit
takes the same path); rays have camera-frame z = -1, so the hit parameter *is*
the z-depth; the rays of all the poses of a call are cast at once; and the
shading is one compiled loop (``_shade``) that writes the RGB and depth
outputs directly. ``shade_reference`` is the readable numpy version the tests
hold it to. The packed texel array is a second copy of the used textures
(about 260 MB for the small house or the hospital). The triangles go to Open3D
as a tensor mesh straight from the ``SceneMesh`` arrays (what converting a
legacy ``TriangleMesh`` gives, without the legacy copy); face id = primitive id.

Threads: Open3D's cast uses ``n_threads`` threads (0 = all cores). The
default is ``OMP_NUM_THREADS`` when set, else 0; with W worker processes give
each ``cores / W`` (DESIGN §10). The shading loop is single-threaded.

Shapes: N poses, H x W image, P = N*H*W rays of a render, R rays of a ``cast``,
F faces, T texels of all textures together.
"""

from __future__ import annotations

import os

import numba
import numpy as np
import open3d as o3d

from . import camera
from .config import SimConfig
from .errors import ConfigError, SceneError
from .mesh import SceneMesh


def default_threads() -> int:
    """Open3D threads when none are given: ``OMP_NUM_THREADS`` if set, else 0 (all cores)."""
    raw = os.environ.get("OMP_NUM_THREADS", "").strip()
    if not raw:
        return 0
    try:
        n = int(raw)
    except ValueError:
        raise ConfigError("OMP_NUM_THREADS", f"must be a positive integer, got {raw!r}") from None
    if n <= 0:
        raise ConfigError("OMP_NUM_THREADS", f"must be a positive integer, got {raw!r}")
    return n


class ShadingTables:
    """Per-face data precomputed for shading; row f describes face f.

    ``uv`` (F, 3, 2) float32: corner-0 UV, then UV1 - UV0 and UV2 - UV0, so a hit at
    barycentrics (b1, b2) has UV = uv[f,0] + b1 uv[f,1] + b2 uv[f,2].
    ``color`` (F, 3, 3) float32: corner-0 colour and the two edges, likewise.
    ``tex`` (F, 3) int64: offset of the face's texture in ``texels``, its width, its height.
    ``texels`` (T, 3) uint8: every texture flattened row-major and concatenated;
    texel 0 is white, the texture of every untextured face. The scene's used textures are
    rebound to views into ``texels`` (same values), so the two share one copy.
    """

    def __init__(self, scene: SceneMesh):
        F = scene.num_faces
        cc = scene.corner_colors
        self.color = np.ascontiguousarray(np.stack([cc[:, 0], cc[:, 1] - cc[:, 0], cc[:, 2] - cc[:, 0]], 1))
        self.uv = np.zeros((F, 3, 2), dtype=np.float32)
        self.tex = np.zeros((F, 3), dtype=np.int64)
        self.tex[:, 1:] = 1  # the white 1 x 1 texel at offset 0
        textured = scene.face_texture >= 0
        if not textured.any():
            self.texels = np.full((1, 3), 255, dtype=np.uint8)
            return
        if scene.face_uv is None:
            raise SceneError(scene.source, f"{int(textured.sum())} textured faces but no face_uv")
        if scene.face_uv.shape != (F, 3, 2):
            raise SceneError(scene.source, f"face_uv must be (F, 3, 2), got {scene.face_uv.shape}")
        if int(scene.face_texture.max()) >= len(scene.textures):
            raise SceneError(scene.source, f"face_texture {int(scene.face_texture.max())} "
                                           f"but only {len(scene.textures)} textures")
        uv = scene.face_uv[textured]
        if not np.all(np.isfinite(uv)):
            raise SceneError(scene.source, "face_uv of a textured face is not finite")
        self.uv[textured] = np.stack([uv[:, 0], uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]], 1)
        used = np.unique(scene.face_texture[textured])
        # Textures shared between materials are packed once (the real scenes reuse images).
        first: dict[int, int] = {}  # id of an image -> its offset in texels
        sharing: dict[int, list[int]] = {}  # id of an image -> the texture slots that hold it
        offset = 1
        table = np.zeros((len(scene.textures), 3), dtype=np.int64)
        for t in used:
            img = scene.textures[t]
            if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8 or img.size == 0:
                raise SceneError(scene.source, f"texture {t} must be a non-empty (h, w, 3) uint8 "
                                               f"array, got {img.dtype} {img.shape}")
            h, w = img.shape[:2]
            if id(img) not in first:
                first[id(img)] = offset
                offset += h * w
            sharing.setdefault(id(img), []).append(int(t))
            table[t] = (first[id(img)], w, h)
        # One allocation, filled a texture at a time; each texture slot is rebound to its view at
        # once, so the decoded original can go before the next is copied: the scene and its
        # renderer hold one copy of the texels, and building them never needs two (an HM3D-sized
        # scene's 60 textures of 2048 x 2048 are 0.75 GB).
        self.texels = np.empty((offset, 3), dtype=np.uint8)
        self.texels[0] = 255
        for slots in sharing.values():
            start, w, h = (int(v) for v in table[slots[0]])
            view = self.texels[start:start + h * w].reshape(h, w, 3)
            view[...] = scene.textures[slots[0]]
            for t in slots:
                scene.textures[t] = view
        self.tex[textured] = table[scene.face_texture[textured]]


@numba.njit(cache=True, nogil=True)
def _make_rays(dirs, eyes, rots, out):  # pragma: no cover - compiled
    """out[n, p] = (eye_n, R_n @ dirs[p]): dirs (HW, 3) f32, eyes (N, 3), rots (N, 3, 3), out (N, HW, 6) f32."""
    for n in range(eyes.shape[0]):
        R = rots[n]
        for p in range(dirs.shape[0]):
            x, y, z = dirs[p, 0], dirs[p, 1], dirs[p, 2]
            o = out[n, p]
            o[0], o[1], o[2] = eyes[n, 0], eyes[n, 1], eyes[n, 2]
            o[3] = R[0, 0] * x + R[0, 1] * y + R[0, 2] * z
            o[4] = R[1, 0] * x + R[1, 1] * y + R[1, 2] * z
            o[5] = R[2, 0] * x + R[2, 1] * y + R[2, 2] * z


@numba.njit(cache=True, nogil=True)
def _shade(t_hit, face_id, bary, uv, color, tex, texels, rgb, depth):  # pragma: no cover - compiled
    """The fast path of ``shade_reference``: writes rgb (P, 3) uint8 and depth (P,) f32 in place."""
    for i in range(t_hit.shape[0]):
        f = face_id[i]
        if f < 0:
            depth[i] = 0.0
            rgb[i, 0] = 0
            rgb[i, 1] = 0
            rgb[i, 2] = 0
            continue
        depth[i] = t_hit[i]
        b1, b2 = np.float64(bary[i, 0]), np.float64(bary[i, 1])  # float64 like the reference
        u = uv[f, 0, 0] + b1 * uv[f, 1, 0] + b2 * uv[f, 2, 0]
        v = uv[f, 0, 1] + b1 * uv[f, 1, 1] + b2 * uv[f, 2, 1]
        w, h = tex[f, 1], tex[f, 2]
        u -= np.floor(u)
        v -= np.floor(v)
        col = min(int(u * w), w - 1)
        row = min(int((1.0 - v) * h), h - 1)
        k = tex[f, 0] + row * w + col
        for ch in range(3):
            c = color[f, 0, ch] + b1 * color[f, 1, ch] + b2 * color[f, 2, ch]
            x = texels[k, ch] * c + 0.5
            rgb[i, ch] = 255 if x >= 255.0 else (0 if x <= 0.0 else np.uint8(x))


def shade_reference(tables: ShadingTables, t_hit, face_id, bary):
    """Readable numpy shading, the reference for ``_shade``.

    t_hit (P,) hit parameter (= z-depth for ``camera.ray_directions`` rays),
    face_id (P,) int (-1 for no hit), bary (P, 2) Open3D's ``primitive_uvs``
    (weights of corners 1 and 2). Returns rgb (P, 3) uint8 and depth (P,) float32.
    """
    hit = face_id >= 0
    f = face_id[hit]
    b = bary[hit].astype(np.float64)  # (h, 2)
    w = np.stack([1.0 - b[:, 0] - b[:, 1], b[:, 0], b[:, 1]], 1)  # (h, 3) corner weights
    c0, c1, c2 = tables.color[f, 0], tables.color[f, 0] + tables.color[f, 1], tables.color[f, 0] + tables.color[f, 2]
    colour = w[:, :1] * c0 + w[:, 1:2] * c1 + w[:, 2:] * c2  # (h, 3)
    uv0, uv1, uv2 = tables.uv[f, 0], tables.uv[f, 0] + tables.uv[f, 1], tables.uv[f, 0] + tables.uv[f, 2]
    uv = w[:, :1] * uv0 + w[:, 1:2] * uv1 + w[:, 2:] * uv2  # (h, 2)
    uv -= np.floor(uv)  # repeat wrap
    width, height = tables.tex[f, 1], tables.tex[f, 2]
    col = np.minimum((uv[:, 0] * width).astype(np.int64), width - 1)
    row = np.minimum(((1.0 - uv[:, 1]) * height).astype(np.int64), height - 1)  # v up, row 0 at the top
    texel = tables.texels[tables.tex[f, 0] + row * width + col]
    rgb = np.zeros((len(face_id), 3), dtype=np.uint8)
    rgb[hit] = np.clip(np.floor(texel * colour + 0.5), 0, 255).astype(np.uint8)
    depth = np.zeros(len(face_id), dtype=np.float32)
    depth[hit] = t_hit[hit]
    return rgb, depth


class Renderer:
    """RGB-D frames of one scene at the camera settings of ``cfg`` (height, width, hfov_deg).

    Every pose is (eye, yaw, pitch): ``eye`` the camera position in world
    metres (agent position + ``cfg.camera_height`` up, not the feet), yaw and
    pitch in radians (``camera`` module conventions). ``raycaster`` is the Open3D
    scene (primitive id = face index). Not thread-safe (the ray buffer is
    reused): one Renderer per thread.
    """

    def __init__(self, scene: SceneMesh, cfg: SimConfig | None = None, n_threads: int | None = None):
        cfg = SimConfig() if cfg is None else cfg
        if scene.num_faces == 0:
            raise SceneError(scene.source, "has no triangles to render")
        if not np.all(np.isfinite(scene.vertices)):
            raise SceneError(scene.source, "has non-finite vertex positions")
        if scene.faces.min() < 0 or scene.faces.max() >= len(scene.vertices):
            raise SceneError(scene.source, "face indices outside the vertex array")
        if n_threads is None:
            n_threads = default_threads()
        if isinstance(n_threads, bool) or not isinstance(n_threads, int) or n_threads < 0:
            raise ConfigError("n_threads", f"must be an integer >= 0 (0 = all cores), got {n_threads!r}")
        self.scene, self.cfg, self.n_threads = scene, cfg, n_threads
        self.height, self.width, self.hfov = cfg.height, cfg.width, cfg.hfov
        self.tables = ShadingTables(scene)
        self._dirs = camera.ray_directions(self.height, self.width, self.hfov).reshape(-1, 3)  # (HW, 3)
        self.raycaster = o3d.t.geometry.RaycastingScene()
        self.raycaster.add_triangles(o3d.core.Tensor(scene.vertices),
                                     o3d.core.Tensor(scene.faces.astype(np.uint32)))
        self._rays = np.empty((0, self.height * self.width, 6), dtype=np.float32)

    # -- rays -------------------------------------------------------------

    def _poses(self, eyes, yaws, pitches):
        eyes = np.asarray(eyes, dtype=np.float64)
        yaws = np.asarray(yaws, dtype=np.float64)
        pitches = np.asarray(pitches, dtype=np.float64)
        if eyes.ndim != 2 or eyes.shape[1] != 3 or len(eyes) == 0:
            raise ConfigError("eyes", f"must have shape (N, 3) with N >= 1, got {eyes.shape}")
        if yaws.shape != (len(eyes),) or pitches.shape != (len(eyes),):
            raise ConfigError("yaws/pitches", f"must have shape ({len(eyes)},), got {yaws.shape} and {pitches.shape}")
        if not np.isfinite(eyes).all():
            raise ConfigError("eyes", "must be finite")
        return eyes, camera.rotation(yaws, pitches)

    def rays(self, eyes, yaws, pitches) -> np.ndarray:
        """The rays of N poses, (N, H*W, 6) float32 [origin, direction]; a buffer reused by the next call.

        Directions have camera-frame z = -1, so a hit parameter is a z-depth.
        """
        eyes, rots = self._poses(eyes, yaws, pitches)
        if len(self._rays) != len(eyes):
            self._rays = np.empty((len(eyes), self.height * self.width, 6), dtype=np.float32)
        _make_rays(self._dirs, eyes, rots, self._rays)
        return self._rays

    def cast_rays(self, rays: np.ndarray):
        """Open3D's cast of contiguous (P, 6) float32 rays [origin, direction], no checks.

        Returns t_hit (P,) float32 (inf = miss), face_id (P,) int32 (-1 = miss) and
        Open3D's barycentrics (P, 2) (weights of corners 1 and 2), views of Open3D's output.
        """
        out = self.raycaster.cast_rays(o3d.core.Tensor.from_numpy(rays), nthreads=self.n_threads)
        # Open3D's INVALID_ID is 2**32 - 1: read as int32 it is -1.
        face_id = out["primitive_ids"].numpy().view(np.int32)
        return out["t_hit"].numpy(), face_id, out["primitive_uvs"].numpy()

    # -- public -----------------------------------------------------------

    def render(self, eyes, yaws, pitches):
        """RGB-D frames of N poses cast together.

        eyes (N, 3) camera positions (agent position + camera_height up), yaws (N,),
        pitches (N,) radians. Returns rgb (N, H, W, 3) uint8 (black where nothing was
        hit) and depth (N, H, W) float32 z-depth in metres (0 where nothing was hit).
        """
        rays = self.rays(eyes, yaws, pitches)
        n = rays.shape[0]
        rgb, depth = self.shade(*self.cast_rays(rays.reshape(-1, 6)))
        return rgb.reshape(n, self.height, self.width, 3), depth.reshape(n, self.height, self.width)

    def shade(self, t_hit, face_id, bary):
        """The hits of ``cast_rays`` (R,) shaded: rgb (R, 3) uint8 and depth (R,) float32."""
        rgb = np.empty((len(t_hit), 3), dtype=np.uint8)
        depth = np.empty(len(t_hit), dtype=np.float32)
        t = self.tables
        _shade(t_hit, face_id, bary, t.uv, t.color, t.tex, t.texels, rgb, depth)
        return rgb, depth

    def cast_view(self, eye, yaw: float, pitch: float) -> "CastView":
        """One pose cast but not shaded yet: its depth now, its RGB when asked (``CastView.rgb``).
        For a view that is often thrown away after looking at its depth (the generator's start
        views); the same depth and RGB as ``render_one``."""
        rays = self.rays(np.asarray(eye, dtype=np.float64)[None], [yaw], [pitch])
        t_hit, face_id, bary = self.cast_rays(rays.reshape(-1, 6))
        # _shade's depth: the hit parameter where a face was hit, 0 elsewhere
        depth = np.where(face_id >= 0, t_hit, np.float32(0.0)).astype(np.float32, copy=False)
        return CastView(self, depth.reshape(self.height, self.width), (t_hit, face_id, bary))

    def cast_pixels(self, eye, yaw: float, pitch: float, pixels: np.ndarray) -> np.ndarray:
        """The depth of some pixels of one pose: pixels (K,) row-major indices, depth (K,) float32
        (0 where nothing was hit), the bits ``cast_view`` gives them (the same float32 rays, and
        Open3D casts each ray alone). What a lazy goal draw casts instead of the whole view."""
        eyes, rots = self._poses(np.asarray(eye, dtype=np.float64)[None], [yaw], [pitch])
        rays = np.empty((1, len(pixels), 6), dtype=np.float32)
        _make_rays(self._dirs[pixels], eyes, rots, rays)
        t_hit, face_id, _ = self.cast_rays(rays.reshape(-1, 6))
        return np.where(face_id >= 0, t_hit, np.float32(0.0)).astype(np.float32, copy=False)

    def render_one(self, eye, yaw: float, pitch: float):
        """One frame: eye (3,) camera position, yaw, pitch radians -> rgb (H, W, 3) uint8, depth (H, W) float32."""
        rgb, depth = self.render(np.asarray(eye, dtype=np.float64)[None], [yaw], [pitch])
        return rgb[0], depth[0]

    def cast(self, origins, directions):
        """First hits of R arbitrary rays: origins (R, 3), directions (R, 3) world.

        Returns t_hit (R,) float32 in units of each direction's length (inf for no
        hit) and face_id (R,) int32 (-1 for no hit).
        """
        o = np.asarray(origins, dtype=np.float32)
        d = np.asarray(directions, dtype=np.float32)
        if o.ndim != 2 or o.shape[1] != 3 or d.shape != o.shape:
            raise ConfigError("origins/directions", f"must both be (R, 3), got {o.shape} and {d.shape}")
        if not (np.isfinite(o).all() and np.isfinite(d).all()):
            raise ConfigError("origins/directions", "must be finite")
        t_hit, face_id, _ = self.cast_rays(np.ascontiguousarray(np.concatenate([o, d], 1)))
        return t_hit, face_id

    def pixel_hits(self, eye, yaw: float, pitch: float, rc):
        """The surface behind continuous pixel coordinates of one pose.

        eye (3,) camera position, yaw/pitch radians, rc (K, 2) (row, col); pixel
        (r, c)'s centre is (r + 0.5, c + 0.5). Returns points (K, 3) float64 world
        (NaN where no hit), depth (K,) float64 z-depth (0 where no hit) and
        face_id (K,) int32 (-1 where no hit).
        """
        eye = camera.check_eye(eye)
        rc = camera.check_points("rc", rc, (2,))
        far = camera.unproject(rc, np.ones(len(rc)), eye, yaw, pitch, self.height, self.width, self.hfov)
        d = far - eye  # (K, 3): direction with camera-frame z = -1, so t = z-depth
        t_hit, face_id = self.cast(np.broadcast_to(eye, d.shape), d)
        hit = face_id >= 0
        depth = np.where(hit, t_hit, 0.0).astype(np.float64)
        points = np.where(hit[:, None], eye + depth[:, None] * d, np.nan)
        return points, depth, face_id


class CastView:
    """A frame cast and not shaded: ``depth`` (H, W) float32 now, ``rgb()`` (H, W, 3) uint8 shaded
    on first use from the kept hits (the same pixels ``Renderer.render`` gives)."""

    def __init__(self, renderer: Renderer, depth: np.ndarray, hits):
        self.depth = depth
        self._renderer, self._hits, self._rgb = renderer, hits, None

    def rgb(self) -> np.ndarray:
        if self._rgb is None:
            r = self._renderer
            self._rgb = r.shade(*self._hits)[0].reshape(r.height, r.width, 3)
            self._hits = None
        return self._rgb
