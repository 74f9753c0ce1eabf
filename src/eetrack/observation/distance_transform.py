"""Exact Euclidean distance transform of an edge map, compiled.

The image distance transform ``D^I`` of eq. (4) is needed in every camera of every frame. This is
the linear-time algorithm of Felzenszwalb and Huttenlocher ("Distance transforms of sampled
functions", Theory of Computing 8, 2012): a 1D transform down every column, then the lower
envelope of parabolas along every row. Squared distances are integers and are computed exactly
(in int64), so ``sqrt`` gives the same bits as scipy's ``distance_transform_edt`` (which takes the
square root of the same integers) on every machine and thread count, at a fraction of its cost.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["squared_distance_transform"]


@njit(cache=True, nogil=True)
def _columns(edges, out):
    """Squared vertical distance to the nearest edge pixel of the same column (or a big value)."""
    H, W = edges.shape
    big = (H + W) * (H + W)
    for x in range(W):
        d = -1  # distance to the last edge above, -1 when none
        for y in range(H):
            if edges[y, x]:
                d = 0
            elif d >= 0:
                d += 1
            out[y, x] = d * d if d >= 0 else big
        d = -1
        for y in range(H - 1, -1, -1):
            if edges[y, x]:
                d = 0
            elif d >= 0:
                d += 1
            if d >= 0 and d * d < out[y, x]:
                out[y, x] = d * d


@njit(cache=True, nogil=True)
def _rows(f, out):
    """Lower envelope of the parabolas ``(x - q)^2 + f[y, q]`` along every row."""
    H, W = f.shape
    v = np.empty(W, dtype=np.int64)  # parabola apexes of the envelope
    z = np.empty(W + 1)  # boundaries between them
    for y in range(H):
        k = 0
        v[0] = 0
        z[0], z[1] = -np.inf, np.inf
        for q in range(1, W):
            while True:  # drop the parabolas that the new one hides (z[0] = -inf stops at k = 0)
                p = v[k]
                s = ((f[y, q] + q * q) - (f[y, p] + p * p)) / (2.0 * (q - p))
                if s > z[k]:
                    break
                k -= 1
            k += 1
            v[k] = q
            z[k], z[k + 1] = s, np.inf
        k = 0
        for x in range(W):
            while z[k + 1] < x:
                k += 1
            p = v[k]
            out[y, x] = (x - p) * (x - p) + f[y, p]


def squared_distance_transform(edges: np.ndarray) -> np.ndarray:
    """Exact squared Euclidean distance (pixels^2) of every pixel to the nearest edge pixel.

    Parameters
    ----------
    edges : ndarray of shape (H, W) bool
        At least one pixel set.

    Returns
    -------
    ndarray of shape (H, W) int64
        0 on the edges; ``dx^2 + dy^2`` to the nearest edge pixel elsewhere.
    """
    edges = np.ascontiguousarray(edges, dtype=np.bool_)
    if not edges.any():
        raise ValueError("the edge map has no edge pixel")
    columns = np.empty(edges.shape, dtype=np.int64)
    _columns(edges, columns)
    out = np.empty(edges.shape, dtype=np.int64)
    _rows(columns, out)
    return out
