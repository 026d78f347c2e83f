"""How well ``pixnav-gen``'s projection holds: projected seconds and bytes against what the run
then measured (issue 14: seconds within +-25 % on a quiet machine, bytes within +-15 %).

Each case is one real run of ``pixnav_data.generate.generate`` into a temporary folder, with
``--workers`` workers: the projection it made at its start (calibrated on the starts of up to
four of its shards, as ``--dry-run`` prints it) beside the run's own wall time, worker-seconds
(the sum of its shards' seconds, what the projection's per-worker figure predicts) and bytes.
The cases differ in scenes and difficulty mix; the real scenes of scenes/ are used when
they are there. Printed per case and as the median ratio over the cases.

    OMP_NUM_THREADS=1 python benchmarks/projection.py [--workers 2 --episodes 36 --no-shared] [--out FILE]

``--out FILE`` also writes the cases as JSON with the machine line (``benchmarks/record.py``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np

from pixnav_data import generate as gen
from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.scenes import resolve_scenes

sys.path.insert(0, str(Path(__file__).resolve().parent))
from record import Recorder  # noqa: E402

SCENES_DIR = Path(__file__).resolve().parents[1] / "scenes"  # the real scenes the repository ships


def cases(shared: bool, episodes: int) -> list[tuple[str, list[str], tuple[str, ...], int]]:
    """(name, scene specs, difficulties, episodes) of each run."""
    out = [("3 apartments, all difficulties", ["procedural:3:40"], ("easy", "medium", "hard"), episodes),
           ("2 apartments, easy + hard", ["procedural:2:50"], ("easy", "hard"), episodes)]
    if shared and SCENES_DIR.is_dir():
        real = [str(SCENES_DIR / n) for n in ("tb3_house.glb", "aws_bookstore.glb")]
        out.append(("2 real scenes + 1 apartment, all", real + ["procedural:1:60"], ("easy", "medium", "hard"),
                    episodes))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--workers", type=int, default=2, help="workers of each run (default 2)")
    ap.add_argument("--episodes", type=int, default=36, help="episodes of each run (default 36)")
    ap.add_argument("--episodes-per-shard", type=int, default=6, help="episodes per shard (default 6)")
    ap.add_argument("--no-shared", action="store_true", help="procedural scenes only")
    ap.add_argument("--out", type=Path, default=None, help="also write the cases as JSON here")
    args = ap.parse_args()
    rec = Recorder(args.out)
    rows = []
    cfg = SimConfig()
    print(f"{'case':34s} {'proj. worker-s':>15s} {'measured':>9s} {'ratio':>6s} {'proj. wall':>21s} "
          f"{'measured':>9s} {'bytes ratio':>11s}")
    ratios, bratios = [], []
    with tempfile.TemporaryDirectory(prefix="pixnav-bench-proj-") as tmp:
        for k, (name, specs, diffs, n) in enumerate(cases(not args.no_shared, args.episodes)):
            settings = gen.GenSettings(episodes=n, episodes_per_shard=args.episodes_per_shard, seed=k,
                                       difficulties=diffs)
            res = gen.generate(Path(tmp) / f"case{k}", resolve_scenes(specs), settings, cfg, workers=args.workers,
                               progress=False)
            p, m = res["projection"], res["measured"]
            r = m["worker_seconds"] / p["worker_seconds"]
            b = m["bytes"] / p["bytes"]
            ratios.append(r)
            bratios.append(b)
            wall = f"{p['hours'] * 3600:.0f} [{p['hours_low'] * 3600:.0f}, {p['hours_high'] * 3600:.0f}] s"
            print(f"{name[:34]:34s} {p['worker_seconds']:13.1f} s {m['worker_seconds']:7.1f} s {r:6.2f} "
                  f"{wall:>21s} {m['wall_seconds']:7.1f} s {b:11.3f}", flush=True)
            rows.append({"case": name, "projected_worker_s": p["worker_seconds"], "measured_worker_s":
                         m["worker_seconds"], "worker_s_ratio": r, "projected_wall_s": p["hours"] * 3600,
                         "measured_wall_s": m["wall_seconds"], "bytes_ratio": b})
    print(f"\nmedian measured / projected: worker-seconds {statistics.median(ratios):.2f} "
          f"(goal within 0.75-1.25 on a quiet machine), bytes {statistics.median(bratios):.3f} (goal 0.85-1.15)")
    print("(worker-seconds: the sum of the shards' seconds, scene loads included, which the projection "
          "predicts; the measured wall time also holds the capacity probes and the calibration)")
    rec.write({"workers": args.workers, "episodes": args.episodes, "cases": rows})


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
