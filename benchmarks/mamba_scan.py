"""Time the pure-PyTorch scans of pixnav_models.mamba: the whole Mamba forward
(B=8, L=64, d_model=384 by default) with the chunked vs the sequential scan,
the scans alone, in inference (no_grad) and training (forward+backward), and a whole
cpu-small training step of causal-ssm-rgb-pixnav with each (``pixnav-train --scan``).

    OMP_NUM_THREADS=1 python benchmarks/mamba_scan.py [--batch 8 --length 64 --d-model 384]
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import torch

import pixnav_models
from pixnav_models.mamba import Mamba, selective_scan_chunked, selective_scan_sequential

sys.path.insert(0, str(Path(__file__).resolve().parent))
from models import train_iterations  # noqa: E402
from timing import median_ms  # noqa: E402

#: the policy whose training step is timed with each scan, and its (B, T) batches
POLICY, POLICY_SHAPES = "causal-ssm-rgb-pixnav", ((8, 16), (8, 64))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--batch", type=int, default=8, help="B (default 8)")
    parser.add_argument("--length", type=int, default=64, help="L (default 64)")
    parser.add_argument("--d-model", type=int, default=384, help="D (default 384)")
    parser.add_argument("--repeats", type=int, default=10, help="timed calls per case (default 10)")
    parser.add_argument("--chunk-sizes", type=int, nargs="+", default=[16, 32, 64], help="T values (default 16 32 64)")
    args = parser.parse_args()

    torch.manual_seed(0)
    block = Mamba(args.d_model)
    x = torch.randn(args.batch, args.length, args.d_model)
    print(f"threads {torch.get_num_threads()}, B={args.batch} L={args.length} D={args.d_model}")

    for scan in ("chunked", "sequential"):
        block.scan = scan
        with torch.no_grad():
            fwd = median_ms(lambda: block(x), args.repeats)

        def train_step():
            block.zero_grad()
            block(x).square().mean().backward()

        print(f"Mamba.forward {scan:10s}  no_grad {fwd:8.2f} ms   forward+backward {median_ms(train_step, args.repeats):8.2f} ms")

    e, n = block.d_inner, block.d_state
    u, delta, z = (torch.randn(args.batch, e, args.length) for _ in range(3))
    b, c = (torch.randn(args.batch, n, args.length) for _ in range(2))
    a = -torch.exp(block.A_log.detach())
    kw = dict(D=block.D.detach(), z=z, delta_bias=block.dt_proj.bias.detach(), delta_softplus=True)
    with torch.no_grad():
        for t in args.chunk_sizes:
            ms = median_ms(lambda: selective_scan_chunked(u, delta, a, b, c, chunk_size=t, **kw), args.repeats)
            print(f"scan only  chunked T={t:<3d}   no_grad {ms:8.2f} ms")
        ms = median_ms(lambda: selective_scan_sequential(u, delta, a, b, c, **kw), args.repeats)
        print(f"scan only  sequential    no_grad {ms:8.2f} ms")

    gen = torch.Generator().manual_seed(0)
    for bt in POLICY_SHAPES:
        ms = {}
        for scan in ("chunked", "sequential"):
            model = pixnav_models.build(POLICY, "cpu-small", scan=scan)
            ms[scan] = 1000 * statistics.median(train_iterations(model, *bt, max(3, args.repeats // 2), gen))
        print(f"{POLICY} cpu-small training step B={bt[0]} T={bt[1]:<3d} chunked {ms['chunked']:7.1f} ms   "
              f"sequential {ms['sequential']:7.1f} ms   ratio {ms['chunked'] / ms['sequential']:.2f}")


if __name__ == "__main__":
    main()
