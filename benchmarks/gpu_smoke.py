"""GPU smoke test, under 5 minutes on one GPU: a few training steps of every
registry variant at the ``paper`` preset on CUDA, with mamba_ssm's kernels when
they are installed and with the pure-PyTorch scan, and the per-step rollout
latency (streaming and ``streaming=False``) at history 64.

    python benchmarks/gpu_smoke.py                 # on a CUDA machine
    python benchmarks/gpu_smoke.py --device cpu --steps 1 --batch 1 --frames 4 --latency-steps 4   # a dry run here

Prints one line per (variant, scan) with the median training-step time, frames/s
and the peak memory, then the latency table with the speed-up over rgb-pixnav
re-encoding 64 frames.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import torch

import pixnav_models
from pixnav_data import DEFAULT_HISTORY
from pixnav_models.loss import pixnav_loss


def synthetic_batch(model, batch: int, frames: int, device: torch.device, seed: int = 0) -> dict:
    """A batch of the DESIGN §6 contract at the model's input size, random but valid."""
    g = torch.Generator().manual_seed(seed)
    H, W = model.config.image_size
    b = {
        "goal_rgb": torch.rand(batch, 3, H, W, generator=g),
        "goal_mask": torch.zeros(batch, 1, H, W),
        "goal_depth": torch.rand(batch, 1, H, W, generator=g),
        "obs_rgb": torch.rand(batch, frames, 3, H, W, generator=g),
        "obs_depth": torch.rand(batch, frames, 1, H, W, generator=g),
        "valid": torch.ones(batch, frames, dtype=torch.bool),
        "action": torch.randint(0, 6, (batch, frames), generator=g),
        "distance": torch.rand(batch, frames, generator=g) * 5,
        "goal_pixel": torch.rand(batch, frames, 2, generator=g),
        "goal_visible": torch.rand(batch, frames, generator=g) > 0.3,
    }
    b["goal_mask"][:, :, H // 2 - 4:H // 2 + 4, W // 2 - 4:W // 2 + 4] = 1
    return {k: v.to(device) for k, v in b.items()}


def sync(device):
    if device.type == "cuda":
        torch.cuda.synchronize()


def train_steps(name: str, scan: str | None, args, device) -> dict:
    overrides = {"scan": scan} if scan is not None else {}
    model = pixnav_models.build(name, preset="paper", **overrides).to(device).train()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    batch = synthetic_batch(model, args.batch, args.frames, device)
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats()
    times = []
    for _ in range(args.steps + 1):
        sync(device)
        t0 = time.perf_counter()
        out = model(batch)
        loss = pixnav_loss(out, batch).total
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sync(device)
        times.append(time.perf_counter() - t0)
    med = statistics.median(times[1:])  # the first step pays for kernel selection
    mem = torch.cuda.max_memory_allocated() / 2**30 if device.type == "cuda" else float("nan")
    return {"step_s": med, "frames_per_s": args.batch * args.frames / med, "peak_gib": mem,
            "loss": float(loss.detach())}


@torch.no_grad()
def latency(name: str, streaming: bool, args, device) -> float:
    """Median time of the 64th step (63 frames of history) over a few rollouts."""
    model = pixnav_models.build(name, preset="paper", history=DEFAULT_HISTORY, streaming=streaming).to(device).eval()
    b = synthetic_batch(model, 1, args.latency_steps, device)
    goal = {k: b[k] for k in ("goal_rgb", "goal_mask", "goal_depth")}
    last = []
    for _ in range(args.repeats):
        state = model.start(goal)
        for t in range(args.latency_steps):
            obs = {"obs_rgb": b["obs_rgb"][:, t], "obs_depth": b["obs_depth"][:, t]}
            sync(device)
            t0 = time.perf_counter()
            state, _ = model.step(state, obs)
            sync(device)
            dt = time.perf_counter() - t0
        last.append(dt)
    return statistics.median(last)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--device", default="cuda", help="cuda or cpu")
    ap.add_argument("--steps", type=int, default=3, help="timed training steps per variant")
    ap.add_argument("--batch", type=int, default=4, help="episodes per training batch")
    ap.add_argument("--frames", type=int, default=64, help="frames per episode")
    ap.add_argument("--latency-steps", type=int, default=64, help="rollout steps (the last one is timed)")
    ap.add_argument("--repeats", type=int, default=3, help="rollouts per latency figure")
    ap.add_argument("--models", default=",".join(pixnav_models.names()), help="comma-separated registry names")
    args = ap.parse_args(argv)
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        print("gpu_smoke: no CUDA device here; run with --device cpu for a dry run", file=sys.stderr)
        return 1
    try:
        import mamba_ssm  # noqa: F401

        scans = ["cuda", "chunked"] if device.type == "cuda" else ["chunked"]
        print(f"mamba_ssm {mamba_ssm.__version__}: timing its kernels and the pure-PyTorch scan")
    except ImportError:
        scans = ["chunked"]
        print("mamba_ssm not installed: timing the pure-PyTorch scan only")
    names = args.models.split(",")
    print(f"device {device} ({torch.cuda.get_device_name() if device.type == 'cuda' else 'cpu'}), torch "
          f"{torch.__version__}, batch {args.batch} x {args.frames} frames, paper preset")
    print(f"{'model':32s} {'scan':8s} {'step s':>8s} {'frames/s':>9s} {'peak GiB':>9s} {'loss':>7s}")
    for name in names:
        has_scan = "scan" in {f for f in pixnav_models.build(name, preset="cpu-small").config.__dataclass_fields__}
        for scan in (scans if has_scan else [None]):
            r = train_steps(name, scan, args, device)
            print(f"{name:32s} {scan or '-':8s} {r['step_s']:8.3f} {r['frames_per_s']:9.1f} {r['peak_gib']:9.2f} "
                  f"{r['loss']:7.3f}", flush=True)
    base = latency("rgb-pixnav", False, args, device)
    print(f"\nper-step latency at step {args.latency_steps} (median of {args.repeats}); "
          f"baseline rgb-pixnav re-encoding {args.latency_steps} frames: {base * 1e3:.2f} ms")
    print(f"{'model':32s} {'streaming ms':>13s} {'speed-up':>9s} {'re-run ms':>10s}")
    for name in names:
        s = latency(name, True, args, device)
        f = latency(name, False, args, device)
        print(f"{name:32s} {s * 1e3:13.2f} {base / s:8.1f}x {f * 1e3:10.2f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
