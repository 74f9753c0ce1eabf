"""Arithmetic whose result bits do not depend on the machine (issue #15).

A particle filter amplifies a one-ulp difference into a different trajectory within a few
frames, so everything on the path from the images to the resampling indices must give the same
bits on every CPU and thread count. Three things in NumPy/SciPy do not:

* BLAS (``@``, ``np.dot``, ``np.linalg.norm`` of a vector, scipy's solvers): OpenBLAS picks its
  kernels at run time (Haswell/Zen, SkylakeX, ...; with or without FMA) and sums in a
  kernel-dependent order;
* NumPy's SIMD-dispatched transcendental loops: ``np.exp``, ``np.log``, ``np.arcsin`` of float64
  give different last bits with AVX-512 (``X86_V4``) than with AVX2;
* LAPACK (``scipy.optimize.least_squares``, ``np.linalg.eigh``), which is BLAS underneath.

The helpers here use only element-wise IEEE operations (``+ - * /``, ``sqrt``: correctly
rounded everywhere), reductions in a fixed order, and the C library's ``exp``/``log`` one
element at a time (compiled by numba without ``fastmath``, so LLVM neither reorders nor fuses).

This module is the package's lowest layer: it imports nothing from eetrack.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["exp", "least_singular_vectors", "logsumexp", "matmul3", "pairwise_sum",
           "transform_points"]


@njit(cache=True, nogil=True)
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


@njit(cache=True, nogil=True)
def _block_sum(a, start, n):
    """NumPy's sum of a run of at most 128 values: eight interleaved partial sums."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[start + i]
        return res
    r = np.empty(8)
    for j in range(8):
        r[j] = a[start + j]
    i = 8
    while i < n - (n % 8):
        for j in range(8):
            r[j] += a[start + i + j]
        i += 8
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    while i < n:
        res += a[start + i]
        i += 1
    return res


@njit(cache=True, nogil=True)
def pairwise_sum(a, start, n):
    """``np.sum(a[start:start + n])`` of a float64 vector, in NumPy's summation order.

    NumPy adds a contiguous vector pairwise: runs below 8 one by one, runs up to 128 in eight
    interleaved partial sums, longer runs as the sum of two halves (the first a multiple of 8
    long). The same tree, walked with an explicit stack (numba cannot cache recursion), gives
    the same bits in compiled code; ``np.sum`` is ``0.0 +`` this.
    """
    if n <= 128:
        return _block_sum(a, start, n)
    depth = 64
    first, size, stage = (np.empty(depth, np.int64), np.empty(depth, np.int64),
                          np.zeros(depth, np.int64))
    values = np.empty(depth)
    top, n_values = 0, 0
    first[0], size[0] = start, n
    while top >= 0:
        if size[top] <= 128:  # a leaf
            values[n_values] = _block_sum(a, first[top], size[top])
            n_values += 1
            top -= 1
            continue
        half = size[top] // 2
        half -= half % 8
        if stage[top] < 2:  # visit the left, then the right half
            child_first = first[top] + (half if stage[top] == 1 else 0)
            child_size = half if stage[top] == 0 else size[top] - half
            stage[top] += 1
            top += 1
            first[top], size[top], stage[top] = child_first, child_size, 0
            continue
        n_values -= 1  # both halves done: left + right
        values[n_values - 1] = values[n_values - 1] + values[n_values]
        top -= 1
    return values[0]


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


def least_singular_vectors(A: np.ndarray) -> np.ndarray:
    """The unit ``h`` minimising ``|A h|`` of every matrix of a stack, without BLAS or LAPACK.

    The eigenvector of the smallest eigenvalue of ``A^T A``, which ``np.linalg.eigh`` gives with
    LAPACK (OpenBLAS's kernels, chosen per CPU). Here ``A^T A`` is summed in a fixed order and
    diagonalised by cyclic Jacobi rotations, which converge to full accuracy for symmetric
    matrices (sweeps until no off-diagonal entry is above 1e-18 of its diagonal neighbours).

    Parameters
    ----------
    A : array_like of shape (N, m, n)

    Returns
    -------
    ndarray of shape (N, n)
        Unit vectors, each with the sign that makes its largest entry (by magnitude) positive.
    """
    A = np.ascontiguousarray(A, dtype=np.float64)
    out = np.empty((A.shape[0], A.shape[2]))
    _least_singular_vectors(A, out)
    return out


@njit(cache=True, nogil=True)
def _least_singular_vectors(A, out):
    """:func:`least_singular_vectors` into ``out`` (N, n)."""
    N, m, n = A.shape
    M = np.empty((n, n))
    V = np.empty((n, n))
    for k in range(N):
        for i in range(n):
            for j in range(n):
                s = 0.0
                for r in range(m):
                    s += A[k, r, i] * A[k, r, j]
                M[i, j] = s
                V[i, j] = 1.0 if i == j else 0.0
        _jacobi(M, V)
        best = 0
        for i in range(1, n):
            if M[i, i] < M[best, best]:
                best = i
        big = 0
        for i in range(1, n):
            if abs(V[i, best]) > abs(V[big, best]):
                big = i
        sign = 1.0 if V[big, best] >= 0.0 else -1.0
        for i in range(n):
            out[k, i] = sign * V[i, best]


@njit(cache=True, nogil=True)
def _jacobi(M, V, max_sweeps=60):
    """Diagonalise the symmetric ``M`` in place by cyclic Jacobi rotations; ``V`` collects them.

    Each rotation zeroes ``M[p, q]`` (the textbook formulation: ``t = sign(theta) / (|theta| +
    sqrt(theta^2 + 1))``); afterwards the columns of ``V`` are the eigenvectors of the input and
    the diagonal of ``M`` its eigenvalues.
    """
    n = M.shape[0]
    for _ in range(max_sweeps):
        rotated = False
        for p in range(n - 1):
            for q in range(p + 1, n):
                apq = M[p, q]
                if abs(apq) <= 1e-18 * (abs(M[p, p]) + abs(M[q, q])) or apq == 0.0:
                    M[p, q] = M[q, p] = 0.0
                    continue
                rotated = True
                theta = (M[q, q] - M[p, p]) / (2.0 * apq)
                t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / np.sqrt(t * t + 1.0)
                s = t * c
                for r in range(n):  # columns p and q, then rows p and q
                    mrp, mrq = M[r, p], M[r, q]
                    M[r, p], M[r, q] = c * mrp - s * mrq, s * mrp + c * mrq
                for r in range(n):
                    mpr, mqr = M[p, r], M[q, r]
                    M[p, r], M[q, r] = c * mpr - s * mqr, s * mpr + c * mqr
                for r in range(n):
                    vrp, vrq = V[r, p], V[r, q]
                    V[r, p], V[r, q] = c * vrp - s * vrq, s * vrp + c * vrq
        if not rotated:
            return
