"""What a shard's byte-pinned codecs cost beside the rendering its frames need (issue 29, item 2).

A shard's bytes are pinned (the shipped specs' digests, per-episode checksums), so three of its
stages run C code whose output may not change: the PNG deflate of every RGB frame (OpenCV, zlib
level ``PNG_LEVEL``, filter ``PNG_FILTER``), the zstd compression of every episode's chunk and the
SHA-256 of the chunks and of every message (the per-episode checksums). Per scene (a procedural
apartment and the given scene files), a few episodes are drawn and recorded once; then, in one
process with one thread, their frames are rendered again, encoded, their chunks compressed and
hashed, and each is printed as microseconds per recorded frame and as a multiple of the
rendering. Generation / rendering cannot fall below 1 + the pinned share (the draws, the oracle
and the messages' Python come on top).

    OMP_NUM_THREADS=1 python benchmarks/generate_floor.py [SCENE ...] [--clock cpu] [--out FILE]
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import time
from pathlib import Path

import numpy as np
import zstandard

from pixnav_data import generate as gen
from pixnav_data import shard_writer
from pixnav_data.episodes import record_episode
from pixnav_data.sim.config import SimConfig
from pixnav_data.sim.scenes import resolve_scenes

sys.path.insert(0, str(Path(__file__).resolve().parent))
from record import Recorder  # noqa: E402

SCENES_DIR = Path(__file__).resolve().parents[1] / "scenes"
#: episodes per difficulty (easy, medium) recorded per scene
PER_DIFFICULTY = 3
#: times each stage is repeated over the scene's episodes
REPEATS = 4


def floor_of_scene(spec: str, cfg: SimConfig, clock) -> dict:
    """Microseconds per recorded frame of rendering, PNG deflate, zstd and SHA-256 on one scene."""
    ref = resolve_scenes([spec])[0]
    settings = gen.GenSettings(episodes=2 * PER_DIFFICULTY, episodes_per_shard=2 * PER_DIFFICULTY,
                               difficulties=("easy", "medium"))
    ctx = gen.scene_context(ref, cfg, 1)
    shard = gen.ShardPlan(index=0, ref=ref, quotas={"easy": PER_DIFFICULTY, "medium": PER_DIFFICULTY})
    recs = [record_episode(ctx, d, split="train", shard=0, index=i, attempt=a)
            for i, (a, d) in enumerate(gen.shard_draws(ctx, shard, settings))]
    frames = sum(r.num_steps for r in recs)
    msgs = [shard_writer.encode_episode(r, shard_writer.RgbCodec.PNG, 0, cfg.camera_height) for r in recs]
    chunks = [b"".join(data for _, _, data in m) for m in msgs]
    packed = [zstandard.compress(c) for c in chunks]

    def per_frame(fn) -> float:
        t0 = clock()
        for _ in range(REPEATS):
            fn()
        return (clock() - t0) / REPEATS / frames * 1e6

    return {"scene": ref.id, "frames": frames,
            "render_us": per_frame(lambda: [ctx.sim.render_poses(r.position, r.yaw, r.pitch) for r in recs]),
            "png_us": per_frame(lambda: [shard_writer._encode_rgb(f, shard_writer.RgbCodec.PNG)
                                         for r in recs for f in r.rgb]),
            "zstd_us": per_frame(lambda: [zstandard.compress(c) for c in chunks]),
            "sha256_us": per_frame(lambda: [hashlib.sha256(c).digest() for c in packed]
                                   + [shard_writer.episode_checksum(m) for m in msgs])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenes", nargs="*", help="scene specs (default: a procedural apartment and scenes/*.glb)")
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                    help="wall clock (a quiet machine) or the process's CPU time (a loaded one)")
    ap.add_argument("--out", type=Path, default=None, help="also write the figures as JSON here")
    args = ap.parse_args()
    rec = Recorder(args.out)
    clock = time.process_time if args.clock == "cpu" else time.perf_counter
    specs = args.scenes or ["procedural:1:0", *map(str, sorted(SCENES_DIR.glob("*.glb")))]
    cfg = SimConfig()
    print(f"clock: {'process CPU time' if args.clock == 'cpu' else 'wall time'}; one thread; "
          f"microseconds per recorded frame (x the rendering)")
    print(f"{'scene':30s} {'render':>7s} {'PNG deflate':>15s} {'zstd':>13s} {'SHA-256':>13s} {'pinned':>7s}")
    rows = []
    for spec in specs:
        r = floor_of_scene(spec, cfg, clock)
        rows.append(r)
        ren = r["render_us"]
        pinned = (r["png_us"] + r["zstd_us"] + r["sha256_us"]) / ren
        print(f"{r['scene'][:30]:30s} {ren:7.0f} {r['png_us']:7.0f} ({r['png_us'] / ren:4.2f}) "
              f"{r['zstd_us']:5.0f} ({r['zstd_us'] / ren:4.2f}) {r['sha256_us']:5.0f} ({r['sha256_us'] / ren:4.2f}) "
              f"{pinned:7.2f}", flush=True)
    print("  pinned: (PNG + zstd + SHA-256) / rendering; generation / rendering >= 1 + pinned")
    rec.write({"clock": args.clock, "rows": rows})


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
