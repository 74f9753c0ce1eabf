"""Several people per image with the single-person BlazePose: one region per tracked person.

BlazePose's solutions API finds the most prominent person of an image. :func:`detect_people`
runs it where each person should be, frame by frame, in step with the association
(:class:`eetrack.observation.keypoints.association.PeopleAssociation`):

1. **Tracked people.** Every person the association tracks is projected into every view (where
   it is expected: ``PersonTrack.predicted``); the landmark model runs on that box, enlarged by
   :data:`REGION_MARGIN` (static mode: the detector runs in every region).
2. **People who enter.** The whole image, with the regions of the tracked people and of everyone
   found so far in this frame painted over (mid grey), is searched again, up to
   ``max_new`` times per image: each search finds at most one more person.

Detections that repeat one another (two regions that found the same person: median keypoint
distance under :data:`SAME_PERSON` of its size) are kept once. The result holds every detection
of every view (M people, padded), in recorded-resolution pixels like
:func:`eetrack.observation.keypoints.detectors.detect_sequence`; the association of these
detections (:func:`eetrack.observation.keypoints.association.associate`) gives back the
association that guided the regions. No person masks are made.
"""

from __future__ import annotations

import numpy as np
from tqdm.auto import tqdm

from eetrack.io.keypoint_layouts import LAYOUTS
from eetrack.io.keypoints import Keypoints2D, to_joints15
from eetrack.io.sequence import SequenceFolder
from eetrack.observation.keypoints.association import AssociationConfig, PeopleAssociation
from eetrack.observation.keypoints.detectors import LAYOUT, BlazePoseDetector

__all__ = ["PEOPLE_KEYPOINTS_FILE", "detect_people"]

#: Where a sequence keeps the detections of several people (``keypoints2d.npz`` keeps one).
PEOPLE_KEYPOINTS_FILE = "keypoints2d_people.npz"
#: A region is the projected body's bounding box grown by this fraction of its size each side.
REGION_MARGIN = 0.35
#: Two detections are the same person within this fraction of the body size (median distance).
SAME_PERSON = 0.15


def _box(points: np.ndarray, size: tuple[int, int], margin: float) -> tuple[int, ...] | None:
    """``(u0, v0, u1, v1)`` of points (N, 2) grown by ``margin``, clipped; None if empty."""
    points = points[np.all(np.isfinite(points), axis=1)]
    if len(points) < 2:
        return None
    lo, hi = points.min(axis=0), points.max(axis=0)
    grow = margin * (hi - lo).max()
    u0, v0 = np.maximum(np.floor(lo - grow), 0).astype(int)
    u1, v1 = np.minimum(np.ceil(hi + grow), size).astype(int)
    return (u0, v0, u1, v1) if u1 - u0 >= 16 and v1 - v0 >= 16 else None


def _in_region(detector: BlazePoseDetector, image: np.ndarray, box
               ) -> tuple[np.ndarray, np.ndarray]:
    """The detector on the box of the image, in the image's pixels."""
    u0, v0, u1, v1 = box
    xy, confidence = detector.detect(np.ascontiguousarray(image[v0:v1, u0:u1]))
    return xy + np.array([u0, v0]), confidence


def _is_new(xy: np.ndarray, found: list[np.ndarray]) -> bool:
    """Whether detection xy (K, 2) is none of ``found``."""
    known = np.all(np.isfinite(xy), axis=1)
    if known.sum() < 2:
        return False
    size = np.ptp(xy[known], axis=0).max()
    for other in found:
        both = known & np.all(np.isfinite(other), axis=1)
        if both.any() and np.median(np.linalg.norm(xy[both] - other[both], axis=1)) \
                < SAME_PERSON * size:
            return False
    return True


def _detect_view(detector, image, camera, predicted, max_new: int):
    """Every person of one image: in the predicted regions, then in the rest. Lists of arrays."""
    found_xy, found_conf = [], []
    boxes = []  # painted over before the search for people who enter
    for joints in predicted:
        pix, depth = camera.project(joints, return_depth=True)
        box = _box(np.where((depth > 0)[:, None], pix, np.nan), camera.size, REGION_MARGIN)
        if box is None:
            continue
        boxes.append(box)
        xy, confidence = _in_region(detector, image, box)
        if confidence.any() and _is_new(xy, found_xy):
            found_xy.append(xy)
            found_conf.append(confidence)
    masked = image.copy()
    for u0, v0, u1, v1 in boxes:
        masked[v0:v1, u0:u1] = 127
    for _ in range(max_new):
        xy, confidence = detector.detect(masked)
        box = _box(xy, camera.size, REGION_MARGIN)
        if not confidence.any() or not _is_new(xy, found_xy) or box is None:
            break
        found_xy.append(xy)
        found_conf.append(confidence)
        u0, v0, u1, v1 = box
        masked[v0:v1, u0:u1] = 127
    return found_xy, found_conf


def detect_people(sequence: SequenceFolder, config: AssociationConfig | None = None,
                  max_new: int = 4, progress: bool = False) -> Keypoints2D:
    """BlazePose keypoints of every person of every frame and camera (see the module docstring).

    Parameters
    ----------
    sequence : SequenceFolder
    config : AssociationConfig, optional
        Of the association that places the regions (the one the run uses afterwards).
    max_new : int
        Searches for people outside the tracked regions per image and frame.
    progress : bool

    Returns
    -------
    Keypoints2D
        Layout ``blazepose_33``, detector ``"mediapipe-regions"``, recorded-resolution pixels,
        ``xy`` of shape (T, C, M, 33, 2) with M the most people found in one image.

    Raises
    ------
    DetectorUnavailable
        If MediaPipe cannot be imported.
    """
    cameras = sequence.cameras
    T, C, K = sequence.n_frames, len(cameras), len(LAYOUTS[LAYOUT])
    association = PeopleAssociation(cameras, config)
    frames_xy, frames_conf = [], []
    with BlazePoseDetector(static=True) as detector:
        for t in tqdm(range(T), disable=not progress, desc="detecting people", unit="frame"):
            predicted = [joints for _, joints in association.predicted(t)]
            views = [_detect_view(detector, sequence.image(t, c), cameras[c], predicted,
                                  max_new) for c in range(C)]
            M = max([len(v[0]) for v in views] + [0])
            xy, conf = np.full((1, C, M, K, 2), np.nan), np.zeros((1, C, M, K))
            for c, (found_xy, found_conf) in enumerate(views):
                for m, (a, b) in enumerate(zip(found_xy, found_conf, strict=True)):
                    xy[0, c, m], conf[0, c, m] = a, b
            frame = Keypoints2D(xy, conf, LAYOUT, LAYOUTS[LAYOUT], sequence.camera_names,
                                "mediapipe-regions")
            j_xy, j_conf = to_joints15(frame)
            association.step(t, j_xy[0], j_conf[0])
            frames_xy.append(xy[0])
            frames_conf.append(conf[0])
    M = max([f.shape[1] for f in frames_xy] + [0])
    xy, conf = np.full((T, C, M, K, 2), np.nan), np.zeros((T, C, M, K))
    for t, (a, b) in enumerate(zip(frames_xy, frames_conf, strict=True)):
        xy[t, :, :a.shape[1]], conf[t, :, :b.shape[1]] = a, b
    found = Keypoints2D(xy, conf, LAYOUT, LAYOUTS[LAYOUT], sequence.camera_names,
                        "mediapipe-regions")
    factor = sequence.image_scale
    return found.scaled(1 / factor) if factor != 1.0 else found
