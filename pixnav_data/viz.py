"""Pictures people would rather look at than read: top-down maps with
trajectories, first-person views and episode contact sheets (matplotlib, PNG)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .sim.config import Action  # noqa: E402

ACTION_NAMES = {int(a): a.name.lower() for a in Action}
ACTION_GLYPHS = {0: "■", 1: "↑", 2: "↺", 3: "↻", 4: "⤒", 5: "⤓"}


def draw_map(ax, navmesh, level_y: float | None = None, paths=(), goals=(), starts=(), title: str | None = None,
             margin: float = 0.5, legend: bool = True):
    """Walkable cells coloured by island, with paths (list of (K, 3) arrays, each (label, array) or array),
    cropped to the walkable cells, paths and marks (plus ``margin`` metres), with a legend."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    tdm = navmesh.top_down_map(level_y)
    isl = np.ma.masked_less(tdm.island.astype(float), 0)
    x0, z0 = tdm.origin
    nz, nx = tdm.island.shape
    extent = (x0, x0 + nx * tdm.cell_size, z0 + nz * tdm.cell_size, z0)
    ax.imshow(np.zeros_like(isl.filled(0)), cmap="Greys", vmin=0, vmax=1, extent=extent)
    ax.imshow(isl, cmap="tab20", interpolation="nearest", extent=extent, alpha=0.85)
    colors = ["tab:red", "tab:blue", "tab:orange", "tab:purple"]
    handles = [Patch(color=plt.get_cmap("tab20")(0), alpha=0.85,
                     label=f"walkable ({len(np.unique(tdm.island[tdm.island >= 0]))} island(s), one colour each)")]
    pts = []
    for i, p in enumerate(paths):
        label, arr = p if isinstance(p, tuple) else (None, p)
        arr = np.asarray(arr)
        if len(arr):
            ax.plot(arr[:, 0], arr[:, 2], "-", color=colors[i % len(colors)], lw=1.8)
            handles.append(Line2D([], [], color=colors[i % len(colors)], lw=1.8, label=label or "path"))
            pts.append(arr[:, [0, 2]])
    for s in starts:
        ax.plot(s[0], s[2], "o", color="lime", mec="k", ms=7)
        pts.append(np.asarray(s)[None, [0, 2]])
    for g in goals:
        ax.plot(g[0], g[2], "*", color="gold", mec="k", ms=13)
        pts.append(np.asarray(g)[None, [0, 2]])
    if len(starts):
        handles.append(Line2D([], [], marker="o", color="lime", mec="k", ls="", ms=7, label="start"))
    if len(goals):
        handles.append(Line2D([], [], marker="*", color="gold", mec="k", ls="", ms=13, label="goal"))
    rows, cols = np.nonzero(tdm.island >= 0)
    if len(rows):  # crop to the scene: the mesh's bounds often hold much empty space
        pts.append(np.stack([x0 + (cols + 0.5) * tdm.cell_size, z0 + (rows + 0.5) * tdm.cell_size], axis=1))
    if pts:
        allp = np.concatenate(pts)  # (K, 2) x, z
        lo, hi = allp.min(axis=0) - margin, allp.max(axis=0) + margin
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(hi[1], lo[1])  # z grows downwards, as the image is drawn
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_aspect("equal")
    if legend:
        ax.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=2, fontsize=7,
                  frameon=False)
    if title:
        ax.set_title(title, fontsize=9)


def save_map(path: str | Path, navmesh, **kw) -> Path:
    fig, ax = plt.subplots(figsize=(8, 8))
    draw_map(ax, navmesh, **kw)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def save_views(folder: str | Path, rgb: np.ndarray, depth: np.ndarray, prefix: str = "view") -> list[Path]:
    """Write N first-person RGB and depth images (PNG) into ``folder``."""
    import cv2

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for i in range(len(rgb)):
        p = folder / f"{prefix}-{i:02d}-rgb.png"
        cv2.imwrite(str(p), cv2.cvtColor(rgb[i], cv2.COLOR_RGB2BGR))
        out.append(p)
        d = depth[i]
        vis = np.zeros(d.shape + (3,), np.uint8)
        if (d > 0).any():
            top = float(np.percentile(d[d > 0], 99))
            vis = (plt.get_cmap("viridis")(np.clip(d / max(top, 1e-6), 0, 1))[..., :3] * 255).astype(np.uint8)
            vis[d <= 0] = 0
        p = folder / f"{prefix}-{i:02d}-depth.png"
        cv2.imwrite(str(p), cv2.cvtColor(vis, cv2.COLOR_RGB2BGR))
        out.append(p)
    return out


def _mark(ax, r, c, color, marker="+"):
    ax.plot([c], [r], marker, color=color, ms=10, mew=2)


def episode_sheet(path: str | Path, rec, navmesh=None, predicted=None, extra_series=None, max_frames: int = 16,
                  title: str | None = None) -> Path:
    """Contact sheet of one episode: goal image with its mask, frames with the tracked goal
    (and, when given, predicted goal pixels (S, 2) normalised), the actions, and a top-down map."""
    S = rec.num_steps
    idx = np.unique(np.linspace(0, S - 1, min(S, max_frames)).round().astype(int))
    ncol = 6
    nrow = 1 + int(np.ceil(len(idx) / ncol)) + (1 if extra_series is not None else 0)
    fig = plt.figure(figsize=(2.4 * ncol, 2.2 * nrow + 0.6))
    gs = fig.add_gridspec(nrow, ncol)
    ax = fig.add_subplot(gs[0, 0:2])
    overlay = rec.goal_rgb.astype(float) / 255
    m = rec.goal_mask.astype(bool)
    overlay[m] = 0.4 * overlay[m] + 0.6 * np.array([1.0, 0.1, 0.1])
    ax.imshow(overlay)
    ax.set_title(f"goal image + mask, l = {rec.geodesic:.2f} m ({rec.difficulty})", fontsize=8)
    ax.axis("off")
    ax = fig.add_subplot(gs[0, 2:4])
    ax.imshow(rec.goal_depth, cmap="viridis")
    ax.set_title("goal depth", fontsize=8)
    ax.axis("off")
    ax = fig.add_subplot(gs[0, 4:6])
    if navmesh is not None:
        draw_map(ax, navmesh, level_y=float(rec.start_position[1]), paths=[("path", rec.position)],
                 goals=[rec.nav_goal], starts=[rec.start_position])
        ax.set_title("top-down map", fontsize=8)
    else:
        ax.plot(rec.position[:, 0], rec.position[:, 2], "r-")
        ax.plot(*rec.nav_goal[[0, 2]], "*", color="gold", ms=12)
        ax.set_aspect("equal")
        ax.set_title("path (x, z)", fontsize=8)
    H, W = rec.goal_rgb.shape[:2]
    for k, t in enumerate(idx):
        ax = fig.add_subplot(gs[1 + k // ncol, k % ncol])
        ax.imshow(rec.rgb[t])
        if rec.tracked_visible[t]:
            _mark(ax, rec.tracked_pixel[t, 0], rec.tracked_pixel[t, 1], "red")
        if predicted is not None:
            _mark(ax, predicted[t][0] * H - 0.5, predicted[t][1] * W - 0.5, "cyan", "x")
        ax.set_title(f"t={t} {ACTION_NAMES.get(int(rec.action[t]), '?')} d={rec.distance[t]:.2f}", fontsize=7)
        ax.axis("off")
    if extra_series is not None:
        ax = fig.add_subplot(gs[nrow - 1, :])
        for name, series in extra_series.items():
            ax.plot(np.arange(len(series)), series, label=name)
        ax.set_xlabel("step")
        ax.legend(fontsize=7)
    acts = "".join(ACTION_GLYPHS.get(int(a), "?") for a in rec.action)
    fig.suptitle(title or f"{rec.episode_id}  {rec.scene_id}  oracle {'success' if rec.oracle_success else 'failure'}"
                 f"  actions: {acts}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)
