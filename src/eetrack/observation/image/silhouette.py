"""A silhouette term beside the chamfer error of eq. (4) (eetrack's addition to the paper).

Edges alone are weak where the subject's clothing has strong texture or where two limbs of the
same colour overlap: the chamfer error of a limb drawn across the textured torso, or of a shin
swung into empty floor next to the other leg, can stay small. When a foreground mask ``F`` of the
subject is available (:mod:`eetrack.observation.image.features`), the bidirectional silhouette
mismatch
used by the HumanEva baseline trackers (Sigal, Balan and Black) adds the missing evidence:

    s_k(x) = 1/2 [ mean_{u in I(x)} (1 - F(u))  +  mean_{q in Q^F_k} (1 - S_x(q)) ]

``I(x)`` are sample points inside the projected cones (along each axis at three lateral
offsets), ``S_x`` is the model silhouette and ``Q^F_k`` a fixed set of foreground pixels near the
predicted body. The tracker adds ``weight_px * s_k`` to ``eps_k`` of eq. (4) before eq. (3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from eetrack.config.configfile import check_fields
from eetrack.geometry.body import PART_NAMES
from eetrack.geometry.part_table import (
    C0X,
    C0Y,
    LENGTH,
    RHO0,
    RHO1,
    TABLE_SIZE,
    UX,
    UY,
    XMAX,
    XMIN,
    YMAX,
    YMIN,
    front_depth_at,
    part_table,
)
from eetrack.geometry.projection import ProjectedParts
from eetrack.observation.image.point_grid import PointGrid, cell_range, point_grid

__all__ = [
    "INTERIOR_PER_PART",
    "InteriorTemplate",
    "SilhouetteConfig",
    "interior_arguments",
    "interior_points",
    "interior_template",
    "silhouette_error_reference",
    "silhouette_errors",
    "view_silhouette_error",
]

#: cell side (pixels) of the grid that buckets the foreground points Q^F
GRID_CELL_PX = 16.0


@dataclass(frozen=True)
class SilhouetteConfig:
    """Parameters of the silhouette term.

    Attributes
    ----------
    weight_px : float
        Pixels of chamfer error that a complete silhouette mismatch (s = 1) is worth; 0 turns the
        term off. It is used only when foreground gating is on.
    foreground_points : int
        Foreground pixels per camera in ``Q^F``.
    band_px : float
        Foreground pixels within this distance of the predicted model (its contour and interior
        samples) form ``Q^F`` (:func:`eetrack.observation.image.chamfer.select_edge_points` selects
        them).
    """

    weight_px: float = 30.0
    foreground_points: int = 120
    band_px: float = 20.0

    def __post_init__(self):
        check_fields(self, positive=("band_px",), nonnegative=("weight_px", "foreground_points"))


@dataclass(frozen=True)
class InteriorTemplate:
    """Sample points inside the cones.

    Attributes
    ----------
    part : ndarray of shape (N,) int
    t : ndarray of shape (N,)
        Fraction along the axis.
    lateral : ndarray of shape (N,)
        Offset from the axis in units of the local pixel radius, in (-1, 1).
    """

    part: np.ndarray
    t: np.ndarray
    lateral: np.ndarray


#: interior samples per part along the axis (each at three lateral offsets)
INTERIOR_PER_PART = 5


def interior_template(per_part: int = INTERIOR_PER_PART) -> InteriorTemplate:
    """``per_part`` positions along every axis, each at lateral offsets -0.6, 0 and 0.6."""
    t = (np.arange(per_part) + 0.5) / per_part
    lateral = np.array([-0.6, 0.0, 0.6])
    S = len(PART_NAMES)
    part = np.repeat(np.arange(S), per_part * 3)
    return InteriorTemplate(part, np.tile(np.repeat(t, 3), S), np.tile(lateral, per_part * S))


def interior_points(proj: ProjectedParts, template: InteriorTemplate) -> np.ndarray:
    """Pixel positions of the interior samples (NumPy; the kernel computes them inline).

    Parameters
    ----------
    proj : ProjectedParts
        P poses in C cameras.

    Returns
    -------
    ndarray of shape (P, C, N, 2)
    """
    ends = proj.centres[:, :, template.part]  # (P, C, N, 2, 2)
    axis = ends[..., 1, :] - ends[..., 0, :]
    length = np.linalg.norm(axis, axis=-1, keepdims=True)
    normal = np.where(length > 1e-9, np.stack([-axis[..., 1], axis[..., 0]], axis=-1)
                      / np.maximum(length, 1e-9), np.array([1.0, 0.0]))
    rho = proj.radius_px[:, :, template.part]
    r = rho[..., 0] + template.t * (rho[..., 1] - rho[..., 0])
    return (ends[..., 0, :] + template.t[:, None] * axis
            + (template.lateral * r)[..., None] * normal)


@njit(cache=True, parallel=True, nogil=True)
def _silhouette_kernel(centres, rho, depth, r_m, part, t, lateral, fg, fg_xy, n_fg, origin,
                       cells, cell_px, start, order, out):
    """s_k of every particle in every camera, parallel over the particles."""
    P, C, S = centres.shape[:3]
    interior = (part, t, lateral)
    grid = (fg_xy, n_fg, origin, cells, cell_px, start, order)
    for p in prange(P):
        table = np.empty((S, TABLE_SIZE))
        covered = np.empty(fg_xy.shape[1], dtype=np.bool_)
        for c in range(C):
            out[p, c] = view_silhouette_error((centres[p, c], rho[p, c], depth[p, c], r_m),
                                              interior, fg, grid, c, table, covered)


@njit(cache=True, nogil=True, inline="always")
def view_silhouette_error(view, interior, fg, grid, c, table, covered):
    """The silhouette mismatch s_c of one pose in camera ``c``.

    Like :func:`eetrack.observation.image.chamfer.view_error`, it allocates nothing and uses scalar
    ``math``, so that the CUDA kernel (:mod:`eetrack.observation.image.cuda_backend`) runs it too.

    Parameters
    ----------
    view : tuple
        ``(centres, rho, depth, r_m)`` of shapes (S, 2, 2), (S, 2), (S, 2), (S, 2): the pose's
        projected parts in camera ``c``.
    interior : tuple
        ``(part, t, lateral)`` of the :class:`InteriorTemplate`.
    fg : ndarray of shape (C, H, W) bool
        Foreground masks.
    grid : tuple
        ``(points, counts, origin, cells, cell_px, start, order)``: the foreground points Q^F
        of every camera (:class:`eetrack.observation.image.point_grid.PointGrid`).
    c : int
        Camera.
    table : ndarray of shape (S, TABLE_SIZE)
        Buffer.
    covered : ndarray of shape (M,) bool
        Buffer, M at least the most foreground points of a camera.

    Returns
    -------
    float
        In [0, 1].
    """
    centres, rho, depth, r_m = view
    part, t, lateral = interior
    fg_xy, n_fg, origin, cells, cell_px, start, order = grid
    S = centres.shape[0]
    N = part.shape[0]
    H, W = fg.shape[1], fg.shape[2]
    part_table(centres, rho, depth, r_m, table)
    miss, count = 0.0, 0
    for k in range(N):  # model interior outside the foreground
        s = part[k]
        ux, uy, length = table[s, UX], table[s, UY], table[s, LENGTH]
        r = table[s, RHO0] + t[k] * (table[s, RHO1] - table[s, RHO0])
        x = table[s, C0X] + t[k] * length * ux - lateral[k] * r * uy
        y = table[s, C0Y] + t[k] * length * uy + lateral[k] * r * ux
        ix, iy = int(x + 0.5), int(y + 0.5)
        if ix < 0 or iy < 0 or ix >= W or iy >= H:
            continue
        count += 1
        if not fg[c, iy, ix]:
            miss += 1.0
    a = miss / count if count > 0 else 1.0
    for m in range(n_fg[c]):  # foreground outside the model: visit the cells of each part
        covered[m] = False
    n_covered = 0
    for j in range(S):
        ix0, ix1, iy0, iy1 = cell_range(origin, cells, cell_px, c, table[j, XMIN],
                                        table[j, XMAX], table[j, YMIN], table[j, YMAX])
        for iy in range(iy0, iy1 + 1):
            row = iy * cells[c, 0]
            for i in range(start[c, row + ix0], start[c, row + ix1 + 1]):
                m = order[c, i]
                x, y = fg_xy[c, m, 0], fg_xy[c, m, 1]
                if covered[m] or x < table[j, XMIN] or x > table[j, XMAX] or (
                        y < table[j, YMIN] or y > table[j, YMAX]):
                    continue
                if math.isfinite(front_depth_at(table, j, x, y)):
                    covered[m] = True
                    n_covered += 1
    uncovered = float(n_fg[c] - n_covered)
    b = uncovered / n_fg[c] if n_fg[c] > 0 else 0.0
    return 0.5 * (a + b)


def silhouette_errors(proj: ProjectedParts, template: InteriorTemplate, foreground: np.ndarray,
                      foreground_points: list[np.ndarray]) -> np.ndarray:
    """Silhouette mismatch ``s_k(x)`` of P particles in C cameras.

    Parameters
    ----------
    proj : ProjectedParts
    template : InteriorTemplate
    foreground : ndarray of shape (C, H, W) bool
    foreground_points : list of C ndarrays of shape (M_k, 2), or PointGrid
        ``Q^F`` per camera (a :class:`PointGrid` of them is used as it is).

    Returns
    -------
    ndarray of shape (P, C)
        In [0, 1].
    """
    P, C = proj.centres.shape[:2]
    out = np.empty((P, C))
    _silhouette_kernel(proj.centres, proj.radius_px, proj.depth, proj.radius_m,
                       *interior_arguments(template, foreground, foreground_points), out)
    return out


def interior_arguments(template: InteriorTemplate, foreground: np.ndarray,
                       foreground_points: list[np.ndarray] | PointGrid) -> tuple:
    """The kernels' arguments after the poses: interior template, masks, foreground points.

    The CPU kernel and the CUDA one (:mod:`eetrack.observation.image.cuda_backend`) both take them.
    """
    grid = (foreground_points if isinstance(foreground_points, PointGrid)
            else point_grid(foreground_points, GRID_CELL_PX))
    return (template.part, template.t, template.lateral,
            np.ascontiguousarray(foreground, np.bool_), grid.points, grid.counts, grid.origin,
            grid.cells, grid.cell_px, grid.start, grid.order)


def silhouette_error_reference(labels: np.ndarray, interior_xy: np.ndarray,
                               foreground: np.ndarray, foreground_points: np.ndarray) -> float:
    """Slow reference of :func:`silhouette_errors` for one pose in one camera.

    Parameters
    ----------
    labels : ndarray of shape (H, W) int
        The pose's part label image (:func:`eetrack.geometry.projection.label_image`), -1 off the
        body.
    interior_xy : ndarray of shape (N, 2)
        The interior samples of the pose in pixels.
    foreground : ndarray of shape (H, W) bool
    foreground_points : ndarray of shape (M, 2)
    """
    H, W = foreground.shape
    pix = np.floor(interior_xy + 0.5).astype(int)
    inside = (pix[:, 0] >= 0) & (pix[:, 1] >= 0) & (pix[:, 0] < W) & (pix[:, 1] < H)
    pix = pix[inside]
    a = float(np.mean(~foreground[pix[:, 1], pix[:, 0]])) if len(pix) else 1.0
    if len(foreground_points) == 0:
        return 0.5 * a
    q = foreground_points.astype(int)
    b = float(np.mean(labels[q[:, 1], q[:, 0]] < 0))
    return 0.5 * (a + b)
