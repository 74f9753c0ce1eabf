"""A body's pixels in one view, drawn coarsely from its joints: the 10 segments as thick lines.

Cheaper than projecting the cones (:mod:`eetrack.geometry.projection`) and enough where only
roughly where a person covers the image matters: which joints of a rendered person another one
hides (:mod:`eetrack.synthetic.detections`).
"""

from __future__ import annotations

import cv2
import numpy as np

from eetrack.geometry.body import PART_JOINTS
from eetrack.geometry.cameras import Camera

__all__ = ["body_mask"]


def body_mask(joints: np.ndarray, camera: Camera, width_m: float) -> tuple[np.ndarray, float]:
    """The pixels of a body in one camera, and its distance from the camera.

    Parameters
    ----------
    joints : ndarray of shape (15, 3)
        Metres, world; NaN where unknown (segments with an unknown end are not drawn).
    camera : Camera
    width_m : float
        Width of every segment, metres (drawn at the body's median depth).

    Returns
    -------
    mask : ndarray of shape (H, W) bool
    depth : float
        The median depth of the known joints in front of the camera (inf where none is).
    """
    mask = np.zeros((camera.height, camera.width), np.uint8)
    known = np.all(np.isfinite(joints), axis=1)
    if not known.any():
        return mask > 0, np.inf
    pixels = np.full((len(joints), 2), np.nan)
    depth = np.full(len(joints), np.nan)
    pixels[known], depth[known] = camera.project(joints[known], return_depth=True)
    front = known & (depth > 0.1)
    if not front.any():
        return mask > 0, np.inf
    distance = float(np.median(depth[front]))
    width = max(int(round(width_m * camera.K[0, 0] / distance)), 1)
    limit = 4 * max(camera.size)  # OpenCV's integer coordinates: clip far-off points
    for a, b in PART_JOINTS:
        if front[a] and front[b]:
            pa, pb = (tuple(int(v) for v in np.clip(np.round(pixels[k]), -limit, limit))
                      for k in (a, b))
            cv2.line(mask, pa, pb, 1, width)
    return mask > 0, distance
