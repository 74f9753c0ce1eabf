"""Simulated 2D detections of rendered people: their true joints projected, occlusions removed.

Not a detector: it gives tests and experiments detections of several people whose errors are
known, in the BODY_25B layout (OpenPose as Pose2Sim runs it, one ``people[]`` entry per person),
so that the association and the per-person tracking can be measured apart from a detector's
mistakes. A joint is absent in a view where another person's body, nearer to the camera, covers
its pixel (:func:`eetrack.geometry.body_mask.body_mask`, segments :data:`LIMB_WIDTH_M` wide); a
person with fewer than :data:`MIN_SEEN` joints left is not detected in that view. The people are
listed in a random order per view and frame, as a detector would; pixel noise is Gaussian.
"""

from __future__ import annotations

import numpy as np

from eetrack.geometry.body import JOINT_NAMES
from eetrack.geometry.body_mask import body_mask
from eetrack.geometry.cameras import Camera
from eetrack.io.keypoint_layouts import JOINT_SOURCES, LAYOUTS
from eetrack.io.keypoints import Keypoints2D

__all__ = ["simulated_people_keypoints"]

LAYOUT = "body_25b"
#: Width of a limb in the occlusion test, metres.
LIMB_WIDTH_M = 0.14
#: Fewest visible joints of a detected person.
MIN_SEEN = 6
#: Confidence of every detected keypoint.
CONFIDENCE = 0.9


def _visible(people_t: np.ndarray, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (P, 15, 2) and visibility (P, 15) of every person in one view and frame."""
    P = len(people_t)
    pixels = np.full((P, len(JOINT_NAMES), 2), np.nan)
    depth = np.full((P, len(JOINT_NAMES)), np.nan)
    shown = np.isfinite(people_t).all(axis=(1, 2))
    for p in np.flatnonzero(shown):
        pixels[p], depth[p] = camera.project(people_t[p], return_depth=True)
    w, h = camera.size
    inside = shown[:, None] & (depth > 0) & (pixels[..., 0] >= 0) & (pixels[..., 0] < w) \
        & (pixels[..., 1] >= 0) & (pixels[..., 1] < h)
    visible = inside.copy()
    u = np.clip(np.round(np.nan_to_num(pixels[..., 0])).astype(int), 0, w - 1)
    v = np.clip(np.round(np.nan_to_num(pixels[..., 1])).astype(int), 0, h - 1)
    bodies = [body_mask(people_t[q], camera, LIMB_WIDTH_M) if shown[q] else (None, np.inf)
              for q in range(P)]
    for q in np.flatnonzero(shown):
        body, distance = bodies[q]
        for p in np.flatnonzero(shown):
            if bodies[p][1] > distance:  # the people behind q
                visible[p] &= ~body[v[p], u[p]]
    return pixels, visible


def simulated_people_keypoints(people: np.ndarray, cameras: list[Camera],
                               rng: np.random.Generator, noise_px: float = 1.5) -> Keypoints2D:
    """Detections (T, C, M, 25) of the people (P, T, 15, 3) in every camera (module docstring).

    Parameters
    ----------
    people : ndarray of shape (P, T, 15, 3)
        NaN where a person is not in the scene.
    cameras : list of Camera
    rng : numpy.random.Generator
        Draws the noise and the order of the people.
    noise_px : float

    Returns
    -------
    Keypoints2D
        Detector ``"simulated"``; M = P (views that detect fewer are padded).
    """
    names = LAYOUTS[LAYOUT]
    P, T = people.shape[:2]
    C = len(cameras)
    index = [(j, names.index(JOINT_SOURCES[LAYOUT][joint][0]))
             for j, joint in enumerate(JOINT_NAMES) if len(JOINT_SOURCES[LAYOUT][joint]) == 1]
    xy = np.full((T, C, P, len(names), 2), np.nan)
    confidence = np.zeros((T, C, P, len(names)))
    for t in range(T):
        for c, cam in enumerate(cameras):
            pixels, visible = _visible(people[:, t], cam)
            seen = [p for p in range(P) if visible[p].sum() >= MIN_SEEN]
            for m, p in enumerate(rng.permutation(np.array(seen, dtype=int))):
                noisy = pixels[p] + rng.normal(0.0, noise_px, pixels[p].shape)
                for j, k in index:
                    if visible[p, j]:
                        xy[t, c, m, k], confidence[t, c, m, k] = noisy[j], CONFIDENCE
    return Keypoints2D(xy, confidence, LAYOUT, names, tuple(c.name for c in cameras),
                       "simulated")
