"""Rendering the synthetic subject by ray casting, and the camera sensor's blur and noise.

Every pixel has a unit viewing ray ``d`` from the camera centre ``C`` (:func:`pixel_rays`, through
:meth:`eetrack.geometry.cameras.Camera.rays`, so lens distortion is exact). An ellipsoid with
centre ``c``, axes ``F`` (columns) and radii ``r`` is the unit sphere in the coordinates
``p = M (X - c)``, ``M = diag(1/r) F^T``; the ray hits it at the smallest positive root of
``|M (C - c) + s M d|^2 = 1``. Only the rays inside the ellipsoid's projected bounding box are
tested; a z-buffer keeps the nearest hit. The surface normal ``M^T p`` gives Lambertian shading
(a fixed light plus ambient); clothing colours per body region carry stripes and band-limited
noise evaluated in segment-fixed coordinates, so the texture moves with the body.

:func:`render_frame` composites the body (:func:`eetrack.synthetic.subject.body_ellipsoids`) over
a background image such as :func:`eetrack.synthetic.room.room_background`;
:func:`sensor_effects` then blurs it mildly and adds Gaussian sensor noise.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

from eetrack.geometry.cameras import Camera
from eetrack.shapes import check_shape
from eetrack.synthetic.subject import (
    REGION_INDEX,
    REGIONS,
    Ellipsoids,
    SubjectAppearance,
    body_ellipsoids,
)

__all__ = ["pixel_rays", "render_frame", "sensor_effects"]

#: Direction towards the light (world, Z up) and the ambient and diffuse shares.
LIGHT_DIRECTION = np.array([0.35, 0.25, 1.0]) / np.linalg.norm([0.35, 0.25, 1.0])
AMBIENT, DIFFUSE = 0.42, 0.68


def pixel_rays(camera: Camera) -> np.ndarray:
    """Unit viewing rays of all pixels (world frame), computed once per camera.

    Parameters
    ----------
    camera : Camera

    Returns
    -------
    ndarray of shape (H, W, 3)
        ``camera.centre + s * rays[v, u]`` projects to pixel ``(u, v)``.
    """
    u, v = np.meshgrid(np.arange(camera.width, dtype=np.float64),
                       np.arange(camera.height, dtype=np.float64))
    return camera.rays(np.stack([u, v], axis=-1))


def _screen_boxes(ell: Ellipsoids, camera: Camera) -> np.ndarray:
    """Pixel bounding boxes ``(u0, u1, v0, v1)`` (half-open) of every ellipsoid, shape (E, 4)."""
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, 8).T  # (8, 3)
    corners = ell.centres[:, None] + np.einsum("eij,ekj->eki", ell.frames,
                                               signs * ell.radii[:, None])
    pix, depth = camera.project(corners, return_depth=True)
    w, h = camera.size
    lo = np.floor(pix.min(axis=1)).astype(np.int64) - 1
    hi = np.ceil(pix.max(axis=1)).astype(np.int64) + 2
    near = (depth < 0.05).any(axis=1)  # a box reaching behind the camera: test everything
    lo[near], hi[near] = 0, (w, h)
    return np.stack([np.clip(lo[:, 0], 0, w), np.clip(hi[:, 0], 0, w),
                     np.clip(lo[:, 1], 0, h), np.clip(hi[:, 1], 0, h)], axis=1)


def _cast(ell: Ellipsoids, camera: Camera, rays: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest ellipsoid along every pixel ray.

    Returns
    -------
    depth : ndarray of shape (H, W)
        Distance along the ray (metres), inf where no ellipsoid is hit.
    index : ndarray of shape (H, W) of int
        Ellipsoid index, -1 where none is hit.
    to_unit : ndarray of shape (E, 3, 3)
        ``M = diag(1/r) F^T`` of every ellipsoid.
    """
    h, w = rays.shape[:2]
    depth = np.full((h, w), np.inf)
    index = np.full((h, w), -1, dtype=np.int64)
    to_unit = ell.frames.transpose(0, 2, 1) / ell.radii[:, :, None]
    origins = np.einsum("eij,ej->ei", to_unit, camera.centre - ell.centres)
    for e, (u0, u1, v0, v1) in enumerate(_screen_boxes(ell, camera)):
        if u1 <= u0 or v1 <= v0:
            continue
        d = rays[v0:v1, u0:u1] @ to_unit[e].T
        a = np.sum(d * d, axis=-1)
        half_b = d @ origins[e]
        c = origins[e] @ origins[e] - 1.0
        disc = half_b * half_b - a * c
        hit = disc > 0
        s = np.where(hit, (-half_b - np.sqrt(np.where(hit, disc, 0.0))) / a, np.inf)
        zbuf = depth[v0:v1, u0:u1]
        closer = (s > 0) & (s < zbuf)
        zbuf[closer] = s[closer]
        index[v0:v1, u0:u1][closer] = e
    return depth, index, to_unit


@lru_cache(maxsize=64)
def _texture_waves(seed: int, n_waves: int = 6) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Noise waves of every region: wave vectors (R, K, 3) rad/m, phases (R, K), amplitudes."""
    rng = np.random.default_rng(seed)
    R = len(REGIONS)
    directions = rng.normal(size=(R, n_waves, 3))
    directions /= np.linalg.norm(directions, axis=-1, keepdims=True)
    wavelength_m = rng.uniform(0.015, 0.15, (R, n_waves))
    vectors = directions * (2 * np.pi / wavelength_m)[..., None]
    strength = np.array([0.08, 0.12, 0.04, 0.15, 0.06, 0.04])  # per region, REGIONS order
    amplitudes = strength[:, None] * rng.uniform(0.5, 1.0, (R, n_waves)) / np.sqrt(n_waves)
    return vectors, rng.uniform(0, 2 * np.pi, (R, n_waves)), amplitudes


def _shade(ell: Ellipsoids, to_unit: np.ndarray, subject: SubjectAppearance, eye: np.ndarray,
           rays: np.ndarray, depth: np.ndarray, index: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray]:
    """Colours of the body pixels: ``(pixels (N, 2) as (v, u), colours (N, 3) BGR floats)``."""
    v, u = np.nonzero(index >= 0)
    e = index[v, u]
    d = rays[v, u]
    X = eye + depth[v, u][:, None] * d
    p = np.einsum("nij,nj->ni", to_unit[e], X - ell.centres[e])  # on the unit sphere
    normal = np.einsum("nij,nj->ni", ell.frames[e], p / ell.radii[e])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    q = np.einsum("nji,nj->ni", ell.texture_frames[e], X - ell.texture_origins[e])
    region = ell.regions[e].copy()
    head = region == REGION_INDEX["head"]
    hair = head & (p[:, 2] - 0.45 * p[:, 0] > subject.hairline)
    region[hair] = REGION_INDEX["hair"]
    vectors, phases, amplitudes = _texture_waves(subject.texture_seed)
    noise = np.sum(amplitudes[region] * np.sin(np.einsum("nkj,nj->nk", vectors[region], q)
                                               + phases[region]), axis=1)
    shirt = region == REGION_INDEX["shirt"]
    stripes = np.zeros_like(noise)
    stripes[shirt] = subject.stripe_contrast * np.tanh(
        3.0 * np.sin(2 * np.pi * q[shirt, 2] / subject.stripe_period_m))
    light = AMBIENT + DIFFUSE * np.clip(normal @ LIGHT_DIRECTION, 0.0, None)
    colour = subject.colours()[region] * ((1.0 + noise + stripes) * light)[:, None]
    return np.stack([v, u], axis=1), colour


def render_frame(joints: np.ndarray, camera: Camera, subject: SubjectAppearance,
                 background: np.ndarray, rays: np.ndarray | None = None) -> np.ndarray:
    """Render the subject in one pose over a background image (no sensor noise).

    Parameters
    ----------
    joints : ndarray of shape (15, 3)
        Joint positions, metres, world (docs/conventions.md order).
    camera : Camera
    subject : SubjectAppearance
    background : ndarray of shape (H, W, 3), uint8
        BGR image of the empty scene (e.g. :func:`eetrack.synthetic.room.room_background`).
    rays : ndarray of shape (H, W, 3), optional
        :func:`pixel_rays` of the camera; pass it when rendering many frames.

    Returns
    -------
    ndarray of shape (H, W, 3), uint8
        BGR image.
    """
    w, h = camera.size
    if background.shape != (h, w, 3) or background.dtype != np.uint8:
        raise ValueError(f"background must be uint8 of shape {(h, w, 3)} for camera "
                         f"{camera.name!r}, got {background.dtype} {background.shape}")
    rays = pixel_rays(camera) if rays is None else rays
    check_shape(rays, (h, w, 3), "rays")
    ell = body_ellipsoids(joints, subject)
    depth, index, to_unit = _cast(ell, camera, rays)
    pixels, colour = _shade(ell, to_unit, subject, camera.centre, rays, depth, index)
    image = background.copy()
    image[pixels[:, 0], pixels[:, 1]] = np.clip(colour + 0.5, 0, 255).astype(np.uint8)
    return image


def sensor_effects(image: np.ndarray, rng: np.random.Generator, noise_sigma: float = 3.0,
                   blur_sigma_px: float = 0.7) -> np.ndarray:
    """Mild optical blur, then Gaussian sensor noise.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8
    rng : numpy.random.Generator
    noise_sigma : float
        Standard deviation of the noise, grey levels.
    blur_sigma_px : float
        Standard deviation of the Gaussian blur, pixels (0: none).

    Returns
    -------
    ndarray of shape (H, W, 3), uint8
    """
    out = cv2.GaussianBlur(image, (0, 0), blur_sigma_px) if blur_sigma_px > 0 else image
    noisy = out + noise_sigma * rng.standard_normal(out.shape, dtype=np.float32)
    return np.clip(noisy + 0.5, 0, 255).astype(np.uint8)
