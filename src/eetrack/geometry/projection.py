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
the hot kernels in :mod:`eetrack.observation.chamfer` generate contour points on the fly from the
projected parts, with no per-particle Python loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from eetrack.geometry.body import PART_JOINTS, PART_NAMES
from eetrack.geometry.cameras import Camera

__all__ = [
    "ContourTemplate",
    "ProjectedParts",
    "contour_points",
    "default_template",
    "label_image",
    "part_ends",
    "project_parts",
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
    ends = np.asarray(joints, dtype=np.float64)[:, PART_JOINTS]  # (P, S, 2, 3)
    axis = ends[:, :, 1] - ends[:, :, 0]
    axis /= np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), 1e-9)
    inset = _END_INSET * np.asarray(radius_m)  # (S, 2)
    return ends + np.stack([inset[None, :, 0, None] * axis, -inset[None, :, 1, None] * axis],
                           axis=2)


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
    ends = part_ends(joints, radius_m)
    P, S = ends.shape[:2]
    C = len(cameras)
    centres = np.empty((P, C, S, 2, 2))
    depth = np.empty((P, C, S, 2))
    for c, cam in enumerate(cameras):
        centres[:, c], depth[:, c] = cam.project(ends, return_depth=True)
    focal = np.array([cam.focal_px for cam in cameras])[None, :, None, None]
    radius_px = focal * radius_m[None, None] / np.maximum(depth, NEAR_M)
    return ProjectedParts(centres, radius_px, depth, np.asarray(radius_m, dtype=np.float64))


# ---------------------------------------------------------------------------- kernels
#: columns of the per-part geometry rows written by :func:`part_geometry`
GEOMETRY_SIZE = 8


@njit(cache=True)
def part_geometry(centres, rho, depth, r_m, out):
    """Per-part quantities shared by every sample of one pose in one camera.

    Parameters
    ----------
    centres : ndarray of shape (S, 2, 2); rho, depth, r_m : ndarray of shape (S, 2)
    out : ndarray of shape (S, 8)
        Filled with ``(x_min, x_max, y_min, y_max, z_min, ux, uy, length)``: the screen box
        outside which no pixel is inside the part, the nearest depth of the part, the unit
        direction of the projected axis and its length in pixels.
    """
    for j in range(centres.shape[0]):
        r = max(rho[j, 0], rho[j, 1])
        x0, y0, x1, y1 = centres[j, 0, 0], centres[j, 0, 1], centres[j, 1, 0], centres[j, 1, 1]
        out[j, 0] = min(x0, x1) - r
        out[j, 1] = max(x0, x1) + r
        out[j, 2] = min(y0, y1) - r
        out[j, 3] = max(y0, y1) + r
        out[j, 4] = min(depth[j, 0], depth[j, 1]) - max(r_m[j, 0], r_m[j, 1])
        dx, dy = x1 - x0, y1 - y0
        length = np.sqrt(dx * dx + dy * dy)
        if length < 1e-9:  # axis along the viewing ray: any direction will do
            out[j, 5], out[j, 6] = 0.0, 1.0
        else:
            out[j, 5], out[j, 6] = dx / length, dy / length
        out[j, 7] = length


@njit(cache=True)
def contour_point(c, rho, z, geom, kind, param):
    """One contour sample of a projected part.

    Parameters
    ----------
    c : ndarray of shape (2, 2)
        Pixel end points. rho, z : ndarray of shape (2,): pixel radii and depths of the ends.
    geom : ndarray of shape (8,)
        The part's row of :func:`part_geometry`.
    kind, param : int, float
        Template entry (see :class:`ContourTemplate`).

    Returns
    -------
    x, y, depth, t : float
        Pixel position, depth (metres) and axis fraction of the sample.
    """
    ux, uy = geom[5], geom[6]
    nx, ny = -uy, ux
    if kind == 2:  # outer half circle of the distal end
        ca, sa = np.cos(param), np.sin(param)
        x = c[1, 0] + rho[1] * (ca * nx + sa * ux)
        y = c[1, 1] + rho[1] * (ca * ny + sa * uy)
        return x, y, z[1], 1.0
    t = param
    side = 1.0 if kind == 0 else -1.0
    r = rho[0] + t * (rho[1] - rho[0])
    x = c[0, 0] + t * (c[1, 0] - c[0, 0]) + side * r * nx
    y = c[0, 1] + t * (c[1, 1] - c[0, 1]) + side * r * ny
    return x, y, z[0] + t * (z[1] - z[0]), t


@njit(cache=True)
def front_depth_at(c, rho, z, r_m, geom, x, y):
    """Front-surface depth of a projected part at pixel (x, y), or +inf if outside it.

    Parameters
    ----------
    c : ndarray of shape (2, 2); rho, z, r_m : ndarray of shape (2,)
        Pixel ends, pixel radii, end depths and metric radii of the part.
    geom : ndarray of shape (8,)
        The part's row of :func:`part_geometry`.
    """
    ux, uy, length = geom[5], geom[6], geom[7]
    qx, qy = x - c[0, 0], y - c[0, 1]
    s = qx * ux + qy * uy
    t = 0.0 if length < 1e-9 else min(max(s / length, 0.0), 1.0)
    px, py = qx - t * length * ux, qy - t * length * uy
    r = rho[0] + t * (rho[1] - rho[0])
    d2 = px * px + py * py
    if d2 >= r * r:
        return np.inf
    bulge = np.sqrt(1.0 - d2 / (r * r))  # round cross-section: nearest at the axis
    return z[0] + t * (z[1] - z[0]) - bulge * (r_m[0] + t * (r_m[1] - r_m[0]))


@njit(cache=True)
def point_hidden(centres, rho, depth, r_m, geom, own, x, y, z):
    """Whether a point of part ``own`` at pixel (x, y), depth z is behind another part.

    Parameters
    ----------
    centres : ndarray of shape (S, 2, 2); rho, depth : ndarray of shape (S, 2)
        One pose in one camera. r_m : ndarray of shape (S, 2).
    geom : ndarray of shape (S, 8)
        From :func:`part_geometry` (its boxes give a cheap rejection before the exact test).
    """
    for j in range(centres.shape[0]):
        if (j == own or z <= geom[j, 4] or x < geom[j, 0] or x > geom[j, 1]
                or y < geom[j, 2] or y > geom[j, 3]):
            continue
        if front_depth_at(centres[j], rho[j], depth[j], r_m[j], geom[j], x, y) < z:
            return True
    return False


@njit(cache=True)
def _contours_kernel(centres, rho, depth, r_m, part, kind, param, out_xy, out_visible):
    P, C, S = centres.shape[:3]
    N = part.shape[0]
    geom = np.empty((S, GEOMETRY_SIZE))
    for p in range(P):
        for c in range(C):
            part_geometry(centres[p, c], rho[p, c], depth[p, c], r_m, geom)
            for k in range(N):
                s = part[k]
                x, y, z, _ = contour_point(centres[p, c, s], rho[p, c, s], depth[p, c, s],
                                           geom[s], kind[k], param[k])
                out_xy[p, c, k, 0] = x
                out_xy[p, c, k, 1] = y
                out_visible[p, c, k] = (depth[p, c, s, 0] > NEAR_M and depth[p, c, s, 1] > NEAR_M
                                        and not point_hidden(centres[p, c], rho[p, c],
                                                             depth[p, c], r_m, geom, s, x, y,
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
                     template.kind, template.param, xy, visible)
    return xy, visible


@njit(cache=True)
def _label_kernel(centres, rho, depth, r_m, x0, y0, only, out):
    H, W = out.shape
    S = centres.shape[0]
    geom = np.empty((S, GEOMETRY_SIZE))
    part_geometry(centres, rho, depth, r_m, geom)
    for iy in range(H):
        for ix in range(W):
            best, label = np.inf, -1
            x, y = ix + x0, iy + y0
            for j in range(S):
                if (only >= 0 and j != only) or x < geom[j, 0] or x > geom[j, 1] or (
                        y < geom[j, 2] or y > geom[j, 3]):
                    continue
                d = front_depth_at(centres[j], rho[j], depth[j], r_m[j], geom[j], x, y)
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
