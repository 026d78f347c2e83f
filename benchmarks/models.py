"""Per-step action latency and training throughput of the nine registry models on this CPU.

Latency: one episode (B = 1) at history K = 64, the time of the 64th ``step`` (63 frames of
history already seen), for ``streaming=True`` (cached frame work; a causal SSM carries its Mamba
state, O(1) per step) and ``streaming=False`` (every step re-encodes the window zero-padded to K
frames, as the original PixNav does). Speed-ups are against two baselines measured in the same
process: ``rgb-pixnav`` with ``streaming=False`` (the original's 64-frame re-run) and with
``streaming=True`` (cached frame embeddings, the decoder re-run over 64 tokens).

Throughput: forward + backward of ``pixnav_loss`` on a random batch (train mode), in valid
frames per second: B=2, T=16 at ``paper``, B=8, T=16 at ``cpu-small``.

Figures are medians over ``--repeats`` episodes (latency; a fast step is timed several times
from the episode's state and counts as its median) or iterations (throughput), after one
untimed warm-up call per case. Images are uniform noise at the preset's size: the cost of these
networks does not depend on the pixels.

    OMP_NUM_THREADS=1 python benchmarks/models.py [--preset paper cpu-small] [--threads 1 2]
                                                  [--repeats 3] [--profile]

``--profile`` prints torch.profiler tables of single 64th steps instead, to see where time goes.
``--models a,b`` times only those variants (``rgb-pixnav``, the baseline, always); ``--out FILE``
also writes the figures as JSON with the machine line (``benchmarks/record.py``).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path

import torch

import pixnav_models
from pixnav_models.loss import pixnav_loss

sys.path.insert(0, str(Path(__file__).resolve().parent))
from record import Recorder  # noqa: E402

HISTORY = 64
#: (B, T) of the throughput batch per preset
TRAIN_SHAPE = {"paper": (2, 16), "cpu-small": (8, 16)}
REENCODE, CACHED = ("rgb-pixnav", False), ("rgb-pixnav", True)
#: a step is timed again from the same state while the episode's calls sum to less than this
SAMPLE_SECONDS = 0.25
MAX_CALLS = 15
#: the issue's goals for a causal SSM's streaming step (reported, not asserted)
GOAL_VS_REENCODE = 20.0


def images(model, n: int, gen: torch.Generator) -> dict[str, torch.Tensor]:
    """n random observation / goal images at the model's input size, (n, C, H, W) per key."""
    h, w = model.config.image_size
    mask = torch.zeros(n, 1, h, w)
    mask[:, :, h // 2 - 4:h // 2 + 4, w // 2 - 4:w // 2 + 4] = 1.0
    return {"rgb": torch.rand(n, 3, h, w, generator=gen), "depth": torch.rand(n, 1, h, w, generator=gen),
            "mask": mask}


@torch.no_grad()
def before_step_64(model, streaming: bool, gen: torch.Generator):
    """A new episode (B = 1) after 63 steps: (state, the 64th observation).

    A recurrent (causal SSM, LSTM, no-mixer) streaming rollout takes the 63 steps for real: its
    carry is built step by step. The others keep only frames, so the state the 63 steps would
    leave is written directly (t = 63 and the 63 frames: raw for ``streaming=False``, encoded
    in one batch for ``streaming=True``); their step costs do not depend on how it was reached.
    """
    model.streaming = streaming
    goal, obs = images(model, 1, gen), images(model, HISTORY, gen)
    depth = obs["depth"] if model.config.uses_depth else None
    frames = [{"obs_rgb": obs["rgb"][i:i + 1], "obs_depth": obs["depth"][i:i + 1]} for i in range(HISTORY)]
    state = model.start({"goal_rgb": goal["rgb"], "goal_mask": goal["mask"], "goal_depth": goal["depth"]})
    if streaming and model.recurrent:
        for f in frames[:-1]:
            state, _ = model.step(state, f)
    elif streaming:
        feats = model.encode_frames(obs["rgb"][:-1], None if depth is None else depth[:-1])  # (63, F)
        state = dataclasses.replace(state, frames=tuple(feats[i:i + 1] for i in range(HISTORY - 1)),
                                    t=HISTORY - 1)
    else:
        raw = tuple((obs["rgb"][i:i + 1], None if depth is None else depth[i:i + 1]) for i in range(HISTORY - 1))
        state = dataclasses.replace(state, frames=raw, t=HISTORY - 1)
    return state, frames[-1]


@torch.no_grad()
def step_at_64(model, streaming: bool, episodes: int, gen: torch.Generator) -> list[float]:
    """Seconds of the 64th step, one figure per episode (one untimed warm-up step first).

    ``step`` leaves its input state as it was, so a fast step is timed several times from the same
    state (until ``SAMPLE_SECONDS`` or ``MAX_CALLS``) and the episode's figure is their median:
    a few-millisecond step is otherwise at the mercy of other processes on a loaded machine.
    """
    times = []
    for episode in range(episodes):
        state, obs = before_step_64(model, streaming, gen)
        if episode == 0:
            model.step(state, obs)  # warm-up
        calls, spent = [], 0.0
        while not calls or (spent < SAMPLE_SECONDS and len(calls) < MAX_CALLS):
            t0 = time.perf_counter()
            model.step(state, obs)
            calls.append(time.perf_counter() - t0)
            spent += calls[-1]
        times.append(statistics.median(calls))
    return times


def train_iterations(model, b: int, t: int, repeats: int, gen: torch.Generator) -> list[float]:
    """Seconds of ``repeats`` forward + backward passes of the loss on one random (B, T) batch."""
    model.train()
    obs, goal = images(model, b * t, gen), images(model, b, gen)
    h, w = model.config.image_size
    batch = {"goal_rgb": goal["rgb"], "goal_mask": goal["mask"], "goal_depth": goal["depth"],
             "obs_rgb": obs["rgb"].reshape(b, t, 3, h, w), "obs_depth": obs["depth"].reshape(b, t, 1, h, w),
             "valid": torch.ones(b, t, dtype=torch.bool), "action": torch.randint(0, 6, (b, t), generator=gen),
             "distance": 5 * torch.rand(b, t, generator=gen), "goal_pixel": torch.rand(b, t, 2, generator=gen),
             "goal_visible": torch.rand(b, t, generator=gen) < 0.5}

    def iteration():
        model.zero_grad(set_to_none=True)
        pixnav_loss(model(batch), batch).total.backward()

    times = []  # no warm-up: the median of >= 3 passes over the first one's allocation
    for _ in range(repeats):
        t0 = time.perf_counter()
        iteration()
        times.append(time.perf_counter() - t0)
    model.eval()
    return times


def build(name: str, preset: str):
    torch.manual_seed(0)
    return pixnav_models.build(name, preset, history=HISTORY).eval()


def latency_table(preset: str, repeats: int, gen: torch.Generator, names: list[str]) -> dict[tuple[str, bool], float]:
    """Print and return the median 64th-step time (seconds) per (variant, streaming)."""
    median: dict[tuple[str, bool], float] = {}
    for name in names:
        model = build(name, preset)
        for streaming in (True, False):
            median[(name, streaming)] = statistics.median(step_at_64(model, streaming, repeats, gen))
    base_re, base_cached = median[REENCODE], median[CACHED]
    print(f"\nper-step latency at step 64 (K = {HISTORY}, B = 1), {preset}, median of {repeats} episodes")
    print(f"baselines: rgb-pixnav streaming=False {1e3 * base_re:.1f} ms (64-frame re-run), "
          f"streaming=True {1e3 * base_cached:.1f} ms (cached frames)")
    print(f"{'variant':32s} {'streaming':>10s} {'vs re-run':>10s} {'vs cached':>10s}   "
          f"{'re-run':>10s} {'vs re-run':>10s}")
    for name in names:
        s, r = median[(name, True)], median[(name, False)]
        print(f"{name:32s} {1e3 * s:8.1f}ms {base_re / s:9.1f}x {base_cached / s:9.2f}x   "
              f"{1e3 * r:8.1f}ms {base_re / r:9.2f}x")
    for name in (n for n in names if n.startswith("causal-ssm") and not n.endswith("nomamba")):
        s = median[(name, True)]
        met = "met" if base_re / s >= GOAL_VS_REENCODE and s < base_cached else "NOT met"
        print(f"goal {name}: {base_re / s:.1f}x the 64-frame re-run (>= {GOAL_VS_REENCODE:.0f}x), "
              f"{base_cached / s:.2f}x the cached transformer (> 1x): {met}")
    return median


def throughput_table(preset: str, repeats: int, gen: torch.Generator, names: list[str]) -> dict[str, float]:
    """Print and return forward + backward valid frames per second per variant."""
    b, t = TRAIN_SHAPE[preset]
    print(f"\nforward+backward throughput, {preset}, B={b} T={t}, median of {repeats} iterations")
    rates = {}
    for name in names:
        sec = statistics.median(train_iterations(build(name, preset), b, t, repeats, gen))
        rates[name] = b * t / sec
        print(f"{name:32s} {b * t / sec:8.1f} frames/s  ({1e3 * sec:.0f} ms per iteration)")
    return rates


def profile_steps(preset: str) -> None:
    """torch.profiler tables of the 64th step: two causal SSMs streaming, rgb-pixnav cached and re-run."""
    from torch.profiler import ProfilerActivity, profile

    gen = torch.Generator().manual_seed(1)
    for name, streaming in (("causal-ssm-rgb-pixnav", True), ("causal-ssm-rgbd-pixnav-gate", True), CACHED,
                            REENCODE):
        model = build(name, preset)
        state, obs = before_step_64(model, streaming, gen)
        with torch.no_grad():
            model.step(state, obs)  # warm-up
            with profile(activities=[ProfilerActivity.CPU]) as prof:
                model.step(state, obs)
        print(f"\nprofile of the 64th step, {name} streaming={streaming} ({preset}, "
              f"{torch.get_num_threads()} thread(s)):")
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=12))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", nargs="+", choices=["paper", "cpu-small"], default=["paper"],
                        help="model presets to measure, in turn (default: paper)")
    parser.add_argument("--threads", type=int, nargs="+", default=[1],
                        help="torch intra-op thread counts, each measured in turn (default: 1)")
    parser.add_argument("--repeats", type=int, default=3,
                        help="timed episodes per latency case and iterations per throughput case (default 3)")
    parser.add_argument("--profile", action="store_true",
                        help="print torch.profiler tables of the 64th step instead of the figures")
    parser.add_argument("--models", default=None, help="comma-separated variants to time (default: all nine)")
    parser.add_argument("--out", type=Path, default=None, help="also write the figures as JSON here")
    args = parser.parse_args()
    if args.repeats < 1 or any(n < 1 for n in args.threads):
        parser.error("--repeats and --threads must be positive")
    names = pixnav_models.names() if args.models is None else args.models.split(",")
    unknown = sorted(set(names) - set(pixnav_models.names()))
    if unknown:
        parser.error(f"--models: not registry names: {', '.join(unknown)}")
    names = [REENCODE[0]] + [n for n in names if n != REENCODE[0]]
    rec = Recorder(args.out)
    runs = []
    t_start = time.perf_counter()
    for threads in args.threads:
        torch.set_num_threads(threads)
        print(f"=== {threads} thread(s), torch {torch.__version__}")
        for preset in args.preset:
            if args.profile:
                profile_steps(preset)
                continue
            gen = torch.Generator().manual_seed(0)
            median = latency_table(preset, args.repeats, gen, names)
            rates = throughput_table(preset, args.repeats, gen, names)
            runs.append({"threads": threads, "preset": preset, "repeats": args.repeats,
                         "latency_ms": {f"{n} streaming={s}": 1e3 * v for (n, s), v in median.items()},
                         "speedup_vs_rerun": {n: median[REENCODE] / median[(n, True)] for n in names},
                         "speedup_vs_cached": {n: median[CACHED] / median[(n, True)] for n in names},
                         "train_frames_per_s": rates})
    print(f"\ntotal {time.perf_counter() - t_start:.0f} s")
    rec.write({"runs": runs})


if __name__ == "__main__":
    main()
