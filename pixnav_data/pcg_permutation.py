"""``Generator.permutation(n)`` of numpy's default generator (PCG64) compiled: the same
permutation and the same generator state afterwards, in about 70 % of the time (the lazy
goal draw permutes all H x W pixels of every attempt's start view; a test holds this to numpy).

numpy shuffles ``arange(n)`` by Fisher-Yates from the end: for i = n-1 .. 1 it swaps item i
with item j, j drawn by ``random_interval(i)``: the 32-bit draws masked to the smallest
all-ones mask >= i until one is <= i. A 32-bit draw is half of a 64-bit PCG64 output (the low
half first, the high half kept for the next draw: ``has_uint32`` / ``uinteger``). PCG64 is a
128-bit LCG (state = state * MULTIPLIER + inc) whose output is the XSL-RR of the new state.
Any other bit generator, or n past 2**32, is left to numpy.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_MASK32 = np.uint64(0xFFFFFFFF)
_MULT_HI = np.uint64(0x2360ED051FC65DA4)  # PCG64's 128-bit multiplier
_MULT_LO = np.uint64(0x4385DF649FCCF645)
_U32 = np.uint64(32)
_U58 = np.uint64(58)
_U63 = np.uint64(63)
_ONE = np.uint64(1)


@njit(cache=True)
def _mulhi(a, b):
    """The high 64 bits of the 128-bit product of two uint64."""
    a_lo, a_hi = a & _MASK32, a >> _U32
    b_lo, b_hi = b & _MASK32, b >> _U32
    lo_lo, hi_lo = a_lo * b_lo, a_hi * b_lo
    lo_hi, hi_hi = a_lo * b_hi, a_hi * b_hi
    cross = (lo_lo >> _U32) + (hi_lo & _MASK32) + lo_hi
    return hi_hi + (hi_lo >> _U32) + (cross >> _U32)


@njit(cache=True)
def _next64(st):
    """Step PCG64 (st: uint64 [state hi, state lo, inc hi, inc lo, has_uint32, uinteger]) and output."""
    hi, lo = st[0], st[1]
    new_lo = lo * _MULT_LO
    new_hi = _mulhi(lo, _MULT_LO) + lo * _MULT_HI + hi * _MULT_LO
    out_lo = new_lo + st[3]
    carry = _ONE if out_lo < new_lo else np.uint64(0)
    out_hi = new_hi + st[2] + carry
    st[0], st[1] = out_hi, out_lo
    x, rot = out_hi ^ out_lo, out_hi >> _U58
    return (x >> rot) | (x << ((np.uint64(64) - rot) & _U63))


@njit(cache=True)
def _next32(st):
    if st[4] != 0:
        st[4] = np.uint64(0)
        return st[5]
    v = _next64(st)
    st[4], st[5] = _ONE, v >> _U32
    return v & _MASK32


@njit(cache=True)
def _permutation(n, st):
    out = np.arange(n)
    for i in range(n - 1, 0, -1):
        top = np.uint64(i)
        mask = top
        mask |= mask >> np.uint64(1)
        mask |= mask >> np.uint64(2)
        mask |= mask >> np.uint64(4)
        mask |= mask >> np.uint64(8)
        mask |= mask >> np.uint64(16)
        j = _next32(st) & mask
        while j > top:
            j = _next32(st) & mask
        k = np.int64(j)
        out[i], out[k] = out[k], out[i]
    return out


def permutation(rng: np.random.Generator, n: int) -> np.ndarray:
    """``rng.permutation(n)`` (int64), leaving ``rng`` where numpy would."""
    bg = rng.bit_generator
    if type(bg) is not np.random.PCG64 or not 1 < n <= 0xFFFFFFFF:
        return rng.permutation(n)
    s = bg.state
    state, inc = s["state"]["state"], s["state"]["inc"]
    st = np.array([state >> 64, state & (2**64 - 1), inc >> 64, inc & (2**64 - 1), s["has_uint32"], s["uinteger"]],
                  dtype=np.uint64)
    out = _permutation(n, st)
    bg.state = {"bit_generator": "PCG64", "state": {"state": (int(st[0]) << 64) | int(st[1]), "inc": inc},
                "has_uint32": int(st[4]), "uinteger": int(st[5])}
    return out
