"""Small linear-algebra helpers shared by the motion models and the appearance model.

- :func:`psd_sqrt`: the symmetric square root of covariances, used to sample the Gaussian
  dynamics of eqs. (8) and (9);
- :func:`floor_std`: covariances whose standard deviations are raised to a floor with their
  correlations kept, so that a motion that barely moved in training cannot freeze the tracker;
- :func:`principal_components`: PCA with deterministic signs, for the pose prior (eq. 6) and the
  eigen-templates (eq. 10).
"""

from __future__ import annotations

import numpy as np

__all__ = ["MIN_ANGLE_STD_RAD_PER_S", "MIN_POSITION_STD_M_PER_S", "floor_std",
           "principal_components", "psd_sqrt"]

#: The absolute floors of the motion models' standard deviations per second of motion (divided
#: by the sequence's fps), so that a motion that barely moved in training cannot freeze the
#: tracker: positions 30 mm/s (0.5 mm per frame at 60 fps) and angles 3 deg/s (0.05 deg). The
#: pose prior (:data:`eetrack.motion.prior.MIN_STD_PER_S`) and the limb dynamics
#: (:data:`eetrack.motion.limb_dynamics.MIN_STD_PER_S`) take theirs from here.
MIN_POSITION_STD_M_PER_S = 0.03
MIN_ANGLE_STD_RAD_PER_S = float(np.deg2rad(3.0))


def psd_sqrt(sigma: np.ndarray) -> np.ndarray:
    """Symmetric square roots ``S S^T = sigma`` of positive semi-definite matrices.

    Parameters
    ----------
    sigma : ndarray of shape (..., n, n)

    Returns
    -------
    ndarray of shape (..., n, n)
        Negative eigenvalues (round-off) are treated as 0.
    """
    w, V = np.linalg.eigh(sigma)
    return (V * np.sqrt(np.clip(w, 0.0, None))[..., None, :]) @ np.swapaxes(V, -1, -2)


def floor_std(sigma: np.ndarray, floor) -> np.ndarray:
    """Covariances whose standard deviations are raised to at least ``floor``.

    Parameters
    ----------
    sigma : ndarray of shape (..., n, n)
    floor : float or ndarray broadcastable to (..., n)
        The least standard deviation of every coordinate.

    Returns
    -------
    ndarray of shape (..., n, n)
        The correlations of ``sigma`` with the raised standard deviations (a coordinate of zero
        variance gets no correlation).
    """
    sigma = np.asarray(sigma, dtype=np.float64)
    n = sigma.shape[-1]
    std = np.sqrt(np.clip(np.diagonal(sigma, axis1=-2, axis2=-1), 0.0, None))  # (..., n)
    outer = std[..., :, None] * std[..., None, :]
    corr = np.divide(sigma, outer, out=np.zeros_like(sigma), where=outer > 0)
    corr[..., np.arange(n), np.arange(n)] = 1.0
    new = np.maximum(std, floor)
    return corr * (new[..., :, None] * new[..., None, :])


def principal_components(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """PCA of samples, every component's sign fixed so that its largest entry is positive.

    Parameters
    ----------
    x : ndarray of shape (N, D)
        N >= 2 samples.

    Returns
    -------
    mean : ndarray of shape (D,)
    components : ndarray of shape (D, R)
        Orthonormal principal directions, by decreasing variance; ``R = min(N, D)``.
    variance : ndarray of shape (R,)
        The eigenvalues of the sample covariance (``N - 1`` normalisation).
    """
    x = np.asarray(x, dtype=np.float64)
    mean = x.mean(axis=0)
    _, s, vt = np.linalg.svd(x - mean, full_matrices=False)
    components = vt.T
    peak = np.abs(components).argmax(axis=0)
    components = components * np.sign(components[peak, np.arange(components.shape[1])])
    return mean, components, s**2 / (x.shape[0] - 1)
