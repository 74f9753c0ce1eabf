"""Compiled primitives on the projected cones of one pose in one camera.

The likelihood kernels (:mod:`eetrack.observation.image.chamfer`,
:mod:`eetrack.observation.image.silhouette`)
and the label images of :mod:`eetrack.geometry.projection` evaluate many points against the same
ten projected parts. :func:`part_table` gathers everything they need about a part into one row
of a small ``(S, TABLE_SIZE)`` table, once per pose and camera; the point primitives then read
scalars from that table by index.

Why a table: in numba, every slice of an array (``centres[p, c, s]``) builds a new array view and
updates the reference count of its buffer with an atomic operation. Taken per contour sample and
per part, those views cost more than the arithmetic; reading ``table[s, C0X]`` costs a load.

The geometry (see :mod:`eetrack.geometry.projection`): a part's image is a tapered capsule with
axis ends ``c0, c1`` (pixels), radii ``rho0, rho1`` (pixels), end depths ``z0, z1`` and metric
radii ``rm0, rm1``; a sample of part ``i`` at depth ``z`` is hidden when it lies inside another
part whose front surface is nearer there (section 3.1 of the paper).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "C0X", "C0Y", "C1X", "C1Y", "LENGTH", "RHO0", "RHO1", "RM0", "RM1", "TABLE_SIZE", "UX", "UY",
    "XMAX", "XMIN", "YMAX", "YMIN", "Z0", "Z1", "ZMIN",
    "angle_cos_sin",
    "contour_point",
    "front_depth_at",
    "hide_samples",
    "occluder_lists",
    "part_table",
    "point_hidden",
]

#: columns of a row of :func:`part_table`
C0X, C0Y, C1X, C1Y, RHO0, RHO1, Z0, Z1, RM0, RM1 = range(10)
XMIN, XMAX, YMIN, YMAX, ZMIN, UX, UY, LENGTH = range(10, 18)
TABLE_SIZE = 18

#: slack (pixels, metres) of the occluder pre-selection: far above rounding, far below a pixel
_MARGIN = 1e-6


@njit(cache=True, nogil=True)
def part_table(centres, rho, depth, r_m, out):
    """The per-part table of one pose in one camera.

    Parameters
    ----------
    centres : ndarray of shape (S, 2, 2)
        Pixel positions of the proximal and distal end of every part.
    rho, depth : ndarray of shape (S, 2)
        Pixel radii and camera depths (metres) of the ends.
    r_m : ndarray of shape (S, 2)
        Metric radii.
    out : ndarray of shape (S, TABLE_SIZE)
        Row ``j``: ``c0x, c0y, c1x, c1y, rho0, rho1, z0, z1, rm0, rm1`` (the inputs), then
        ``x_min, x_max, y_min, y_max`` (the screen box outside which no pixel is inside the
        part), ``z_min`` (the nearest depth of the part), ``ux, uy`` (the unit direction of the
        projected axis) and ``length`` (its length in pixels).
    """
    for j in range(centres.shape[0]):
        x0, y0, x1, y1 = centres[j, 0, 0], centres[j, 0, 1], centres[j, 1, 0], centres[j, 1, 1]
        out[j, C0X], out[j, C0Y], out[j, C1X], out[j, C1Y] = x0, y0, x1, y1
        out[j, RHO0], out[j, RHO1] = rho[j, 0], rho[j, 1]
        out[j, Z0], out[j, Z1] = depth[j, 0], depth[j, 1]
        out[j, RM0], out[j, RM1] = r_m[j, 0], r_m[j, 1]
        r = max(rho[j, 0], rho[j, 1])
        out[j, XMIN] = min(x0, x1) - r
        out[j, XMAX] = max(x0, x1) + r
        out[j, YMIN] = min(y0, y1) - r
        out[j, YMAX] = max(y0, y1) + r
        out[j, ZMIN] = min(depth[j, 0], depth[j, 1]) - max(r_m[j, 0], r_m[j, 1])
        dx, dy = x1 - x0, y1 - y0
        length = math.sqrt(dx * dx + dy * dy)
        if length < 1e-9:  # axis along the viewing ray: any direction will do
            out[j, UX], out[j, UY] = 0.0, 1.0
        else:
            out[j, UX], out[j, UY] = dx / length, dy / length
        out[j, LENGTH] = length


@njit(cache=True, nogil=True)
def angle_cos_sin(param):
    """``cos`` and ``sin`` of every template parameter, for :func:`contour_point`'s caps.

    Computed once per template (compiled, so with the same ``cos``/``sin`` as a call inside the
    kernels) instead of once per sample, pose and camera.

    Parameters
    ----------
    param : ndarray of shape (N,)

    Returns
    -------
    ndarray of shape (2, N)
    """
    out = np.empty((2, param.shape[0]))
    for k in range(param.shape[0]):
        out[0, k], out[1, k] = np.cos(param[k]), np.sin(param[k])
    return out


@njit(cache=True, nogil=True)
def contour_point(table, s, kind, param, ca, sa):
    """One contour sample of a projected part.

    Parameters
    ----------
    table : ndarray of shape (S, TABLE_SIZE)
        From :func:`part_table`.
    s : int
        Part index.
    kind, param : int, float
        Template entry (see :class:`eetrack.geometry.projection.ContourTemplate`): 0 / 1 the
        left / right side line at axis fraction ``param``, 2 the distal cap at angle ``param``.
    ca, sa : float
        ``cos(param)`` and ``sin(param)`` (:func:`angle_cos_sin`; read for caps only).

    Returns
    -------
    x, y, depth, t : float
        Pixel position, depth (metres) and axis fraction of the sample.
    """
    ux, uy = table[s, UX], table[s, UY]
    nx, ny = -uy, ux
    if kind == 2:  # outer half circle of the distal end
        x = table[s, C1X] + table[s, RHO1] * (ca * nx + sa * ux)
        y = table[s, C1Y] + table[s, RHO1] * (ca * ny + sa * uy)
        return x, y, table[s, Z1], 1.0
    t = param
    side = 1.0 if kind == 0 else -1.0
    r = table[s, RHO0] + t * (table[s, RHO1] - table[s, RHO0])
    x = table[s, C0X] + t * (table[s, C1X] - table[s, C0X]) + side * r * nx
    y = table[s, C0Y] + t * (table[s, C1Y] - table[s, C0Y]) + side * r * ny
    return x, y, table[s, Z0] + t * (table[s, Z1] - table[s, Z0]), t


@njit(cache=True, nogil=True)
def front_depth_at(table, j, x, y):
    """Front-surface depth of projected part ``j`` at pixel (x, y), or +inf if outside it.

    Parameters
    ----------
    table : ndarray of shape (S, TABLE_SIZE)
        From :func:`part_table`.
    j : int
        Part index.
    x, y : float
        Pixel position.
    """
    ux, uy, length = table[j, UX], table[j, UY], table[j, LENGTH]
    qx, qy = x - table[j, C0X], y - table[j, C0Y]
    s = qx * ux + qy * uy
    t = 0.0 if length < 1e-9 else min(max(s / length, 0.0), 1.0)
    px, py = qx - t * length * ux, qy - t * length * uy
    r = table[j, RHO0] + t * (table[j, RHO1] - table[j, RHO0])
    d2 = px * px + py * py
    if d2 >= r * r:
        return math.inf
    bulge = math.sqrt(1.0 - d2 / (r * r))  # round cross-section: nearest at the axis
    return (table[j, Z0] + t * (table[j, Z1] - table[j, Z0])
            - bulge * (table[j, RM0] + t * (table[j, RM1] - table[j, RM0])))


@njit(cache=True, nogil=True)
def occluder_lists(table, weight, out, counts):
    """For every part, the other parts that may hide some of its contour samples.

    A part ``j`` can hide a sample of part ``s`` only if their screen boxes overlap and ``j``'s
    nearest depth is in front of ``s``'s farthest one (a test of their oriented boxes was
    tried: it removed a tenth of the candidates and cost more than it saved).
    :func:`point_hidden` then tests only those; the exact test is unchanged, this is a
    pre-selection with a small slack.

    Parameters
    ----------
    table : ndarray of shape (S, TABLE_SIZE)
        From :func:`part_table`.
    weight : ndarray of shape (S,)
        Parts of weight <= 0 have no samples to hide: their lists are left empty.
    out : ndarray of shape (S, S) int
        Row ``s`` receives the candidate occluders of part ``s``, in increasing order.
    counts : ndarray of shape (S,) int
        Number of candidates of every part.
    """
    S = weight.shape[0]  # not table.shape[0]: the CUDA kernel's table has spare rows
    for s in range(S):
        counts[s] = 0
        if weight[s] <= 0:
            continue
        z_far = max(table[s, Z0], table[s, Z1]) + _MARGIN
        n = 0
        for j in range(S):
            # written as exclusions, so that NaN keeps j as a candidate
            if j == s or table[j, ZMIN] >= z_far or table[j, XMIN] > table[s, XMAX] + _MARGIN or (
                    table[j, XMAX] < table[s, XMIN] - _MARGIN
                    or table[j, YMIN] > table[s, YMAX] + _MARGIN
                    or table[j, YMAX] < table[s, YMIN] - _MARGIN):
                continue
            out[s, n] = j
            n += 1
        counts[s] = n


@njit(cache=True, inline="always")
def _hides(table, j, x, y, z):
    """Whether part ``j`` hides a point at pixel (x, y), depth z (box and depth first)."""
    if (z <= table[j, ZMIN] or x < table[j, XMIN] or x > table[j, XMAX]
            or y < table[j, YMIN] or y > table[j, YMAX]):
        return False
    return front_depth_at(table, j, x, y) < z


@njit(cache=True, nogil=True)
def point_hidden(table, occluders, counts, s, x, y, z):
    """Whether a contour point of part ``s`` at pixel (x, y), depth z is behind another part.

    Parameters
    ----------
    table : ndarray of shape (S, TABLE_SIZE)
        From :func:`part_table` (its boxes give a cheap rejection before the exact test).
    occluders, counts : ndarray of shape (S, S) and (S,) int
        From :func:`occluder_lists`.
    s : int
        The point's part.
    x, y, z : float
        Pixel position and depth (metres) of the point.
    """
    for i in range(counts[s]):
        if _hides(table, occluders[s, i], x, y, z):
            return True
    return False


@njit(cache=True, inline="always")
def _slab(a, b, lo, hi, t0, t1):
    """The t in [t0, t1] with lo <= a + b t <= hi (empty when t0 > t1 is returned).

    A pre-selection only: the bounds are computed with ``1 / b`` (one division instead of
    two) and are widened by the callers' slack, which is far above that rounding.
    """
    return _slab_inv(a, b, 1.0 / b if abs(b) >= 1e-12 else 0.0, lo, hi, t0, t1)


@njit(cache=True, inline="always")
def _slab_inv(a, b, inv, lo, hi, t0, t1):
    """:func:`_slab` with ``inv = 1 / b`` given (a line's, computed once for its occluders)."""
    if abs(b) < 1e-12:
        return (t0, t1) if lo <= a <= hi else (1.0, 0.0)
    ta, tb = (lo - a) * inv, (hi - a) * inv
    if ta > tb:
        ta, tb = tb, ta
    return max(t0, ta), min(t1, tb)


@njit(cache=True, inline="always")
def _capsule_slabs(table, j, ax, ay, bx, by, reach, slack, t0, t1):
    """Narrow [t0, t1] to where ``A + B t`` is within ``reach`` of part j's oriented box.

    In part j's axis frame (origin ``c0``, unit axis ``u``, normal ``n``) its capsule lies in
    ``[-r, L + r] x [-r, r]`` with ``r`` its larger pixel radius; a point farther than ``reach``
    from that box is farther than ``reach`` from every pixel inside the part. Returns [t0, t1]
    unchanged where part j's row is not finite (the exact test then decides alone).
    """
    ux, uy = table[j, UX], table[j, UY]
    r = max(table[j, RHO0], table[j, RHO1]) + reach
    length = table[j, LENGTH]
    ox, oy = ax - table[j, C0X], ay - table[j, C0Y]
    if not (math.isfinite(r) and math.isfinite(length) and math.isfinite(ox) and math.isfinite(oy)):
        return t0, t1
    t0, t1 = _slab(ox * ux + oy * uy, bx * ux + by * uy, -r - slack, length + r + slack, t0, t1)
    return _slab(oy * ux - ox * uy, by * ux - bx * uy, -r - slack, r + slack, t0, t1)


@njit(cache=True, nogil=True)
def hide_samples(table, occluders, counts, param, groups, members, even, xs, ys, zs, keep,
                 hidden):
    """:func:`point_hidden` of every kept contour sample, visiting only the likely ones.

    The samples of a part's side line lie on a straight line ``A + B t`` (pixels) with depth
    ``z0 + (z1 - z0) t``; for every candidate occluder, only those whose axis fraction ``t``
    falls where that line crosses the occluder's screen box, its oriented box and the depths
    behind its nearest point (all widened by a slack) get the exact test. A cap's samples lie
    on a circle of radius ``rho1`` around ``c1`` at depth ``z1``; they are tested only against
    the occluders whose boxes that circle meets. The flags are those of :func:`point_hidden`:
    a sample outside these regions is never hidden by that part.

    Parameters
    ----------
    table, occluders, counts
        From :func:`part_table` and :func:`occluder_lists`.
    param : ndarray of shape (N,)
        The contour template's axis fractions (side lines) and angles (caps).
    groups : ndarray of shape (S', 3, 2) int
        ``(first, count)`` in ``members`` of every part's side 0, side 1 and cap samples, for
        the parts up to the template's last (:attr:`ContourTemplate.groups`); the other parts
        have no samples to hide.
    members : ndarray of shape (N,) int
        Template indices grouped by part and kind.
    even : bool
        The side samples of every part are evenly spaced in increasing ``t``
        (:attr:`ContourTemplate.even_sides`): the samples within a ``t`` interval are then
        found by index instead of by a visit of the side.
    xs, ys, zs : ndarray of shape (N,)
        Sample positions (pixels) and depths (metres).
    keep : ndarray of shape (N,) bool
        The samples to test (scored and inside the image).
    hidden : ndarray of shape (N,) bool
        Receives the flags of the kept samples (others are left False).
    """
    for i in range(members.shape[0]):
        hidden[members[i]] = False
    for s in range(groups.shape[0]):
        if counts[s] == 0:
            continue
        nx, ny = -table[s, UY], table[s, UX]
        for g in range(2):  # side lines
            first, n = groups[s, g, 0], groups[s, g, 1]
            if n == 0:
                continue
            side = 1.0 if g == 0 else -1.0  # the line of contour_point, written as A + B t
            _hide_side(table, occluders, counts, s, side, nx, ny, first, n, param, members, even,
                       xs, ys, zs, keep, hidden)
        first, n = groups[s, 2, 0], groups[s, 2, 1]  # cap samples: on a circle around c1
        if n == 0:
            continue
        _hide_cap(table, occluders, counts, s, first, n, members, xs, ys, zs, keep, hidden)


@njit(cache=True, nogil=True, inline="always")
def _hide_side(table, occluders, counts, s, side, nx, ny, first, n, param, members, even, xs,
               ys, zs, keep, hidden):
    """:func:`hide_samples` for one side line of part ``s``.

    Its ``n`` samples are ``members[first:first + n]``, offset by ``side`` (+1 or -1) times the
    radius along the normal (nx, ny).
    """
    ax = table[s, C0X] + side * table[s, RHO0] * nx
    ay = table[s, C0Y] + side * table[s, RHO0] * ny
    bx = (table[s, C1X] - table[s, C0X]) + side * (table[s, RHO1] - table[s, RHO0]) * nx
    by = (table[s, C1Y] - table[s, C0Y]) + side * (table[s, RHO1] - table[s, RHO0]) * ny
    az, bz = table[s, Z0], table[s, Z1] - table[s, Z0]
    finite = (math.isfinite(ax) and math.isfinite(ay) and math.isfinite(bx)
              and math.isfinite(by) and math.isfinite(az) and math.isfinite(bz))
    slack = _MARGIN * (1.0 + abs(ax) + abs(ay) + abs(bx) + abs(by))
    zslack = _MARGIN * (1.0 + abs(az) + abs(bz))
    t_first = param[members[first]]
    step = param[members[first + 1]] - t_first if n > 1 else 1.0
    t_lo, t_hi = t_first, t_first  # the samples' range of t: no slab starts wider
    for i in range(first + 1, first + n):
        t_lo, t_hi = min(t_lo, param[members[i]]), max(t_hi, param[members[i]])
    # the line's reciprocals, once for all its occluders' slabs
    inv_x = 1.0 / bx if abs(bx) >= 1e-12 else 0.0
    inv_y = 1.0 / by if abs(by) >= 1e-12 else 0.0
    inv_z = 1.0 / bz if abs(bz) >= 1e-12 else 0.0
    for c in range(counts[s]):
        j = occluders[s, c]
        t0, t1 = t_lo, t_hi
        if finite:  # each slab only where the ones before left some t
            t0, t1 = _slab_inv(ax, bx, inv_x, table[j, XMIN] - slack,
                               table[j, XMAX] + slack, t0, t1)
            if t0 <= t1:
                t0, t1 = _slab_inv(ay, by, inv_y, table[j, YMIN] - slack,
                                   table[j, YMAX] + slack, t0, t1)
            if t0 <= t1 and math.isfinite(table[j, ZMIN]):  # only behind j's nearest point
                t0, t1 = _slab_inv(az, bz, inv_z, table[j, ZMIN] - zslack, math.inf, t0,
                                   t1)
            if t0 <= t1:
                t0, t1 = _capsule_slabs(table, j, ax, ay, bx, by, 0.0, slack, t0, t1)
        if not t0 <= t1:
            continue
        lo, hi = 0, n - 1
        if even and n > 1 and step > 0:  # the indices whose t may lie in [t0, t1]
            lo = int(max((t0 - t_first) / step - 1.0, 0.0))
            hi = int(min((t1 - t_first) / step + 1.0, n - 1.0))
        for i in range(first + lo, first + hi + 1):
            k = members[i]
            if keep[k] and not hidden[k] and t0 <= param[k] <= t1:
                hidden[k] = _hides(table, j, xs[k], ys[k], zs[k])


@njit(cache=True, nogil=True, inline="always")
def _hide_cap(table, occluders, counts, s, first, n, members, xs, ys, zs, keep, hidden):
    """:func:`hide_samples` for the cap of part ``s``.

    Its ``n`` samples ``members[first:first + n]`` lie on a circle around its end c1.
    """
    cx, cy, rho, z = table[s, C1X], table[s, C1Y], table[s, RHO1], table[s, Z1]
    reach = rho * (1.0 + _MARGIN) + _MARGIN * (1.0 + abs(cx) + abs(cy))
    for c in range(counts[s]):
        j = occluders[s, c]
        if (z <= table[j, ZMIN] or cx + reach < table[j, XMIN] or cx - reach > table[j, XMAX]
                or cy + reach < table[j, YMIN] or cy - reach > table[j, YMAX]):
            continue  # written as exclusions, so that NaN keeps j as a candidate
        t0, t1 = _capsule_slabs(table, j, cx, cy, 0.0, 0.0, reach, 0.0, 0.0, 0.0)
        if not t0 <= t1:
            continue
        for i in range(first, first + n):
            k = members[i]
            if keep[k] and not hidden[k]:
                hidden[k] = _hides(table, j, xs[k], ys[k], zs[k])
