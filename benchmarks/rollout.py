"""Rollout throughput of the benchmark harness: episodes per second for the SPF oracle
and for a trained registry model (by default the shipped cpu-small checkpoint
``checkpoints/causal-ssm-rgb-pixnav-procedural.pt``; ``--preset`` times untrained weights
instead) on 1 and 2 workers, and where the time goes: rendering, the policy, and the
harness (simulation steps, per-episode checks, geodesics, bookkeeping); scene loading is
reported apart.

The shares are of the summed worker time (render + policy + harness + load); the
episodes per second are of the wall time, worker start included. Each configuration runs
``--repeats`` times on the first ``--episodes`` episodes of the shipped procedural
benchmark (or ``--benchmark``), after a warm-up run that compiles and caches what it can;
figures are medians, and the model's episodes per second are also given as a ratio to the
oracle's, measured in the same process. A trained policy's episodes end when it stops, so
its episodes per second depend on the weights: untrained weights rarely stop and run to
the step limit.

    OMP_NUM_THREADS=1 python benchmarks/rollout.py [--episodes 24 --repeats 3 --quick] [--out FILE]

``--out FILE`` also writes the figures as JSON with the machine line (``benchmarks/record.py``).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
from pathlib import Path

from pixnav_bench.agents import AgentSpec
from pixnav_bench.episode_sets import DEFAULT_BENCHMARK, load_benchmark
from pixnav_bench.rollout import RolloutSettings, rollout

sys.path.insert(0, str(Path(__file__).resolve().parent))
from record import Recorder  # noqa: E402

CHECKPOINT = Path(__file__).resolve().parents[1] / "checkpoints" / "causal-ssm-rgb-pixnav-procedural.pt"
SHARES = ("render", "policy", "harness", "load")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    ap.add_argument("--benchmark", default=str(DEFAULT_BENCHMARK), help="benchmark file")
    ap.add_argument("--scenes-root", default=None, help="folder of the benchmark's mesh files")
    ap.add_argument("--episodes", type=int, default=24, help="first N episodes")
    ap.add_argument("--model", default="causal-ssm-rgb-pixnav", help="registry model of the checkpoint")
    ap.add_argument("--checkpoint", default=str(CHECKPOINT), help="trained weights of --model")
    ap.add_argument("--preset", default=None, help="time untrained weights of this preset instead of --checkpoint")
    ap.add_argument("--batch-size", type=int, default=8, help="episodes per policy batch")
    ap.add_argument("--workers", default="1,2", help="worker counts to time")
    ap.add_argument("--threads", type=int, default=1,
                    help="threads per worker (the harness's own default, cores / W, oversubscribes a loaded machine)")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per configuration")
    ap.add_argument("--quick", action="store_true", help="smoke test: 4 episodes, 1 worker, 1 run")
    ap.add_argument("--out", type=Path, default=None, help="also write the figures as JSON here")
    args = ap.parse_args()
    rec = Recorder(args.out)
    if args.quick:
        args.episodes, args.workers, args.repeats = 4, "1", 1
    bench = load_benchmark(args.benchmark).subset(args.episodes)
    st = RolloutSettings(batch_size=args.batch_size)
    model = (AgentSpec(args.model, preset=args.preset) if args.preset else
             AgentSpec(args.model, checkpoint=args.checkpoint))
    weights = f"untrained {args.preset} weights" if args.preset else f"trained weights {args.checkpoint}"
    cores = os.cpu_count() or 1
    print(f"{len(bench.episodes)} episodes of {bench.id}, batch {args.batch_size}, {cores} cores "
          f"({args.threads} thread(s) per worker; load average {os.getloadavg()[0]:.1f}); "
          f"{args.model}: {weights}; medians of {args.repeats} runs")
    print(f"{'agent':24s} {'W':>2s} {'episodes/s':>10s} {'vs oracle':>9s} {'steps/ep':>8s} {'steps/s':>8s} "
          f"{'wall s':>7s} {'load s':>7s} {'render':>7s} {'policy':>7s} {'harness':>8s} {'load':>6s} {'render*':>8s}")
    oracle_rate: dict[int, float] = {}
    rows = []
    for spec in (AgentSpec("oracle"), model):
        rollout(bench.subset(min(2, len(bench.episodes))), spec, RolloutSettings(batch_size=2, max_steps=4),
                scenes_root=args.scenes_root)  # warm-up: numba caches, torch kernels
        for w in (int(v) for v in args.workers.split(",")):
            runs = [rollout(bench, spec, st, scenes_root=args.scenes_root, workers=w, threads=args.threads).timing
                    for _ in range(args.repeats)]
            med = {k: statistics.median(t[k] for t in runs) for k in ("wall_s", "load_s")}
            rate = statistics.median(t["episodes"] / t["wall_s"] for t in runs)
            step_rate = statistics.median(t["steps"] / t["wall_s"] for t in runs)
            t = runs[0]  # episodes and steps are the same in every run
            busy = [sum(r[f"{k}_s"] for k in SHARES) for r in runs]
            share = {k: 100 * statistics.median(r[f"{k}_s"] / b for r, b in zip(runs, busy)) for k in SHARES}
            stepping = statistics.median(r["render_s"] / (b - r["load_s"]) for r, b in zip(runs, busy))
            if spec.name == "oracle":
                oracle_rate[w] = rate
            versus = f"{rate / oracle_rate[w]:8.2f}x" if w in oracle_rate else f"{'-':>9s}"
            print(f"{spec.name:24s} {w:2d} {rate:10.2f} {versus} {t['steps'] / t['episodes']:8.1f} {step_rate:8.1f} "
                  f"{med['wall_s']:7.1f} {med['load_s']:7.1f} {share['render']:6.1f}% {share['policy']:6.1f}% "
                  f"{share['harness']:7.1f}% {share['load']:5.1f}% {100 * stepping:7.1f}%")
            rows.append({"agent": spec.name, "workers": w, "episodes_per_s": rate,
                         "vs_oracle": rate / oracle_rate[w] if w in oracle_rate else None,
                         "steps_per_episode": t["steps"] / t["episodes"], "steps_per_s": step_rate,
                         "wall_s": med["wall_s"], "load_s": med["load_s"], "share_percent": share,
                         "render_share_of_stepping": stepping})
    print("render / policy / harness / load: shares of the summed worker time; render*: the share of rendering "
          "in the rollout without its scene loading (the oracle reads no images and renders none)")
    rec.write({"benchmark": bench.id, "episodes": len(bench.episodes), "model": args.model, "weights": weights,
               "repeats": args.repeats, "threads": args.threads, "rows": rows})


if __name__ == "__main__":
    main()
