"""Exact Euclidean distance transform of an edge map, truncated, compiled.

The image distance transform ``D^I`` of eq. (4) is needed in every camera of every frame. This is
the linear-time algorithm of Felzenszwalb and Huttenlocher ("Distance transforms of sampled
functions", Theory of Computing 8, 2012): a 1D transform down every column, then the lower
envelope of parabolas along every row. Squared distances are integers and are computed exactly,
so the square root has the bits of scipy's ``distance_transform_edt`` (which takes the square
root of the same integers) on every machine and thread count.

Only distances below the truncation ``max_distance_px`` matter to the likelihood, which saves
work without changing a value: the column pass runs along rows (contiguous memory) and stops
counting at a cap ``K > max_distance_px``; the row pass builds the envelope of the parabolas of
the columns that have an edge pixel within ``K`` only. A capped parabola is at least ``K^2``
everywhere, above the truncation, so every pixel nearer than ``max_distance_px`` to an edge gets
its exact distance and every other pixel the truncation.

For the small caps of the likelihood (``K = 26`` at its default truncation) the row pass is
instead the minimum over the ``2K - 1`` columns within ``K`` of a pixel, ``min_dx dx^2 +
g(x + dx)^2``: more arithmetic than the envelope, but in loops that the compiler vectorises and
without its divisions, so faster (7.2 to 4.8 ms for a 640x480 edge map on one core). Columns
farther than ``K`` contribute at least ``K^2``, so the two passes give the same integers.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["truncated_distance"]


@njit(cache=True, nogil=True)
def _columns(edges, cap, out):
    """Vertical distance to the nearest edge pixel of the same column, at most ``cap``."""
    H, W = edges.shape
    for x in range(W):
        out[0, x] = 0 if edges[0, x] else cap
    for y in range(1, H):  # down, then up: along rows, so that the inner loops are contiguous
        for x in range(W):
            out[y, x] = 0 if edges[y, x] else min(out[y - 1, x] + 1, cap)
    for y in range(H - 2, -1, -1):
        for x in range(W):
            out[y, x] = min(out[y, x], out[y + 1, x] + 1)


#: caps up to this take the windowed row pass (:func:`_rows_window`), larger ones the envelope
WINDOW_MAX_CAP = 64


@njit(cache=True, inline="always")
def _truncated(d2, cap2, limit, max_distance):
    """The distance of an integer squared distance ``d2``, truncated (float32)."""
    # sqrt(d2) >= cap > max_distance: the truncation, without the square root
    return limit if d2 >= cap2 else np.float32(min(np.sqrt(np.float64(d2)), max_distance))


@njit(cache=True, nogil=True)
def _window_min(g2, acc, n):
    """``acc[x] = min(acc[x], g2[x +- dx] + dx^2)`` for ``0 < dx < n``, ``n <= len(g2)``.

    Exact: the values are integers below 2^24 in float32. The indices are unsigned, so that
    numba adds no wrap-around test and the loops vectorise.
    """
    W = np.uint64(g2.shape[0])
    for dx in range(np.uint64(1), np.uint64(n)):
        d2 = np.float32(dx * dx)
        for x in range(np.uint64(0), W - dx):  # the column dx to the right
            v = g2[x + dx] + d2
            acc[x] = v if v < acc[x] else acc[x]
        for x in range(dx, W):  # the column dx to the left
            v = g2[x - dx] + d2
            acc[x] = v if v < acc[x] else acc[x]


@njit(cache=True, nogil=True)
def _rows_window(g, cap, max_distance, out):
    """The row pass as a minimum over the columns within ``cap`` (``cap <= WINDOW_MAX_CAP``)."""
    H, W = g.shape
    g2 = np.empty(W, dtype=np.float32)
    acc = np.empty(W, dtype=np.float32)
    limit = np.float32(max_distance)
    cap2 = np.float32(cap * cap)
    for y in range(H):
        near = False
        for x in range(W):
            g2[x] = np.float32(g[y, x] * g[y, x])
            near |= g[y, x] < cap
        if not near:
            out[y, :] = limit
            continue
        acc[:] = g2
        _window_min(g2, acc, min(cap, W))
        for x in range(W):
            out[y, x] = _truncated(acc[x], cap2, limit, max_distance)


@njit(cache=True, nogil=True)
def _rows(g, cap, max_distance, out):
    """Lower envelope of the parabolas ``(x - q)^2 + g[y, q]^2`` along every row, truncated."""
    H, W = g.shape
    v = np.empty(W, dtype=np.int64)  # parabola apexes of the envelope
    z = np.empty(W + 1)  # boundaries between them
    limit = np.float32(max_distance)
    cap2 = cap * cap
    for y in range(H):
        k = -1
        for q in range(W):
            if g[y, q] >= cap:  # no edge pixel within cap in this column: above the truncation
                continue
            fq = g[y, q] * g[y, q] + q * q
            s = -np.inf
            while k >= 0:  # drop the parabolas that the new one hides
                p = v[k]
                s = (fq - (g[y, p] * g[y, p] + p * p)) / (2.0 * (q - p))
                if s > z[k]:
                    break
                k -= 1
            k += 1
            v[k] = q
            z[k], z[k + 1] = (-np.inf if k == 0 else s), np.inf
        if k < 0:
            out[y, :] = limit
            continue
        k = 0
        for x in range(W):
            while z[k + 1] < x:
                k += 1
            p = v[k]
            d2 = (x - p) * (x - p) + g[y, p] * g[y, p]
            out[y, x] = _truncated(d2, cap2, limit, max_distance)


def truncated_distance(edges: np.ndarray, max_distance_px: float) -> np.ndarray:
    """Euclidean distance (pixels) of every pixel to the nearest edge pixel, truncated.

    Parameters
    ----------
    edges : ndarray of shape (H, W) bool
    max_distance_px : float
        Truncation (> 0).

    Returns
    -------
    ndarray of shape (H, W) float32
        ``min(sqrt(dx^2 + dy^2), max_distance_px)`` to the nearest edge pixel (exact: the bits
        of scipy's ``distance_transform_edt`` below the truncation); ``max_distance_px``
        everywhere when there is no edge pixel.
    """
    if not max_distance_px > 0:
        raise ValueError(f"max_distance_px must be positive, got {max_distance_px}")
    edges = np.ascontiguousarray(edges, dtype=np.bool_)
    cap = int(np.floor(min(max_distance_px, sum(edges.shape)))) + 1  # cap^2 > max_distance^2
    columns = np.empty(edges.shape, dtype=np.int64)
    out = np.empty(edges.shape, dtype=np.float32)
    if edges.size:
        _columns(edges, cap, columns)
        rows = _rows_window if cap <= WINDOW_MAX_CAP else _rows
        rows(columns, cap, float(max_distance_px), out)
    return out
