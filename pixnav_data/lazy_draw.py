"""The lazy exact goal draw (issue 29; the ``lazy`` sampler stream): one candidate pixel of a
start view, uniform over the same candidates as ``episodes.draw_candidate``, casting only the
rays it looks at.

``draw_candidate`` casts all H x W pixels and permutes those in the height band. Here all H x W
pixels are permuted and cast in that order, a batch at a time (LAZY_FIRST_BATCH, doubling up to
LAZY_MAX_BATCH), and the first that hits a surface in the band with a walkable point within
GOAL_SNAP_RADIUS is taken: the first success of a uniform permutation is uniform over the
successes, and a pixel is a success exactly when it is a candidate of the full view (its ray is
the full view's float32 ray, its point and band test the same arithmetic as ``BandView``). A view
with a few hundred candidates among 19,200 pixels is decided after a few dozen rays; one without
any casts them all.
"""

from __future__ import annotations

import numpy as np

from .goal_band import GOAL_ABOVE_FLOOR, GOAL_BELOW_FLOOR, eye_of, snap_goals
from .pcg_permutation import permutation
from .sim import camera

#: pixels cast in a lazy draw's first batch; each later batch is twice the one before ...
LAZY_FIRST_BATCH = 16
#: ... up to this many (a view with few candidates is cast in a dozen calls, not a thousand)
LAZY_MAX_BATCH = 4096


def lazy_batches(n: int):
    """The (lo, hi) slices of a permutation of ``n`` pixels that a lazy draw casts, in order."""
    lo, size = 0, LAZY_FIRST_BATCH
    while lo < n:
        yield lo, min(lo + size, n)
        lo += size
        size = min(2 * size, LAZY_MAX_BATCH)


def draw_candidate_lazy(ctx, start: np.ndarray, yaw: float, island: int, rng: np.random.Generator):
    """One candidate goal pixel of the start view at (``start``, ``yaw``, pitch 0), uniform over all
    its candidates, casting pixels in a random order until one is a candidate (see the module doc).
    Returns ((r, c), point (3,), nav_goal (3,)) as ``draw_candidate`` does, or None when the view
    has no candidate. ``ctx`` is an ``episodes.SceneContext``."""
    order = permutation(rng, ctx.cfg.height * ctx.cfg.width)  # rng.permutation, compiled
    return next(candidates_in_order(ctx, start, yaw, island, order), None)


def candidates_in_order(ctx, start: np.ndarray, yaw: float, island: int, order: np.ndarray):
    """The candidates among the pixels ``order`` (row-major indices) of the start view, in that order,
    cast in ``lazy_batches`` as they are asked for: yields ((r, c), point (3,), nav_goal (3,)). The
    lazy draw takes the first; read to the end, every candidate of the view (a test holds the set to
    the full view's)."""
    cfg = ctx.cfg
    eye = eye_of(start, cfg)
    factors = ctx.pixel_factors  # (H*W, 3)
    rt = camera.rotation(yaw, 0.0).T
    floor = start[1]
    for lo, hi in lazy_batches(len(order)):
        chunk = order[lo:hi]
        d = ctx.renderer.cast_pixels(eye, yaw, 0.0, chunk).astype(np.float64)  # (B,) z-depth, 0 = miss
        y = factors[chunk, 1] * d + eye[1]  # BandView's world y, bit for bit
        band = np.flatnonzero((d > 0) & (y >= floor - GOAL_BELOW_FLOOR) & (y <= floor + GOAL_ABOVE_FLOOR))
        if len(band) == 0:
            continue
        sel = chunk[band]
        pts = (factors[sel] * d[band, None]) @ rt + eye  # BandView.points
        nav, good = snap_goals(ctx, island, pts)
        for k in np.flatnonzero(good):
            r, c = divmod(int(sel[k]), cfg.width)
            yield (r, c), pts[k], nav[k]
