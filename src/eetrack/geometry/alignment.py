"""Aligning point sets: the similarity (scale, rotation, translation) of least squares.

Umeyama, *Least-squares estimation of transformation parameters between two point patterns*
(IEEE PAMI 13(4), 1991): the ``s, R, t`` minimising ``sum_i |s R a_i + t - b_i|^2``, ``R`` a
proper rotation. Used to compare a calibration with a ground truth that has another world frame.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["camera_errors", "similarity_transform"]


def similarity_transform(a: np.ndarray, b: np.ndarray, scale: bool = True):
    """The similarity that maps points ``a`` onto points ``b`` best (least squares).

    Parameters
    ----------
    a, b : ndarray of shape (N, 3)
        Corresponding points, N >= 3 not all on a line.
    scale : bool
        Estimate the scale (else ``s = 1``: a rigid transform).

    Returns
    -------
    s : float
    R : ndarray of shape (3, 3)
    t : ndarray of shape (3,)
        ``b ~ s * a @ R.T + t``.
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape or a.ndim != 2 or a.shape[1] != 3 or len(a) < 3:
        raise ValueError(f"need two (N, 3) point sets with N >= 3, got {a.shape} and {b.shape}")
    ma, mb = a.mean(0), b.mean(0)
    da, db = a - ma, b - mb
    U, S, Vt = np.linalg.svd(db.T @ da / len(a))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / np.mean(np.sum(da ** 2, axis=1))) if scale else 1.0
    return s, R, mb - s * R @ ma


def camera_errors(estimated, truth) -> dict:
    """How far calibrated cameras are from the true ones, after a similarity alignment.

    The estimated camera centres are aligned to the true ones (:func:`similarity_transform`),
    which also turns the estimated rotations into the true world.

    Parameters
    ----------
    estimated, truth : sequence of Camera
        The same cameras in the same order (at least 3; with 2 the alignment is not defined).

    Returns
    -------
    dict of str to ndarray of shape (C,)
        ``focal_pct`` (``fx`` relative error, %), ``principal_px`` (distance of the principal
        points, pixels), ``centre_mm`` (aligned centres, millimetres), ``rotation_deg``
        (angle of ``R_est R_true^T`` in the true world, degrees), and the alignment's ``scale``
        (a float).
    """
    est = np.array([c.centre for c in estimated])
    true = np.array([c.centre for c in truth])
    s, R, t = similarity_transform(est, true)
    aligned = s * est @ R.T + t
    angles = []
    for e, g in zip(estimated, truth, strict=True):
        M = e.R @ R.T @ g.R.T  # camera_from_true-world, estimated, against the true one
        angles.append(np.degrees(Rotation.from_matrix(M).magnitude()))
    return {
        "focal_pct": np.array([100 * (e.K[0, 0] / g.K[0, 0] - 1)
                               for e, g in zip(estimated, truth, strict=True)]),
        "principal_px": np.array([np.linalg.norm(e.K[:2, 2] - g.K[:2, 2])
                                  for e, g in zip(estimated, truth, strict=True)]),
        "centre_mm": 1000 * np.linalg.norm(aligned - true, axis=1),
        "rotation_deg": np.array(angles),
        "scale": s,
    }
