"""The appearance gap between procedural apartments and real scenes, from image statistics alone.

Renders the same number of random views (agent camera, random yaw, level pitch,
on each scene's largest island) from procedural apartments of each generator
version asked and from the real scenes of the train and val splits
(scenes/ATTRIBUTION.md; never the test scenes), pools each set's
per-image statistics into histograms and prints, per statistic, the distance
of each version's histogram to the real one and the ratio to v1's:

- ``rgb``: joint colour histogram, 4 x 4 x 4 bins (Jensen-Shannon distance)
- ``saturation`` and ``value``: HSV channel histograms, 16 bins (earth mover's, in bin units / bins)
- ``gradient``: Sobel gradient magnitude of the grey image, 16 log-spaced bins (earth mover's)
- ``edges``: Canny edge density per 16 x 16 patch, 12 bins (earth mover's)
- ``uniform``: share of near-uniform 8 x 8 patches (grey std < 3/255) per image, 11 bins (earth mover's)
- ``depth``: depth of every pixel, 0-12 m in 24 bins plus a bin for no hit (earth mover's)

It also prints the benchmark's own noise floor: the distance between two
independent draws of the same set (the real scenes from another camera seed;
each version's apartments from other seeds). A distance at the floor cannot be
told from a perfect match with this many views.

The defaults (800 views; 80 apartments per version, seeds 0-79) keep every
floor well under the distances compared; at 200 views over 20 apartments
v3's own floor (its looks differ a lot between apartments) was as large as
some of its distances. No learned model. About 1.5 minutes on one core:

    OMP_NUM_THREADS=1 python benchmarks/appearance.py [--views 800] [--procgen v1 --procgen v2 --procgen v3] [--json]
        [--out FILE]

``--out FILE`` also writes the table as JSON with the machine line (``benchmarks/record.py``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from pixnav_data.sim.procgen import procedural
from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.navmesh import MAIN_ISLAND, NavMesh
from pixnav_data.sim.render import Renderer
from pixnav_data.sim.scenes import load_mesh

sys.path.insert(0, str(Path(__file__).resolve().parent))
from record import Recorder  # noqa: E402

SCENES_DIR = Path(__file__).resolve().parents[1] / "scenes"  # the real scenes the repository ships
REAL_SCENES = ("aws_hospital_partial.glb", "willow_garage_office.glb",  # train
               "rendu_fireplace_room.glb", "aws_bookstore.glb")  # val
STATS = ("rgb", "saturation", "value", "gradient", "edges", "uniform", "depth")
GRAD_EDGES = np.concatenate([[0.0], np.geomspace(1.0, 1024.0, 16)[1:], [np.inf]])
NAV_CFG = SimConfig(cell_size=0.1)
"""a coarse navmesh is enough to place cameras on walkable floor"""


def sample_views(mesh, n: int, rng: np.random.Generator, cfg: SimConfig):
    """``n`` renders (RGB (n, H, W, 3) uint8, depth (n, H, W) float32) from random walkable poses."""
    nm = NavMesh.build(mesh, NAV_CFG)
    eyes = np.array([nm.sample(rng, island=MAIN_ISLAND) for _ in range(n)]) + [0.0, cfg.camera_height, 0.0]
    yaws = rng.uniform(-np.pi, np.pi, n)
    return Renderer(mesh, cfg, n_threads=1).render(eyes, yaws, np.zeros(n))


def image_counts(rgb: np.ndarray, depth: np.ndarray) -> dict[str, np.ndarray]:
    """Histogram counts of one view, per statistic (unnormalised, so views pool by summing)."""
    q = (rgb // 64).astype(np.int64)
    out = {"rgb": np.bincount((q[..., 0] * 16 + q[..., 1] * 4 + q[..., 2]).ravel(), minlength=64)}
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    out["saturation"] = np.bincount((hsv[..., 1] // 16).ravel(), minlength=16)
    out["value"] = np.bincount((hsv[..., 2] // 16).ravel(), minlength=16)
    grey = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    g = grey.astype(np.float32)
    mag = np.hypot(cv2.Sobel(g, cv2.CV_32F, 1, 0), cv2.Sobel(g, cv2.CV_32F, 0, 1))
    out["gradient"] = np.histogram(mag, GRAD_EDGES)[0]
    edges = cv2.Canny(grey, 50, 150) > 0
    h, w = (edges.shape[0] // 16) * 16, (edges.shape[1] // 16) * 16
    dens = edges[:h, :w].reshape(h // 16, 16, w // 16, 16).mean(axis=(1, 3))
    out["edges"] = np.histogram(dens, np.linspace(0, 0.6, 12).tolist() + [np.inf])[0][:12]
    h, w = (grey.shape[0] // 8) * 8, (grey.shape[1] // 8) * 8
    std = g[:h, :w].reshape(h // 8, 8, w // 8, 8).std(axis=(1, 3))
    share = float((std < 3.0).mean())
    out["uniform"] = np.bincount([min(int(share * 10 + 0.5), 10)], minlength=11)
    d = depth.ravel()
    hit = d > 0
    out["depth"] = np.concatenate([[np.sum(~hit)], np.histogram(np.minimum(d[hit], 11.999), np.linspace(0, 12, 25))[0]])
    return out


def pooled(views) -> dict[str, np.ndarray]:
    """Normalised histograms of a list of (rgb, depth) views, per statistic."""
    total = {k: 0 for k in STATS}
    for rgb, depth in views:
        for k, c in image_counts(rgb, depth).items():
            total[k] = total[k] + c
    return {k: np.asarray(v, dtype=np.float64) / max(float(np.sum(v)), 1.0) for k, v in total.items()}


def js_distance(p: np.ndarray, q: np.ndarray) -> float:
    """Jensen-Shannon distance (base 2, in [0, 1]) between two normalised histograms."""
    m = (p + q) / 2

    def kl(a):
        nz = a > 0
        return float(np.sum(a[nz] * np.log2(a[nz] / m[nz])))

    return float(np.sqrt(max(0.5 * kl(p) + 0.5 * kl(q), 0.0)))


def emd(p: np.ndarray, q: np.ndarray) -> float:
    """Earth mover's distance between two ordered histograms, in bins / number of bins (in [0, 1])."""
    return float(np.abs(np.cumsum(p - q)).sum() / len(p))


def distance(stat: str, p: np.ndarray, q: np.ndarray) -> float:
    return js_distance(p, q) if stat == "rgb" else emd(p, q)


def real_views(n: int, rng, cfg: SimConfig) -> list:
    """``n`` views spread evenly over the real train and val scenes."""
    views = []
    for i, name in enumerate(REAL_SCENES):
        k = n // len(REAL_SCENES) + (1 if i < n % len(REAL_SCENES) else 0)
        rgb, depth = sample_views(load_mesh(SCENES_DIR / name), k, rng, cfg)
        views += list(zip(rgb, depth))
    return views


def procedural_views(version: str, n: int, apartments: int, seed0: int, rng, cfg: SimConfig) -> list:
    """``n`` views spread evenly over ``apartments`` apartments of one generator version."""
    views = []
    for i in range(apartments):
        k = n // apartments + (1 if i < n % apartments else 0)
        rgb, depth = sample_views(procedural.generate(version, seed0 + i), k, rng, cfg)
        views += list(zip(rgb, depth))
    return views


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--views", type=int, default=800, help="views per set (real, and each generator version)")
    ap.add_argument("--apartments", type=int, default=80, help="procedural apartments per version")
    ap.add_argument("--seed0", type=int, default=0, help="first apartment seed")
    ap.add_argument("--procgen", action="append", choices=sorted(procedural.VERSIONS),
                    help="generator version to measure, repeatable (default: every version)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the camera poses")
    ap.add_argument("--json", action="store_true", help="print the table as JSON on stdout")
    ap.add_argument("--out", type=Path, default=None, help="also write the table as JSON here")
    args = ap.parse_args(argv)
    rec = Recorder(args.out)
    if args.views < 1 or args.apartments < 1:
        ap.error("--views and --apartments must be >= 1")
    versions = args.procgen or sorted(procedural.VERSIONS)
    missing = [n for n in REAL_SCENES if not (SCENES_DIR / n).is_file()]
    if missing:
        print(f"real scenes missing under {SCENES_DIR}: {', '.join(missing)}", file=sys.stderr)
        return 1
    cfg = SimConfig()
    t0 = time.perf_counter()
    real = pooled(real_views(args.views, np.random.default_rng(args.seed), cfg))
    again = pooled(real_views(args.views, np.random.default_rng(args.seed + 1), cfg))
    floor = {"real": {s: distance(s, again[s], real[s]) for s in STATS}}
    table = {}
    for v in versions:
        views = procedural_views(v, args.views, args.apartments, args.seed0, np.random.default_rng(args.seed), cfg)
        hist = pooled(views)
        other = pooled(procedural_views(v, args.views, args.apartments, args.seed0 + args.apartments,
                                        np.random.default_rng(args.seed + 1), cfg))
        table[v] = {s: distance(s, hist[s], real[s]) for s in STATS}
        floor[v] = {s: distance(s, other[s], hist[s]) for s in STATS}
        print(f"{v}: {2 * len(views)} views rendered ({time.perf_counter() - t0:.0f} s so far)", file=sys.stderr)
    figures = {"views": args.views, "apartments": args.apartments, "distance": table, "floor": floor}
    rec.write(figures)
    if args.json:
        print(json.dumps(figures, indent=1))
        return 0
    base = "v1" if "v1" in table else None
    head = f"{'statistic':<11}" + "".join(f"{v:>10}" for v in versions)
    head += "".join(f"{v + '/v1':>10}" for v in versions if base and v != base)
    print(f"distance to the real train+val scenes ({args.views} views each)")
    print(head)
    for s in STATS:
        row = f"{s:<11}" + "".join(f"{table[v][s]:>10.4f}" for v in versions)
        row += "".join(f"{table[v][s] / max(table[base][s], 1e-12):>10.2f}" for v in versions if base and v != base)
        print(row)
    print(f"\nnoise floor: distance between two independent draws of the same set ({args.views} views each)")
    print(f"{'statistic':<11}" + "".join(f"{k:>10}" for k in floor))
    for s in STATS:
        print(f"{s:<11}" + "".join(f"{floor[k][s]:>10.4f}" for k in floor))
    return 0


if __name__ == "__main__":
    sys.exit(main())
