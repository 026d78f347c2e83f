"""Numba kernels on the navmesh node graph: fast marching (geodesic distance
fields), a feature-propagation distance transform (erosion and clearance), and
point queries (locate, bilinear field lookup, walking a straight line cell by
cell with Detour-like sliding).

The graph is the walkable 2.5-D grid of ``navmesh``: node n is one walkable
cell at one level, in column (ix[n], iz[n]) at floor height h[n]; nbr[n, d] is
its neighbour in direction d (0: -x, 1: +x, 2: -z, 3: +z) at its own level, or
-1. Each node has at most one neighbour per direction, so a 2-D upwind update
works unchanged on multi-level scenes (one code path for one or many floors).

Symbols: N nodes, S seeds, C columns (nx * nz).
  nbr        (N, 4) int32
  ix, iz     (N,) int32 column indices; world x = x0 + (ix + 0.5) * c
  h          (N,) float32 floor heights
  col_start  (C + 1,) int64 CSR: nodes of column k = ix * nz + iz are
             col_start[k] : col_start[k + 1], sorted by height
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

INF = np.inf
_FAR, _BAND, _DONE = 0, 1, 2
#: (dx, dz) of the four directions, indexed like nbr's second axis
DIRS = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]], dtype=np.int32)


# ---------------------------------------------------------------- binary heap

#
# ``_push`` and ``_pop`` move a hole instead of swapping: the entry sifted is compared with the
# same entries as a swap would compare it with (it is what a swap would hold at that slot), so
# the arrays end the same, slot for slot, as ``_push_reference`` / ``_pop_reference`` leave them
# (a test holds them together), with half the writes.

@njit(cache=True)
def _push(hk, hv, size, key, val):
    i = size
    while i > 0:
        p = (i - 1) >> 1
        if hk[p] <= key:
            break
        hk[i] = hk[p]
        hv[i] = hv[p]
        i = p
    hk[i] = key
    hv[i] = val
    return size + 1


@njit(cache=True)
def _pop(hk, hv, size):
    key, val = hk[0], hv[0]
    size -= 1
    x, xv = hk[size], hv[size]
    i = 0
    while True:
        l = 2 * i + 1
        if l >= size:
            break
        r = l + 1
        m = l if (r >= size or hk[l] <= hk[r]) else r
        if x <= hk[m]:
            break
        hk[i] = hk[m]
        hv[i] = hv[m]
        i = m
    hk[i] = x
    hv[i] = xv
    return key, val, size


@njit(cache=True)
def _push_reference(hk, hv, size, key, val):
    """``_push`` by swaps (the readable reference)."""
    i = size
    hk[i] = key
    hv[i] = val
    while i > 0:
        p = (i - 1) >> 1
        if hk[p] <= hk[i]:
            break
        hk[p], hk[i] = hk[i], hk[p]
        hv[p], hv[i] = hv[i], hv[p]
        i = p
    return size + 1


@njit(cache=True)
def _pop_reference(hk, hv, size):
    """``_pop`` by swaps (the readable reference)."""
    key, val = hk[0], hv[0]
    size -= 1
    hk[0] = hk[size]
    hv[0] = hv[size]
    i = 0
    while True:
        l = 2 * i + 1
        if l >= size:
            break
        r = l + 1
        m = l if (r >= size or hk[l] <= hk[r]) else r
        if hk[i] <= hk[m]:
            break
        hk[m], hk[i] = hk[i], hk[m]
        hv[m], hv[i] = hv[i], hv[m]
        i = m
    return key, val, size


# ---------------------------------------------------------------- fast marching

@njit(cache=True)
def _upwind(n, nbr, T, state, c, second_order):
    """Solve the eikonal update |grad T| = 1 at node n from its accepted
    neighbours: second order (3T - 4T1 + T2)/(2c) where the two upwind nodes on
    an axis are accepted and monotone, first order otherwise."""
    A = 0.0
    B = 0.0
    C = 0.0
    lo = INF
    hi = -INF
    for axis in range(2):
        best = INF
        second = INF
        for d in (2 * axis, 2 * axis + 1):
            m = nbr[n, d]
            if m >= 0 and state[m] == _DONE and T[m] < best:
                best = T[m]
                second = INF
                m2 = nbr[m, d]
                if m2 >= 0 and state[m2] == _DONE and T[m2] <= T[m]:
                    second = T[m2]
        lo = min(lo, best)
        hi = max(hi, best)
        if best < INF:
            if second_order and second < INF:
                alpha = 2.25
                beta = (4.0 * best - second) / 3.0
            else:
                alpha = 1.0
                beta = best
            A += alpha
            B -= 2.0 * alpha * beta
            C += alpha * beta * beta
    if A > 0.0:
        disc = B * B - 4.0 * A * (C - c * c)
        if disc >= 0.0:
            t = (-B + math.sqrt(disc)) / (2.0 * A)
            if t >= hi or (hi == INF and t >= lo):
                return t
    # first-order fallback
    if hi < INF and hi - lo < c:
        return 0.5 * (lo + hi + math.sqrt(2.0 * c * c - (hi - lo) ** 2))
    return lo + c


@njit(cache=True)
def fast_march(nbr, seeds, seed_values, c, max_distance, targets, second_order):
    """Distances from the seeds over the node graph, (N,) float64; inf where
    not reached. Seed values are exact and never revised. Stops once the front passes ``max_distance`` or once every
    node in ``targets`` (may be empty) is accepted; only accepted nodes keep a
    value, so the result is exact inside the band and inf outside."""
    N = nbr.shape[0]
    T = np.full(N, INF)
    state = np.zeros(N, np.int8)
    cap = 4 * N + seeds.shape[0] + 1
    hk = np.empty(cap)
    hv = np.empty(cap, np.int32)
    size = 0
    fixed = np.zeros(N, np.bool_)
    for k in range(seeds.shape[0]):
        s = seeds[k]
        if seed_values[k] < T[s]:
            T[s] = seed_values[k]
            state[s] = _BAND
            fixed[s] = True
            size = _push(hk, hv, size, T[s], s)
    is_target = np.zeros(N, np.bool_)
    remaining = 0
    for k in range(targets.shape[0]):
        if not is_target[targets[k]]:
            is_target[targets[k]] = True
            remaining += 1
    stop_on_targets = remaining > 0
    while size > 0:
        t, n, size = _pop(hk, hv, size)
        if state[n] == _DONE or t > T[n]:
            continue
        if t > max_distance:
            break
        state[n] = _DONE
        if is_target[n]:
            remaining -= 1
            if stop_on_targets and remaining == 0:
                break
        for d in range(4):
            m = nbr[n, d]
            if m < 0 or state[m] == _DONE or fixed[m]:
                continue
            tm = _upwind(m, nbr, T, state, c, second_order)
            if tm < T[m]:
                T[m] = tm
                state[m] = _BAND
                size = _push(hk, hv, size, tm, m)
    for n in range(N):
        if state[n] != _DONE:
            T[n] = INF
    return T


# ---------------------------------------------------------------- resumable fast marching
#
# ``fast_march`` in steps: the same heap operations in the same order, paused before popping
# an entry above a limit (or after accepting the last target) and resumed later. A march run
# to ``limit`` with ``targets`` and then resumed to a larger bound without targets performs
# exactly the operations of one ``fast_march`` to that bound, so every value it fixes is the
# reference's, bit for bit: the generator's goal check (a march that stops at the start) and
# the episode's field (the same march, continued only as far as the oracle reads) share one
# march instead of two. ``fast_march`` stays the reference; tests hold this one to it.
#
# State (``pixnav_data.sim.navmesh.Marcher`` owns it): T (N,) tentative values, P (N,) the
# published field (T of accepted nodes, inf elsewhere: what ``fast_march`` returns at this
# point), state/fixed/is_target (N,), the heap hk/hv, touched (N,) nodes whose state left
# _FAR (to reset a workspace in O(touched)), and meta int64 [heap size, touched count,
# pending node (-1: none), targets remaining].

@njit(cache=True)
def march_seed(T, state, fixed, hk, hv, touched, meta, seeds, seed_values):
    """Seed a reset march exactly as ``fast_march`` does."""
    size = meta[0]
    nt = meta[1]
    for k in range(seeds.shape[0]):
        s = seeds[k]
        if seed_values[k] < T[s]:
            if state[s] == _FAR:
                touched[nt] = s
                nt += 1
            T[s] = seed_values[k]
            state[s] = _BAND
            fixed[s] = True
            size = _push(hk, hv, size, T[s], s)
    meta[0] = size
    meta[1] = nt


@njit(cache=True)
def _relax(n, nbr, T, state, fixed, hk, hv, touched, size, nt, c, second_order):
    for d in range(4):
        m = nbr[n, d]
        if m < 0 or state[m] == _DONE or fixed[m]:
            continue
        tm = _upwind(m, nbr, T, state, c, second_order)
        if tm < T[m]:
            if state[m] == _FAR:
                touched[nt] = m
                nt += 1
            T[m] = tm
            state[m] = _BAND
            size = _push(hk, hv, size, tm, m)
    return size, nt


@njit(cache=True)
def march_resume(nbr, T, P, state, fixed, is_target, hk, hv, touched, meta, c, limit, second_order):
    """Continue a march until the heap's smallest entry exceeds ``limit`` (not popped) or, while
    targets remain (meta[3] > 0), until the last of them is accepted (its neighbours are then
    updated at the start of the next call, where ``fast_march`` would update them at once).
    Returns True when the heap is empty."""
    size = meta[0]
    nt = meta[1]
    pend = meta[2]
    remaining = meta[3]
    if pend >= 0:
        size, nt = _relax(pend, nbr, T, state, fixed, hk, hv, touched, size, nt, c, second_order)
        pend = -1
    while size > 0:
        if hk[0] > limit:
            break
        t, n, size = _pop(hk, hv, size)
        if state[n] == _DONE or t > T[n]:
            continue
        state[n] = _DONE
        P[n] = T[n]
        if remaining > 0 and is_target[n]:
            remaining -= 1
            if remaining == 0:
                pend = n
                break
        size, nt = _relax(n, nbr, T, state, fixed, hk, hv, touched, size, nt, c, second_order)
    meta[0] = size
    meta[1] = nt
    meta[2] = pend
    meta[3] = remaining
    return size == 0


@njit(cache=True)
def march_reset(T, P, state, fixed, touched, meta):
    """Return a march's workspace to the state of a fresh one (inf, _FAR, no heap), in O(touched)."""
    for k in range(meta[1]):
        n = touched[k]
        T[n] = INF
        P[n] = INF
        state[n] = _FAR
        fixed[n] = False
    meta[0] = 0
    meta[1] = 0
    meta[2] = -1
    meta[3] = 0


@njit(cache=True)
def field_known(T, n, x, z, x0, z0, c, nbr, ix, iz):
    """Whether ``field_value(T, n, x, z, ...)`` reads only finite entries of T (or n < 0): on a
    field still being marched those are accepted nodes, whose values are final, so the value
    read is the finished field's (the corners are those ``field_value`` reads: ``_corners``)."""
    if n < 0:
        return True
    if T[n] == INF:
        return False
    a, b, d, _, _ = _corners(n, x, z, x0, z0, c, nbr, ix, iz)
    return (a < 0 or T[a] < INF) and (b < 0 or T[b] < INF) and (d < 0 or T[d] < INF)


# ---------------------------------------------------------------- distance transform

@njit(cache=True)
def boundary_distance(nbr, ix, iz, c, max_distance):
    """Horizontal distance from every node centre to the nearest boundary of
    the node set, (N,) float64 (inf beyond ``max_distance``). A boundary is
    the shared edge towards a missing neighbour; its midpoint is the feature
    point, propagated Dijkstra-style (vector propagation, a near-exact EDT
    that follows the graph, so it works per level on multi-level scenes).
    Coordinates are in cell units internally and returned in metres."""
    N = nbr.shape[0]
    D = np.full(N, INF)
    fx = np.zeros(N)
    fz = np.zeros(N)
    cap = 5 * N + 1
    hk = np.empty(cap)
    hv = np.empty(cap, np.int32)
    size = 0
    for n in range(N):
        for d in range(4):
            if nbr[n, d] < 0:
                # feature: midpoint of the edge towards the missing cell, distance 0.5 cell
                if 0.5 < D[n]:
                    D[n] = 0.5
                    fx[n] = ix[n] + 0.5 * DIRS[d, 0]
                    fz[n] = iz[n] + 0.5 * DIRS[d, 1]
        if D[n] < INF:
            size = _push(hk, hv, size, D[n], n)
    lim = max_distance / c
    done = np.zeros(N, np.bool_)
    while size > 0:
        t, n, size = _pop(hk, hv, size)
        if done[n] or t > D[n]:
            continue
        done[n] = True
        for d in range(4):
            m = nbr[n, d]
            if m < 0 or done[m]:
                continue
            dm = math.hypot(ix[m] - fx[n], iz[m] - fz[n])
            if dm < D[m] and dm <= lim:
                D[m] = dm
                fx[m] = fx[n]
                fz[m] = fz[n]
                size = _push(hk, hv, size, dm, m)
    for n in range(N):
        D[n] = D[n] * c if done[n] else INF
    return D


@njit(cache=True)
def components(nbr):
    """Connected components of the node graph: (N,) int32 labels 0..K-1."""
    N = nbr.shape[0]
    lab = np.full(N, -1, np.int32)
    stack = np.empty(N, np.int32)
    k = 0
    for s in range(N):
        if lab[s] >= 0:
            continue
        lab[s] = k
        top = 0
        stack[0] = s
        top = 1
        while top > 0:
            top -= 1
            n = stack[top]
            for d in range(4):
                m = nbr[n, d]
                if m >= 0 and lab[m] < 0:
                    lab[m] = k
                    stack[top] = m
                    top += 1
        k += 1
    return lab


# ---------------------------------------------------------------- point queries

@njit(cache=True)
def locate(x, y, z, x0, z0, c, nx, nz, col_start, h, max_dy):
    """The node whose cell holds (x, z) at the level nearest to y (within
    max_dy), or -1."""
    i = int(math.floor((x - x0) / c))
    j = int(math.floor((z - z0) / c))
    if i < 0 or j < 0 or i >= nx or j >= nz:
        return -1
    k = i * nz + j
    best = -1
    bd = max_dy
    for n in range(col_start[k], col_start[k + 1]):
        dy = abs(h[n] - y)
        if dy <= bd:
            bd = dy
            best = n
    return best


@njit(cache=True)
def step_cell(n, x, z, x0, z0, c, nbr, ix, iz):
    """The node, linked to node n, whose cell holds (x, z), or -1 when that
    cell is not walkable at n's level or is more than one cell away."""
    i = int(math.floor((x - x0) / c))
    j = int(math.floor((z - z0) / c))
    di = i - ix[n]
    dj = j - iz[n]
    if di == 0 and dj == 0:
        return n
    if abs(di) > 1 or abs(dj) > 1:
        return -1
    dx = 0 if di < 0 else 1
    dz = 2 if dj < 0 else 3
    if dj == 0:
        return nbr[n, dx]
    if di == 0:
        return nbr[n, dz]
    # diagonal: through whichever side cell the segment can use
    a = nbr[n, dx]
    if a >= 0 and nbr[a, dz] >= 0:
        return nbr[a, dz]
    b = nbr[n, dz]
    if b >= 0 and nbr[b, dx] >= 0:
        return nbr[b, dx]
    return -1


@njit(cache=True)
def move_along(n, sx, sz, tx, tz, x0, z0, c, nbr, ix, iz, sliding):
    """Walk from (sx, sz) on node n towards (tx, tz) in sub-steps of at most
    a quarter cell. A blocked sub-step slides along the boundary (keeps the
    axis component that stays walkable, the larger one first), like Detour's
    moveAlongSurface; without sliding the walk stops there. Returns
    (node, x, z) of the point reached; it is always walkable and linked to n."""
    dx = tx - sx
    dz = tz - sz
    L = math.hypot(dx, dz)
    if L == 0.0:
        return n, sx, sz
    k = int(math.ceil(L / (0.25 * c)))
    ux = dx / k
    uz = dz / k
    x = sx
    z = sz
    for _ in range(k):
        m = step_cell(n, x + ux, z + uz, x0, z0, c, nbr, ix, iz)
        if m >= 0:
            n = m
            x += ux
            z += uz
            continue
        if not sliding:
            break
        mx = step_cell(n, x + ux, z, x0, z0, c, nbr, ix, iz)
        mz = step_cell(n, x, z + uz, x0, z0, c, nbr, ix, iz)
        if mx >= 0 and (mz < 0 or abs(ux) >= abs(uz)):
            n = mx
            x += ux
        elif mz >= 0:
            n = mz
            z += uz
    return n, x, z


@njit(cache=True)
def line_clear(n, ax, az, bx, bz, x0, z0, c, nbr, ix, iz):
    """Node reached by walking the straight segment a -> b without sliding,
    or -1 when the segment leaves the walkable cells of n's level."""
    m, x, z = move_along(n, ax, az, bx, bz, x0, z0, c, nbr, ix, iz, False)
    if abs(x - bx) > 1e-9 or abs(z - bz) > 1e-9:
        return -1
    return m


@njit(cache=True)
def _corners(n, x, z, x0, z0, c, nbr, ix, iz):
    """The other three cell centres around (x, z) on node n's level that a bilinear read uses
    (a along x, b along z, d diagonal; -1 where missing) and the weights wx, wz of a and b."""
    cx = x0 + (ix[n] + 0.5) * c
    cz = z0 + (iz[n] + 0.5) * c
    fx = (x - cx) / c
    fz = (z - cz) / c
    dxi = 1 if fx >= 0 else 0
    dzi = 3 if fz >= 0 else 2
    a = nbr[n, dxi]
    b = nbr[n, dzi]
    d = -1
    if a >= 0:
        d = nbr[a, dzi]
    if d < 0 and b >= 0:
        d = nbr[b, dxi]
    return a, b, d, abs(fx), abs(fz)


@njit(cache=True)
def field_value(T, n, x, z, x0, z0, c, nbr, ix, iz):
    """Bilinear interpolation of the node field T at (x, z) on node n from the
    four cell centres around it at n's level (missing or unreached corners are
    left out and the weights renormalised); inf where T[n] is inf."""
    if n < 0 or T[n] == INF:
        return INF
    a, b, d, wx, wz = _corners(n, x, z, x0, z0, c, nbr, ix, iz)
    num = (1 - wx) * (1 - wz) * T[n]
    den = (1 - wx) * (1 - wz)
    if a >= 0 and T[a] < INF:
        num += wx * (1 - wz) * T[a]
        den += wx * (1 - wz)
    if b >= 0 and T[b] < INF:
        num += (1 - wx) * wz * T[b]
        den += (1 - wx) * wz
    if d >= 0 and T[d] < INF:
        num += wx * wz * T[d]
        den += wx * wz
    return num / den


@njit(cache=True)
def descend(T, n, nbr, stop_value, max_len):
    """Steepest descent of T over the 8-neighbourhood (diagonals through a
    linked side cell) from node n until T <= stop_value; the node sequence."""
    out = [n]
    for _ in range(max_len):
        if T[n] <= stop_value:
            break
        best = n
        bv = T[n]
        for d in range(4):
            m = nbr[n, d]
            if m < 0:
                continue
            if T[m] < bv:
                bv = T[m]
                best = m
            e0 = 2 if d < 2 else 0
            for e in (e0, e0 + 1):
                q = nbr[m, e]
                if q >= 0 and T[q] < bv:
                    bv = T[q]
                    best = q
        if best == n:
            break
        n = best
        out.append(n)
    return np.array(out, np.int64)


@njit(cache=True)
def disk_seeds(nbr, ix, iz, x0, z0, c, start, gx, gz, radius):
    """Nodes graph-connected to ``start`` whose centres lie within ``radius``
    (horizontal) of the goal (gx, gz) and in straight view of it, with their
    exact Euclidean distances:
    the sub-cell initialisation that keeps fast marching unbiased near the goal."""
    out = [start]
    seen = {start: True}
    k = 0
    while k < len(out):
        n = out[k]
        k += 1
        for d in range(4):
            m = nbr[n, d]
            if m < 0 or m in seen:
                continue
            mx = x0 + (ix[m] + 0.5) * c
            mz = z0 + (iz[m] + 0.5) * c
            if (mx - gx) ** 2 + (mz - gz) ** 2 <= radius * radius:
                seen[m] = True
                # in straight view of the goal, so the Euclidean value is the geodesic
                if line_clear(start, gx, gz, mx, mz, x0, z0, c, nbr, ix, iz) == m:
                    out.append(m)
    nodes = np.array(out, np.int64)
    vals = np.empty(nodes.shape[0])
    for k in range(nodes.shape[0]):
        n = nodes[k]
        vals[k] = math.hypot(x0 + (ix[n] + 0.5) * c - gx, z0 + (iz[n] + 0.5) * c - gz)
    return nodes, vals
