"""PyTorch vs onnxruntime per-step latency of a streaming policy (issue 15): the model is exported
with ``pixnav_models.onnx_export`` and both runtimes step the same random frames, batch 1, for
``--steps`` steps of one episode, after a few warm-up steps; prints the median step times and
their ratio, for each preset. Both run on the CPU with the same thread count.

    OMP_NUM_THREADS=1 python benchmarks/onnx_latency.py [--model causal-ssm-rgb-pixnav]
        [--presets paper cpu-small] [--steps 64] [--threads 1] [--out FILE]

``--out FILE`` also writes the figures as JSON with the machine line (``benchmarks/record.py``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch

import pixnav_models
from pixnav_models.onnx_export import export_onnx
from pixnav_models.onnx_runtime import OnnxPolicy

sys.path.insert(0, str(Path(__file__).resolve().parent))
from record import Recorder  # noqa: E402

WARMUP = 3


def _time_episode(policy, goal, frames, to_input) -> list[float]:
    state = policy.start(to_input(goal))
    times = []
    for obs in frames:
        t0 = time.perf_counter()
        state, out = policy.step(state, to_input(obs))
        out["action_logits"].argmax(-1)
        times.append(time.perf_counter() - t0)
    return times[WARMUP:]


def measure(name: str, preset: str, steps: int, threads: int) -> dict:
    """Median step seconds of PyTorch's streaming step and of the ONNX step on onnxruntime."""
    torch.manual_seed(0)
    model = pixnav_models.build(name, preset=preset).eval()
    h, w = model.config.image_size
    gen = torch.Generator().manual_seed(1)
    goal = {"goal_rgb": torch.rand(1, 3, h, w, generator=gen), "goal_mask": (torch.rand(1, 1, h, w, generator=gen) > 0.9).float(),
            "goal_depth": torch.rand(1, 1, h, w, generator=gen)}
    frames = [{"obs_rgb": torch.rand(1, 3, h, w, generator=gen), "obs_depth": torch.rand(1, 1, h, w, generator=gen)}
              for _ in range(steps)]
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        step, _ = export_onnx(model, f"{tmp}/policy.onnx")
        export_s = time.perf_counter() - t0
        ort = OnnxPolicy(step, threads=threads)
    with torch.no_grad():
        t_pt = _time_episode(model, goal, frames, lambda d: d)
    t_ox = _time_episode(ort, goal, frames, lambda d: {k: v.numpy() for k, v in d.items()})
    pt, ox = statistics.median(t_pt), statistics.median(t_ox)
    return {"model": name, "preset": preset, "image_size": model.config.image_size, "steps": len(t_pt),
            "torch_median_ms": 1e3 * pt, "onnxruntime_median_ms": 1e3 * ox, "ratio": ox / pt, "export_s": export_s}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--model", default="causal-ssm-rgb-pixnav", help="registry name (default causal-ssm-rgb-pixnav)")
    parser.add_argument("--presets", nargs="+", default=["paper", "cpu-small"], help="presets (default paper cpu-small)")
    parser.add_argument("--steps", type=int, default=64, help="steps of the episode, warm-up included (default 64)")
    parser.add_argument("--threads", type=int, default=1, help="torch and onnxruntime threads (default 1)")
    parser.add_argument("--out", type=Path, default=None, help="also write the figures as JSON here")
    args = parser.parse_args()
    rec = Recorder(args.out)
    rows = []
    torch.set_num_threads(args.threads)
    print(f"per-step latency, batch 1, {args.threads} thread(s), {args.steps} steps ({WARMUP} warm-up), CPU")
    print(f"{'model':24s} {'preset':10s} {'H x W':>9s} {'torch ms':>9s} {'onnxrt ms':>10s} {'ort/torch':>10s} {'export s':>9s}")
    for preset in args.presets:
        r = measure(args.model, preset, args.steps, args.threads)
        hw = "x".join(map(str, r["image_size"]))
        print(f"{r['model']:24s} {preset:10s} {hw:>9s} {r['torch_median_ms']:9.2f} {r['onnxruntime_median_ms']:10.2f} "
              f"{r['ratio']:10.3f} {r['export_s']:9.1f}", flush=True)
        rows.append(r)
    rec.write({"threads": args.threads, "steps": args.steps, "rows": rows})


if __name__ == "__main__":
    main()
