"""Throughput of the dataset generator (pixnav_data.generate) on one core, and of the loader.

Per scene (a procedural apartment, and the shared scenes when ../shared/scenes is there),
``--repeats`` shards of ``--per-difficulty`` episodes per difficulty are generated
in-process with one thread (``run_shard``, the scene loaded once beforehand), timing
every call of the renderer inside them. Figures are medians over the shards:

- episodes per second per core and frames per second,
- bytes per frame and per episode (PNG RGB, 16-bit depth, zstd chunks),
- render share: renderer seconds / shard seconds, and the ratio shard / render
  (goal: generation costs at most 2x the rendering it needs),
- the loader (PixNavDataset over a small generated dataset): episodes per second
  with 0 and 2 DataLoader workers,
- the projection for 300,000 episodes on 2, 32 and 256 cores (linear in cores: shards
  are independent; capacity probes and scene loads excluded) and its disk.

    OMP_NUM_THREADS=1 python benchmarks/generate.py [--repeats 3 --per-difficulty 2 --no-shared]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from pixnav_data import generate as gen
from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.render import Renderer
from pixnav_data.sim.scenes import resolve_scenes

SCENES_DIR = Path(__file__).resolve().parents[1].parent / "shared" / "scenes"
TARGET_EPISODES = 300_000
CORES = (2, 32, 256)


class RenderTimer:
    """Wraps Renderer.render (render_one goes through it) and sums its wall time."""

    def __init__(self):
        self.seconds = 0.0
        self.frames = 0
        self._orig = Renderer.render

    def __enter__(self):
        timer, orig = self, self._orig

        def timed(renderer, eyes, yaws, pitches):
            t0 = time.perf_counter()
            out = orig(renderer, eyes, yaws, pitches)
            timer.seconds += time.perf_counter() - t0
            timer.frames += len(out[1])
            return out

        Renderer.render = timed
        return self

    def __exit__(self, *exc):
        Renderer.render = self._orig


def bench_scene(ref, cfg: SimConfig, repeats: int, per_difficulty: int, difficulties: tuple[str, ...],
                out: Path) -> list[dict]:
    """Time ``repeats`` shards of one scene (loaded beforehand); one row per shard."""
    settings = gen.GenSettings(episodes=len(difficulties) * per_difficulty * repeats,
                               episodes_per_shard=len(difficulties) * per_difficulty, difficulties=difficulties)
    gen.scene_context(ref, cfg, 1)
    (out / "shards").mkdir(parents=True, exist_ok=True)
    rows = []
    for k in range(repeats):
        shard = gen.ShardPlan(index=k, ref=ref, quotas={d: per_difficulty for d in difficulties})
        with RenderTimer() as rt:
            t0 = time.perf_counter()
            res = gen.run_shard(shard, settings, cfg, str(out), threads=1)
            total = time.perf_counter() - t0 - res.load_seconds
        info = res.info
        rows.append({"seconds": total, "render": rt.seconds, "episodes": info.episodes,
                     "frames": sum(e.length for e in info.entries), "rendered": rt.frames,
                     "bytes": info.bytes, "attempts": res.attempts})
    return rows


def bench_loader(cfg: SimConfig, tmp: Path, episodes: int) -> dict[int, float]:
    """Episodes per second of PixNavDataset through a DataLoader with 0 and 2 workers."""
    import torch
    from torch.utils.data import DataLoader

    from pixnav_data.batch import collate
    from pixnav_data.dataset import PixNavDataset

    root = tmp / "loader"
    gen.generate(root, resolve_scenes(["procedural:1:0"]), gen.GenSettings(episodes=episodes, episodes_per_shard=6),
                 cfg, workers=1, progress=False)
    ds = PixNavDataset(root, "train")
    out = {}
    for workers in (0, 2):
        rates = []
        for _ in range(3):
            loader = DataLoader(ds, batch_size=4, num_workers=workers, collate_fn=collate,
                                persistent_workers=False)
            if workers:
                next(iter(loader))  # worker start-up is not reading
            t0 = time.perf_counter()
            n = sum(int(b["valid"].shape[0]) for b in loader)
            rates.append(n / (time.perf_counter() - t0))
        out[workers] = statistics.median(rates)
    torch.set_num_threads(1)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3, help="shards timed per scene")
    ap.add_argument("--per-difficulty", type=int, default=2, help="episodes per difficulty per shard")
    ap.add_argument("--no-shared", action="store_true", help="procedural scene only")
    ap.add_argument("--loader-episodes", type=int, default=12, help="episodes of the loader's dataset")
    args = ap.parse_args()
    cfg = SimConfig()
    specs = ["procedural:1:0"]
    if not args.no_shared:
        if SCENES_DIR.is_dir():
            specs += [str(p) for p in sorted(SCENES_DIR.glob("*.glb"))]
        else:
            print(f"({SCENES_DIR} not found: procedural scene only)")
    all_rows = []
    with tempfile.TemporaryDirectory(prefix="pixnav-bench-gen-") as tmp:
        tmp = Path(tmp)
        print(f"{'scene':32s} {'ep/s/core':>9s} {'frames/s':>9s} {'KB/frame':>9s} {'MB/ep':>7s} "
              f"{'render %':>9s} {'gen/render':>10s} {'attempts/ep':>11s}")
        for spec in specs:
            ref = resolve_scenes([spec])[0]
            rows = bench_scene(ref, cfg, args.repeats, args.per_difficulty, _able(ref, cfg),
                               tmp / ref.id.replace(":", "_"))
            all_rows += rows
            _print_row(ref.id, rows)
        _print_row("all scenes", all_rows)
        eps_core = statistics.median(r["episodes"] / r["seconds"] for r in all_rows)
        bytes_ep = statistics.median(r["bytes"] / r["episodes"] for r in all_rows)
        print(f"\nprojection for {TARGET_EPISODES:,} episodes at {eps_core:.2f} episodes/s/core "
              f"(shards only; linear in cores):")
        for cores in CORES:
            hours = TARGET_EPISODES / (eps_core * cores) / 3600
            print(f"  {cores:4d} cores: {hours:8.2f} h")
        print(f"  disk: {gen.human_bytes(TARGET_EPISODES * bytes_ep * gen.DISK_MARGIN)} "
              f"({gen.human_bytes(bytes_ep)} per episode, {gen.DISK_MARGIN:.2f}x margin)")
        rates = bench_loader(cfg, tmp, args.loader_episodes)
        print(f"\nloader (PixNavDataset + DataLoader, batch 4, T=64, 120x160): "
              + ", ".join(f"{w} workers {r:.1f} episodes/s" for w, r in rates.items())
              + f"; ratio 2/0 workers {rates[2] / rates[0]:.2f}")


def _able(ref, cfg: SimConfig) -> tuple[str, ...]:
    """Difficulties the scene's capacity probe gives a quota to (the fireplace room: no hard)."""
    probe = gen.probe_scene(ref, cfg, 0, ("easy", "medium", "hard"), threads=1)
    return tuple(d for d, v in probe["capacity"].items() if v >= gen.MIN_CAPACITY)


def _print_row(name: str, rows: list[dict]) -> None:
    med = lambda f: statistics.median(f(r) for r in rows)  # noqa: E731
    eps = med(lambda r: r["episodes"] / r["seconds"])
    fps = med(lambda r: r["frames"] / r["seconds"])
    kbf = med(lambda r: r["bytes"] / r["frames"] / 1000)
    mbe = med(lambda r: r["bytes"] / r["episodes"] / 1e6)
    share = med(lambda r: r["render"] / r["seconds"])
    att = med(lambda r: r["attempts"] / r["episodes"])
    print(f"{name[:32]:32s} {eps:9.2f} {fps:9.1f} {kbf:9.1f} {mbe:7.2f} {100 * share:8.1f}% {1 / share:10.2f} "
          f"{att:11.2f}")


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
