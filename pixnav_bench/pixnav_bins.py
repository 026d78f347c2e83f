"""PixNav's bands and bins (``pixnav_sampler``'s rule; read by the benchmark file check and the
metrics too, so it sits below all three): the camera-depth band of each difficulty, the height band
around the robot's base and the geodesic bins of PixNav's metrics (wzcai99/Pixel-Navigator
``evaluate_policy.py`` lines 38-40 and 136-146; hard is ours, the paper's Table 2 bounds)."""

from __future__ import annotations

import math

#: camera-depth band of each difficulty, metres, both ends open (evaluate_policy.py lines 38-40; hard ours)
DEPTH_BANDS = {"easy": (1.0, 3.0), "medium": (3.0, 5.0), "hard": (5.0, 8.0)}
#: geodesic bins of PixNav's metrics, metres (lines 136, 141: l < 3 easy, 3 < l < 5 medium; hard ours)
GEODESIC_BINS = {"easy": (-math.inf, 3.0), "medium": (3.0, 5.0), "hard": (5.0, 8.0)}
#: PixNav's height band around the robot's base, metres, both ends open (lines 38-40)
BELOW_BASE, ABOVE_BASE = 0.2, 1.0


def pixnav_difficulty(l: float) -> str | None:
    """PixNav's geodesic bin of l (metres): easy l < 3, medium 3 < l < 5, hard 5 < l < 8, else None."""
    for d, (lo, hi) in GEODESIC_BINS.items():
        if lo < l < hi:
            return d
    return None
