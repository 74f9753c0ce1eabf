"""Limb patches for the eigen-templates of section 3.2, cut along the projected limb.

A limb projects to the pixel segment from its proximal end ``c0``
(elbow, knee) to its distal end ``c1`` (wrist, ankle) with a pixel radius ``rho``. With the unit
axis ``u = (c1 - c0) / |c1 - c0|`` and the normal ``n = (u_y, -u_x)``, patch pixel (row i,
column j) of an ``h x w`` patch samples the image at::

    c0 + a_i (c1 - c0) + b_j m rho n,   a_i = (i + 1/2) / h,   b_j = 2 (j + 1/2) / w - 1

so the patch covers the limb's length and ``2 m rho`` across (``m`` the margin, 1.2 by default:
a strip of background on both sides carries the limb's outline), with the axis vertical and the
proximal end at the top. ``(c0, c1) -> (top, bottom)`` is a rotation, not a reflection: a limb
drawn downwards in the image gives the image's own pixels. The grey levels (OpenCV's BGR -> grey
weights) are read by one bilinear :func:`cv2.remap` of all patches at once; samples outside the
image read the nearest edge pixel, and :func:`limb_patches` can return the fraction of samples
inside the image. Every patch is then shifted to zero mean and scaled to unit Euclidean norm,
which removes the brightness and contrast of the illumination (an affine change of grey levels
``g -> alpha g + beta``, ``alpha > 0``, leaves the patch unchanged); a patch without contrast stays
all zeros.

The sample maps are built by one compiled pass (float32, in the order of the NumPy expressions
they replace, so the values are the same bits); :func:`cv2.remap` reads the grey levels.
"""

from __future__ import annotations

import cv2
import numpy as np
from numba import njit

from eetrack.shapes import check_shape

__all__ = ["MIN_CONTRAST", "PATCH_MARGIN", "PATCH_SIZE", "check_patch_size", "cut_patches",
           "grey_image", "limb_patches", "normalise_patches"]

#: default patch ``(height, width)`` in pixels: height along the limb axis
PATCH_SIZE: tuple[int, int] = (32, 16)
#: default patch width over the limb's diameter (its larger pixel radius, times 2)
PATCH_MARGIN = 1.2
#: cv2.remap takes maps of fewer than SHRT_MAX rows
_REMAP_MAX_ROWS = 32766
#: patches whose grey-level norm after mean removal is below this stay zero (no contrast)
MIN_CONTRAST = 1e-3


def grey_image(image: np.ndarray) -> np.ndarray:
    """Grey levels of an image as float32.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3) uint8 BGR, or (H, W)
        A colour frame (converted with OpenCV's grey weights) or grey levels of any real dtype.

    Returns
    -------
    ndarray of shape (H, W), float32
    """
    image = np.asarray(image)
    if image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8:
        return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).astype(np.float32)
    if image.ndim == 2 and (np.issubdtype(image.dtype, np.floating)
                            or np.issubdtype(image.dtype, np.integer)):
        return np.ascontiguousarray(image, dtype=np.float32)
    raise ValueError(f"image must be (H, W, 3) uint8 BGR or (H, W) grey, got {image.dtype} "
                     f"{image.shape}")


def check_patch_size(size) -> tuple[int, int]:
    """``(height, width)`` of a patch as two ints >= 2, or ValueError."""
    h, w = (int(v) for v in size)
    if h < 2 or w < 2 or (h, w) != tuple(size):
        raise ValueError(f"patch size must be two integers (height, width) >= 2, got {size}")
    return h, w


def limb_patches(image: np.ndarray, proximal: np.ndarray, distal: np.ndarray,
                 radius_px: np.ndarray, size: tuple[int, int] = PATCH_SIZE,
                 margin: float = PATCH_MARGIN, return_inside: bool = False
                 ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Cut limb patches in canonical orientation, grey, zero mean and unit norm.

    See the module docstring for the sampling grid. All patches come from one bilinear
    :func:`cv2.remap` of a stacked map (2400 patches of 32 x 16 in about 10 ms).

    Parameters
    ----------
    image : ndarray of shape (H, W, 3) uint8 BGR, or (H, W)
        The frame; pass :func:`grey_image` of it when cutting several batches from one frame.
    proximal, distal : ndarray of shape (N, 2)
        Pixel positions of the limb's proximal (top of the patch) and distal end.
    radius_px : ndarray of shape (N,)
        The limb's pixel radius (the larger of its two ends).
    size : (int, int)
        Patch ``(height, width)``.
    margin : float
        Patch width over the limb's diameter ``2 radius_px``.
    return_inside : bool
        Also return the fraction of samples inside the image.

    Returns
    -------
    patches : ndarray of shape (N, height * width), float32
        Row-major patches; zero for limbs with non-finite ends or radius.
    inside : ndarray of shape (N,), only with ``return_inside``
        Fraction of each patch's samples inside the image (0 for non-finite limbs); samples
        outside read the nearest edge pixel.
    """
    grey = grey_image(image)
    h, w = check_patch_size(size)
    proximal = np.asarray(proximal, dtype=np.float64)
    N = proximal.shape[0] if proximal.ndim == 2 else 0
    patches = np.empty((N, h * w), dtype=np.float32)
    maps = np.empty((2, N, h * w), dtype=np.float32)
    inside = cut_patches(grey, proximal, distal, radius_px, (h, w), margin, patches, maps)
    if return_inside:
        return patches, inside
    return patches


def cut_patches(image, proximal, distal, radius_px, size, margin, out, maps,
                normalise: bool = True) -> np.ndarray:
    """:func:`limb_patches` into given arrays.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3) uint8 BGR, or (H, W)
        The frame (best its :func:`grey_image`).
    proximal, distal, radius_px, size, margin
        As for :func:`limb_patches`.
    out : ndarray of shape (N, height * width) float32, C-contiguous
        Receives the patches.
    maps : ndarray of shape (2, M, height * width) float32, M >= N, C-contiguous
        Scratch for the :func:`cv2.remap` maps.
    normalise : bool
        Normalise the patches (:func:`normalise_patches`); False leaves the raw grey levels
        (0 for a limb that is not finite), for :func:`eetrack.observation.limbs.patch_energy.
        raw_patch_energies`.

    Returns
    -------
    ndarray of shape (N,)
        The fraction of each patch's samples inside the image.
    """
    grey = grey_image(image)
    H, W = grey.shape
    h, w = check_patch_size(size)
    proximal = np.asarray(proximal, dtype=np.float64)
    distal = np.asarray(distal, dtype=np.float64)
    radius_px = np.asarray(radius_px, dtype=np.float64)
    if proximal.ndim != 2 or proximal.shape[1] != 2 or distal.shape != proximal.shape:
        raise ValueError(f"proximal and distal must both have shape (N, 2), got "
                         f"{proximal.shape} and {distal.shape}")
    check_shape(radius_px, proximal.shape[:1], "radius_px")
    if not margin > 0:
        raise ValueError(f"margin must be positive, got {margin}")
    N = proximal.shape[0]
    xs, ys = maps[0, :N], maps[1, :N]
    inside = np.empty(N)
    ok = np.empty(N, dtype=np.bool_)
    _patch_maps(np.ascontiguousarray(proximal), np.ascontiguousarray(distal),
                np.ascontiguousarray(radius_px), float(margin), h, w, H, W, xs, ys, inside, ok)
    for start in range(0, N, _REMAP_MAX_ROWS):
        rows = slice(start, start + _REMAP_MAX_ROWS)
        dst = out[rows]
        got = cv2.remap(grey, xs[rows], ys[rows], cv2.INTER_LINEAR, dst=dst,
                        borderMode=cv2.BORDER_REPLICATE)
        if got is not dst:  # cv2 wrote elsewhere
            dst[...] = got
    out[~ok] = 0.0
    if normalise:
        normalise_patches(out)
    return inside


@njit(cache=True, nogil=True)
def _patch_maps(proximal, distal, radius_px, margin, h, w, H, W, xs, ys, inside, ok):
    """The :func:`cv2.remap` maps of :func:`limb_patches`, clipped, with the inside fractions.

    The same bits as the NumPy expressions it replaces. Per limb, in float64: ``ok`` when its
    ends and radius are finite (else its ends and radius count as 0); the axis
    ``distal - proximal``, its length ``sqrt(ax^2 + ay^2)``, the unit axis ``u`` (``(0, 1)``
    for a length up to 1e-9) and the half-width vector ``(radius * margin) * (u_y, -u_x)``;
    then, rounded to float32, every sample ``(p0 + a_i axis) + b_j across`` (``a``, ``b`` the
    grid of the module docstring, rounded to float32), two float32 products and sums in that
    order. The inside test compares with the float32 bounds ``-0.5``, ``W - 0.5``,
    ``H - 0.5`` before the positions are clipped to ``[-1, W] x [-1, H]`` (NaN stays NaN, like
    :func:`numpy.clip`). Only the sign bit of a NaN position may differ from NumPy's (LLVM does
    not keep NaN signs); :func:`cv2.remap` reads the same pixel for either.

    Parameters
    ----------
    proximal, distal : ndarray of shape (N, 2) float64
        The limbs' ends, pixels.
    radius_px : ndarray of shape (N,) float64
    margin : float
    h, w : int
        Patch height and width.
    H, W : int
        Image height and width.
    xs, ys : ndarray of shape (N, h * w) float32
        Output: the clipped sample positions (x and y) of every patch pixel, row-major.
    inside : ndarray of shape (N,) float64
        Output: fraction of the samples inside the image, 0 where not ``ok``.
    ok : ndarray of shape (N,) bool
        Output: whether the limb's ends and radius are finite.
    """
    a = np.empty(h, dtype=np.float32)
    b = np.empty(w, dtype=np.float32)
    for i in range(h):
        a[i] = np.float32((i + 0.5) / h)
    for j in range(w):
        b[j] = np.float32(2 * (j + 0.5) / w - 1)
    # NumPy compares float32 with Python numbers and clips to them in float32
    lo, x_in, y_in = np.float32(-0.5), np.float32(W - 0.5), np.float32(H - 0.5)
    x_lo, x_hi, y_lo, y_hi = np.float32(-1), np.float32(W), np.float32(-1), np.float32(H)
    hw = h * w
    for n in range(proximal.shape[0]):
        px, py, dx, dy, r = proximal[n, 0], proximal[n, 1], distal[n, 0], distal[n, 1], \
            radius_px[n]
        ok[n] = (np.isfinite(px) and np.isfinite(py) and np.isfinite(dx) and np.isfinite(dy)
                 and np.isfinite(r))
        if not ok[n]:
            px = py = dx = dy = r = 0.0
        ax, ay = dx - px, dy - py
        length = np.sqrt(ax * ax + ay * ay)
        ux, uy = 0.0, 1.0
        if length > 1e-9:
            ux, uy = ax / length, ay / length
        half = r * margin
        p0x, p0y = np.float32(px), np.float32(py)
        axx, axy = np.float32(ax), np.float32(ay)
        acx, acy = np.float32(half * uy), np.float32(half * -ux)
        count = 0
        for i in range(h):
            base_x = p0x + a[i] * axx
            base_y = p0y + a[i] * axy
            row = i * w
            for j in range(w):  # branch-free, so that it vectorises
                x = base_x + b[j] * acx
                y = base_y + b[j] * acy
                count += (x >= lo) & (x <= x_in) & (y >= lo) & (y <= y_in)
                xs[n, row + j] = x_lo if x < x_lo else (x_hi if x > x_hi else x)
                ys[n, row + j] = y_lo if y < y_lo else (y_hi if y > y_hi else y)
        inside[n] = count / hw if ok[n] else 0.0


def normalise_patches(patches: np.ndarray) -> None:
    """Zero mean and unit norm per row, in place (rows without contrast become 0)."""
    patches -= patches.mean(axis=1, keepdims=True)
    norm = np.sqrt(np.einsum("nd,nd->n", patches, patches))
    patches *= np.where(norm >= MIN_CONTRAST, 1 / np.maximum(norm, MIN_CONTRAST), 0)[:, None]


