"""Aligning point sets: the similarity (scale, rotation, translation) of least squares.

Umeyama, *Least-squares estimation of transformation parameters between two point patterns*
(IEEE PAMI 13(4), 1991): the ``s, R, t`` minimising ``sum_i |s R a_i + t - b_i|^2``, ``R`` a
proper rotation. Used to compare a calibration with a ground truth that has another world frame.
"""

from __future__ import annotations

import numpy as np

__all__ = ["similarity_transform"]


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
