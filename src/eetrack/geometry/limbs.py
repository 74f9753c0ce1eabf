r"""The four end-effectors of the paper (section 3.2): limb state, dynamics, visibility, energies.

The end-effectors are the lower limbs :data:`LIMB_NAMES` (both forearms, both shins). Limb ``i`` is
a truncated cone from its proximal joint (elbow, knee) to its distal joint (wrist, ankle), with the
length and radii of the subject's :class:`~eetrack.body.BodyShape`. Its state is

.. math:: g_i = (p_i, \alpha_i, \beta_i),

``p_i`` the proximal joint (world metres) and ``(alpha_i, beta_i)`` the pointing direction ``d_i``
(unit vector proximal -> distal).

Direction coordinates
---------------------
The paper's "cylindrical parameterisation" has polar angles: the angle ``theta`` between the limb
and straight down and the azimuth ``phi`` (about world Z) of its horizontal direction. In polar form
``(theta, phi)`` is singular at straight down, the most common direction of a shin and of a
hanging forearm (``phi`` is undefined there and a random walk in it is meaningless). eetrack uses
the Cartesian form of the same polar coordinates, the *tilt* (azimuthal equidistant coordinates
centred on straight down)::

    alpha = theta cos(phi),   beta = theta sin(phi)             (radians)
    d = (sin(theta) cos(phi), sin(theta) sin(phi), -cos(theta)),   theta = |(alpha, beta)|

``alpha`` is the tilt of the limb towards world +x, ``beta`` towards world +y; ``(0, 0)`` is
straight down. The map is smooth and locally isometric at straight down, and stays regular for
every direction except straight up (``theta = pi``), which a shin never reaches and a forearm only
when the hand is held vertically above the elbow. States are kept canonical, ``theta <= pi``.

Dynamics, eq. (9)
-----------------
First-order Gaussian random walks, ``p_t ~ N(p_{t-1}, Sigma_p)`` and ``(alpha, beta)_t ~
N((alpha, beta)_{t-1}, Sigma_dir)`` with ``Sigma_dir = diag(sigma_alpha^2, sigma_beta^2)`` in the
paper. Like the root displacement of the pose prior (:mod:`eetrack.prior`) both covariances are
expressed in the subject's *heading frame* (x forward, y left, z up; the heading is the normal of
the hip line), because their axes are then the anatomical ones (limbs swing forward and back far
more than sideways) whatever the direction the subject walks in. They are learned per limb by
:func:`fit_limb_dynamics` as the second moment of the frame-to-frame increments (drift included,
as in :func:`eetrack.prior.fit_prior`) and rescaled to another frame rate by ``(fps / f)^2``
(:func:`limb_covariances`). :func:`default_limb_dynamics` gives the values measured on the shared
CMU walks when no prior is given.

Visibility, Fig. 4
------------------
``v_ik = A_ik / A_i0`` (:func:`limb_visibility`): ``A_ik`` is the number of pixels of camera k
where limb i is the nearest part of the whole body rendered with occlusion
(:func:`eetrack.render.label_image`), ``A_i0`` the pixels covered by limb i rendered alone. Both are
counted on a crop around the limb; ``A_ik`` counts only pixels inside the image, so a limb half
outside the image has ``v = 0.5`` and one behind the camera ``v = 0``. The rounded ends of the
cones of the limb and of its parent (upper arm, thigh) overlap around the joint they share; there
the parent does not count as an occluder, so that an unoccluded limb has ``v = 1``.

Energies, eqs. (4), (10), (11)
------------------------------
``d_c(g_i^k)`` is the chamfer error of eq. (4) (:func:`eetrack.likelihoods.chamfer_errors`)
restricted to the limb's own projected outline: the limb is projected as a one-part model
(:func:`limb_projection`, :func:`limb_template`), with no occlusion (occlusion enters through
``v_ik``), against the image edges attributed to the limb (:func:`limb_edge_points`). All the
foreground edges count, not only the silhouette's: a forearm in front of the torso has no
silhouette edges. ``d_a(g_i^k)`` is the eigen-template energy (DIFS + DFFS, Moghaddam and
Pentland) of the patch cut along the projected limb (:func:`appearance_energies`). Eq. (11) sums
each over the cameras weighted by ``v_ik`` and eq. (10) mixes them (:func:`limb_energy`).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from eetrack.geometry.body import PART_JOINTS, PART_NAMES, BodyShape
from eetrack.geometry.cameras import Camera
from eetrack.geometry.projection import (
    NEAR_M,
    ContourTemplate,
    ProjectedParts,
    contour_points,
    default_template,
    project_parts,
    visible_fraction,
)
from eetrack.observation.appearance import EigenTemplate, limb_patches

__all__ = [
    "LIMB_KINDS",
    "LIMB_NAMES",
    "LIMB_PART_INDEX",
    "MIN_STD_PER_S",
    "appearance_energies",
    "default_limb_dynamics",
    "direction_from_tilt",
    "fit_limb_dynamics",
    "heading_yaw",
    "limb_covariances",
    "limb_edge_points",
    "limb_energy",
    "limb_joints",
    "limb_lengths",
    "limb_projection",
    "limb_states_from_joints",
    "limb_template",
    "limb_visibility",
    "propagate_limb",
    "psd_sqrt",
    "tilt_from_direction",
]

LIMB_NAMES: tuple[str, ...] = ("l_forearm", "r_forearm", "l_shin", "r_shin")
#: limb type of every limb (left and right share an eigen-template model)
LIMB_KINDS: tuple[str, ...] = ("forearm", "forearm", "shin", "shin")
#: (4,) index of every limb in :data:`eetrack.body.PART_NAMES`
LIMB_PART_INDEX = np.array([PART_NAMES.index(name) for name in LIMB_NAMES], dtype=np.int64)
#: (4, 2) joint indices of the proximal and distal end of every limb
LIMB_JOINTS = PART_JOINTS[LIMB_PART_INDEX]
#: (4,) index of every limb's parent part (upper arm, thigh), which shares its proximal joint
LIMB_PARENT_INDEX = np.array([PART_NAMES.index(name.replace("forearm", "upperarm")
                                               .replace("shin", "thigh")) for name in LIMB_NAMES])
N_STATE = 5

#: Minimum standard deviations of the dynamics per second of motion (divided by the sequence
#: fps): position 30 mm/s, direction 3 deg/s, so a limb that barely moved in training cannot freeze.
MIN_STD_PER_S = {"p": 0.03, "dir": float(np.deg2rad(3.0))}
#: Standard deviations of eq. (9) at 60 fps in the heading frame, measured by
#: :func:`fit_limb_dynamics` on the 11 shared CMU walks (rounded): position (forward, left, up)
#: metres and direction (forward, left tilt) radians per frame, per limb type.
_DEFAULT_FPS = 60.0
_DEFAULT_STD = {
    "forearm": ((0.023, 0.0055, 0.0026), (0.034, 0.0125)),
    "shin": ((0.028, 0.0045, 0.0043), (0.044, 0.010)),
}
_DYNAMICS_KEYS = ("fps", "sigma_p", "sigma_dir")


# ----------------------------------------------------------------------------- limb state
def tilt_from_direction(d: np.ndarray) -> np.ndarray:
    """Tilt coordinates of unit directions (module docstring).

    Parameters
    ----------
    d : ndarray of shape (..., 3)
        Unit vectors.

    Returns
    -------
    ndarray of shape (..., 2)
        ``(alpha, beta)`` radians, ``|(alpha, beta)| <= pi``; straight up gives ``(pi, 0)``.
    """
    d = np.asarray(d, dtype=np.float64)
    horizontal = np.hypot(d[..., 0], d[..., 1])
    theta = np.arctan2(horizontal, -d[..., 2])
    vertical = horizontal < 1e-12
    scale = np.where(vertical, 0.0, theta / np.where(vertical, 1.0, horizontal))
    tilt = scale[..., None] * d[..., :2]
    tilt[..., 0] = np.where(vertical & (d[..., 2] > 0), np.pi, tilt[..., 0])
    return tilt


def direction_from_tilt(tilt: np.ndarray) -> np.ndarray:
    """Unit directions of tilt coordinates, the inverse of :func:`tilt_from_direction`.

    Parameters
    ----------
    tilt : ndarray of shape (..., 2)

    Returns
    -------
    ndarray of shape (..., 3)
    """
    tilt = np.asarray(tilt, dtype=np.float64)
    theta = np.hypot(tilt[..., 0], tilt[..., 1])
    sinc = np.sinc(theta / np.pi)  # sin(theta) / theta, 1 at theta = 0
    return np.concatenate([sinc[..., None] * tilt, -np.cos(theta)[..., None]], axis=-1)


def limb_states_from_joints(joints: np.ndarray) -> np.ndarray:
    """The end-effector states of poses, ``g = f(x)`` of eq. (5).

    Parameters
    ----------
    joints : ndarray of shape (..., 15, 3)
        World joint positions, metres.

    Returns
    -------
    ndarray of shape (..., 4, 5)
        ``(p_x, p_y, p_z, alpha, beta)`` of the limbs :data:`LIMB_NAMES`.
    """
    joints = np.asarray(joints, dtype=np.float64)
    if joints.shape[-2:] != (15, 3):
        raise ValueError(f"joints must have shape (..., 15, 3), got {joints.shape}")
    proximal = joints[..., LIMB_JOINTS[:, 0], :]
    axis = joints[..., LIMB_JOINTS[:, 1], :] - proximal
    d = axis / np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), 1e-12)
    return np.concatenate([proximal, tilt_from_direction(d)], axis=-1)


def limb_lengths(shape: BodyShape) -> np.ndarray:
    """Lengths of the four limbs (metres), ndarray of shape (4,)."""
    return np.array([shape.lengths[name] for name in LIMB_NAMES])


def limb_joints(states: np.ndarray, shape: BodyShape) -> tuple[np.ndarray, np.ndarray]:
    """Proximal and distal joints of limb states.

    Parameters
    ----------
    states : ndarray of shape (..., 4, 5)
        States of the four limbs.
    shape : BodyShape
        Gives the limb lengths.

    Returns
    -------
    proximal, distal : ndarray of shape (..., 4, 3)
        Elbow/knee and wrist/ankle, metres.
    """
    states = np.asarray(states, dtype=np.float64)
    if states.shape[-2:] != (4, N_STATE):
        raise ValueError(f"limb states must have shape (..., 4, 5), got {states.shape}")
    proximal = states[..., :3]
    distal = proximal + limb_lengths(shape)[:, None] * direction_from_tilt(states[..., 3:])
    return proximal, distal


def heading_yaw(joints: np.ndarray) -> np.ndarray:
    """Heading of poses: the angle about world Z of the normal of the hip line (forward).

    Parameters
    ----------
    joints : ndarray of shape (..., 15, 3)

    Returns
    -------
    ndarray of shape (...,)
        Radians; 0 when the subject faces world +x (its left is +y).
    """
    joints = np.asarray(joints, dtype=np.float64)
    left = joints[..., PART_JOINTS[PART_NAMES.index("l_thigh"), 0], :] - joints[
        ..., PART_JOINTS[PART_NAMES.index("r_thigh"), 0], :]
    return np.arctan2(-left[..., 0], left[..., 1])


# ------------------------------------------------------------------------------ dynamics
def _rotate_xy(v: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Turn the first two coordinates of ``v`` (..., n) by ``yaw`` (...,) about Z."""
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.array(v, dtype=np.float64)
    out[..., 0] = c * v[..., 0] - s * v[..., 1]
    out[..., 1] = s * v[..., 0] + c * v[..., 1]
    return out


def fit_limb_dynamics(clips, fps: float) -> dict[str, np.ndarray | float]:
    """Learn the covariances of eq. (9) from motion capture.

    Each increment ``g_t - g_{t-1}`` of a clip (never across two clips) is turned into the
    heading frame of frame ``t - 1`` (module docstring); the covariances are the second moments
    of the increments about zero, per limb.

    Parameters
    ----------
    clips : sequence of ndarray of shape (T, 15, 3)
        World joint positions (metres, Z up) of clips recorded or resampled at ``fps``.
    fps : float
        Their frame rate.

    Returns
    -------
    dict
        ``fps`` (float), ``sigma_p`` (ndarray of shape (4, 3, 3), m^2 per frame^2) and
        ``sigma_dir`` (ndarray of shape (4, 2, 2), rad^2), the format of
        :attr:`eetrack.prior.MotionPrior.limb_dynamics`.
    """
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps}")
    increments = []
    for i, joints in enumerate(clips):
        joints = np.asarray(joints, dtype=np.float64)
        if joints.ndim != 3 or joints.shape[1:] != (15, 3) or not np.all(np.isfinite(joints)):
            raise ValueError(f"clip {i}: joints must be finite with shape (T, 15, 3), got "
                             f"{joints.shape}")
        if joints.shape[0] < 2:
            continue
        states = limb_states_from_joints(joints)  # (T, 4, 5)
        yaw = heading_yaw(joints[:-1])[:, None]  # (T - 1, 1)
        d = np.diff(states, axis=0)
        increments.append(np.concatenate([_rotate_xy(d[..., :3], -yaw),
                                          _rotate_xy(d[..., 3:], -yaw)], axis=-1))
    if not increments:
        raise ValueError("fit_limb_dynamics needs at least one clip of two frames or more")
    d = np.concatenate(increments)  # (n, 4, 5)
    moment = np.einsum("nia,nib->iab", d, d) / d.shape[0]  # eq. (9)
    return {"fps": float(fps), "sigma_p": moment[:, :3, :3], "sigma_dir": moment[:, 3:, 3:]}


def default_limb_dynamics() -> dict[str, np.ndarray | float]:
    """The dynamics of eq. (9) when no motion prior gives them (see :data:`_DEFAULT_STD`).

    Returns
    -------
    dict
        As :func:`fit_limb_dynamics`, at 60 fps, diagonal covariances.
    """
    p = np.array([np.diag(np.square(_DEFAULT_STD[k][0])) for k in LIMB_KINDS])
    d = np.array([np.diag(np.square(_DEFAULT_STD[k][1])) for k in LIMB_KINDS])
    return {"fps": _DEFAULT_FPS, "sigma_p": p, "sigma_dir": d}


def psd_sqrt(sigma: np.ndarray) -> np.ndarray:
    """Symmetric square roots ``S S^T = sigma`` of covariances of shape (..., n, n)."""
    w, V = np.linalg.eigh(sigma)
    return (V * np.sqrt(np.clip(w, 0.0, None))[..., None, :]) @ np.swapaxes(V, -1, -2)


def limb_covariances(dynamics: dict | None, fps: float) -> tuple[np.ndarray, np.ndarray]:
    """Covariances of eq. (9) at a sequence frame rate, with the floors of :data:`MIN_STD_PER_S`.

    Parameters
    ----------
    dynamics : dict or None
        As returned by :func:`fit_limb_dynamics` (values may be 0-d arrays, as read back from a
        prior file); None or an empty dict (a prior without limb dynamics) takes
        :func:`default_limb_dynamics`.
    fps : float
        Frame rate of the tracked sequence.

    Returns
    -------
    sigma_p : ndarray of shape (4, 3, 3)
    sigma_dir : ndarray of shape (4, 2, 2)
        Heading frame, per frame at ``fps``: the learned ones times ``(dynamics fps / fps)^2``,
        every standard deviation raised to at least the floor (correlations kept).
    """
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps}")
    dynamics = dynamics or default_limb_dynamics()
    if set(dynamics) != set(_DYNAMICS_KEYS):
        raise ValueError(f"limb dynamics must have the keys {_DYNAMICS_KEYS}, got "
                         f"{sorted(dynamics)}")
    rate = float(np.asarray(dynamics["fps"]))
    if not (np.isfinite(rate) and rate > 0):
        raise ValueError(f"limb dynamics fps must be positive, got {rate}")
    out = []
    for key, n, floor in (("sigma_p", 3, MIN_STD_PER_S["p"]), ("sigma_dir", 2,
                                                                MIN_STD_PER_S["dir"])):
        sigma = np.asarray(dynamics[key], dtype=np.float64)
        if sigma.shape != (4, n, n) or not np.all(np.isfinite(sigma)):
            raise ValueError(f"limb dynamics {key} must be finite with shape (4, {n}, {n}), got "
                             f"{sigma.shape}")
        sigma = sigma * (rate / fps) ** 2
        std = np.sqrt(np.clip(np.diagonal(sigma, axis1=1, axis2=2), 0.0, None))  # (4, n)
        outer = std[:, :, None] * std[:, None, :]
        corr = np.divide(sigma, outer, out=np.zeros_like(sigma), where=outer > 0)
        corr[:, np.arange(n), np.arange(n)] = 1.0
        new = np.maximum(std, floor / fps)
        out.append(corr * new[:, :, None] * new[:, None, :])
    return out[0], out[1]


def propagate_limb(states: np.ndarray, sqrt_p: np.ndarray, sqrt_dir: np.ndarray, yaw: float,
                   scale: float, rng: np.random.Generator) -> np.ndarray:
    """Sample eq. (9) for the particles of one limb.

    Parameters
    ----------
    states : ndarray of shape (N, 5)
    sqrt_p : ndarray of shape (3, 3)
        Symmetric square root of ``Sigma_p`` (heading frame).
    sqrt_dir : ndarray of shape (2, 2)
        Symmetric square root of ``Sigma_dir`` (heading frame).
    yaw : float
        Heading of the subject, radians (:func:`heading_yaw`).
    scale : float
        Multiplies the standard deviations (annealing layers shrink it).
    rng : numpy.random.Generator

    Returns
    -------
    ndarray of shape (N, 5)
        Canonical states (``|(alpha, beta)| <= pi``).
    """
    n = states.shape[0]
    noise_p = _rotate_xy(scale * rng.standard_normal((n, 3)) @ sqrt_p, yaw)
    noise_d = _rotate_xy(scale * rng.standard_normal((n, 2)) @ sqrt_dir, yaw)
    out = states + np.concatenate([noise_p, noise_d], axis=1)
    over = np.hypot(out[:, 3], out[:, 4]) > np.pi
    out[over, 3:] = tilt_from_direction(direction_from_tilt(out[over, 3:]))
    return out


# ---------------------------------------------------------------------------- visibility
def limb_visibility(joints: np.ndarray, shape: BodyShape, cameras: list[Camera]) -> np.ndarray:
    """Visibility ``v_ik = A_ik / A_i0`` of the four limbs in every camera (Fig. 4).

    Parameters
    ----------
    joints : ndarray of shape (15, 3)
        The pose of the previous frame.
    shape : BodyShape
    cameras : list of Camera
        C cameras.

    Returns
    -------
    ndarray of shape (4, C)
        In [0, 1]: the visible, in-image fraction of each limb's projected area; 0 when the limb
        is behind the camera or entirely outside the image.
    """
    joints = np.asarray(joints, dtype=np.float64)
    if joints.shape != (15, 3):
        raise ValueError(f"joints must have shape (15, 3), got {joints.shape}")
    proj = project_parts(joints[None], shape.radii_array(), cameras)
    out = np.zeros((len(LIMB_NAMES), len(cameras)))
    for i, (s, parent) in enumerate(zip(LIMB_PART_INDEX, LIMB_PARENT_INDEX, strict=True)):
        for c, cam in enumerate(cameras):
            out[i, c] = visible_fraction(proj, c, int(s), int(parent), cam.size)
    return out


# ----------------------------------------------------------------------------- energies
def limb_projection(proximal: np.ndarray, distal: np.ndarray, radius_m: np.ndarray,
                    cameras: list[Camera]) -> ProjectedParts:
    """One limb as a one-part cone model, for N particles in C cameras.

    Parameters
    ----------
    proximal, distal : ndarray of shape (N, 3)
        Joint positions of the limb particles, metres.
    radius_m : ndarray of shape (2,)
        Proximal and distal cone radius.
    cameras : list of Camera

    Returns
    -------
    ProjectedParts
        ``S = 1``: centres (N, C, 1, 2, 2), radius_px and depth (N, C, 1, 2), radius_m (1, 2).
    """
    ends = np.stack([proximal, distal], axis=1)[:, None]  # (N, 1, 2, 3)
    N, C = ends.shape[0], len(cameras)
    centres = np.empty((N, C, 1, 2, 2))
    depth = np.empty((N, C, 1, 2))
    for c, cam in enumerate(cameras):
        centres[:, c], depth[:, c] = cam.project(ends, return_depth=True)
    radius_m = np.asarray(radius_m, dtype=np.float64).reshape(1, 2)
    focal = np.array([cam.focal_px for cam in cameras])[None, :, None, None]
    radius_px = focal * radius_m[None, None] / np.maximum(depth, NEAR_M)
    return ProjectedParts(centres, radius_px, depth, radius_m)


def limb_template(limb: int, density: float = 1.0) -> ContourTemplate:
    """Contour template of one limb as part 0 of a one-part model.

    Parameters
    ----------
    limb : int
        Index in :data:`LIMB_NAMES`.
    density : float
        Sample density relative to :func:`eetrack.render.default_template`.
    """
    full = default_template(density)
    mask = full.part == LIMB_PART_INDEX[limb]
    return ContourTemplate(np.zeros(int(mask.sum()), dtype=np.int64), full.kind[mask],
                           full.param[mask])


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
        Grey frames (:func:`eetrack.appearance.grey_image`).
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
