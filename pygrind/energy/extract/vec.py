"""Row-wise arithmetic on (n, 3) arrays, written out per component, and row gathers.

numpy's reductions over a short last axis ((a * b).sum(axis=1)) and np.cross cost ~10x the arithmetic
they do on the extractor's (rows, 3) arrays; fancy indexing a[rows] of (n, 3) and a[k, ids] of
(k, n_ids, 3) arrays ~4x np.take. These functions give the same bits as the numpy expressions they
replace (tests/test_energy_vec.py checks them, signed zeros, denormals and NaN rows included; not the
sign of a NaN made where two different NaNs meet, which needs infinities the rows do not have):

* `dot3(a, b)`  = (a * b).sum(axis=1): numpy adds the three products in order onto its identity +0.0,
  ((0 + p0) + p1) + p2, which equals ((p0 + p1) + p2) + 0 (the + 0 only turns -0.0 into +0.0);
* `norm2(a)`    = (a ** 2).sum(axis=1) (squares are never -0.0: no + 0 needed);
* `cross3(a, b)` = np.cross(a, b) (numpy computes a1 b2 - a2 b1, ... the same way), either argument
  may be a single (3,) vector;
* `take_rows(a, index)` = a[index] for an integer index array, `gather(per_id, frame, ids)` =
  per_id[frame, ids] of a C-contiguous (k, n_ids, 3) array.
"""
from __future__ import annotations

import numpy as np


def dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a . b of (n, 3) arrays (or one of them a (3,) vector), bit-equal to (a * b).sum(axis=1)."""
    a0, a1, a2 = (a[..., 0], a[..., 1], a[..., 2])
    b0, b1, b2 = (b[..., 0], b[..., 1], b[..., 2])
    out = a0 * b0
    out += a1 * b1
    out += a2 * b2
    out += 0.0
    return out


def norm2(a: np.ndarray) -> np.ndarray:
    """Row-wise |a|² of an (n, 3) array, bit-equal to (a ** 2).sum(axis=1)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    out = a0 * a0
    out += a1 * a1
    out += a2 * a2
    return out


def norm(a: np.ndarray) -> np.ndarray:
    """Row-wise |a| of an (n, 3) array, bit-equal to np.sqrt((a ** 2).sum(axis=1))."""
    return np.sqrt(norm2(a))


def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a x b of (n, 3) arrays (either may be one (3,) vector), bit-equal to np.cross(a, b)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    np.multiply(a1, b2, out=out[:, 0])
    out[:, 0] -= a2 * b1
    np.multiply(a2, b0, out=out[:, 1])
    out[:, 1] -= a0 * b2
    np.multiply(a0, b1, out=out[:, 2])
    out[:, 2] -= a1 * b0
    return out


def any_nonzero(a: np.ndarray) -> np.ndarray:
    """Row-wise (a != 0).any(axis=1) of an (n, 3) array."""
    out = a[:, 0] != 0
    out |= a[:, 1] != 0
    out |= a[:, 2] != 0
    return out


def columns(a: np.ndarray, first: int) -> np.ndarray:
    """A contiguous copy of the three columns a[..., first:first + 3] of a C-contiguous table (shape
    a.shape[:-1] + (3,)), copied column by column (np.ascontiguousarray of the strided view copies
    with an inner loop of 3)."""
    out = np.empty(a.shape[:-1] + (3,))
    flat_out, flat_in = out.reshape(-1, 3), a.reshape(-1, a.shape[-1])
    for c in range(3):
        flat_out[:, c] = flat_in[:, first + c]
    return out


def interleave(components: np.ndarray) -> np.ndarray:
    """(3, ...) component-major -> a contiguous (..., 3) array (components.transpose, copied)."""
    out = np.empty(components.shape[1:] + (3,))
    flat = out.reshape(-1, 3)
    for c in range(3):
        flat[:, c] = components[c].reshape(-1)
    return out


def take_rows(a: np.ndarray, index) -> np.ndarray:
    """a[index] for an integer index array or a boolean mask (a copy; np.take for the integer case)."""
    index = np.asarray(index)
    if index.dtype == bool:
        index = np.flatnonzero(index)
    return a.take(index, axis=0)


def flat_index(frame: np.ndarray, ids: np.ndarray, n_ids: int) -> np.ndarray:
    """The row of (frame, id) in a (k, n_ids, ...) array reshaped to (k n_ids, ...)."""
    return frame * n_ids + ids


def gather(per_id: np.ndarray, frame: np.ndarray, ids: np.ndarray) -> np.ndarray:
    """per_id[frame, ids] of a (k, n_ids, 3) array, as a new (n, 3) array."""
    k, n_ids = per_id.shape[:2]
    flat = per_id.reshape(k * n_ids, *per_id.shape[2:])
    return np.take(flat, flat_index(frame, ids, n_ids), axis=0)


# numpy broadcasts a per-row factor s[:, None] against (n, 3) with an inner loop of 3 (~5x the cost
# of the same arithmetic on whole columns): these do it column by column, with the same operands in
# the same order (so the same bits)

def scale(s, a: np.ndarray) -> np.ndarray:
    """s[:, None] * a (s per row, or a scalar)."""
    if np.ndim(s) == 0:
        return s * a
    out = np.empty(a.shape)
    for c in range(3):
        np.multiply(s, a[:, c], out=out[:, c])
    return out


def outer(s: np.ndarray, vec) -> np.ndarray:
    """s[:, None] * vec[None, :] for a per-row s and one (3,) vector."""
    out = np.empty((len(s), 3))
    for c in range(3):
        np.multiply(s, vec[c], out=out[:, c])
    return out


def divide(a: np.ndarray, s) -> np.ndarray:
    """a / s[:, None] (s per row)."""
    out = np.empty(a.shape)
    for c in range(3):
        np.divide(a[:, c], s, out=out[:, c])
    return out


def sub_scaled(a: np.ndarray, s, b: np.ndarray) -> np.ndarray:
    """a - s[:, None] * b (a new array; b may be one (3,) vector)."""
    out = np.empty(np.broadcast_shapes(a.shape, np.shape(b)))
    for c in range(3):
        np.multiply(s, b[..., c], out=out[:, c])
        np.subtract(a[..., c], out[:, c], out=out[:, c])
    return out


def where_rows(mask: np.ndarray, a, b) -> np.ndarray:
    """np.where(mask[:, None], a, b) for (n, 3) arrays or scalars a, b."""
    out = np.empty((len(mask), 3))
    for c in range(3):
        out[:, c] = np.where(mask, a if np.ndim(a) == 0 else a[:, c], b if np.ndim(b) == 0 else b[:, c])
    return out


def sum3(a: np.ndarray) -> np.ndarray:
    """Row-wise a.sum(axis=1) of an (n, 3) array (the same bits, see `dot3`)."""
    out = a[:, 0] + a[:, 1]
    out += a[:, 2]
    out += 0.0
    return out
