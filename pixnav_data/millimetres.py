"""A shard's depth frames from metres to the stored millimetres in one compiled pass
(``shard_writer.depth_mm``): the float32 operations of the numpy expression, value by value,
without its three passes and two temporary arrays (``depth_mm_reference``; a test holds the two
together on every rounding boundary of the range).

Symbols: float32 depth in metres, any shape; uint16 millimetres of the same shape.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from .shard_format import MAX_DEPTH_MM

#: the reference's operands as numpy makes them for a float32 array: Python floats are cast to float32
_LIMIT = np.float32(MAX_DEPTH_MM / 1000.0)
_SCALE = np.float32(1000.0)


def depth_mm_reference(depth: np.ndarray) -> np.ndarray:
    """Metres to millimetres, uint16 little-endian: rounded half to even, clipped at MAX_DEPTH_MM."""
    return np.rint(np.minimum(depth, MAX_DEPTH_MM / 1000.0) * 1000.0).astype("<u2")


@njit(cache=True)
def _millimetres(flat, out):
    for i in range(flat.shape[0]):
        v = flat[i]
        if v > _LIMIT:  # np.minimum: the limit above it (no NaN reaches a shard: records.check)
            v = _LIMIT
        out[i] = np.uint16(np.rint(v * _SCALE))


def depth_mm(depth: np.ndarray) -> np.ndarray:
    """``depth_mm_reference`` of finite depths >= 0; a float32 array in one pass, anything else by the
    reference."""
    depth = np.asarray(depth)
    if depth.dtype != np.float32 or not depth.size:
        return depth_mm_reference(depth)
    out = np.empty(depth.shape, dtype="<u2")
    _millimetres(np.ascontiguousarray(depth).reshape(-1), out.reshape(-1))
    return out
