"""What a shard's codecs cost beside the rendering its frames need (issue 29, item 2).

Three of a shard's stages run C code whose output the format fixes: the RGB codec of every
frame, the zstd compression of every episode's chunk and the SHA-256 of the chunks and of every
message (the per-episode checksums). Under ``png`` (the shipped specs' codec, bytes pinned) the
codec is OpenCV's PNG deflate (zlib level ``PNG_LEVEL``, filter ``PNG_FILTER``); under ``raw``
(on request since issue 29) it is a copy of the rendered rows, and the chunk's zstd compresses
them with depth and masks. Per scene (a procedural apartment and the given scene files), a few
episodes are drawn and recorded once; then, in one process with one thread, their frames are
rendered again and, per codec, encoded, their chunks compressed and hashed, each printed as
microseconds per recorded frame and as a multiple of the rendering, with the chunk bytes per
frame. Generation / rendering cannot fall below 1 + the codec's share (the draws, the oracle and
the messages' Python come on top).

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
    """Microseconds per recorded frame of rendering, and per codec (png, raw) of the RGB encoding,
    zstd and SHA-256 on one scene, with the compressed bytes per frame."""
    ref = resolve_scenes([spec])[0]
    settings = gen.GenSettings(episodes=2 * PER_DIFFICULTY, episodes_per_shard=2 * PER_DIFFICULTY,
                               difficulties=("easy", "medium"))
    ctx = gen.scene_context(ref, cfg, 1)
    shard = gen.ShardPlan(index=0, ref=ref, quotas={"easy": PER_DIFFICULTY, "medium": PER_DIFFICULTY})
    recs = [record_episode(ctx, d, split="train", shard=0, index=i, attempt=a)
            for i, (a, d) in enumerate(gen.shard_draws(ctx, shard, settings))]
    frames = sum(r.num_steps for r in recs)

    def per_frame(fn) -> float:
        t0 = clock()
        for _ in range(REPEATS):
            fn()
        return (clock() - t0) / REPEATS / frames * 1e6

    row = {"scene": ref.id, "frames": frames,
           "render_us": per_frame(lambda: [ctx.sim.render_poses(r.position, r.yaw, r.pitch) for r in recs])}
    for codec in (shard_writer.RgbCodec.PNG, shard_writer.RgbCodec.RAW):
        msgs = [shard_writer.encode_episode(r, codec, 0, cfg.camera_height) for r in recs]
        chunks = [b"".join(data for _, _, data in m) for m in msgs]
        packed = [zstandard.compress(c) for c in chunks]
        key = "" if codec is shard_writer.RgbCodec.PNG else "raw_"  # png's keys as issue 29's first run named them
        row.update({
            f"{key}{'png' if not key else 'encode'}_us": per_frame(
                lambda: [shard_writer._encode_rgb(f, codec) for r in recs for f in r.rgb]),
            f"{key}zstd_us": per_frame(lambda: [zstandard.compress(c) for c in chunks]),
            f"{key}sha256_us": per_frame(lambda: [hashlib.sha256(c).digest() for c in packed]
                                         + [shard_writer.episode_checksum(m) for m in msgs]),
            f"{key}chunk_bytes_per_frame": sum(map(len, packed)) / frames})
    return row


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
          f"microseconds per recorded frame (x the rendering); KB: zstd chunk bytes per frame")
    print(f"{'':30s} {'':>7s} {'png':-^47s} {'raw':-^47s}")
    print(f"{'scene':30s} {'render':>7s}" + f" {'encode':>12s} {'zstd':>12s} {'SHA-256':>12s} {'x':>4s} {'KB':>4s}" * 2)
    rows = []
    for spec in specs:
        r = floor_of_scene(spec, cfg, clock)
        rows.append(r)
        ren = r["render_us"]
        cells = []
        for enc, k in (("png_us", ""), ("raw_encode_us", "raw_")):
            parts = (r[enc], r[f"{k}zstd_us"], r[f"{k}sha256_us"])
            cells.append(" ".join(f"{v:5.0f} ({v / ren:4.2f})" for v in parts)
                         + f" {sum(parts) / ren:4.2f} {r[f'{k}chunk_bytes_per_frame'] / 1e3:4.1f}")
        print(f"{r['scene'][:30]:30s} {ren:7.0f} " + " ".join(cells), flush=True)
    for k, name in (("", "png"), ("raw_", "raw")):
        enc = "png_us" if not k else "raw_encode_us"
        share = sum(r[enc] + r[f"{k}zstd_us"] + r[f"{k}sha256_us"] for r in rows) / sum(r["render_us"] for r in rows)
        print(f"  {name}: (encode + zstd + SHA-256) / rendering over all scenes {share:.2f}; "
              f"generation / rendering >= {1 + share:.2f}")
    rec.write({"clock": args.clock, "rows": rows})


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
