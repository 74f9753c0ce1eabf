"""Arithmetic whose result bits do not depend on the machine (issue #15).

A particle filter amplifies a one-ulp difference into a different trajectory within a few
frames, so everything on the path from the images to the resampling indices must give the same
bits on every CPU and thread count. Three things in NumPy/SciPy do not:

* BLAS (``@``, ``np.dot``, ``np.linalg.norm`` of a vector, scipy's solvers): OpenBLAS picks its
  kernels at run time (Haswell/Zen, SkylakeX, ...; with or without FMA) and sums in a
  kernel-dependent order;
* NumPy's SIMD-dispatched transcendental loops: ``np.exp``, ``np.log``, ``np.arcsin`` of float64
  give different last bits with AVX-512 (``X86_V4``) than with AVX2;
* LAPACK (``scipy.optimize.least_squares``), which is BLAS underneath.

The helpers here use only element-wise IEEE operations (``+ - * /``, ``sqrt``: correctly
rounded everywhere), reductions in a fixed order, and the C library's ``exp``/``log`` one
element at a time (compiled by numba without ``fastmath``, so LLVM neither reorders nor fuses).

This module is the package's lowest layer: it imports nothing from eetrack.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["exp", "logsumexp", "matmul3", "matvec3", "transform_points"]


@njit(cache=True)
def _exp(x, out):
    for i in range(x.shape[0]):
        out[i] = math.exp(x[i])


def exp(x: np.ndarray) -> np.ndarray:
    """``np.exp`` with the C library's result on every CPU (NumPy's AVX-512 loop differs).

    Parameters
    ----------
    x : array_like of any shape
        Converted to float64.

    Returns
    -------
    ndarray of the shape of ``x``, float64
    """
    x = np.asarray(x, dtype=np.float64)
    flat = np.ascontiguousarray(x).ravel()
    out = np.empty_like(flat)
    _exp(flat, out)
    return out.reshape(x.shape)


def logsumexp(x: np.ndarray) -> float:
    """``log(sum(exp(x)))`` of a vector, shifted by its maximum against overflow.

    Parameters
    ----------
    x : array_like of shape (n,)

    Returns
    -------
    float
        ``-inf`` when every entry is ``-inf`` (``+inf`` when one is ``+inf``).
    """
    x = np.asarray(x, dtype=np.float64)
    m = float(np.max(x))
    if not np.isfinite(m):
        return m
    return m + math.log(float(np.sum(exp(x - m))))


def matmul3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` for stacks of 3x3 matrices, without BLAS.

    Parameters
    ----------
    a, b : ndarray of shape (..., 3, 3)
        Broadcast against each other.

    Returns
    -------
    ndarray of shape (..., 3, 3)
    """
    return (a[..., :, 0, None] * b[..., None, 0, :] + a[..., :, 1, None] * b[..., None, 1, :]
            + a[..., :, 2, None] * b[..., None, 2, :])


def matvec3(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``a @ v`` for stacks of 3x3 matrices and vectors, without BLAS.

    Parameters
    ----------
    a : ndarray of shape (..., 3, 3)
    v : array_like of shape (..., 3)
        Broadcast against ``a``'s stack, for example one constant vector (3,).

    Returns
    -------
    ndarray of shape (..., 3)
    """
    v = np.asarray(v, dtype=np.float64)
    return a[..., 0] * v[..., 0, None] + a[..., 1] * v[..., 1, None] + a[..., 2] * v[..., 2, None]


def transform_points(points: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``points @ R.T + t``, a rigid transform of points, without BLAS.

    Parameters
    ----------
    points : array_like of shape (..., 3)
    R : ndarray of shape (3, 3)
    t : ndarray of shape (3,)

    Returns
    -------
    ndarray of shape (..., 3)
    """
    p = np.asarray(points, dtype=np.float64)
    return (p[..., 0, None] * R[:, 0] + p[..., 1, None] * R[:, 1]
            + p[..., 2, None] * R[:, 2]) + t
