r"""The four end-effectors of the paper (section 3.2): the limb table, limb states, visibility.

The end-effectors are the lower limbs :data:`LIMB_NAMES` (both forearms, both shins). Limb ``i`` is
a truncated cone from its proximal joint (elbow, knee) to its distal joint (wrist, ankle), with the
length and radii of the subject's :class:`~eetrack.geometry.body.BodyShape`. Its state is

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

Visibility, Fig. 4
------------------
``v_ik = A_ik / A_i0`` (:func:`limb_visibility`): ``A_ik`` is the number of pixels of camera k
where limb i is the nearest part of the whole body rendered with occlusion
(:func:`eetrack.geometry.projection.label_image`), ``A_i0`` the pixels covered by limb i rendered
alone. Both are counted on a crop around the limb; ``A_ik`` counts only pixels inside the image, so
a limb half outside the image has ``v = 0.5`` and one behind the camera ``v = 0``. The rounded ends
of the cones of the limb and of its parent (upper arm, thigh) overlap around the joint they share;
there the parent does not count as an occluder, so that an unoccluded limb has ``v = 1``.

The dynamics of eq. (9) are in :mod:`eetrack.motion.limb_dynamics`, the image energies of
eqs. (4), (10) and (11) in :mod:`eetrack.observation.limbs.limb_energy`.
"""

from __future__ import annotations

import numpy as np

from eetrack.geometry.body import PART_JOINTS, PART_NAMES, BodyShape
from eetrack.geometry.cameras import Camera
from eetrack.geometry.projection import (
    ContourTemplate,
    ProjectedParts,
    default_template,
    project_ends,
    project_parts,
    visible_fraction,
)
from eetrack.shapes import check_shape

__all__ = [
    "LIMB_JOINTS",
    "LIMB_NAMES",
    "LIMB_PARENT_INDEX",
    "LIMB_PART_INDEX",
    "LIMB_TYPES",
    "LIMB_TYPE_OF",
    "direction_from_tilt",
    "heading_yaw",
    "limb_joints",
    "limb_lengths",
    "limb_projection",
    "limb_states_from_joints",
    "limb_template",
    "limb_visibility",
    "rotate_xy",
    "tilt_from_direction",
]

LIMB_NAMES: tuple[str, ...] = ("l_forearm", "r_forearm", "l_shin", "r_shin")
#: the limb types: left and right limbs share one eigen-template model (paper, section 3.2)
LIMB_TYPES: tuple[str, ...] = ("forearm", "shin")
#: the limb type of every limb of :data:`LIMB_NAMES`
LIMB_TYPE_OF: tuple[str, ...] = ("forearm", "forearm", "shin", "shin")
#: (4,) index of every limb in :data:`eetrack.geometry.body.PART_NAMES`
LIMB_PART_INDEX = np.array([PART_NAMES.index(name) for name in LIMB_NAMES], dtype=np.int64)
#: (4, 2) joint indices of the proximal and distal end of every limb
LIMB_JOINTS = PART_JOINTS[LIMB_PART_INDEX]
#: (4,) index of every limb's parent part (upper arm, thigh), which shares its proximal joint
LIMB_PARENT_INDEX = np.array([PART_NAMES.index(name.replace("forearm", "upperarm")
                                               .replace("shin", "thigh")) for name in LIMB_NAMES])
N_STATE = 5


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


def rotate_xy(v: np.ndarray, yaw: np.ndarray) -> np.ndarray:
    """Turn the first two coordinates of ``v`` (..., n) by ``yaw`` (...,) about Z."""
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.array(v, dtype=np.float64)
    out[..., 0] = c * v[..., 0] - s * v[..., 1]
    out[..., 1] = s * v[..., 0] + c * v[..., 1]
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
    check_shape(joints, (15, 3), "joints")
    proj = project_parts(joints[None], shape.radii_array(), cameras)
    out = np.zeros((len(LIMB_NAMES), len(cameras)))
    for i, (s, parent) in enumerate(zip(LIMB_PART_INDEX, LIMB_PARENT_INDEX, strict=True)):
        for c, cam in enumerate(cameras):
            out[i, c] = visible_fraction(proj, c, int(s), int(parent), cam.size)
    return out


# -------------------------------------------------------------------------- projection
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
    return project_ends(ends, np.asarray(radius_m, dtype=np.float64).reshape(1, 2), cameras)


def limb_template(limb: int, density: float = 1.0) -> ContourTemplate:
    """Contour template of one limb as part 0 of a one-part model.

    Parameters
    ----------
    limb : int
        Index in :data:`LIMB_NAMES`.
    density : float
        Sample density relative to :func:`eetrack.geometry.projection.default_template`.
    """
    full = default_template(density)
    mask = full.part == LIMB_PART_INDEX[limb]
    return ContourTemplate(np.zeros(int(mask.sum()), dtype=np.int64), full.kind[mask],
                           full.param[mask])


