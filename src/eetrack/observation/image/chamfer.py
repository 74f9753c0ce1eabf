"""The edge (chamfer) observation model of the paper, eqs. (3) and (4).

For a pose x in camera k, eq. (4) compares the model edge map E^M(x) with the image edge map E^I
in both directions:

    eps_k(x) = mean_{u in E^M(x), visible} D^I(u)  +  mean_{q in Q_k} min_{u in E^M(x)} |q - u|

The first term reads the image distance transform at the visible model contour samples (see
:mod:`eetrack.geometry.projection`); the second is the mean distance from a fixed set ``Q_k`` of
image edge points near the predicted body (:func:`select_edge_points`) to the visible model outline
(the polyline through consecutive visible samples of a part's side), i.e. ``D^M(x)`` evaluated at
the image edges. The distances are truncated (``max_distance_px`` and the smaller
``edge_max_distance_px``, which limits the pull of edges of body parts the cone model lacks:
feet, hands, hair). The observation model of eq. (3) sums over cameras:

    log P(z | x) = - sum_k eps_k(x)^2 / sigma_z^2

:func:`chamfer_errors` evaluates P particles x C cameras in one compiled call, parallel over
particles; :func:`eetrack.observation.image.chamfer_reference.chamfer_error_reference` is a
slow, independent implementation (per-pixel depth buffer, rasterised model edge map, exact
Euclidean distance transform) used by the tests.

The kernel skips only work that cannot change a value, so its result is that of a visit of
everything: samples are tested for occlusion only against the parts that can hide them
(:func:`eetrack.geometry.part_table.hide_samples`); the image edge points are bucketed on a
grid (:mod:`eetrack.observation.image.point_grid`) and each run of visible samples visits only the
cells within the truncation distance of its box; the visible samples of a side line lie on one
straight segment, so the distance to their polyline is one point-segment distance
(:func:`_line_segments`; equal to a visit of the pieces up to rounding).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit, prange

from eetrack.config.configfile import check_fields
from eetrack.geometry.part_table import (
    TABLE_SIZE,
    contour_point,
    hide_samples,
    occluder_lists,
    part_table,
)
from eetrack.geometry.projection import NEAR_M, ContourTemplate, ProjectedParts
from eetrack.observation.image.point_grid import PointGrid, cell_range, point_grid
from eetrack.threads import parallel_chunks

__all__ = [
    "ChamferConfig",
    "chamfer_errors",
    "frame_arguments",
    "log_likelihood",
    "select_edge_points",
    "view_error",
]

#: fewer visible contour samples than this in a camera count as "body not seen"
MIN_VISIBLE = 8
#: fewer particles x cameras x contour samples than this are scored in the calling thread
#: (a limb filter's 100 x 4 x 24; a parallel launch, with the other core busy, can cost more
#: than such a call)
PARALLEL_MIN_SAMPLES = 32768
#: where eq. (4) of the pose filter can be computed (:attr:`ChamferConfig.backend`)
BACKENDS = ("cpu", "cuda")


@dataclass(frozen=True)
class ChamferConfig:
    """Parameters of the chamfer observation model.

    Attributes
    ----------
    sigma_z_px : float
        sigma_z of eq. (3), pixels.
    edge_points : int
        Image edge points per camera used by the second term of eq. (4).
    band_px : float
        Image edges within this distance of the predicted model contour count as "near the body".
    contour_density : float
        Contour samples per part, relative to the default template (about 150 points); 0
        takes the tracking method's default
        (:data:`eetrack.inference.methods.DEFAULT_CONTOUR_DENSITY`).
    edge_max_distance_px : float
        Truncation of the second term of eq. (4) (see :func:`chamfer_errors`).
    weight : float
        Multiplies the chamfer error of every camera (1: the paper's eq. 4; 0 switches the edges
        off, for ablations).
    backend : str
        Where the pose filter's image likelihood (eq. 4, the silhouette term and the projection
        they need) is computed: ``cpu`` (numba's threads) or ``cuda`` (an NVIDIA GPU,
        :mod:`eetrack.observation.image.cuda_backend`; the ``cuda`` extra, ``pip install -e
        ".[cuda]"``). The limb filters' short outlines stay on the CPU.
    """

    sigma_z_px: float = 3.0
    edge_points: int = 80
    band_px: float = 15.0
    contour_density: float = 0.0
    edge_max_distance_px: float = 10.0
    weight: float = 1.0
    backend: str = "cpu"

    def __post_init__(self):
        check_fields(self, positive=("sigma_z_px", "band_px", "edge_max_distance_px"),
                     nonnegative=("edge_points", "weight", "contour_density"))
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")


def select_edge_points(edges: np.ndarray, contour_xy: np.ndarray, band_px: float, n: int
                       ) -> np.ndarray:
    """Image edge pixels near a predicted model contour, evenly subsampled.

    A pixel is near when it is closer than ``band_px`` to one of the contour samples (the
    criterion of a k-d tree query with ``distance_upper_bound=band_px``, which
    ``tests/observation/image/test_chamfer.py`` compares it with).

    Parameters
    ----------
    edges : ndarray of shape (H, W) bool
        Image edge map E^I of one camera (or any mask: the silhouette term passes the
        foreground).
    contour_xy : ndarray of shape (N, 2)
        Visible contour samples of the predicted pose in that camera.
    band_px : float
    n : int
        Number of points to keep (fewer when fewer edges are near).

    Returns
    -------
    ndarray of shape (M, 2) float64, M <= n
        Pixel (x, y) positions, in row-major order of the image.
    """
    if len(contour_xy) == 0:
        return np.empty((0, 2))
    # only pixels within band_px of the contour's box can be within band_px of the contour
    H, W = edges.shape
    lo = np.clip(np.floor(contour_xy.min(axis=0) - band_px), 0, [W, H]).astype(np.int64)
    hi = np.clip(np.ceil(contour_xy.max(axis=0) + band_px) + 1, 0, [W, H]).astype(np.int64)
    near = _near_pixels(np.ascontiguousarray(edges, dtype=np.bool_),
                        np.ascontiguousarray(contour_xy, dtype=np.float64), float(band_px),
                        lo[0], lo[1], hi[0], hi[1])
    if len(near) > n:
        near = near[np.linspace(0, len(near) - 1, n).round().astype(np.int64)]
    return near


@njit(cache=True, nogil=True)
def _near_pixels(mask, points, band, x_lo, y_lo, x_hi, y_hi):
    """The pixels of ``mask[y_lo:y_hi, x_lo:x_hi]`` closer than ``band`` to one of ``points``.

    Every point marks the pixels of its disc in a map of the box; the marked pixels of the
    mask are then read row by row. The squared distance ``(x - px)^2 + (y - py)^2 < band^2``
    is the one a k-d tree compares.

    Returns
    -------
    ndarray of shape (M, 2) float64
        (x, y) of the pixels, in row-major order.
    """
    w, h = max(x_hi - x_lo, 0), max(y_hi - y_lo, 0)
    near = np.zeros((h, w), dtype=np.bool_)
    band2 = band * band
    for i in range(points.shape[0]):
        px, py = points[i, 0], points[i, 1]
        if not (np.isfinite(px) and np.isfinite(py)):
            continue
        x0, x1 = max(int(np.floor(px - band)), x_lo), min(int(np.ceil(px + band)), x_hi - 1)
        y0, y1 = max(int(np.floor(py - band)), y_lo), min(int(np.ceil(py + band)), y_hi - 1)
        for y in range(y0, y1 + 1):
            dy2 = (y - py) * (y - py)
            for x in range(x0, x1 + 1):
                if (x - px) * (x - px) + dy2 < band2:
                    near[y - y_lo, x - x_lo] = True
    count = 0
    for y in range(h):
        for x in range(w):
            if near[y, x] and mask[y + y_lo, x + x_lo]:
                count += 1
    out = np.empty((count, 2))
    count = 0
    for y in range(h):
        for x in range(w):
            if near[y, x] and mask[y + y_lo, x + x_lo]:
                out[count, 0], out[count, 1] = x + x_lo, y + y_lo
                count += 1
    return out


@njit(cache=True, inline="always")
def _bilinear(images, c, x, y):
    """Bilinear lookup in ``images[c]`` (no slice: see :mod:`eetrack.geometry.part_table`)."""
    H, W = images.shape[1], images.shape[2]
    x0 = min(max(int(math.floor(x)), 0), W - 2)
    y0 = min(max(int(math.floor(y)), 0), H - 2)
    fx, fy = x - x0, y - y0
    return ((1 - fy) * ((1 - fx) * images[c, y0, x0] + fx * images[c, y0, x0 + 1])
            + fy * ((1 - fx) * images[c, y0 + 1, x0] + fx * images[c, y0 + 1, x0 + 1]))


@njit(cache=True, inline="always")
def _segment_distance2(ax, ay, bx, by, qx, qy):
    """Squared distance from (qx, qy) to the segment a-b."""
    vx, vy = bx - ax, by - ay
    wx, wy = qx - ax, qy - ay
    vv = vx * vx + vy * vy
    t = 0.0 if vv < 1e-12 else min(max((wx * vx + wy * vy) / vv, 0.0), 1.0)
    dx, dy = wx - t * vx, wy - t * vy
    return dx * dx + dy * dy


@njit(cache=True, inline="always")
def _line_segments(buf, run_a, run_b, run_line, n_runs, seg):
    """Per side-line run, its segment ``buf[a] + t v`` as ``(a_x, a_y, v_x, v_y, 1 / |v|^2)``.

    The samples of a side line lie on one straight line (:func:`contour_point`: the axis plus
    a radius linear in ``t``), so the polyline through a run of consecutive ones is the segment
    from its first to its last sample, whatever their spacing. The reciprocal is 0 for a
    segment shorter than 1e-6 px (the distance is then to its first point). Cap runs (arcs)
    are left out: :func:`_arc_distance2` visits their pieces.
    """
    for r in range(n_runs):
        if not run_line[r]:
            continue
        a, b = run_a[r], run_b[r]
        vx, vy = buf[b, 0] - buf[a, 0], buf[b, 1] - buf[a, 1]
        vv = vx * vx + vy * vy
        seg[r, 0], seg[r, 1], seg[r, 2], seg[r, 3] = buf[a, 0], buf[a, 1], vx, vy
        seg[r, 4] = 0.0 if vv < 1e-12 else 1.0 / vv


@njit(cache=True, inline="always")
def _line_distance2(seg, r, qx, qy):
    """Squared distance from (qx, qy) to the segment ``seg[r]`` of :func:`_line_segments`."""
    wx, wy = qx - seg[r, 0], qy - seg[r, 1]
    t = min(max((wx * seg[r, 2] + wy * seg[r, 3]) * seg[r, 4], 0.0), 1.0)
    dx, dy = wx - t * seg[r, 2], wy - t * seg[r, 3]
    return dx * dx + dy * dy


#: slack above the rounding of a squared distance (px^2) in the box test below
_SLACK_REL, _SLACK_ABS = 1e-9, 1e-9


@njit(cache=True, inline="always")
def _arc_distance2(buf, box, r, a, b, qx, qy, best):
    """Smallest squared distance below ``best`` from (qx, qy) to the cap's polyline buf[a..b].

    ``best`` is returned unchanged when no point of the polyline is nearer: a point farther
    than ``best`` from the run's box ``box[r]`` is rejected, and the others visit its pieces.
    """
    gx = max(box[r, 0] - qx, qx - box[r, 1], 0.0)
    gy = max(box[r, 2] - qy, qy - box[r, 3], 0.0)
    if gx * gx + gy * gy > best * (1.0 + _SLACK_REL) + _SLACK_ABS:
        return best
    dx, dy = buf[a, 0] - qx, buf[a, 1] - qy
    best = min(best, dx * dx + dy * dy)
    for k in range(a, b):
        d2 = _segment_distance2(buf[k, 0], buf[k, 1], buf[k + 1, 0], buf[k + 1, 1], qx, qy)
        if d2 < best:
            best = d2
    return best


@njit(cache=True, parallel=True, nogil=True)
def _chamfer_parallel(centres, rho, depth, r_m, part, kind, param, trig, follows, even_sides,
                      groups, members, dist, edge_xy, n_edge, origin, cells, cell_px, start,
                      order, max_d, max_d2, part_weight, n_chunks, out):
    """:func:`_chamfer_kernel` of ``n_chunks`` chunks of the particles in numba's threads."""
    P = centres.shape[0]
    for chunk in prange(n_chunks):
        _chamfer_kernel(centres, rho, depth, r_m, part, kind, param, trig, follows, even_sides,
                        groups, members, dist, edge_xy, n_edge, origin, cells, cell_px, start,
                        order, max_d, max_d2, part_weight, chunk * P // n_chunks,
                        (chunk + 1) * P // n_chunks, out)


@njit(cache=True, nogil=True)
def _chamfer_kernel(centres, rho, depth, r_m, part, kind, param, trig, follows, even_sides,
                    groups, members, dist, edge_xy, n_edge, origin, cells, cell_px, start, order,
                    max_d, max_d2, part_weight, first, stop, out):
    """The eps of eq. (4) of the particles ``first`` to ``stop - 1`` in every camera."""
    C, S = centres.shape[1:3]
    N = part.shape[0]
    # camera by camera: the buffers are made once per call, and one camera's maps stay in
    # cache while the particles are scored
    table = np.empty((S, TABLE_SIZE))
    occluders = np.empty((S, S), dtype=np.int64)
    n_occluders = np.empty(S, dtype=np.int64)
    buf = np.empty((N, 2))
    run_a = np.empty(N, dtype=np.int64)
    run_b = np.empty(N, dtype=np.int64)
    run_line = np.empty(N, dtype=np.bool_)
    run_box = np.empty((N, 4))
    seg = np.empty((N, 5))
    best = np.empty(edge_xy.shape[1])
    xs, ys, zs = np.empty(N), np.empty(N), np.empty(N)
    keep = np.empty(N, dtype=np.bool_)
    hidden = np.empty(N, dtype=np.bool_)
    outline = (part, kind, param, trig, follows, even_sides, groups, members)
    grid = (edge_xy, n_edge, origin, cells, cell_px, start, order)
    work = (table, occluders, n_occluders, buf, run_a, run_b, run_line, run_box, seg, best, xs,
            ys, zs, keep, hidden)
    for c in range(C):
        for p in range(first, stop):
            out[p, c] = view_error((centres[p, c], rho[p, c], depth[p, c], r_m), outline, grid,
                                   dist, max_d, max_d2, part_weight, c, work)


@njit(cache=True, nogil=True, inline="always")
def view_error(view, outline, grid, dist, max_d, max_d2, part_weight, c, work):
    """The eps of eq. (4) of one pose in camera ``c``: one camera-view evaluation.

    The CPU kernel and the CUDA one (:mod:`eetrack.observation.image.cuda_backend`) both call it, so
    it allocates nothing and uses only scalar ``math``: the work buffers come from the caller
    (NumPy arrays on the CPU, per-thread local arrays on the GPU).

    Parameters
    ----------
    view : tuple
        ``(centres, rho, depth, r_m)`` of shapes (S, 2, 2), (S, 2), (S, 2), (S, 2): the pose's
        projected parts in camera ``c`` (a particle's rows of
        :class:`eetrack.geometry.projection.ProjectedParts`).
    outline : tuple
        ``(part, kind, param, trig, follows, even_sides, groups, members)``: the contour
        template (:class:`eetrack.geometry.projection.ContourTemplate`).
    grid : tuple
        ``(points, counts, origin, cells, cell_px, start, order)``: every camera's image edge
        points (:class:`eetrack.observation.image.point_grid.PointGrid`).
    dist : ndarray of shape (C, H, W) float32
        D^I of every camera.
    max_d, max_d2 : float
        Truncations of the first and second term.
    part_weight : ndarray of shape (S,)
    c : int
        Camera.
    work : tuple
        Buffers ``(table, occluders, n_occluders, buf, run_a, run_b, run_line, run_box, seg,
        best, xs, ys, zs, keep, hidden)`` of shapes (S, TABLE_SIZE), (S, S) int, (S,) int,
        (N, 2), (N,) int, (N,) int, (N,) bool, (N, 4), (N, 5), (M,), (N,), (N,), (N,),
        (N,) bool and (N,) bool, with N the template's samples and M the most edge points of
        a camera.

    Returns
    -------
    float
        eps_c of the particle, pixels.
    """
    centres, rho, depth, r_m = view
    part, kind, param, trig, follows, even_sides, groups, members = outline
    (table, occluders, n_occluders, buf, run_a, run_b, run_line, run_box, seg, best, xs, ys, zs,
     keep, hidden) = work
    S = centres.shape[0]
    H, W = dist.shape[1], dist.shape[2]
    for s in range(S):
        if part_weight[s] > 0 and (depth[s, 0] <= NEAR_M or depth[s, 1] <= NEAR_M):
            return 2.0 * max_d
    part_table(centres, rho, depth, r_m, table)
    occluder_lists(table, part_weight, occluders, n_occluders)
    _place_samples(table, part, kind, param, trig, part_weight, W, H, xs, ys, zs, keep)
    hide_samples(table, occluders, n_occluders, param, groups, members, even_sides, xs, ys, zs,
                 keep, hidden)
    total, count, n_runs = _visible_runs(dist, c, max_d, kind, follows, xs, ys, keep, hidden,
                                         buf, run_a, run_b, run_line, run_box)
    if count < MIN_VISIBLE:
        return 2.0 * max_d
    e = total / count
    n_edge = grid[1]
    if n_edge[c] > 0:  # D^M . E^I: distance of the image edge points to the visible outline
        e += _edge_term(grid, c, max_d2, buf, run_a, run_b, run_line, run_box, n_runs, seg, best)
    return e


@njit(cache=True, nogil=True, inline="always")
def _place_samples(table, part, kind, param, trig, part_weight, W, H, xs, ys, zs, keep):
    """Place the template samples of the weighted parts in the image (:func:`view_error`).

    Writes the image position and depth (xs, ys, zs) of every such sample and ``keep``: whether
    it lies inside the W x H image (False for the samples of the other parts).
    """
    for k in range(part.shape[0]):
        s = part[k]
        keep[k] = False
        if part_weight[s] <= 0:
            continue
        x, y, z, _ = contour_point(table, s, kind[k], param[k], trig[0, k], trig[1, k])
        xs[k], ys[k], zs[k] = x, y, z
        keep[k] = not (x < 0.0 or y < 0.0 or x > W - 1.0 or y > H - 1.0)


@njit(cache=True, nogil=True, inline="always")
def _visible_runs(dist, c, max_d, kind, follows, xs, ys, keep, hidden, buf, run_a, run_b,
                  run_line, run_box):
    """The first term's sum over the visible samples (D^I . E^M) and their runs.

    The visible samples go to ``buf[:count]``; run r of consecutive visible samples of one side
    or cap is ``buf[run_a[r]..run_b[r]]``, a line when ``run_line[r]``, in the box
    ``run_box[r]`` (x min, x max, y min, y max). Returns (the sum, count, the number of runs).
    """
    count = 0
    n_runs = 0
    total = 0.0
    last = -2  # template index of the last visible sample
    for k in range(kind.shape[0]):
        if not keep[k] or hidden[k]:
            continue
        x, y = xs[k], ys[k]
        total += min(_bilinear(dist, c, x, y), max_d)  # D^I . E^M
        buf[count, 0] = x
        buf[count, 1] = y
        if follows[k] and last == k - 1:
            r = n_runs - 1
            run_b[r] = count
            run_box[r, 0], run_box[r, 1] = min(run_box[r, 0], x), max(run_box[r, 1], x)
            run_box[r, 2], run_box[r, 3] = min(run_box[r, 2], y), max(run_box[r, 3], y)
        else:
            run_a[n_runs] = run_b[n_runs] = count
            run_line[n_runs] = kind[k] != 2
            run_box[n_runs, 0] = run_box[n_runs, 1] = x
            run_box[n_runs, 2] = run_box[n_runs, 3] = y
            n_runs += 1
        last = k
        count += 1
    return total, count, n_runs


@njit(cache=True, nogil=True, inline="always")
def _edge_term(grid, c, max_d2, buf, run_a, run_b, run_line, run_box, n_runs, seg, best):
    """The second term of eq. (4) in camera ``c`` (D^M . E^I).

    The mean distance, truncated at ``max_d2``, of the camera's image edge points (at least one)
    to the runs of :func:`_visible_runs`.
    """
    edge_xy, n_edge, origin, cells, cell_px, start, order = grid
    M = n_edge[c]
    nx = cells[c, 0]
    for m in range(M):
        best[m] = max_d2 * max_d2  # squared distance of every edge point to the outline
    _line_segments(buf, run_a, run_b, run_line, n_runs, seg)
    for r in range(n_runs):  # only the points within max_d2 of a run's box
        ix0, ix1, iy0, iy1 = cell_range(origin, cells, cell_px, c, run_box[r, 0] - max_d2,
                                        run_box[r, 1] + max_d2, run_box[r, 2] - max_d2,
                                        run_box[r, 3] + max_d2)
        for iy in range(iy0, iy1 + 1):
            for i in range(start[c, iy * nx + ix0], start[c, iy * nx + ix1 + 1]):
                m = order[c, i]
                qx, qy = edge_xy[c, m, 0], edge_xy[c, m, 1]
                if run_line[r]:
                    best[m] = min(best[m], _line_distance2(seg, r, qx, qy))
                else:
                    best[m] = _arc_distance2(buf, run_box, r, run_a[r], run_b[r], qx, qy,
                                             best[m])
    acc = 0.0
    for m in range(M):
        acc += math.sqrt(best[m])
    return acc / M


def chamfer_errors(proj: ProjectedParts, template: ContourTemplate, distance: np.ndarray,
                   edge_points: list[np.ndarray] | PointGrid, max_distance_px: float,
                   edge_max_distance_px: float | None = None,
                   parts: np.ndarray | None = None) -> np.ndarray:
    """Bidirectional chamfer error eps of eq. (4) for P particles in C cameras.

    Parameters
    ----------
    proj : ProjectedParts
        P poses in C cameras.
    template : ContourTemplate
    distance : ndarray of shape (C, H, W) float32
        Image distance transforms D^I.
    edge_points : list of C ndarrays of shape (M_k, 2), or PointGrid
        Image edge points near the predicted body (second term); a :class:`PointGrid` of
        them (:func:`eetrack.observation.image.point_grid.point_grid`) saves bucketing them again
        when the same points score many particle sets.
    max_distance_px : float
        Truncation of the first term (model contour to image edges).
    edge_max_distance_px : float, optional
        Truncation of the second term (image edges to model contour); default
        ``max_distance_px``. A smaller value limits the pull of edges of body parts that the
        cone model lacks (feet, hands, hair).
    parts : ndarray of shape (S,) bool, optional
        Restrict the model contour to these parts (the limb edge energy d_c). Occlusion by the
        other parts still applies.

    Returns
    -------
    ndarray of shape (P, C)
        eps in pixels; ``2 * max_distance_px`` when the body is behind the camera or fewer than
        :data:`MIN_VISIBLE` contour samples are visible.
    """
    P, C = proj.centres.shape[:2]
    out = np.empty((P, C))
    args = (proj.centres, proj.radius_px, proj.depth, proj.radius_m,
            *frame_arguments(template, distance, edge_points, max_distance_px,
                             edge_max_distance_px, parts, proj.radius_m.shape[0]))
    chunks = parallel_chunks(P * C * template.n_points, PARALLEL_MIN_SAMPLES, P, per_thread=4)
    if chunks:
        _chamfer_parallel(*args, chunks, out)
    else:  # a limb filter's few short outlines: a parallel launch would cost more
        _chamfer_kernel(*args, 0, P, out)
    return out


def frame_arguments(template: ContourTemplate, distance: np.ndarray,
                    edge_points: list[np.ndarray] | PointGrid, max_distance_px: float,
                    edge_max_distance_px: float | None, parts: np.ndarray | None,
                    n_parts: int) -> tuple:
    """The kernels' arguments after the poses: template, distance maps, edge points, weights.

    Parameters are those of :func:`chamfer_errors`; ``n_parts`` is the body's S. The CPU
    kernel and the CUDA one (:mod:`eetrack.observation.image.cuda_backend`) both take them: the
    template's arrays, D^I as float32, the edge points' grid, the two truncations and the
    part weights.
    """
    weight = np.ones(n_parts) if parts is None else np.asarray(parts, dtype=np.float64)
    edge_max = float(edge_max_distance_px or max_distance_px)
    grid = edge_points if isinstance(edge_points, PointGrid) else point_grid(edge_points,
                                                                             edge_max)
    groups, members = template.groups
    return (template.part, template.kind, template.param, template.trig, template.follows,
            template.even_sides, groups, members, np.ascontiguousarray(distance, np.float32),
            grid.points, grid.counts, grid.origin, grid.cells, grid.cell_px, grid.start,
            grid.order, float(max_distance_px), edge_max, weight)


def log_likelihood(eps: np.ndarray, sigma_z_px: float) -> np.ndarray:
    """Observation model of eq. (3) summed over cameras.

    Parameters
    ----------
    eps : ndarray of shape (P, C)

    Returns
    -------
    ndarray of shape (P,)
        ``-sum_k eps_k^2 / sigma_z^2``.
    """
    return -np.sum(eps ** 2, axis=1) / sigma_z_px ** 2
