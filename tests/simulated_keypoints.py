"""A simulated 2D detector for tests: ground-truth joints projected, with seeded pixel noise.

It is not a detector: it lets tests check the keypoint machinery (triangulation, the automatic
start, the keypoint term, recovery) against known truth. The detections are written in the
BODY_25B layout (OpenPose as Pose2Sim runs it) or another; its keypoints that are not among the
15 joints (eyes, ears, feet, nose) are absent, and so is a joint the layout makes of several.
"""

import numpy as np

from eetrack.geometry.body import JOINT_NAMES
from eetrack.io.keypoint_layouts import JOINT_SOURCES, LAYOUTS
from eetrack.io.keypoints import Keypoints2D

LAYOUT = "body_25b"


def simulated_keypoints(cameras, joints, rng, noise_px=1.5, head=True,
                        layout=LAYOUT) -> Keypoints2D:
    """Detections (T, C, 1, K) of known joints (T, 15, 3) in every camera.

    Parameters
    ----------
    head : bool
        Whether the head top is detected (False: like BlazePose, which has none).
    layout : str
        A layout of :data:`eetrack.io.keypoint_layouts.LAYOUTS` (K keypoints).
    """
    names = LAYOUTS[layout]
    T, C = len(joints), len(cameras)
    xy = np.full((T, C, 1, len(names), 2), np.nan)
    conf = np.zeros((T, C, 1, len(names)))
    for j, joint in enumerate(JOINT_NAMES):
        sources = JOINT_SOURCES[layout][joint]
        if len(sources) != 1 or (joint == "head" and not head):
            continue  # the pelvis is the mean of the two hips in BODY_25B
        k = names.index(sources[0])
        for c, cam in enumerate(cameras):
            xy[:, c, 0, k] = cam.project(joints[:, j]) + rng.normal(0, noise_px, (T, 2))
            conf[:, c, 0, k] = 0.9
    return Keypoints2D(xy, conf, layout, names, tuple(c.name for c in cameras), "simulated")


def unsynchronised_keypoints(cameras, camera_joints, rng, noise_px=1.5) -> Keypoints2D:
    """Detections (T, C, 1, 25) of each camera's own joints (C, T, 15, 3): cameras out of step."""
    parts = [simulated_keypoints([cam], joints, rng, noise_px)
             for cam, joints in zip(cameras, camera_joints, strict=True)]
    return Keypoints2D(np.concatenate([p.xy for p in parts], axis=1),
                       np.concatenate([p.confidence for p in parts], axis=1), LAYOUT,
                       LAYOUTS[LAYOUT], tuple(c.name for c in cameras), "simulated")


def blackout(keypoints: Keypoints2D, frames, cameras=None) -> Keypoints2D:
    """``keypoints`` with nothing detected in ``frames`` of ``cameras`` (default: all)."""
    xy, conf = keypoints.xy.copy(), keypoints.confidence.copy()
    cams = slice(None) if cameras is None else cameras
    for t in frames:
        xy[t, cams], conf[t, cams] = np.nan, 0.0
    return Keypoints2D(xy, conf, keypoints.layout, keypoints.names, keypoints.camera_names,
                       keypoints.detector)
