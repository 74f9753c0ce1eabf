r"""The end-effectors' image energies, eqs. (4), (10) and (11).

``d_c(g_i^k)`` is the chamfer error of eq. (4)
(:func:`eetrack.observation.image.chamfer.chamfer_errors`)
restricted to the limb's own projected outline: the limb is projected as a one-part model
(:func:`eetrack.geometry.limbs.limb_projection`, :func:`eetrack.geometry.limbs.limb_template`),
with no occlusion (occlusion enters through the visibility ``v_ik``,
:func:`eetrack.geometry.limbs.limb_visibility`), against the image edges attributed to the limb
(:func:`limb_edge_points`). All the foreground edges count, not only the silhouette's: a forearm in
front of the torso has no silhouette edges. ``d_a(g_i^k)`` is the eigen-template energy (DIFS +
DFFS, Moghaddam and Pentland) of the patch cut along the projected limb
(:func:`appearance_energies`). Eq. (11) sums each over the cameras weighted by ``v_ik`` and
eq. (10) mixes them (:func:`limb_energy`).
"""

from __future__ import annotations

import threading

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from eetrack.geometry.body import BodyShape
from eetrack.geometry.cameras import Camera
from eetrack.geometry.limbs import LIMB_NAMES, LIMB_PART_INDEX
from eetrack.geometry.projection import (
    NEAR_M,
    ProjectedParts,
    contour_points,
    default_template,
    project_parts,
)
from eetrack.observation.limbs.appearance import EigenTemplate
from eetrack.observation.limbs.patch_energy import raw_patch_energies
from eetrack.observation.limbs.patches import cut_patches

__all__ = ["appearance_energies", "limb_edge_points", "limb_energy"]

def limb_edge_points(outline: np.ndarray, joints: np.ndarray, shape: BodyShape,
                     cameras: list[Camera], band_px: float, n: int) -> list[list[np.ndarray]]:
    """Image edge points attributed to each limb, for the second term of eq. (4).

    An edge pixel belongs to limb i when it lies within ``band_px`` of the predicted body's
    visible outline and its nearest visible outline sample is one of limb i's: edges of the
    other leg, the thigh or the torso next to the limb are left to those parts.

    Parameters
    ----------
    outline : ndarray of shape (C, H, W) bool
        Image edges measured by the second chamfer term (:attr:`FrameFeatures.outline`).
    joints : ndarray of shape (15, 3)
        The predicted pose.
    shape : BodyShape
    cameras : list of Camera
    band_px : float
    n : int
        Points kept per limb and camera (evenly subsampled).

    Returns
    -------
    list of 4 lists of C ndarrays of shape (M, 2), M <= n
        Pixel (x, y) positions per limb and camera.
    """
    template = default_template()
    proj = project_parts(np.asarray(joints, dtype=np.float64)[None], shape.radii_array(),
                         cameras)
    xy, visible = contour_points(proj, template)
    # A pixel farther than the band from the bounding box of limb i's samples, axis-aligned or
    # along the limb, is not within the band of any of them: only the edge pixels in both boxes
    # (one pixel wider, against rounding) of some limb are queried, in row-major order.
    reach = abs(float(band_px)) + 1.0
    out: list[list[np.ndarray]] = [[] for _ in LIMB_NAMES]
    for c in range(len(cameras)):
        model, part = xy[0, c][visible[0, c]], template.part[visible[0, c]]
        pts = _band_candidates(np.ascontiguousarray(outline[c], dtype=np.bool_),
                               np.ascontiguousarray(model), part, LIMB_PART_INDEX,
                               proj.centres[0, c, LIMB_PART_INDEX], reach)
        owner = None
        if len(pts):
            dist, nearest = cKDTree(model).query(pts, distance_upper_bound=band_px)
            near = np.isfinite(dist)
            owner = np.full(pts.shape[0], -1)
            owner[near] = part[nearest[near]]
        for i, s in enumerate(LIMB_PART_INDEX):
            if owner is None:
                out[i].append(np.empty((0, 2)))
                continue
            mine = pts[owner == s]
            if len(mine) > n:
                mine = mine[np.linspace(0, len(mine) - 1, n).round().astype(np.int64)]
            out[i].append(mine)
    return out


@njit(cache=True, nogil=True)
def _band_candidates(edges, model, part, limbs, ends, reach):
    """Edge pixels within ``reach`` of the bounding boxes of some limb's outline samples.

    Per limb, a pixel is a candidate when it lies within ``reach`` of both the axis-aligned
    bounding box and the bounding box along the limb's axis of the limb's samples (the whole
    image when these are not finite).

    Parameters
    ----------
    edges : ndarray of shape (H, W) bool
    model : ndarray of shape (M, 2) float64
        Outline samples, pixels.
    part : ndarray of shape (M,) int64
        Part index of every sample.
    limbs : ndarray of shape (L,) int64
        The limbs' part indices.
    ends : ndarray of shape (L, 2, 2) float64
        Every limb's projected end centres (the axis of its second box).
    reach : float

    Returns
    -------
    ndarray of shape (K, 2) float64
        Pixel (x, y) positions of the candidates, in row-major order.
    """
    H, W = edges.shape
    box, frame, oriented = _limb_boxes(model, part, limbs, ends, reach, W, H)
    return _pixels_in_boxes(edges, box, frame, oriented)


@njit(cache=True, nogil=True)
def _limb_boxes(model, part, limbs, ends, reach, W, H):
    """Every limb's two boxes of :func:`_band_candidates`, widened by ``reach``.

    Returns ``box`` (L, 4) int: x0, x1, y0, y1, half-open and clipped to the W x H image (empty,
    x0 >= x1, for a limb without samples; the whole image when not finite); ``frame`` (L, 6):
    ux, uy, lo and hi along, lo and hi across the limb's axis; ``oriented`` (L,) bool: whether
    the second box applies.
    """
    L = limbs.shape[0]
    box = np.zeros((L, 4), dtype=np.int64)  # x0, x1, y0, y1 (half-open); empty: x0 >= x1
    frame = np.zeros((L, 6))  # ux, uy, lo and hi along, lo and hi across
    oriented = np.zeros(L, dtype=np.bool_)
    for k in range(L):
        ax, ay = ends[k, 1, 0] - ends[k, 0, 0], ends[k, 1, 1] - ends[k, 0, 1]
        length = np.sqrt(ax * ax + ay * ay)
        ux, uy = 1.0, 0.0
        if np.isfinite(length) and length > 1e-6:
            ux, uy = ax / length, ay / length
        xmin = ymin = amin = bmin = np.inf
        xmax = ymax = amax = bmax = -np.inf
        found = False
        finite = True
        for m in range(model.shape[0]):
            if part[m] != limbs[k]:
                continue
            x, y = model[m, 0], model[m, 1]
            if not (np.isfinite(x) and np.isfinite(y)):
                finite = False
            found = True
            a, b = x * ux + y * uy, y * ux - x * uy
            xmin, xmax = min(xmin, x), max(xmax, x)
            ymin, ymax = min(ymin, y), max(ymax, y)
            amin, amax = min(amin, a), max(amax, a)
            bmin, bmax = min(bmin, b), max(bmax, b)
        if not found:
            continue
        lo_x, hi_x = np.floor(xmin - reach), np.ceil(xmax + reach) + 1.0
        lo_y, hi_y = np.floor(ymin - reach), np.ceil(ymax + reach) + 1.0
        finite = finite and np.isfinite(lo_x + hi_x + lo_y + hi_y)
        finite = finite and np.isfinite(amin + amax + bmin + bmax - reach)
        if finite:
            box[k, 0] = int(min(max(lo_x, 0.0), W))
            box[k, 1] = int(min(max(hi_x, 0.0), W))
            box[k, 2] = int(min(max(lo_y, 0.0), H))
            box[k, 3] = int(min(max(hi_y, 0.0), H))
            frame[k, 0], frame[k, 1] = ux, uy
            frame[k, 2], frame[k, 3] = amin - reach, amax + reach
            frame[k, 4], frame[k, 5] = bmin - reach, bmax + reach
            oriented[k] = True
        else:
            box[k, 0], box[k, 1], box[k, 2], box[k, 3] = 0, W, 0, H
    return box, frame, oriented


@njit(cache=True, nogil=True)
def _pixels_in_boxes(edges, box, frame, oriented):
    """The edge pixels inside both boxes of some limb (:func:`_limb_boxes`).

    Returns their (K, 2) positions x, y in row-major order.
    """
    H, W = edges.shape
    L = box.shape[0]
    X0, X1, Y0, Y1 = W, 0, H, 0
    for k in range(L):
        if box[k, 0] < box[k, 1] and box[k, 2] < box[k, 3]:
            X0, X1 = min(X0, box[k, 0]), max(X1, box[k, 1])
            Y0, Y1 = min(Y0, box[k, 2]), max(Y1, box[k, 3])
    keep = np.zeros(max(X1 - X0, 0) * max(Y1 - Y0, 0), dtype=np.bool_)
    count = 0
    for iy in range(Y0, Y1):
        for ix in range(X0, X1):
            if not edges[iy, ix]:
                continue
            x, y = float(ix), float(iy)
            for k in range(L):
                if not (box[k, 0] <= ix < box[k, 1] and box[k, 2] <= iy < box[k, 3]):
                    continue
                if oriented[k]:
                    a = x * frame[k, 0] + y * frame[k, 1]
                    b = y * frame[k, 0] - x * frame[k, 1]
                    if not (frame[k, 2] <= a <= frame[k, 3] and frame[k, 4] <= b <= frame[k, 5]):
                        continue
                keep[(iy - Y0) * (X1 - X0) + (ix - X0)] = True
                count += 1
                break
    pts = np.empty((count, 2))
    j = 0
    for q in range(keep.shape[0]):
        if keep[q]:
            pts[j, 0] = X0 + q % (X1 - X0)
            pts[j, 1] = Y0 + q // (X1 - X0)
            j += 1
    return pts


def appearance_energies(proj: ProjectedParts, greys: list[np.ndarray], template: EigenTemplate,
                        max_energy: float, min_inside: float = 0.5) -> np.ndarray:
    """``d_a(g_i^k)``: eigen-template energy of the patch along the projected limb.

    Parameters
    ----------
    proj : ProjectedParts
        One limb, N particles, C cameras (:func:`limb_projection`).
    greys : list of C ndarrays of shape (H, W) float32
        Grey frames (:func:`eetrack.observation.limbs.appearance.grey_image`).
    template : EigenTemplate
        The model of the limb's type; patches are cut with its size and margin.
    max_energy : float
        Truncation of the energy (like the distance truncation of eq. 4, it bounds the weight
        of one camera with a misleading patch), and the energy of a particle whose limb is
        behind the camera or whose patch lies less than ``min_inside`` inside the image.
    min_inside : float
        Fraction of a patch that must lie inside the image.

    Returns
    -------
    ndarray of shape (N, C)
    """
    N, C = proj.centres.shape[:2]
    out = np.full((N, C), float(max_energy))
    front = np.all(proj.depth[:, :, 0] > NEAR_M, axis=2)  # (N, C)
    counts = [int(np.count_nonzero(front[:, c])) for c in range(len(greys))]
    if not any(counts):
        return out
    # all cameras' raw patches in one buffer, for one energy call (camera-major)
    patches, maps = _workspace(sum(counts), max(counts), template.D)
    kept = np.empty(patches.shape[0], dtype=np.bool_)
    start = 0
    for c, grey in enumerate(greys):
        if counts[c]:
            rows = slice(start, start + counts[c])
            ends = proj.centres[front[:, c], c, 0]  # (n, 2, 2)
            inside = cut_patches(grey, ends[:, 0], ends[:, 1],
                                 proj.radius_px[front[:, c], c, 0].max(axis=1), template.size,
                                 template.margin, patches[rows], maps, normalise=False)
            kept[rows] = inside >= min_inside
            start = rows.stop
    energy = np.minimum(raw_patch_energies(patches, template), max_energy)
    out.T[front.T] = np.where(kept, energy, max_energy)  # camera-major
    return out


_WORKSPACE = threading.local()


def _workspace(rows: int, map_rows: int, d: int) -> tuple[np.ndarray, np.ndarray]:
    """Float32 buffers of :func:`appearance_energies`, kept between calls (one set per thread).

    Fresh buffers of this size (hundreds of kB a call, 24 calls a frame) come from new memory
    pages often enough that faulting them in costs more than the computation on them.

    Parameters
    ----------
    rows : int
        Patches of all cameras.
    map_rows : int
        Patches of one camera, at most.
    d : int
        Patch dimension.

    Returns
    -------
    patches : ndarray of shape (rows, d) float32
    maps : ndarray of shape (2, map_rows, d) float32
    """
    buffers = getattr(_WORKSPACE, "buffers", None)
    if buffers is None:
        buffers = _WORKSPACE.buffers = {}
    sizes = {"patches": rows * d, "maps": 2 * map_rows * d}
    for name, size in sizes.items():
        if name not in buffers or buffers[name].size < size:
            buffers[name] = np.empty(size, dtype=np.float32)
    return (buffers["patches"][:rows * d].reshape(rows, d),
            buffers["maps"][:2 * map_rows * d].reshape(2, map_rows, d))


def limb_energy(d_c: np.ndarray, visibility: np.ndarray, d_a: np.ndarray | None = None,
                alpha_a: float = 0.0) -> np.ndarray:
    """The energy of eq. (10) with the visibility-weighted sums of eq. (11).

    Parameters
    ----------
    d_c : ndarray of shape (N, C)
        Edge energies per particle and camera.
    visibility : ndarray of shape (C,)
        ``v_ik`` of the limb.
    d_a : ndarray of shape (N, C), optional
        Appearance energies; without them the energy is the edge term alone.
    alpha_a : float
        Weight of the appearance term, in [0, 1].

    Returns
    -------
    ndarray of shape (N,)
        ``alpha_a d_a + (1 - alpha_a) d_c`` with ``d = sum_k v_ik d(g_i^k)``; ``log P(z | g_i)``
        is its negative, up to the temperature.
    """
    if d_a is None:
        return d_c @ visibility  # eq. (11)
    return alpha_a * (d_a @ visibility) + (1.0 - alpha_a) * (d_c @ visibility)  # eqs. (10-11)
