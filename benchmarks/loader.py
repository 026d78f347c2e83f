"""Loader throughput: PixNavDataset through a torch DataLoader with 0 and 2 workers, today's
float items (``compact=False``, the reference) beside compact items (``compact=True``:
uint8 images, uint16 millimetre depth, ``collate_compact`` in the worker, ``to_float`` once per
batch in the main process), beside what one training step of the ``--preset`` model consumes.

Frames are the images an item delivers (its kept steps plus the goal view); frames per second
are of the wall time of a whole epoch, the float conversion included, after a warm-up epoch,
with persistent workers (their start-up is not reading). The four loaders run in turn, epoch
by epoch, so load on the machine falls on each alike; figures are medians over ``--epochs``
and the ratios are of medians measured in this process.

The training step is forward + loss + backward + AdamW on real batches of the loader,
``--step-batch`` episodes each, T = the model's max_len; the models encode the valid frames
only, so a step consumes frames at about the same rate whatever B, and the preset's step time
is that rate over the preset's batch of mean episodes. How many loader cores a GPU step would
need is worked out from these GPU-less figures only: the step's FLOPs per frame counted on the
CPU (torch.utils.flop_counter) over an assumed sustained GPU rate (``--gpu-tflops``), and the
loader's frames per second per core measured here; no GPU is measured.

The dataset is generated at run time (procedural apartment, 120 x 160) unless ``--data``.

    OMP_NUM_THREADS=1 python benchmarks/loader.py [--episodes 96 --epochs 3 --data DIR --quick] [--out FILE]

``--out FILE`` also writes the rates as JSON with the machine line (``benchmarks/record.py``).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch.utils.data import DataLoader

import pixnav_models
from pixnav_data import generate as gen
from pixnav_data.batch import collate
from pixnav_data.dataset import PixNavDataset, collate_compact, to_float
from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.scenes import resolve_scenes
from pixnav_models.loss import pixnav_loss
from pixnav_models.train import preset_hyper

sys.path.insert(0, str(Path(__file__).resolve().parent))
from record import Recorder  # noqa: E402

WORKERS = (0, 2)
#: the issue's goal for the compact loader's 2-worker / 0-worker ratio on this 2-core machine
GOAL_RATIO = 1.2


def make_data(tmp: Path, episodes: int, rgb_codec: str) -> Path:
    root = tmp / "data"
    gen.generate(root, resolve_scenes(["procedural:1:0"]),
                 gen.GenSettings(episodes=episodes, episodes_per_shard=24, rgb_codec=rgb_codec), SimConfig(), workers=1,
                 progress=False)
    return root


@dataclass
class Figures:
    """One loader's epochs: wall seconds, and CPU seconds of the main process and of its workers."""

    wall: list[float] = field(default_factory=list)
    main_cpu: list[float] = field(default_factory=list)
    worker_cpu: list[float] = field(default_factory=list)

    def per_frame_ms(self, frames: int) -> tuple[float, float]:
        """Median CPU ms per frame: (main process, workers)."""
        return (1e3 * statistics.median(self.main_cpu) / frames, 1e3 * statistics.median(self.worker_cpu) / frames)


def children_cpu() -> float:
    """CPU seconds (user + system) of this process's live children, from /proc (Linux)."""
    me, tick, total = os.getpid(), os.sysconf("SC_CLK_TCK"), 0.0
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:  # gone meanwhile
            continue
        if int(fields[1]) == me:  # fields after the name: state, ppid, ..., utime (12), stime (13)
            total += (int(fields[11]) + int(fields[12])) / tick
    return total


def _spin(seconds: float, queue) -> None:
    t0, c0 = time.perf_counter(), time.process_time()
    while time.perf_counter() - t0 < seconds:
        pass
    queue.put(time.process_time() - c0)


def cpu_share(seconds: float = 2.0) -> tuple[float, float]:
    """Cores this session gets with 1 and with 2 busy processes. On a machine others load, the
    scheduler (autogroup: one share per session) may give two processes no more than one."""
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    out = []
    for n in (1, 2):
        queue = ctx.Queue()
        procs = [ctx.Process(target=_spin, args=(seconds, queue)) for _ in range(n)]
        for p in procs:
            p.start()
        cpu = sum(queue.get() for _ in procs)
        for p in procs:
            p.join()
        out.append(cpu / seconds)
    return out[0], out[1]


def epoch_figures(datasets: dict[bool, PixNavDataset], batch_size: int, epochs: int) -> dict[tuple[bool, int], Figures]:
    """Each (compact, workers) loader's epochs, run in turn epoch by epoch."""
    loaders = {(c, w): DataLoader(datasets[c], batch_size=batch_size, num_workers=w, shuffle=False,
                                  collate_fn=collate_compact if c else collate, persistent_workers=w > 0)
               for c in (False, True) for w in WORKERS}
    figs = {k: Figures() for k in loaders}
    for epoch in range(epochs + 1):  # epoch 0 warms up: workers start, files open, caches fill
        for key, loader in loaders.items():
            c0, m0, t0 = children_cpu(), time.process_time(), time.perf_counter()
            for batch in loader:
                if key[0]:
                    batch = to_float(batch)
            wall, main, workers = time.perf_counter() - t0, time.process_time() - m0, children_cpu() - c0
            if epoch:
                figs[key].wall.append(wall)
                figs[key].main_cpu.append(main)
                figs[key].worker_cpu.append(workers)
    del loaders
    return figs


def delivered(batch: dict) -> int:
    """Frames a batch carries: its valid steps and its goal views."""
    return int(batch["valid"].sum()) + int(batch["valid"].shape[0])


def step_rate(model, batches: list[dict]) -> tuple[float, float]:
    """Median frames per wall second and per CPU second of forward + loss + backward + AdamW
    over ``batches``, after a warm-up step."""
    model.train()
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    wall, cpu = [], []
    for r, batch in enumerate(batches[:1] + batches):
        t0, c0 = time.perf_counter(), time.process_time()
        terms = pixnav_loss(model(batch), batch)
        opt.zero_grad(set_to_none=True)
        terms.total.backward()
        opt.step()
        if r:
            wall.append(delivered(batch) / (time.perf_counter() - t0))
            cpu.append(delivered(batch) / (time.process_time() - c0))
    return statistics.median(wall), statistics.median(cpu)


def step_flops(model, batch: dict) -> int:
    from torch.utils.flop_counter import FlopCounterMode

    counter = FlopCounterMode(display=False)
    with counter:
        pixnav_loss(model(batch), batch).total.backward()
    model.zero_grad(set_to_none=True)
    return counter.get_total_flops()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=96, help="episodes of the generated dataset (default 96)")
    ap.add_argument("--data", type=Path, default=None, help="read this dataset's train split instead")
    ap.add_argument("--rgb-codec", default="png", choices=("png", "raw", "jpeg"),
                    help="RGB codec of the generated dataset (default png, the generator's)")
    ap.add_argument("--epochs", type=int, default=3, help="timed epochs per loader (default 3)")
    ap.add_argument("--model", default="causal-ssm-rgb-pixnav", help="registry model (default causal-ssm-rgb-pixnav)")
    ap.add_argument("--preset", default="paper", help="its preset: image size, modalities, T, batch (default paper)")
    ap.add_argument("--step-batch", type=int, default=2, help="episodes of a timed training step (default 2)")
    ap.add_argument("--step-repeats", type=int, default=2, help="timed training steps (default 2)")
    ap.add_argument("--gpu-tflops", type=float, default=100.0,
                    help="assumed sustained GPU rate for the GPU estimate, TFLOP/s (default 100)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads of this process (default 1)")
    ap.add_argument("--quick", action="store_true", help="smoke test: 8 episodes, 1 epoch, a 1-episode step")
    ap.add_argument("--out", type=Path, default=None, help="also write the rates as JSON here")
    args = ap.parse_args(argv)
    rec = Recorder(args.out)
    if args.quick:
        args.episodes, args.epochs, args.step_batch, args.step_repeats = 8, 1, 1, 1
    torch.manual_seed(0)
    model = pixnav_models.build(args.model, preset=args.preset)
    cfg = model.config
    batch_size = preset_hyper(args.model, args.preset).batch_size
    kw = dict(modalities=tuple(cfg.modalities), history=int(cfg.max_len), image_size=tuple(cfg.image_size))
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        root = args.data or make_data(Path(tmp), args.episodes, args.rgb_codec)
        made = time.perf_counter() - t0
        torch.set_num_threads(args.threads)  # (generation sets its own)
        datasets = {c: PixNavDataset(root, "train", compact=c, **kw) for c in (False, True)}
        ds = datasets[True]
        per_episode = statistics.mean(min(e["length"], ds.history) + 1 for e in ds.entries)
        made_how = f"generated in {made:.0f} s, RGB {args.rgb_codec}" if args.data is None else str(root)
        print(f"{len(ds)} episodes ({made_how}), "
              f"{per_episode:.1f} frames each; {args.model} {args.preset}: {kw['modalities']}, "
              f"T={ds.history}, {cfg.image_size[0]}x{cfg.image_size[1]}, batch {batch_size}; "
              f"torch threads {torch.get_num_threads()}")
        frames_epoch = sum(min(e["length"], ds.history) + 1 for e in ds.entries)
        load0 = os.getloadavg()[0]
        share_before = cpu_share()
        figs = epoch_figures(datasets, batch_size, args.epochs)
        share_after = cpu_share()
        rates = {k: frames_epoch / statistics.median(f.wall) for k, f in figs.items()}
        print(f"\n{'loader':32s} {'0 workers':>10s} {'2 workers':>10s} {'2 / 0':>6s}   CPU ms / frame: "
              f"{'0 w':>5s} {'2 w main':>8s} {'workers':>7s}  2-core bound")
        for c, name in ((False, "float items (today, reference)"), (True, "compact items + to_float")):
            cpu0 = sum(figs[c, 0].per_frame_ms(frames_epoch))
            main2, work2 = figs[c, 2].per_frame_ms(frames_epoch)
            bound = cpu0 / max(main2, work2 / 2)  # 2 workers on 2 free cores: the busier side sets the pace
            print(f"{name:32s} {rates[c, 0]:6.0f} f/s {rates[c, 2]:6.0f} f/s {rates[c, 2] / rates[c, 0]:6.2f}"
                  f"   {'':15s}{cpu0:5.2f} {main2:8.2f} {work2:7.2f}  {bound:11.2f}")
        ratio = rates[True, 2] / rates[True, 0]
        share = {w: (sum(figs[True, w].per_frame_ms(frames_epoch)) / 1e3) * rates[True, w] for w in WORKERS}
        verdict = "met" if ratio > GOAL_RATIO else "NOT met"
        print(f"compact 2-worker / 0-worker: {ratio:.2f} (goal > {GOAL_RATIO}: {verdict}); "
              f"compact / today at 2 workers: {rates[True, 2] / rates[False, 2]:.2f}")
        ceiling = (share_before[1] + share_after[1]) / (share_before[0] + share_after[0])
        print(f"machine: {os.cpu_count()} cores, load average {load0:.1f} before, {os.getloadavg()[0]:.1f} after; "
              f"this session gets {share_before[0]:.2f} / {share_after[0]:.2f} cores with 1 busy process and "
              f"{share_before[1]:.2f} / {share_after[1]:.2f} with 2 (before / after), so no loader's 2 / 0 ratio "
              f"can pass "
              f"about {ceiling:.2f} here now; the compact loader used {share[0]:.2f} cores with 0 workers, "
              f"{share[2]:.2f} with 2; the 2-core bound is the ratio its CPU times allow on 2 free cores")

        loader = DataLoader(ds, batch_size=args.step_batch, shuffle=False, collate_fn=collate_compact)
        it = iter(loader)
        batches = [to_float(next(it)) for _ in range(min(args.step_repeats, len(loader)))]
        step_wall, step_cpu = step_rate(model, batches)
        flops_per_frame = step_flops(model, batches[0]) / delivered(batches[0])
    frames = batch_size * per_episode
    core = 1e3 / sum(figs[True, 0].per_frame_ms(frames_epoch))  # one core decoding, collating, converting
    threads = torch.get_num_threads()
    print(f"\n{args.preset} training step on this CPU ({threads} thread{'s' * (threads > 1)}, B={args.step_batch}, "
          f"T={ds.history}): {step_cpu:.1f} frames per CPU second ({step_wall:.1f} per wall second), so "
          f"{frames / step_cpu:.0f} CPU seconds for the preset's batch of {batch_size} mean episodes "
          f"({frames:.0f} frames)")
    print(f"  the compact loader gives {core:.0f} frames per CPU second (0 workers: read, decode, collate, convert): "
          f"{core / step_cpu:.0f} x what the CPU step consumes")
    gpu_rate = args.gpu_tflops * 1e12 / flops_per_frame
    print(f"GPU estimate, from the GPU-less figures only (no GPU measured): {flops_per_frame / 1e9:.1f} GFLOP per "
          f"frame counted on the CPU (which sustains {step_cpu * flops_per_frame / 1e9:.0f} GFLOP/s per thread); at an "
          f"assumed {args.gpu_tflops:.0f} TFLOP/s a step of {frames:.0f} frames takes "
          f"{1e3 * frames / gpu_rate:.0f} ms, "
          f"{gpu_rate:.0f} frames/s, which needs {gpu_rate / core:.0f} loader cores at {core:.0f} frames/s each "
          f"(cores scale with the assumed rate; with the float conversion on the GPU a core gives somewhat more)")
    rec.write({"episodes": len(ds), "epochs": args.epochs, "frames_per_s": {
        f"{'compact' if c else 'float'} {w} workers": r for (c, w), r in rates.items()},
        "compact_2_over_0": ratio, "float_2_over_0": rates[False, 2] / rates[False, 0],
        "compact_over_float_2_workers": rates[True, 2] / rates[False, 2],
        "step_frames_per_cpu_s": step_cpu, "loader_frames_per_cpu_s": core})
    return 0


if __name__ == "__main__":
    sys.exit(main())
