"""Projection of the cone body model into cameras, contour sampling and self-occlusion.

Every body part is a truncated cone between two joints with radii ``(r0, r1)`` (metres). Its
image is approximated by a *tapered capsule*: the axis end points ``c0, c1`` projected with the
full lens model, pixel radii ``rho_k = f r_k / z_k`` at the end depths, and the outline made of the
two side lines ``c_k +- rho_k n`` (``n`` the unit normal of the projected axis) plus, for parts
whose end is a real silhouette end (the top of the head, the shoulders), the outer half circle
of that end. A pixel ``q`` lies inside part ``j`` when its distance to the projected axis segment
is below the radius interpolated at the closest axis point. Rounded ends bulge beyond the joint
for the limbs (a joint is the centre of its roundness); the torso's and the head's outer ends are
pulled in by their radius so that the outline stops at the shoulders, the hips and the top of
the head.

Self-occlusion (section 3.1, "easy to check its limb occlusions"): a contour point of part ``i`` at
axis depth ``z_i`` is hidden when it lies inside another part ``j`` whose front surface is nearer
to the camera there: ``z_j(t) - r_j(t) sqrt(1 - (d / rho_j(t))^2)`` at the closest axis point
``t``, with ``d`` the pixel distance to the axis (a round cross-section is nearest on its axis
and recedes to the axis depth at its outline). The same rule, evaluated per pixel over all
parts, gives the filled, occlusion-aware label image (:func:`label_image`) used for limb
visibility (Fig. 4) and overlays.

The contour template (which part, which side, where along the axis) is fixed for the model, so
the hot kernels in :mod:`eetrack.observation.image.chamfer` generate contour points on the fly from
the
projected parts, with no per-particle Python loop.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit, prange

from eetrack.geometry.body import PART_JOINTS, PART_NAMES
from eetrack.geometry.cameras import PARALLEL_MIN_POINTS, Camera, project_point
from eetrack.geometry.part_table import (
    TABLE_SIZE,
    XMAX,
    XMIN,
    YMAX,
    YMIN,
    angle_cos_sin,
    contour_point,
    front_depth_at,
    occluder_lists,
    part_table,
    point_hidden,
)
from eetrack.threads import parallel_chunks

__all__ = [
    "ContourTemplate",
    "ProjectedParts",
    "camera_arrays",
    "contour_points",
    "default_template",
    "label_image",
    "part_ends",
    "project_ends",
    "project_parts",
    "project_view",
    "visible_fraction",
]

#: minimum depth (metres) in front of a camera for a part end to count as visible
NEAR_M = 0.05

#: side-line samples per side and outer-cap samples, per part kind (a 640x480 view at 4-5 m)
_LINE_SAMPLES = {"torso": 10, "head": 5, "upperarm": 6, "forearm": 6, "thigh": 8, "shin": 8}
#: parts whose distal end is a silhouette end, with their number of cap samples
_DISTAL_CAP = {"torso": 5, "head": 5}
#: (S, 2): ends whose rounded cap must stay within the segment (1) rather than bulge beyond the
#: joint (0): the head ends at the top of the head, the torso at the shoulder line and the hips
_END_INSET = np.array([[1.0, 1.0] if name == "torso" else [0.0, 1.0] if name == "head"
                       else [0.0, 0.0] for name in PART_NAMES])


@dataclass(frozen=True)
class ContourTemplate:
    """Where the contour samples of the model lie.

    Attributes
    ----------
    part : ndarray of shape (N,) int
        Part index of every sample.
    kind : ndarray of shape (N,) int
        0 / 1: left / right side line (param = axis fraction t); 2: distal cap (param = angle).
    param : ndarray of shape (N,) float
    """

    part: np.ndarray
    kind: np.ndarray
    param: np.ndarray

    @property
    def n_points(self) -> int:
        """Number of contour samples N."""
        return int(self.part.shape[0])

    @property
    def follows(self) -> np.ndarray:
        """(N,) bool: sample k continues the outline of sample k - 1 (same part and kind)."""
        same = (self.part[1:] == self.part[:-1]) & (self.kind[1:] == self.kind[:-1])
        return np.concatenate([[False], same])

    @cached_property
    def groups(self) -> tuple[np.ndarray, np.ndarray]:
        """The samples grouped by part and kind, for :func:`part_table.hide_samples`.

        Returns
        -------
        groups : ndarray of shape (S, 3, 2) int
            ``(first, count)`` in ``members`` of the side 0, side 1 and cap samples of every part
            (S = the largest part index + 1).
        members : ndarray of shape (N,) int
            Template indices sorted by (part, kind), in template order within a group.
        """
        key = self.part * 3 + self.kind
        members = np.argsort(key, kind="stable")
        S = int(self.part.max()) + 1 if self.n_points else 0
        counts = np.bincount(key, minlength=3 * S).reshape(S, 3)
        first = (np.cumsum(counts.ravel()) - counts.ravel()).reshape(S, 3)
        return np.stack([first, counts], axis=-1).astype(np.int64), members.astype(np.int64)

    @cached_property
    def trig(self) -> np.ndarray:
        """(2, N): ``cos`` and ``sin`` of :attr:`param` (the caps' sample directions)."""
        return angle_cos_sin(self.param)

    @cached_property
    def even_sides(self) -> bool:
        """Whether the side-line samples of every part are evenly spaced in increasing ``t``.

        The samples of a side line are then equally spaced along a straight line, which lets
        :func:`eetrack.observation.image.chamfer.chamfer_errors` find the nearest outline segment
        without visiting all of them.
        """
        for s in np.unique(self.part):
            for side in (0, 1):
                t = self.param[(self.part == s) & (self.kind == side)]
                if t.size > 2 and not np.allclose(np.diff(t), t[1] - t[0], rtol=1e-9,
                                                  atol=0.0):
                    return False
                if t.size > 1 and t[1] <= t[0]:
                    return False
        return True


def default_template(density: float = 1.0) -> ContourTemplate:
    """The contour template of the 10-part model.

    Parameters
    ----------
    density : float
        Multiplies the number of samples per part (1.0 gives about 150 points).
    """
    part, kind, param = [], [], []
    for s, name in enumerate(PART_NAMES):
        key = name[2:] if name[:2] in ("l_", "r_") else name
        n = max(2, round(_LINE_SAMPLES[key] * density))
        t = (np.arange(n) + 0.5) / n
        for side in (0, 1):
            part += [s] * n
            kind += [side] * n
            param += list(t)
        if key in _DISTAL_CAP:
            m = max(2, round(_DISTAL_CAP[key] * density))
            part += [s] * m
            kind += [2] * m
            param += list((np.arange(m) + 0.5) / m * np.pi)
    return ContourTemplate(np.array(part, dtype=np.int64), np.array(kind, dtype=np.int64),
                           np.array(param, dtype=np.float64))


@dataclass(frozen=True)
class ProjectedParts:
    """The cone model of P poses seen by C cameras.

    Attributes
    ----------
    centres : ndarray of shape (P, C, S, 2, 2)
        Pixel positions of the proximal and distal end of every part.
    radius_px : ndarray of shape (P, C, S, 2)
        Pixel radius at both ends.
    depth : ndarray of shape (P, C, S, 2)
        Camera depth (metres) of both ends.
    radius_m : ndarray of shape (S, 2)
        Metric radii of the cones.
    """

    centres: np.ndarray
    radius_px: np.ndarray
    depth: np.ndarray
    radius_m: np.ndarray


def part_ends(joints: np.ndarray, radius_m: np.ndarray) -> np.ndarray:
    """3D axis end points of the cones.

    Limb cones run between their joints; the torso's ends and the head's top end are pulled in
    along the axis by their radius (see the module docstring).

    Parameters
    ----------
    joints : ndarray of shape (P, 15, 3)
    radius_m : ndarray of shape (S, 2)

    Returns
    -------
    ndarray of shape (P, S, 2, 3)
        Proximal and distal axis end of every part.
    """
    joints = np.ascontiguousarray(joints, dtype=np.float64)
    ends = np.empty((joints.shape[0], PART_JOINTS.shape[0], 2, 3))
    _ends_kernel(joints, PART_JOINTS, _END_INSET * np.asarray(radius_m), ends)
    return ends


def project_parts(joints: np.ndarray, radius_m: np.ndarray, cameras: list[Camera]
                  ) -> ProjectedParts:
    """Project the cones of P poses into C cameras.

    Parameters
    ----------
    joints : ndarray of shape (P, 15, 3)
        World joint positions.
    radius_m : ndarray of shape (S, 2)
        Cone radii (proximal, distal), see :meth:`eetrack.geometry.body.BodyShape.radii_array`.
    cameras : list of Camera

    Returns
    -------
    ProjectedParts
    """
    radius_m = np.ascontiguousarray(radius_m, dtype=np.float64)
    return project_ends(part_ends(joints, radius_m), radius_m, cameras)


def camera_arrays(cameras: list[Camera]) -> tuple[np.ndarray, ...]:
    """The cameras' models stacked for the kernels.

    Returns
    -------
    R, t, dist, K, focal : ndarray of shapes (C, 3, 3), (C, 3), (C, 5), (C, 3, 3), (C,)
    """
    R, t, dist, K = (np.stack([getattr(cam, name) for cam in cameras])
                     for name in ("R", "t", "dist", "K"))
    return R, t, dist, K, np.array([cam.focal_px for cam in cameras])


def project_ends(ends: np.ndarray, radius_m: np.ndarray, cameras: list[Camera]
                 ) -> ProjectedParts:
    """Project given cone axis ends into C cameras.

    Parameters
    ----------
    ends : ndarray of shape (P, S, 2, 3)
        Proximal and distal axis end of every part (:func:`part_ends`), world metres.
    radius_m : ndarray of shape (S, 2)
    cameras : list of Camera

    Returns
    -------
    ProjectedParts
    """
    radius_m = np.ascontiguousarray(radius_m, dtype=np.float64)
    ends = np.ascontiguousarray(ends, dtype=np.float64)
    P, S = ends.shape[:2]
    C = len(cameras)
    centres = np.empty((P, C, S, 2, 2))
    depth = np.empty((P, C, S, 2))
    radius_px = np.empty((P, C, S, 2))
    R, t, dist, K, focal = camera_arrays(cameras)
    chunks = parallel_chunks(P * S * 2, PARALLEL_MIN_POINTS)
    if chunks:  # the same bits in chunks
        _project_ends_parallel(ends, R, t, dist, K, focal, radius_m, centres, depth, radius_px,
                               chunks)
    else:  # a parallel launch costs more than a few hundred ends
        _project_ends_kernel(ends, R, t, dist, K, focal, radius_m, centres, depth, radius_px,
                             0, P)
    return ProjectedParts(centres, radius_px, depth, radius_m)


# ---------------------------------------------------------------------------- kernels
@njit(cache=True, nogil=True)
def _project_ends_kernel(ends, R, t, dist, K, focal, r_m, centres, depth, radius_px, first,
                         stop):
    """:func:`project_ends` of the poses ``first`` to ``stop - 1``, view by view."""
    for c in range(R.shape[0]):  # one camera's slices per call, not per point
        Rc, tc, dc, Kc = R[c], t[c], dist[c], K[c]
        for p in range(first, stop):
            project_view(ends, p, Rc, tc, dc, Kc, focal[c], r_m, centres[p, c], depth[p, c],
                         radius_px[p, c])


@njit(cache=True, nogil=True)
def project_view(ends, p, R, t, dist, K, focal, r_m, centres, depth, radius_px):
    """:func:`project_ends` of pose ``p`` in one camera, into per-view arrays.

    Every end by :func:`eetrack.geometry.cameras.project_point` (``Camera.project``'s
    arithmetic), and its pixel radius ``(f r) / max(z, NEAR_M)`` in NumPy's order; a NaN
    depth gives a NaN radius, as ``np.maximum`` does. The CPU kernel runs it for every view,
    and each thread of the GPU kernels (:mod:`eetrack.observation.image.cuda_backend`) for its own.

    Parameters
    ----------
    ends : ndarray of shape (P, S, 2, 3)
    p : int
    R, t, dist, K : ndarray of shapes (3, 3), (3,), (5,), (3, 3)
        The camera's model (:class:`eetrack.geometry.cameras.Camera`).
    focal : float
        The camera's focal length, pixels.
    r_m : ndarray of shape (S, 2)
    centres, depth, radius_px : ndarray of shapes (S, 2, 2), (S, 2), (S, 2)
        Receive the view's :class:`ProjectedParts` rows.
    """
    for s in range(ends.shape[1]):
        for e in range(2):
            u, v, z = project_point(ends[p, s, e, 0], ends[p, s, e, 1], ends[p, s, e, 2], R, t,
                                    dist, K)
            centres[s, e, 0], centres[s, e, 1] = u, v
            depth[s, e] = z
            radius_px[s, e] = focal * r_m[s, e] / (NEAR_M if z < NEAR_M else z)


@njit(cache=True, parallel=True, nogil=True)
def _project_ends_parallel(ends, R, t, dist, K, focal, r_m, centres, depth, radius_px, n_chunks):
    """:func:`_project_ends_kernel` of ``n_chunks`` chunks of the poses in numba's threads."""
    P = ends.shape[0]
    for chunk in prange(n_chunks):
        _project_ends_kernel(ends, R, t, dist, K, focal, r_m, centres, depth, radius_px,
                             chunk * P // n_chunks, (chunk + 1) * P // n_chunks)


@njit(cache=True, nogil=True)
def _ends_kernel(joints, part_joints, inset, out):
    P, S = out.shape[:2]
    for p in range(P):
        for s in range(S):
            a, b = part_joints[s, 0], part_joints[s, 1]
            ax = joints[p, b, 0] - joints[p, a, 0]
            ay = joints[p, b, 1] - joints[p, a, 1]
            az = joints[p, b, 2] - joints[p, a, 2]
            norm = max(np.sqrt(ax * ax + ay * ay + az * az), 1e-9)
            ax, ay, az = ax / norm, ay / norm, az / norm
            out[p, s, 0, 0] = joints[p, a, 0] + inset[s, 0] * ax
            out[p, s, 0, 1] = joints[p, a, 1] + inset[s, 0] * ay
            out[p, s, 0, 2] = joints[p, a, 2] + inset[s, 0] * az
            out[p, s, 1, 0] = joints[p, b, 0] + -inset[s, 1] * ax
            out[p, s, 1, 1] = joints[p, b, 1] + -inset[s, 1] * ay
            out[p, s, 1, 2] = joints[p, b, 2] + -inset[s, 1] * az


@njit(cache=True, nogil=True)
def _contours_kernel(centres, rho, depth, r_m, part, kind, param, trig, out_xy, out_visible):
    P, C, S = centres.shape[:3]
    N = part.shape[0]
    table = np.empty((S, TABLE_SIZE))
    occluders = np.empty((S, S), dtype=np.int64)
    counts = np.empty(S, dtype=np.int64)
    every_part = np.ones(S)
    for p in range(P):
        for c in range(C):
            part_table(centres[p, c], rho[p, c], depth[p, c], r_m, table)
            occluder_lists(table, every_part, occluders, counts)
            for k in range(N):
                s = part[k]
                x, y, z, _ = contour_point(table, s, kind[k], param[k], trig[0, k],
                                           trig[1, k])
                out_xy[p, c, k, 0] = x
                out_xy[p, c, k, 1] = y
                out_visible[p, c, k] = (depth[p, c, s, 0] > NEAR_M and depth[p, c, s, 1] > NEAR_M
                                        and not point_hidden(table, occluders, counts, s, x, y,
                                                             z))


def contour_points(proj: ProjectedParts, template: ContourTemplate
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Model contour samples with their self-occlusion flags.

    Parameters
    ----------
    proj : ProjectedParts
        P poses in C cameras.
    template : ContourTemplate
        N samples.

    Returns
    -------
    xy : ndarray of shape (P, C, N, 2)
        Pixel positions.
    visible : ndarray of shape (P, C, N) bool
        False where the sample is hidden behind another part or the part is behind the camera.
    """
    P, C = proj.centres.shape[:2]
    xy = np.empty((P, C, template.n_points, 2))
    visible = np.empty((P, C, template.n_points), dtype=np.bool_)
    _contours_kernel(proj.centres, proj.radius_px, proj.depth, proj.radius_m, template.part,
                     template.kind, template.param, template.trig, xy, visible)
    return xy, visible


@njit(cache=True, nogil=True)
def _label_kernel(centres, rho, depth, r_m, x0, y0, only, out):
    H, W = out.shape
    S = centres.shape[0]
    table = np.empty((S, TABLE_SIZE))
    part_table(centres, rho, depth, r_m, table)
    for iy in range(H):
        for ix in range(W):
            best, label = np.inf, -1
            x, y = ix + x0, iy + y0
            for j in range(S):
                if (only >= 0 and j != only) or x < table[j, XMIN] or x > table[j, XMAX] or (
                        y < table[j, YMIN] or y > table[j, YMAX]):
                    continue
                d = front_depth_at(table, j, x, y)
                if d < best:
                    best, label = d, j
            out[iy, ix] = label


def label_image(proj: ProjectedParts, p: int, c: int, size: tuple[int, int],
                only: int | None = None, offset: tuple[int, int] = (0, 0)) -> np.ndarray:
    """Occlusion-aware part labels of one pose in one camera.

    Parameters
    ----------
    proj : ProjectedParts
    p, c : int
        Pose and camera index.
    size : (int, int)
        ``(width, height)`` of the label image.
    only : int, optional
        Render this part alone (no occluders): the area ``A_i0`` of Fig. 4.
    offset : (int, int)
        Pixel coordinates of the label image's top-left pixel (for crops).

    Returns
    -------
    ndarray of shape (height, width) int
        Index of the nearest part at every pixel, -1 for background.
    """
    w, h = size
    out = np.empty((h, w), dtype=np.int64)
    valid = proj.depth[p, c] > NEAR_M
    depth = np.where(valid, proj.depth[p, c], np.inf)
    _label_kernel(proj.centres[p, c], proj.radius_px[p, c], depth, proj.radius_m,
                  float(offset[0]), float(offset[1]), -1 if only is None else int(only), out)
    return out


#: parts whose crop exceeds the image this many times are too close to the camera to score
MAX_CROP = 4


def visible_fraction(proj: ProjectedParts, c: int, s: int, parent: int,
                     image_size: tuple[int, int]) -> float:
    """Visibility ``A_ik / A_i0`` (Fig. 4) of part ``s`` of pose 0 in camera ``c``.

    ``A_i0`` is the part's area rendered alone, ``A_ik`` the in-image part of it that stays
    the part's own when the whole body is rendered with occlusion; around the joint the part
    shares with ``parent`` (the upper arm of a forearm, the thigh of a shin) the parent's rounded
    end does not count as an occluder. Counted on a crop around the part.

    Parameters
    ----------
    proj : ProjectedParts
    c, s, parent : int
        Camera, part and parent part indices.
    image_size : (int, int)
        ``(width, height)`` of camera ``c``.

    Returns
    -------
    float
        In [0, 1]; 0 behind the camera, outside the image or absurdly close to the camera.
    """
    if np.any(proj.depth[0, c, s] <= NEAR_M):
        return 0.0
    w, h = image_size
    ends, rho = proj.centres[0, c, s], proj.radius_px[0, c, s]
    lo = np.floor(ends.min(axis=0) - rho.max() - 1).astype(int)
    hi = np.ceil(ends.max(axis=0) + rho.max() + 1).astype(int)
    size = (int(hi[0] - lo[0]), int(hi[1] - lo[1]))
    if (hi[0] < 0 or hi[1] < 0 or lo[0] >= w or lo[1] >= h or size[0] > MAX_CROP * w
            or size[1] > MAX_CROP * h):
        return 0.0
    alone = label_image(proj, 0, c, size, only=s, offset=(lo[0], lo[1])) >= 0
    area0 = np.count_nonzero(alone)  # A_i0
    if area0 == 0:
        return 0.0
    labels = label_image(proj, 0, c, size, offset=(lo[0], lo[1]))
    xs, ys = lo[0] + np.arange(size[0]), lo[1] + np.arange(size[1])
    joint_r = max(rho[0], proj.radius_px[0, c, parent, 1])  # the rounded ends at the joint
    at_joint = (xs[None, :] - ends[0, 0]) ** 2 + (ys[:, None] - ends[0, 1]) ** 2 <= joint_r**2
    inside = ((ys >= 0) & (ys < h))[:, None] & ((xs >= 0) & (xs < w))[None, :]
    seen = alone & ((labels == s) | ((labels == parent) & at_joint))
    return np.count_nonzero(seen & inside) / area0  # A_ik / A_i0
