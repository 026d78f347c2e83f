"""Shard size and speed at the default 120 x 160 camera with 64-step episodes:
bytes per frame, write speed (encode + compress + fsync), read speed through
PixNavDataset (seek, decompress, CRC, checksum, decode, batch contract), and
verify speed. Synthetic frames (tests/synthetic_episodes.py: gradients, shapes,
mild noise) stand in for renders; real textured renders compress differently.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/shards.py --episodes 24 --json
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from pixnav_data.sim.config import SimConfig  # noqa: E402
from pixnav_data.dataset import PixNavDataset  # noqa: E402
from pixnav_data.manifest import add_split, new_manifest, write_manifest  # noqa: E402
from pixnav_data.shards import RGB_CODECS, SHARDS_DIR, RgbCodec, shard_file, write_shard  # noqa: E402
from pixnav_data.verify import verify_dataset  # noqa: E402
from synthetic_episodes import make_record  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=24, help="episodes, 64 steps each (default 24)")
    ap.add_argument("--per-shard", type=int, default=12, help="episodes per shard (default 12)")
    ap.add_argument("--codec", default=RgbCodec.PNG.value, choices=RGB_CODECS, help="RGB codec (default png)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON on stdout")
    args = ap.parse_args(argv)
    cfg = SimConfig()
    diffs = ["easy", "medium", "hard"]
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        (root / SHARDS_DIR).mkdir()
        infos, write_s, frames = [], 0.0, 0
        for k in range(0, args.episodes, args.per_shard):
            shard = k // args.per_shard
            n = min(args.per_shard, args.episodes - k)
            recs = [make_record(cfg, "train", shard, i, diffs[i % 3], seed=k + i, steps=64) for i in range(n)]
            frames += sum(r.num_steps + 1 for r in recs)  # + the goal view
            t = time.perf_counter()
            infos.append(write_shard(root / SHARDS_DIR / shard_file("train", shard), recs, cfg, args.codec))
            write_s += time.perf_counter() - t
        m = add_split(new_manifest(cfg, args.codec), "train", cfg=cfg, seed=0,
                      scenes=[{"id": "procedural:1:0", "content_hash": "x", "up": "y"}], shards=infos,
                      difficulties=diffs, generation={}, rejections={})
        write_manifest(root, m)
        total = sum(i.bytes for i in infos)
        ds = PixNavDataset(root, "train")
        t = time.perf_counter()
        for i in range(len(ds)):
            ds[i]
        read_s = time.perf_counter() - t
        t = time.perf_counter()
        problems = verify_dataset(root)
        verify_s = time.perf_counter() - t
    out = {"episodes": args.episodes, "frames": frames, "codec": args.codec, "bytes": total,
           "bytes_per_frame": round(total / frames), "write_frames_per_s": round(frames / write_s),
           "write_MB_per_s": round(total / write_s / 1e6, 1), "read_episodes_per_s": round(args.episodes / read_s, 1),
           "read_frames_per_s": round(frames / read_s), "verify_MB_per_s": round(total / verify_s / 1e6, 1),
           "verify_problems": len(problems)}
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:>22}: {v}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
