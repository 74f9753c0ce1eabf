r"""The end-effectors' image energies, eqs. (4), (10) and (11).

``d_c(g_i^k)`` is the chamfer error of eq. (4) (:func:`eetrack.observation.chamfer.chamfer_errors`)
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

import numpy as np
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
from eetrack.observation.appearance import EigenTemplate, limb_patches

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
    out: list[list[np.ndarray]] = [[] for _ in LIMB_NAMES]
    for c in range(len(cameras)):
        ys, xs = np.nonzero(outline[c])
        model, part = xy[0, c][visible[0, c]], template.part[visible[0, c]]
        if xs.size == 0 or model.shape[0] == 0:
            for points in out:
                points.append(np.empty((0, 2)))
            continue
        pts = np.stack([xs, ys], axis=1).astype(np.float64)
        dist, nearest = cKDTree(model).query(pts, distance_upper_bound=band_px)
        near = np.isfinite(dist)
        owner = np.full(pts.shape[0], -1)
        owner[near] = part[nearest[near]]
        for i, s in enumerate(LIMB_PART_INDEX):
            mine = pts[owner == s]
            if len(mine) > n:
                mine = mine[np.linspace(0, len(mine) - 1, n).round().astype(np.int64)]
            out[i].append(mine)
    return out


def appearance_energies(proj: ProjectedParts, greys: list[np.ndarray], template: EigenTemplate,
                        max_energy: float, min_inside: float = 0.5) -> np.ndarray:
    """``d_a(g_i^k)``: eigen-template energy of the patch along the projected limb.

    Parameters
    ----------
    proj : ProjectedParts
        One limb, N particles, C cameras (:func:`limb_projection`).
    greys : list of C ndarrays of shape (H, W) float32
        Grey frames (:func:`eetrack.observation.appearance.grey_image`).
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
    cut, kept = [], []
    for c, grey in enumerate(greys):
        if front[:, c].any():
            ends = proj.centres[front[:, c], c, 0]  # (n, 2, 2)
            patches, inside = limb_patches(grey, ends[:, 0], ends[:, 1],
                                           proj.radius_px[front[:, c], c, 0].max(axis=1),
                                           template.size, template.margin, return_inside=True)
            cut.append(patches)
            kept.append(inside >= min_inside)
    if cut:  # one energy call for all cameras
        energy = np.minimum(template.energy(np.concatenate(cut)), max_energy)
        out.T[front.T] = np.where(np.concatenate(kept), energy, max_energy)  # camera-major
    return out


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
