"""The figures of docs/procedural.md: random views of procedural apartments (generators v1, v2 and v3)
beside views of the real train and val scenes, and top-down maps of v2 and v3 apartments.

    python scripts/procedural_figures.py --out docs [--scenes-root scenes]
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from pixnav_data.episodes import SceneContext, eye_of
from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.scenes import load_scene, resolve_scenes
from pixnav_data.viz import draw_map

REAL = ("aws_hospital_partial.glb", "willow_garage_office.glb", "rendu_fireplace_room.glb", "aws_bookstore.glb")


def views(spec: str, n: int, seed: int, cfg: SimConfig) -> list[np.ndarray]:
    """n random start views (RGB) of the scenes of one spec, one scene after the other."""
    refs = resolve_scenes([spec])
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        ctx = SceneContext.build(load_scene(refs[i % len(refs)]), cfg, n_threads=1)
        start = ctx.sample_start(rng)
        rgb, _ = ctx.renderer.render_one(eye_of(start, cfg), float(rng.uniform(-math.pi, math.pi)), 0.0)
        out.append(rgb)
    return out


def grid(rows: list[tuple[str, list[np.ndarray]]], path: Path) -> None:
    cols = max(len(v) for _, v in rows)
    fig, axes = plt.subplots(len(rows), cols, figsize=(1.6 * cols, 1.35 * len(rows)), squeeze=False)
    for r, (label, imgs) in enumerate(rows):
        for c in range(cols):
            ax = axes[r, c]
            ax.axis("off")
            if c < len(imgs):
                ax.imshow(imgs[c])
        axes[r, 0].set_title(label, fontsize=7, loc="left")
    fig.tight_layout(pad=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def maps(version: str, seeds: list[int], path: Path, cfg: SimConfig) -> None:
    from pixnav_data.sim.navmesh import NavMesh

    fig, axes = plt.subplots(1, len(seeds), figsize=(3.0 * len(seeds), 3.0))
    for ax, s in zip(np.atleast_1d(axes), seeds):
        ref = resolve_scenes([f"procedural-{version}:1:{s}"])[0]
        mesh = load_scene(ref)
        nm = NavMesh.build(mesh, cfg)
        draw_map(ax, nm, title=f"{version} seed {s}: {nm.walkable_area:.0f} m² walkable")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs", help="folder for the PNGs")
    ap.add_argument("--scenes-root", default="scenes", help="the real scenes (default: scenes)")
    ap.add_argument("--per-row", type=int, default=8, help="views per row")
    args = ap.parse_args()
    cfg = SimConfig()
    out = Path(args.out)
    k = args.per_row
    rows = [("procedural v1", views("procedural-v1:8:0", k, 0, cfg)),
            ("procedural v2", views("procedural-v2:8:0", k, 0, cfg)),
            ("procedural v3", views("procedural-v3:8:0", k, 0, cfg)),
            ("procedural v3 (more)", views("procedural-v3:8:8", k, 1, cfg)),
            ("real train + val scenes", [v for name in REAL
                                         for v in views(str(Path(args.scenes_root) / name), k // len(REAL), 2, cfg)])]
    grid(rows, out / "procedural-views.png")
    maps("v2", [0, 3, 5, 11], out / "procedural-maps.png", cfg)
    maps("v3", [0, 3, 5, 11], out / "procedural-maps-v3.png", cfg)
    print(f"wrote {out / 'procedural-views.png'}, {out / 'procedural-maps.png'} and {out / 'procedural-maps-v3.png'}")


if __name__ == "__main__":
    main()
