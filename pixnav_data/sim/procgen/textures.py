"""Procedural textures for the generated apartments, made with numpy from a seed.

Each generator takes a ``numpy.random.Generator`` and returns an (S, S, 3)
uint8 RGB image (row 0 at the top) that tiles seamlessly: every pattern is
periodic over the image, so a face whose UVs run over several repeats shows
no seams. S is the texture size (64 or 128). Colours are RGB floats in [0, 1].
"""

from __future__ import annotations

import numpy as np

SIZE = 64
"""Default texture side in pixels."""


def _to_uint8(img: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray((np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8))


def periodic_noise(rng: np.random.Generator, size: int, cells: int) -> np.ndarray:
    """(size, size) smooth value noise in [0, 1] that tiles, with ``cells`` lattice cells per side."""
    lattice = rng.random((cells, cells))
    t = np.arange(size) * cells / size
    i0 = np.floor(t).astype(int)
    f = t - i0
    f = f * f * (3 - 2 * f)  # smoothstep
    i1 = (i0 + 1) % cells
    rows = lattice[i0] * (1 - f)[:, None] + lattice[i1] * f[:, None]  # (size, cells)
    return rows[:, i0] * (1 - f)[None, :] + rows[:, i1] * f[None, :]


def _fbm(rng, size, octaves=(4, 8, 16)) -> np.ndarray:
    """(size, size) tiling fractal noise, roughly zero-mean in [-0.5, 0.5]."""
    total, weight = np.zeros((size, size)), 0.0
    for k, cells in enumerate(octaves):
        w = 0.5**k
        total += w * periodic_noise(rng, size, min(cells, size))
        weight += w
    return total / weight - 0.5


def wood_planks(rng, color, size: int = SIZE, planks: int = 4) -> np.ndarray:
    """Horizontal planks with grain, per-plank tint and dark seams (covers ``planks`` boards)."""
    color = np.asarray(color, dtype=np.float64)
    y, x = np.mgrid[0:size, 0:size] / size
    plank = np.floor(y * planks).astype(int)
    tint = 0.8 + 0.4 * rng.random(planks)
    phase = rng.random(planks) * 2 * np.pi
    grain = 0.5 + 0.5 * np.sin(2 * np.pi * (y * planks * 6 + 0.6 * np.sin(2 * np.pi * x + phase[plank])))
    shade = tint[plank] * (0.82 + 0.18 * grain) + 0.25 * _fbm(rng, size)
    seam = ((y * planks) % 1.0) < 1.5 / size * planks
    ends = rng.random(planks)  # each plank's butt joint at its own x
    seam |= np.abs(((x - ends[plank]) % 1.0)) < 1.0 / size
    img = color[None, None, :] * shade[..., None]
    img[seam] *= 0.45
    return _to_uint8(img)


def tiles(rng, color, grout=(0.85, 0.85, 0.82), size: int = SIZE, n: int = 2, checker: bool = False) -> np.ndarray:
    """An n x n grid of square tiles with grout lines, per-tile tint, optionally a checkerboard."""
    color = np.asarray(color, dtype=np.float64)
    y, x = np.mgrid[0:size, 0:size] / size
    ti, tj = np.floor(y * n).astype(int), np.floor(x * n).astype(int)
    tint = 0.9 + 0.15 * rng.random((n, n))
    base = color[None, None, :] * tint[ti, tj][..., None]
    if checker:
        dark = ((ti + tj) % 2 == 1)[..., None]
        base = np.where(dark, base * 0.45, base)
    base = base + 0.06 * _fbm(rng, size)[..., None]
    g = 1.5 / size * n
    line = ((y * n) % 1.0 < g) | ((x * n) % 1.0 < g)
    base[line] = np.asarray(grout)
    return _to_uint8(base)


def carpet(rng, color, size: int = SIZE) -> np.ndarray:
    """Short-pile carpet: fine per-pixel noise over a soft mottling."""
    color = np.asarray(color, dtype=np.float64)
    fine = rng.random((size, size)) - 0.5
    mottle = _fbm(rng, size, (4, 8))
    shade = 1.0 + 0.25 * fine + 0.35 * mottle
    return _to_uint8(color[None, None, :] * shade[..., None])


def wallpaper_stripes(rng, color, color2, size: int = SIZE, stripes: int = 4) -> np.ndarray:
    """Vertical stripes of two colours with a thin accent line and slight paper noise."""
    c1, c2 = np.asarray(color, dtype=np.float64), np.asarray(color2, dtype=np.float64)
    x = np.arange(size) / size
    band = (np.floor(x * stripes * 2).astype(int) % 2 == 0)
    img = np.where(band[None, :, None], c1, c2) * np.ones((size, 1, 1))
    accent = np.abs(((x * stripes) % 1.0) - 0.5) < 0.6 / size * stripes
    img[:, accent] *= 0.7
    img += 0.05 * _fbm(rng, size)[..., None]
    return _to_uint8(img)


def plaster(rng, color, size: int = SIZE) -> np.ndarray:
    """Painted plaster: low-frequency blotches and a faint grain."""
    color = np.asarray(color, dtype=np.float64)
    shade = 1.0 + 0.18 * _fbm(rng, size, (2, 4, 8)) + 0.04 * (rng.random((size, size)) - 0.5)
    return _to_uint8(color[None, None, :] * shade[..., None])


def fabric(rng, color, size: int = SIZE, threads: int = 16) -> np.ndarray:
    """Woven fabric: a crosshatch of warp and weft threads with a slight colour drift."""
    color = np.asarray(color, dtype=np.float64)
    y, x = np.mgrid[0:size, 0:size] / size
    warp = 0.5 + 0.5 * np.cos(2 * np.pi * threads * x)
    weft = 0.5 + 0.5 * np.cos(2 * np.pi * threads * y)
    over = ((np.floor(x * threads) + np.floor(y * threads)) % 2 == 0)
    weave = np.where(over, warp, weft)
    shade = 0.75 + 0.3 * weave + 0.2 * _fbm(rng, size, (2, 4))
    return _to_uint8(color[None, None, :] * shade[..., None])


def painting(rng, size: int = SIZE) -> np.ndarray:
    """An abstract picture: a few coloured rectangles and discs on a tinted ground (for wall art)."""
    img = np.ones((size, size, 3)) * rng.uniform(0.5, 1.0, 3)
    y, x = np.mgrid[0:size, 0:size] / size
    for _ in range(rng.integers(3, 7)):
        c = rng.random(3)
        if rng.random() < 0.5:
            x0, y0 = rng.random(2) * 0.7
            w, h = rng.uniform(0.1, 0.5, 2)
            img[(x >= x0) & (x < x0 + w) & (y >= y0) & (y < y0 + h)] = c
        else:
            cx, cy, r = rng.uniform(0.2, 0.8), rng.uniform(0.2, 0.8), rng.uniform(0.05, 0.25)
            img[(x - cx) ** 2 + (y - cy) ** 2 < r * r] = c
    border = (x < 0.04) | (x > 0.96) | (y < 0.04) | (y > 0.96)
    img[border] = 0.15
    return _to_uint8(img)


# ---------------------------------------------------------------------------
# generator v2 families (v1's textures above stay as they are: v1 apartments must not change)


def bricks(rng, color, mortar=(0.75, 0.73, 0.68), size: int = SIZE, rows: int = 4, jitter: float = 0.25) -> np.ndarray:
    """Running-bond bricks (two per row, rows offset by half a brick) with mortar joints and per-brick tint."""
    color = np.asarray(color, dtype=np.float64)
    y, x = np.mgrid[0:size, 0:size] / size
    row = np.floor(y * rows).astype(int)
    xs = (x * 2 + 0.5 * (row % 2)) % 2.0
    col = np.floor(xs).astype(int) + 2 * row
    tint = 1.0 + jitter * (rng.random(2 * rows + 2) - 0.5)
    img = color[None, None, :] * tint[col][..., None] + 0.08 * _fbm(rng, size)[..., None]
    g = 1.5 / size
    joint = ((y * rows) % 1.0 < g * rows) | ((xs % 1.0) < g * 2)
    img[joint] = np.asarray(mortar)
    return _to_uint8(img)


def concrete(rng, color, size: int = SIZE, speckle: float = 0.08, seams: int = 0) -> np.ndarray:
    """Cast concrete: soft blotches, fine speckle and optional formwork seams every 1/seams."""
    color = np.asarray(color, dtype=np.float64)
    shade = 1.0 + 0.22 * _fbm(rng, size, (2, 4, 8, 16)) + speckle * (rng.random((size, size)) - 0.5)
    img = color[None, None, :] * shade[..., None]
    if seams:
        y, x = np.mgrid[0:size, 0:size] / size
        img[((y * seams) % 1.0 < 1.0 / size) | ((x * seams) % 1.0 < 1.0 / size)] *= 0.75
    return _to_uint8(img)


def marble(rng, color, vein=(0.35, 0.35, 0.38), size: int = SIZE, veins: float = 3.0) -> np.ndarray:
    """Polished stone: turbulent veins of ``vein`` colour through a mottled ground."""
    color, vein = np.asarray(color, dtype=np.float64), np.asarray(vein, dtype=np.float64)
    y, x = np.mgrid[0:size, 0:size] / size
    turb = _fbm(rng, size, (2, 4, 8))
    v = np.abs(np.sin(2 * np.pi * (veins * x + veins * 0.5 * y + 2.5 * turb)))
    t = np.clip(1.0 - v, 0, 1) ** 6
    img = color[None, None, :] * (1.0 + 0.1 * turb[..., None]) * (1 - t[..., None]) + vein * t[..., None]
    return _to_uint8(img)


def flagstone(rng, color, size: int = SIZE, n: int = 3) -> np.ndarray:
    """Slate or flagstone slabs: a jittered grid of stones, each its own tint, dark joints, rough surface."""
    color = np.asarray(color, dtype=np.float64)
    y, x = np.mgrid[0:size, 0:size] / size
    warp = 0.04 * _fbm(rng, size, (4, 8))
    ti, tj = np.floor((y + warp) * n).astype(int) % n, np.floor((x - warp) * n).astype(int) % n
    tint = 0.75 + 0.5 * rng.random((n, n))
    img = color[None, None, :] * tint[ti, tj][..., None] * (1 + 0.25 * _fbm(rng, size, (8, 16, 32)))[..., None]
    joint = (((y + warp) * n) % 1.0 < 2.0 / size * n) | (((x - warp) * n) % 1.0 < 2.0 / size * n)
    img[joint] *= 0.4
    return _to_uint8(img)


def wallpaper_pattern(rng, color, color2, size: int = SIZE, motifs: int = 4, kind: str = "dots") -> np.ndarray:
    """Patterned paper: a lattice of ``motifs`` x ``motifs`` dots, diamonds or leaves in ``color2`` on ``color``."""
    c1, c2 = np.asarray(color, dtype=np.float64), np.asarray(color2, dtype=np.float64)
    y, x = np.mgrid[0:size, 0:size] / size
    fy, fx = (y * motifs) % 1.0 - 0.5, (x * motifs) % 1.0 - 0.5
    if kind == "dots":
        mask = fx**2 + fy**2 < 0.09
    elif kind == "diamonds":
        mask = np.abs(fx) + np.abs(fy) < 0.3
    else:  # leaves: two crossing ellipses, rows offset
        fx2 = ((x * motifs + 0.5 * np.floor(y * motifs)) % 1.0) - 0.5
        mask = ((fx2 + fy) ** 2 / 0.12 + (fx2 - fy) ** 2 / 0.01 < 1) | ((fx2 - fy) ** 2 / 0.12 + (fx2 + fy) ** 2 / 0.01 < 1)
    img = np.where(mask[..., None], c2, c1) + 0.04 * _fbm(rng, size)[..., None]
    return _to_uint8(img)


def ceiling_tiles(rng, color, size: int = SIZE, n: int = 2) -> np.ndarray:
    """Suspended-ceiling panels: an n x n grid with metal T-bars and a fissured panel surface."""
    color = np.asarray(color, dtype=np.float64)
    y, x = np.mgrid[0:size, 0:size] / size
    img = color[None, None, :] * (1 + 0.06 * (rng.random((size, size)) - 0.5) + 0.08 * _fbm(rng, size))[..., None]
    bar = ((y * n) % 1.0 < 1.5 / size * n) | ((x * n) % 1.0 < 1.5 / size * n)
    img[bar] = color * 0.8
    return _to_uint8(img)


def sky(rng, size: int = SIZE) -> np.ndarray:
    """The view through a window: a bright, washed-out sky over a blurred band of trees or buildings."""
    y = np.mgrid[0:size, 0:size][0] / size
    top, horizon = np.array([0.72, 0.82, 0.95]), np.array([0.95, 0.96, 0.97])
    img = top * (1 - y[..., None]) + horizon * y[..., None]
    band = y > 0.55 + 0.15 * (_fbm(rng, size, (2, 4)) + 0.5)
    ground = np.asarray(rng.choice([[0.35, 0.45, 0.30], [0.55, 0.55, 0.55], [0.60, 0.52, 0.45]]))
    img[band] = ground * (1 + 0.3 * _fbm(rng, size, (4, 8)))[band][:, None]
    return _to_uint8(img)


# ---------------------------------------------------------------------------
# generator v3


def speckle(rng, size: int = SIZE, density: float = 0.4, contrast: float = 0.7) -> np.ndarray:
    """Flecked carpet or terrazzo (grey, times the material colour): a ``density`` share of texels lighter
    or darker than a 0.6 ground, by up to ``contrast`` of the range that is left."""
    u, sign, k = rng.random((size, size)), rng.random((size, size)) < 0.5, rng.uniform(0.5, 1.0, (size, size))
    fleck = np.where(sign, 0.4, -0.6) * contrast * k
    return _to_uint8(np.repeat((0.6 + np.where(u < density, fleck, 0.0))[..., None], 3, axis=2))


def book_spines(rng, size: int = SIZE, rows: int = 4) -> np.ndarray:
    """Shelving seen from the aisle: ``rows`` shelves of book spines of random widths and muted colours
    between light boards (a shop's or library's walls)."""
    img = np.empty((size, size, 3))
    board = rng.uniform(0.75, 0.95, 3).mean() * np.ones(3)
    h = size // rows
    for k in range(rows):
        y0, y1 = k * h, (k + 1) * h if k < rows - 1 else size
        img[y0:y1] = board
        top = y0 + max(1, h // 8)
        x = 0
        while x < size:
            w = int(rng.integers(2, 7))
            c = rng.uniform(0.1, 0.9, 3) * rng.uniform(0.4, 1.0)
            img[top + int(rng.integers(0, max(1, h // 6))):y1 - max(1, h // 16), x:x + w] = c
            x += w + int(rng.integers(0, 2))
    return _to_uint8(img)
