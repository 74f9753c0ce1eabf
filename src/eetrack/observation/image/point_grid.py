"""Fixed image point sets per camera, bucketed on a uniform grid for neighbour queries.

The second term of eq. (4) (image edge points to the model outline) and the silhouette term
(foreground points covered by the model) compare every particle with the same point set of a
camera, fixed for the frame. Instead of testing every point against every part of every
particle, the kernels visit only the grid cells that a part's screen box (widened by the
truncation distance) overlaps: the points outside cannot change the result, so the value is the
same as a visit of all points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = ["PointGrid", "cell_range", "pack_points", "point_grid"]


def pack_points(point_sets: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Per-camera point sets of different sizes as one padded array and their counts.

    Parameters
    ----------
    point_sets : list of C ndarrays of shape (M_k, 2)

    Returns
    -------
    packed : ndarray of shape (C, max M_k, 2)
    counts : ndarray of shape (C,) int
    """
    C = len(point_sets)
    M = max([len(q) for q in point_sets] + [1])
    packed = np.zeros((C, M, 2))
    counts = np.zeros(C, dtype=np.int64)
    for c, q in enumerate(point_sets):
        packed[c, :len(q)] = q
        counts[c] = len(q)
    return packed, counts


@dataclass(frozen=True)
class PointGrid:
    """Point sets of C cameras and their buckets.

    Attributes
    ----------
    points : ndarray of shape (C, M, 2)
        Padded pixel positions (:func:`pack_points`).
    counts : ndarray of shape (C,) int
        Points per camera.
    origin : ndarray of shape (C, 2)
        Pixel position of the corner of cell (0, 0) of every camera's grid.
    cells : ndarray of shape (C, 2) int
        Number of cells along x and y.
    cell_px : float
        Side of a cell, pixels.
    start : ndarray of shape (C, max cells + 1) int
        Cell ``i = iy * nx + ix`` of camera c holds the points
        ``order[c, start[c, i]:start[c, i + 1]]``.
    order : ndarray of shape (C, M) int
        Point indices sorted by cell.
    """

    points: np.ndarray
    counts: np.ndarray
    origin: np.ndarray
    cells: np.ndarray
    cell_px: float
    start: np.ndarray
    order: np.ndarray


def point_grid(point_sets: list[np.ndarray], cell_px: float) -> PointGrid:
    """Bucket per-camera point sets on a grid of square cells.

    Parameters
    ----------
    point_sets : list of C ndarrays of shape (M_k, 2)
        Pixel positions.
    cell_px : float
        Side of a cell, pixels (> 0).

    Returns
    -------
    PointGrid
    """
    if not cell_px > 0:
        raise ValueError(f"cell_px must be positive, got {cell_px}")
    points, counts = pack_points(point_sets)
    C, M = points.shape[:2]
    origin = np.zeros((C, 2))
    cells = np.ones((C, 2), dtype=np.int64)
    keys = []
    for c in range(C):
        q = points[c, :counts[c]]
        if len(q):
            origin[c] = q.min(axis=0)
            cells[c] = np.floor((q.max(axis=0) - origin[c]) / cell_px).astype(np.int64) + 1
        ij = np.floor((q - origin[c]) / cell_px).astype(np.int64)
        keys.append(ij[:, 1] * cells[c, 0] + ij[:, 0])
    n_cells = int(np.max(cells[:, 0] * cells[:, 1]))
    start = np.zeros((C, n_cells + 1), dtype=np.int64)
    order = np.zeros((C, M), dtype=np.int64)
    for c, key in enumerate(keys):
        order[c, :len(key)] = np.argsort(key, kind="stable")
        start[c, 1:] = np.cumsum(np.bincount(key, minlength=n_cells))
    return PointGrid(points, counts, origin, cells, float(cell_px), start, order)


@njit(cache=True, nogil=True)
def cell_range(origin, cells, cell_px, c, x0, x1, y0, y1):
    """Cells of camera c's grid that overlap the box [x0, x1] x [y0, y1].

    Parameters
    ----------
    origin, cells : ndarray of shape (C, 2)
        :attr:`PointGrid.origin` and :attr:`PointGrid.cells`.
    cell_px : float
    c : int
        Camera.
    x0, x1, y0, y1 : float
        The box, pixels.

    Returns
    -------
    ix0, ix1, iy0, iy1 : int
        Inclusive cell index ranges; empty (``ix0 > ix1`` or ``iy0 > iy1``) when the box misses
        the grid or is not finite.
    """
    ox, oy = origin[c, 0], origin[c, 1]
    nx, ny = cells[c, 0], cells[c, 1]
    if not (x1 >= ox and y1 >= oy and x0 <= ox + nx * cell_px and y0 <= oy + ny * cell_px):
        return 0, -1, 0, -1
    ix0 = max(int(math.floor((x0 - ox) / cell_px)), 0)
    ix1 = min(int(math.floor((x1 - ox) / cell_px)), nx - 1)
    iy0 = max(int(math.floor((y0 - oy) / cell_px)), 0)
    iy1 = min(int(math.floor((y1 - oy) / cell_px)), ny - 1)
    return ix0, ix1, iy0, iy1
