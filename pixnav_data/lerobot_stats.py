"""Feature statistics of a LeRobot export: per episode (the ``stats/*`` columns of
``meta/episodes``) and over the export (``meta/stats.json``), by LeRobot's rules
(huggingface/lerobot v0.4.4, ``src/lerobot/datasets/compute_stats.py``):

* the statistics are min, max, mean, std (population), count and the quantiles q01 q10 q50 q90 q99
  (L20, L110-120);
* a numeric feature reduces every axis but its last (``RunningQuantileStats.update`` flattens a
  batch to (-1, last), L54): shape (1,) and (n,) features give (1,) and (n,) stats, an (H, W)
  one (depth, masks) per-column (W,) stats; count is the number of frames (L471);
* a video reduces frames and pixels per channel, values / 255, shape (3, 1, 1) (L511-527);
* fewer than 2 rows to reduce: the quantiles are the mean (``_compute_basic_stats`` L395-422);
* the export's stats aggregate the episodes' (``aggregate_feature_stats`` L565-602): min of the
  minima, max of the maxima, count-weighted mean, pooled variance
  sum(count * (std^2 + (mean - total mean)^2)) / total count, count-weighted mean of the quantiles.

Where we depart: LeRobot estimates an episode's quantiles from a 5000-bin histogram (L23-191) and
reads at most ~100 sampled frames of a video episode (``sample_indices`` L214-216); we take exact
quantiles (``numpy.quantile``, linear) over every frame, so a recomputation from the files gives
the same numbers.

Symbols: S frames, H x W image rows x columns.
"""

from __future__ import annotations

import numpy as np

from .lerobot_format import QUANTILE_KEYS, QUANTILES


def feature_stats(rows: np.ndarray, count: int) -> dict[str, np.ndarray]:
    """Stats of (N, C) ``rows`` per column C, ``count`` the frames they come from."""
    rows = rows.astype(np.float64)
    mean = rows.mean(axis=0)
    out = {"min": rows.min(axis=0), "max": rows.max(axis=0), "mean": mean, "std": rows.std(axis=0),
           "count": np.array([count], dtype=np.int64)}
    qs = np.quantile(rows, QUANTILES, axis=0) if len(rows) >= 2 else np.stack([mean] * len(QUANTILES))
    out.update({k: q for k, q in zip(QUANTILE_KEYS, qs)})
    return out


def numeric_stats(values: np.ndarray) -> dict[str, np.ndarray]:
    """Stats of a numeric feature: ``values`` (S, ...) reduced over all axes but the last."""
    v = np.asarray(values)
    rows = v.reshape(-1, 1) if v.ndim == 1 else v.reshape(-1, v.shape[-1])
    return feature_stats(rows, len(v))


def video_stats(frames: np.ndarray) -> dict[str, np.ndarray]:
    """Stats of a video feature: ``frames`` (S, H, W, 3) uint8 -> per channel, / 255, (3, 1, 1)."""
    s = feature_stats(frames.reshape(-1, 3) / 255.0, len(frames))
    return {k: v if k == "count" else v.reshape(3, 1, 1) for k, v in s.items()}


def aggregate(stats: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """One feature's stats over episodes (``aggregate_feature_stats``, see the module doc)."""
    counts = np.stack([s["count"] for s in stats]).astype(np.float64)  # (E, 1)
    means = np.stack([s["mean"] for s in stats])
    w = counts.reshape(counts.shape + (1,) * (means.ndim - counts.ndim))  # broadcast over the stat's shape
    total = counts.sum(axis=0)
    tw = total.reshape(total.shape + (1,) * (means.ndim - 1 - total.ndim))
    mean = (means * w).sum(axis=0) / tw
    var = ((np.stack([s["std"] for s in stats]) ** 2 + (means - mean) ** 2) * w).sum(axis=0) / tw
    out = {"min": np.min(np.stack([s["min"] for s in stats]), axis=0),
           "max": np.max(np.stack([s["max"] for s in stats]), axis=0),
           "mean": mean, "std": np.sqrt(var), "count": total.astype(np.int64)}
    for k in QUANTILE_KEYS:
        out[k] = (np.stack([s[k] for s in stats]) * w).sum(axis=0) / tw
    return out


def to_json(stats: dict[str, dict[str, np.ndarray]]) -> dict:
    """Arrays as nested lists (``serialize_dict``, utils.py L198-224)."""
    return {key: {k: v.tolist() for k, v in s.items()} for key, s in stats.items()}
