r"""The eigen-template energy ``d_a`` of raw limb patches, in one compiled pass per patch.

:meth:`eetrack.observation.limbs.appearance.EigenTemplate.energy` scores *normalised* patches
(:func:`eetrack.observation.limbs.patches.normalise_patches`: zero mean, unit norm) by the distance
in
and from feature space of Moghaddam and Pentland, ``d_a = (DIFS + DFFS) / D``, with ``x_c = x_n -
mu`` and ``y = Phi^T x_c``::

    DIFS = sum_i y_i^2 / lambda_i,    DFFS = |x_c - Phi y|^2 / rho.

The limb filters score thousands of patches a frame, and writing the normalised, the centred and
the reconstructed patches costs more than the arithmetic. :func:`raw_patch_energies` computes the
same from the raw grey levels ``x`` of a patch, without writing any of them. With ``z = x -
mean(x)`` and ``n = |z|`` (``x_n = z / n``, or 0 for a patch without contrast, ``n`` below
:data:`eetrack.observation.limbs.patches.MIN_CONTRAST`), and since the columns of ``Phi`` are
orthonormal::

    y = Phi^T z / n - Phi^T mu,
    |x_c|^2 = |x_n|^2 - 2 mu . z / n + |mu|^2,
    |x_c - Phi y|^2 = |x_c|^2 - |y|^2.

So one pass over a patch gives its mean, a second its norm and the K + 1 dot products ``Phi^T z``
and ``mu . z`` (in float32, as the BLAS products of :meth:`EigenTemplate.energy`; the sums may be
reassociated, i.e. vectorised); the rest is K-sized arithmetic in float64. The value equals
:meth:`EigenTemplate.energy` of the normalised patch up to float32 rounding (relative 1e-5,
tested).
"""

from __future__ import annotations

import weakref

import numpy as np
from numba import njit

from eetrack.observation.limbs.appearance import EigenTemplate
from eetrack.observation.limbs.patches import MIN_CONTRAST

__all__ = ["raw_patch_energies"]

#: per template: (Phi^T and mu as rows (K + 1, D) float32, Phi^T mu (K,), |mu|^2)
_TABLES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _tables(template: EigenTemplate) -> tuple[np.ndarray, np.ndarray, float]:
    tables = _TABLES.get(template)
    if tables is None:
        phi = template.components.astype(np.float64)
        mu = template.mean.astype(np.float64)
        rows = np.ascontiguousarray(np.vstack([template.components.T, template.mean[None]]),
                                    dtype=np.float32)
        tables = _TABLES[template] = (rows, phi.T @ mu, float(mu @ mu))
    return tables


def raw_patch_energies(raw: np.ndarray, template: EigenTemplate,
                       out: np.ndarray | None = None) -> np.ndarray:
    """``d_a`` of raw patches: ``template.energy`` of the normalised patches.

    Parameters
    ----------
    raw : ndarray of shape (N, D) float32, C-contiguous
        Grey levels of N patches cut with the template's size (not normalised).
    template : EigenTemplate
        Its components must be orthonormal (as :func:`fit_eigen_template` makes them).
    out : ndarray of shape (N,) float64, optional
        Receives the energies.

    Returns
    -------
    ndarray of shape (N,)
    """
    raw = np.ascontiguousarray(raw, dtype=np.float32)
    if raw.ndim != 2 or raw.shape[1] != template.D:
        raise ValueError(f"{template.limb_type} patches must have shape (N, {template.D}), got "
                         f"{raw.shape}")
    if out is None:
        out = np.empty(raw.shape[0])
    rows, phi_mu, mu2 = _tables(template)
    _energies(raw, rows, phi_mu, template.eigenvalues, mu2, template.rho, MIN_CONTRAST, out)
    return out


@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _energies(raw, rows, phi_mu, eigenvalues, mu2, rho, min_norm, out):
    """The module docstring's formulas, one patch after the other.

    Divided by ``lambda_i`` and ``rho``, not multiplied by their inverses, as
    :meth:`EigenTemplate.energy` does: a degenerate template (blank training patches, denormal
    eigenvalues) then gives 0, not 0 times infinity.
    """
    N, D = raw.shape
    K = phi_mu.shape[0]
    z = np.empty(D, dtype=np.float32)
    for i in range(N):
        s = np.float32(0.0)
        for d in range(D):
            s += raw[i, d]
        m = np.float32(s / D)
        n2 = np.float32(0.0)
        for d in range(D):
            v = raw[i, d] - m
            z[d] = v
            n2 += v * v
        norm = np.sqrt(np.float64(n2))
        inv = 1.0 / norm if norm >= min_norm else 0.0
        mu_z = np.float32(0.0)
        for d in range(D):
            mu_z += z[d] * rows[K, d]
        xc2 = np.float64(n2) * inv * inv - 2.0 * np.float64(mu_z) * inv + mu2
        difs = 0.0
        y2 = 0.0
        for k in range(K):
            a = np.float32(0.0)
            for d in range(D):
                a += z[d] * rows[k, d]
            y = np.float64(a) * inv - phi_mu[k]
            difs += y * y / eigenvalues[k]
            y2 += y * y
        out[i] = (difs + max(xc2 - y2, 0.0) / rho) / D
