"""Synthetic but realistic episode records for the shard, manifest, verify and loader
tests: images with structure (gradients, shapes, mild noise) so PNG compresses as it
would on renders, depth in metres with planes and holes (0), tracked goals that come
in and out of view. No simulator needed."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pixnav_data.codecs import DEFAULT_RGB_CODEC
from pixnav_data.sim.config import Difficulty, SimConfig
from pixnav_data.manifest import add_split, new_manifest, write_manifest
from pixnav_data.records import CameraIntrinsics, EpisodeRecord, episode_id
from pixnav_data.shards import SHARDS_DIR, shard_file, write_shard

SMALL = SimConfig(height=48, width=64, max_steps=12)
GEODESIC = {"easy": 2.0, "medium": 4.0, "hard": 6.5}


def frame(rng: np.random.Generator, h: int, w: int, k: float) -> tuple[np.ndarray, np.ndarray]:
    """One RGB (h, w, 3) uint8 and depth (h, w) float32 metres view, varying with k."""
    r, c = np.mgrid[0:h, 0:w].astype(np.float32)
    rgb = np.stack([r * 200 / h + 20 * np.sin(k), c * 180 / w + 10 * k, 120 + 60 * np.sin(c / 5 + k)], -1)
    x0 = int(k * 3) % max(1, w - w // 3)
    rgb[h // 2: h // 2 + h // 4, x0: x0 + w // 4] = (200, 40, 40)
    rgb += rng.normal(0, 2.0, rgb.shape)
    ray = (r + 0.5 - h / 2) / (w / 2)
    depth = np.where(ray > 0.05, 0.88 / np.maximum(ray, 1e-3), 3.0 + 0.2 * k + 0.01 * c)
    depth = np.minimum(depth, 3.0 + 0.2 * k + 0.01 * c)
    depth[h // 2: h // 2 + h // 4, x0: x0 + w // 4] = 1.5 + 0.001 * c[h // 2: h // 2 + h // 4, x0: x0 + w // 4]
    depth[: h // 8, : w // 6] = 0.0  # a hole in the mesh: nothing hit
    return np.clip(rgb, 0, 255).astype(np.uint8), depth.astype(np.float32)


def window(h: int, w: int, r: int, c: int) -> np.ndarray:
    m = np.zeros((h, w), np.uint8)
    m[max(0, r - 4): r + 4, max(0, c - 4): c + 4] = 1
    return m


def make_record(cfg: SimConfig, split: str, shard: int, index: int, difficulty: str, seed: int,
                steps: int | None = None, scene: str = "procedural:1:0") -> EpisodeRecord:
    rng = np.random.default_rng(seed)
    H, W = cfg.height, cfg.width
    S = steps if steps is not None else int(rng.integers(3, cfg.max_steps + 1))
    views = [frame(rng, H, W, seed + 0.7 * s) for s in range(S)]
    vis = rng.random(S) < 0.6
    pix = np.stack([rng.integers(0, H, S), rng.integers(0, W, S)], -1).astype(np.int32)
    pix[~vis] = -1
    gr, gc = int(rng.integers(0, H)), int(rng.integers(0, W))
    yaw = np.cumsum(rng.choice([0.0, np.pi / 6, -np.pi / 6], S))
    return EpisodeRecord(
        episode_id=episode_id(split, shard, index), split=split, shard=shard, index_in_shard=index,
        scene_id=scene, scene_hash="sha256:" + "ab" * 32, difficulty=difficulty, attempt=3 * index + 1,
        start_position=rng.normal(0, 2, 3), start_yaw=float(yaw[0]), goal_pixel=(gr, gc),
        goal_point=rng.normal(0, 2, 3), nav_goal=rng.normal(0, 2, 3),
        geodesic=GEODESIC[difficulty] + 0.1 * rng.random(),
        goal_rgb=views[0][0], goal_depth=views[0][1], goal_mask=window(H, W, gr, gc),
        rgb=np.stack([v[0] for v in views]), depth=np.stack([v[1] for v in views]),
        action=rng.integers(0, 6, S), distance=np.linspace(GEODESIC[difficulty], 0.4, S),
        position=rng.normal(0, 2, (S, 3)), yaw=yaw, pitch=rng.choice([0.0, 0.5236], S),
        tracked_pixel=pix, tracked_visible=vis,
        tracked_mask=np.stack([window(H, W, *p) if v else np.zeros((H, W), np.uint8) for p, v in zip(pix, vis)]),
        oracle_success=bool(rng.random() < 0.8), path_length=float(rng.uniform(0.5, 3.0)),
        intrinsics=CameraIntrinsics.from_config(cfg))


def shard_records(cfg: SimConfig, split: str, shard: int, n: int, seed: int = 0,
                  scene: str = "procedural:1:0") -> list[EpisodeRecord]:
    """n records of one shard, difficulties cycling easy, medium, hard."""
    diffs = [d.value for d in Difficulty]
    return [make_record(cfg, split, shard, i, diffs[i % 3], seed * 1000 + shard * 100 + i, scene=scene)
            for i in range(n)]


def make_dataset(root: Path, cfg: SimConfig = SMALL, split: str = "train", shards: int = 2, per_shard: int = 3,
                 seed: int = 0, manifest: dict | None = None, scene: str | None = None,
                 rgb_codec: str = DEFAULT_RGB_CODEC) -> tuple[dict, dict[str, EpisodeRecord]]:
    """Write a small dataset (or add a split to ``manifest``); returns (manifest, records by id)."""
    (root / SHARDS_DIR).mkdir(parents=True, exist_ok=True)
    scene = scene or f"procedural:1:{seed}"
    records, infos = {}, []
    for k in range(shards):
        recs = shard_records(cfg, split, k, per_shard, seed, scene)
        infos.append(write_shard(root / SHARDS_DIR / shard_file(split, k), recs, cfg, rgb_codec))
        records.update({r.episode_id: r for r in recs})
    m = add_split(manifest or new_manifest(cfg, rgb_codec), split, cfg=cfg, seed=seed,
                  scenes=[{"id": scene, "content_hash": "sha256:" + "ab" * 32, "up": "y"}], shards=infos,
                  difficulties=["easy", "medium", "hard"], generation={"episodes": shards * per_shard},
                  rejections={"geodesic_out_of_range": 7, "no_candidate_pixel": 2})
    write_manifest(root, m)
    return m, records
