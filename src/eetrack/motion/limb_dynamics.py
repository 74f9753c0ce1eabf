r"""The limb dynamics of eq. (9): how the four end-effector states move from frame to frame.

First-order Gaussian random walks, ``p_t ~ N(p_{t-1}, Sigma_p)`` and ``(alpha, beta)_t ~
N((alpha, beta)_{t-1}, Sigma_dir)`` with ``Sigma_dir = diag(sigma_alpha^2, sigma_beta^2)`` in the
paper (the state ``g_i = (p_i, alpha_i, beta_i)`` is that of :mod:`eetrack.geometry.limbs`). Like
the root displacement of the pose prior (:mod:`eetrack.motion.prior`) both covariances are
expressed in the subject's *heading frame* (x forward, y left, z up; the heading is the normal of
the hip line), because their axes are then the anatomical ones (limbs swing forward and back far
more than sideways) whatever the direction the subject walks in. They are learned per limb by
:func:`fit_limb_dynamics` as the second moment of the frame-to-frame increments (drift included,
as in :func:`eetrack.motion.prior.fit_prior`) and rescaled to another frame rate by
``(fps / f)^2`` (:func:`limb_covariances`). :func:`default_limb_dynamics` gives the values
measured on the shared CMU walks when no prior is given.
"""

from __future__ import annotations

import numpy as np

from eetrack.geometry.limbs import (
    LIMB_TYPE_OF,
    direction_from_tilt,
    heading_yaw,
    limb_states_from_joints,
    rotate_xy,
    tilt_from_direction,
)
from eetrack.linalg import MIN_ANGLE_STD_RAD_PER_S, MIN_POSITION_STD_M_PER_S, floor_std
from eetrack.shapes import check_shape

__all__ = [
    "MIN_STD_PER_S",
    "default_limb_dynamics",
    "fit_limb_dynamics",
    "limb_covariances",
    "propagate_limb",
]

#: Minimum standard deviations of the dynamics per second of motion (divided by the sequence
#: fps), the floors of :mod:`eetrack.linalg`: the position as a position, the direction as an
#: angle, so a limb that barely moved in training cannot freeze.
MIN_STD_PER_S = {"p": MIN_POSITION_STD_M_PER_S, "dir": MIN_ANGLE_STD_RAD_PER_S}
#: Standard deviations of eq. (9) at 60 fps in the heading frame, measured by
#: :func:`fit_limb_dynamics` on the 11 shared CMU walks (rounded): position (forward, left, up)
#: metres and direction (forward, left tilt) radians per frame, per limb type.
_DEFAULT_FPS = 60.0
_DEFAULT_STD = {
    "forearm": ((0.023, 0.0055, 0.0026), (0.034, 0.0125)),
    "shin": ((0.028, 0.0045, 0.0043), (0.044, 0.010)),
}
_DYNAMICS_KEYS = ("fps", "sigma_p", "sigma_dir")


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
        :attr:`eetrack.motion.prior.MotionPrior.limb_dynamics`.
    """
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps}")
    increments = []
    for i, joints in enumerate(clips):
        joints = np.asarray(joints, dtype=np.float64)
        check_shape(joints, ("T", 15, 3), "joints", where=f"clip {i}", finite=True)
        if joints.shape[0] < 2:
            continue
        states = limb_states_from_joints(joints)  # (T, 4, 5)
        yaw = heading_yaw(joints[:-1])[:, None]  # (T - 1, 1)
        d = np.diff(states, axis=0)
        increments.append(np.concatenate([rotate_xy(d[..., :3], -yaw),
                                          rotate_xy(d[..., 3:], -yaw)], axis=-1))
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
    p = np.array([np.diag(np.square(_DEFAULT_STD[k][0])) for k in LIMB_TYPE_OF])
    d = np.array([np.diag(np.square(_DEFAULT_STD[k][1])) for k in LIMB_TYPE_OF])
    return {"fps": _DEFAULT_FPS, "sigma_p": p, "sigma_dir": d}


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
        check_shape(sigma, (4, n, n), f"limb dynamics {key}", finite=True)
        out.append(floor_std(sigma * (rate / fps) ** 2, floor / fps))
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
    noise_p = rotate_xy(scale * rng.standard_normal((n, 3)) @ sqrt_p, yaw)
    noise_d = rotate_xy(scale * rng.standard_normal((n, 2)) @ sqrt_dir, yaw)
    out = states + np.concatenate([noise_p, noise_d], axis=1)
    over = np.hypot(out[:, 3], out[:, 4]) > np.pi
    out[over, 3:] = tilt_from_direction(direction_from_tilt(out[over, 3:]))
    return out
