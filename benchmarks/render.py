"""RGB-D frames per second of pixnav_data.sim.render beside Open3D's bare ``cast_rays``
on the same rays, per scene: the real scenes (scenes/, skipped with a
message when absent) and a procedural apartment. Also the navmesh build and
distance-field times per scene, when ``pixnav_data.sim.navmesh`` is there.

Figures are medians over ``--repeats`` random poses (eye 0.88 m above the
floor, y = 0 in these scenes, at a random x, z inside the middle 80 % of the
bounds, random yaw, pitch in {-30, 0, 30} deg). The ratio is render time /
bare cast time (goal: <= 1.5, DESIGN §10). Single frames and batches of 8.

    OMP_NUM_THREADS=1 python benchmarks/render.py [--repeats 30 --threads 1] [--out FILE]

``--out FILE`` also writes the figures as JSON with the machine line (``benchmarks/record.py``).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np
import open3d as o3d

from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.mesh import SceneMesh
from pixnav_data.sim.render import Renderer
from pixnav_data.sim.scenes import load_mesh

sys.path.insert(0, str(Path(__file__).resolve().parent))
from record import Recorder  # noqa: E402

SCENES_DIR = Path(__file__).resolve().parents[1] / "scenes"  # the real scenes the repository ships


def poses(scene: SceneMesh, nav, n: int, rng: np.random.Generator, cfg: SimConfig):
    """n random (eyes (n, 3), yaws (n,), pitches (n,)): eyes camera_height above a navmesh sample,
    or, without a navmesh, above y = 0 at a random x, z inside the middle 80 % of the bounds."""
    if nav is not None:
        feet = np.stack([nav.sample(rng) for _ in range(n)])
    else:
        lo, hi = scene.bounds
        pad = 0.1 * (hi - lo)
        feet = np.stack([rng.uniform(lo[0] + pad[0], hi[0] - pad[0], n), np.zeros(n),
                         rng.uniform(lo[2] + pad[2], hi[2] - pad[2], n)], 1)
    eyes = feet + np.array([0.0, cfg.camera_height, 0.0])
    return eyes, rng.uniform(-math.pi, math.pi, n), rng.choice(np.radians([-30.0, 0.0, 30.0]), n)


def seconds(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def time_render(r: Renderer, eyes, yaws, pitches, batch: int, repeats: int) -> tuple[float, float]:
    """Median seconds per call of (bare cast_rays, full render) on the same rays, interleaved."""
    r.render(eyes[:batch], yaws[:batch], pitches[:batch])  # warm-up (and JIT cache load)
    cast, full = [], []
    for i in range(repeats):
        sl = slice(i * batch, (i + 1) * batch)
        rays = o3d.core.Tensor(r.rays(eyes[sl], yaws[sl], pitches[sl]).reshape(-1, 6))
        cast.append(seconds(lambda: r.raycaster.cast_rays(rays, nthreads=r.n_threads)))
        full.append(seconds(lambda: r.render(eyes[sl], yaws[sl], pitches[sl])))
    return float(np.median(cast)), float(np.median(full))


def bench_scene(name: str, scene: SceneMesh, cfg: SimConfig, args) -> list[dict]:
    """Print the scene's rows and return them (one per batch size) for ``--out``."""
    rng = np.random.default_rng(args.seed)
    nav, nav_line = navmesh_times(scene, cfg, rng)
    t0 = time.perf_counter()
    r = Renderer(scene, cfg, n_threads=args.threads)
    build = time.perf_counter() - t0
    eyes, yaws, pitches = poses(scene, nav, 8 * args.repeats, rng, cfg)
    hit = float((r.render(eyes[:8], yaws[:8], pitches[:8])[1] > 0).mean())
    rows = []
    for batch in (1, 8):
        cast, full = time_render(r, eyes, yaws, pitches, batch, args.repeats)
        print(f"{name:28s} {scene.num_faces:8d} {batch:5d} {1e3 * cast / batch:9.2f} {1e3 * full / batch:9.2f} "
              f"{batch / full:8.1f} {full / cast:6.2f} {hit:5.2f} {build:6.2f}")
        rows.append({"scene": name, "faces": int(scene.num_faces), "batch": batch, "cast_ms": 1e3 * cast / batch,
                     "rgbd_ms": 1e3 * full / batch, "fps": batch / full, "ratio": full / cast, "hit": hit,
                     "init_s": build})
    print(f"{'':28s} {nav_line}")
    return rows


def navmesh_times(scene: SceneMesh, cfg: SimConfig, rng: np.random.Generator):
    """(navmesh or None, a line of figures): build time, and one distance field to a random
    goal over the whole island and bounded at 10 m (an episode needs at most l = 8 m)."""
    try:
        from pixnav_data.sim.navmesh import NavMesh
    except ImportError:
        return None, "navmesh: pixnav_data.sim.navmesh is not there, not timed"
    t0 = time.perf_counter()
    nav = NavMesh.build(scene, cfg)
    build = time.perf_counter() - t0
    goal = nav.sample(rng)
    nav.distance_field(goal, 1.0)  # warm-up (JIT cache load)
    full = seconds(lambda: nav.distance_field(goal))
    bounded = seconds(lambda: nav.distance_field(goal, 10.0))
    return nav, (f"navmesh build {build:.2f} s ({nav.walkable_area:.0f} m2), distance field "
                 f"{full:.3f} s whole island, {bounded:.3f} s within 10 m")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=30, help="timed calls per case (default 30)")
    parser.add_argument("--threads", type=int, default=1, help="Open3D threads, 0 = all cores (default 1)")
    parser.add_argument("--seed", type=int, default=0, help="pose seed (default 0)")
    parser.add_argument("--scenes-dir", type=Path, default=SCENES_DIR, help=f"shared scenes (default {SCENES_DIR})")
    parser.add_argument("--out", type=Path, default=None, help="also write the figures as JSON here")
    args = parser.parse_args()
    rec = Recorder(args.out)
    rows = []
    cfg = SimConfig()
    print(f"{cfg.height}x{cfg.width}, hfov {cfg.hfov_deg} deg, {args.threads} Open3D thread(s), "
          f"median of {args.repeats}")
    print(f"{'scene':28s} {'faces':>8s} {'batch':>5s} {'cast ms':>9s} {'rgbd ms':>9s} {'fps':>8s} "
          f"{'ratio':>6s} {'hit':>5s} {'init s':>6s}")
    if args.scenes_dir.is_dir():
        for path in sorted(args.scenes_dir.glob("*.glb")):
            rows += bench_scene(path.stem, load_mesh(path), cfg, args)
    else:
        print(f"{args.scenes_dir} not found: shared scenes skipped")
    from pixnav_data.sim.procgen import procedural

    rows += bench_scene("procedural apartment 0", procedural.generate("v1", 0), cfg, args)
    rec.write({"repeats": args.repeats, "threads": args.threads, "rows": rows})


if __name__ == "__main__":
    main()
