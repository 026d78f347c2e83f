"""Rollout throughput of the benchmark harness: episodes per second for the SPF
oracle and for a registry model (untrained cpu-small weights by default) on 1 and
2 workers, and where the time goes: rendering, the policy, and the harness
(simulation steps, per-episode checks, geodesics, bookkeeping); scene loading is
reported apart.

The shares are of the summed worker time (render + policy + harness + load); the
episodes per second are of the wall time, worker start included. Each
configuration runs once on the first ``--episodes`` episodes of the shipped
procedural benchmark (or ``--benchmark``), after a warm-up run that compiles and
caches what it can.

    OMP_NUM_THREADS=1 python benchmarks/rollout.py [--episodes 24 --model causal-ssm-rgbd-pixnav-gate]
"""

from __future__ import annotations

import argparse
import os

from pixnav_bench.agents import AgentSpec
from pixnav_bench.benchmarks import DEFAULT_BENCHMARK, load_benchmark
from pixnav_bench.rollout import RolloutSettings, rollout


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--benchmark", default=str(DEFAULT_BENCHMARK), help="benchmark file")
    ap.add_argument("--scenes-root", default=None, help="folder of the benchmark's mesh files")
    ap.add_argument("--episodes", type=int, default=24, help="first N episodes")
    ap.add_argument("--model", default="causal-ssm-rgbd-pixnav-gate", help="registry model")
    ap.add_argument("--preset", default="cpu-small", help="preset of its untrained weights")
    ap.add_argument("--batch-size", type=int, default=8, help="episodes per policy batch")
    ap.add_argument("--workers", default="1,2", help="worker counts to time")
    ap.add_argument("--threads", type=int, default=None, help="threads per worker (default: cores / W)")
    args = ap.parse_args()
    bench = load_benchmark(args.benchmark).subset(args.episodes)
    st = RolloutSettings(batch_size=args.batch_size)
    agents = [AgentSpec("oracle"), AgentSpec(args.model, preset=args.preset)]
    cores = os.cpu_count() or 1
    print(f"{len(bench.episodes)} episodes of {bench.id}, batch {args.batch_size}, {cores} cores "
          f"(threads per worker: {args.threads or 'cores / W'})")
    print(f"{'agent':32s} {'W':>2s} {'episodes/s':>10s} {'steps/s':>8s} {'wall s':>7s} {'load s':>7s} "
          f"{'render':>7s} {'policy':>7s} {'harness':>8s} {'load':>6s}")
    for spec in agents:
        rollout(bench.subset(min(2, len(bench.episodes))), spec, RolloutSettings(batch_size=2, max_steps=4),
                scenes_root=args.scenes_root)  # warm-up: numba caches, torch kernels
        for w in (int(v) for v in args.workers.split(",")):
            t = rollout(bench, spec, st, scenes_root=args.scenes_root, workers=w, threads=args.threads).timing
            busy = t["render_s"] + t["policy_s"] + t["harness_s"] + t["load_s"]
            share = {k: 100 * t[f"{k}_s"] / busy for k in ("render", "policy", "harness", "load")}
            print(f"{spec.name:32s} {w:2d} {t['episodes'] / t['wall_s']:10.2f} {t['steps'] / t['wall_s']:8.1f} "
                  f"{t['wall_s']:7.1f} {t['load_s']:7.1f} {share['render']:6.1f}% {share['policy']:6.1f}% "
                  f"{share['harness']:7.1f}% {share['load']:5.1f}%")


if __name__ == "__main__":
    main()
