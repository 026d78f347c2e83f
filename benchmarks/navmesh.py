"""Navmesh, geodesic and oracle figures per scene: build time, walkable area,
islands, distance-field time (full and bounded), geodesic error on open floor,
and the SPF oracle's success / SPL on random start-goal pairs (geodesic 1-8 m).

    OMP_NUM_THREADS=1 python benchmarks/navmesh.py [--scenes scenes/*.glb] [--pairs 200] [--out FILE]

``--out FILE`` also writes the figures as JSON with the machine line (``benchmarks/record.py``).
"""

from __future__ import annotations

import argparse
import glob
import math
import sys
import time
from pathlib import Path

import numpy as np

from pixnav_data.sim.agent import AgentState
from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.navmesh import NavMesh
from pixnav_data.sim.oracle import run_oracle
from pixnav_data.sim.procgen.primitives import box_room
from pixnav_data.sim.scenes import load_mesh

sys.path.insert(0, str(Path(__file__).resolve().parent))
from record import Recorder  # noqa: E402
from timing import median_ms  # noqa: E402


def open_floor_error(cfg: SimConfig) -> tuple[float, float]:
    """(mean, max) relative geodesic error against Euclidean in an empty 10 m room, 1-8 m pairs."""
    nm = NavMesh.build(box_room(10.0, 10.0), cfg)
    rng = np.random.default_rng(0)
    errs = []
    while len(errs) < 200:
        a, b = nm.sample(rng), nm.sample(rng)
        e = math.hypot(a[0] - b[0], a[2] - b[2])
        if 1.0 <= e <= 8.0:
            errs.append(abs(nm.geodesic(a, b) - e) / e)
    return float(np.mean(errs)), float(np.max(errs))


def oracle_figures(nm: NavMesh, cfg: SimConfig, pairs: int) -> dict:
    rng = np.random.default_rng(1)
    sr, spl, steps, t_field, t0 = [], [], [], 0.0, time.perf_counter()
    while len(sr) < pairs:
        goal = nm.sample(rng, 0)
        t1 = time.perf_counter()
        field = nm.distance_field(goal, 9.0)
        t_field += time.perf_counter() - t1
        cand = np.flatnonzero((field.values >= 1.0) & (field.values <= 8.0))
        if len(cand) == 0:
            continue
        start = AgentState(nm.node_position(cand[rng.integers(len(cand))]), float(rng.uniform(-np.pi, np.pi)))
        tr = run_oracle(nm, cfg, start, goal, 500, field=field)
        sr.append(tr.success)
        spl.append(tr.spl)
        steps.append(len(tr.actions))
    total = time.perf_counter() - t0
    return {"sr": np.mean(sr), "spl": np.mean(spl), "steps": np.mean(steps), "seconds": total,
            "field_seconds": t_field}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", nargs="*", default=sorted(glob.glob(str(Path(__file__).resolve().parents[1]
                                                                          / "scenes/*.glb"))),
                    help="mesh files (default: the repository's scenes/*.glb)")
    ap.add_argument("--pairs", type=int, default=200, help="oracle start-goal pairs per scene (default 200)")
    ap.add_argument("--out", type=Path, default=None, help="also write the figures as JSON here")
    args = ap.parse_args()
    rec = Recorder(args.out)
    cfg = SimConfig()
    mean_e, max_e = open_floor_error(cfg)
    rows = []
    print(f"open floor geodesic vs Euclidean (1-8 m): mean {100 * mean_e:.2f} %, max {100 * max_e:.2f} %")
    for path in args.scenes:
        mesh = load_mesh(path)
        t0 = time.perf_counter()
        nm = NavMesh.build(mesh, cfg)
        build = time.perf_counter() - t0
        rng = np.random.default_rng(0)
        goal = nm.sample(rng, 0)
        full = median_ms(lambda: nm.distance_field(goal))
        band = median_ms(lambda: nm.distance_field(goal, 9.0))
        o = oracle_figures(nm, cfg, args.pairs)
        print(f"{Path(path).name}: build {build:.2f} s, walkable {nm.walkable_area:.1f} m² "
              f"(largest island {nm.islands[0]:.1f} m², {len(nm.islands)} islands, {nm.roofs_removed} roofs dropped), "
              f"field full {full:.1f} ms / 9 m band {band:.1f} ms; oracle SR {o['sr']:.3f} SPL {o['spl']:.3f} "
              f"({o['steps']:.1f} steps) over {args.pairs} pairs in {o['seconds']:.1f} s "
              f"(fields {o['field_seconds']:.1f} s)")
        rows.append({"scene": Path(path).name, "build_s": build, "walkable_m2": nm.walkable_area,
                     "islands": len(nm.islands), "field_full_ms": full, "field_band_ms": band,
                     "oracle_sr": float(o["sr"]), "oracle_spl": float(o["spl"]), "pairs": args.pairs})
    rec.write({"open_floor_error_mean": mean_e, "open_floor_error_max": max_e, "scenes": rows})


if __name__ == "__main__":
    main()
