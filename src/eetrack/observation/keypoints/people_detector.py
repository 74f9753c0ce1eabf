"""Several people per image with the single-person BlazePose: one region per tracked person.

BlazePose's solutions API finds the most prominent person of an image. :func:`detect_people`
runs it where each person should be, frame by frame, in step with the association
(:class:`eetrack.observation.keypoints.association.PeopleAssociation`):

1. **Tracked people.** Every person the association tracks is projected into every view (where
   it is expected: ``PersonTrack.predicted``); the landmark model runs on that box, enlarged by
   :data:`REGION_MARGIN` (static mode: the detector runs in every region), with the other
   people's predicted bodies painted over (mid grey; the 10 segments drawn
   :data:`OTHERS_WIDTH_M` wide, :func:`eetrack.geometry.body_mask.body_mask`, and a head above
   the thorax, which BlazePose's detector looks for): a region holding two people shows the
   model one. A body behind the person is painted only outside the person's own body. Of what
   the model returns, the keypoints on another person's painted body (hidden: the model
   guessed them) and those farther than :data:`OFF_BODY` of the body's size from the person's
   own predicted body (another's limb) are dropped; a person whose body nearer people cover
   beyond :data:`HIDDEN_SHARE` is not looked for in that view.
2. **People who enter.** The whole image, with the tracked people's predicted bodies and the
   box of everyone found so far in this frame painted over, is searched again, up to
   ``max_new`` times per image: each search finds at most one more person.

Detections that repeat one another (two regions that found the same person: median keypoint
distance under :data:`SAME_PERSON` of its size) are kept once. The result holds every detection
of every view (M people, padded), in recorded-resolution pixels like
:func:`eetrack.observation.keypoints.detectors.detect_sequence`; the association of these
detections (:func:`eetrack.observation.keypoints.association.associate`) gives back the
association that guided the regions. No person masks are made.
"""

from __future__ import annotations

import cv2
import numpy as np
from tqdm.auto import tqdm

from eetrack.geometry.body import J
from eetrack.geometry.body_mask import body_mask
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
#: Width of the other people's bodies painted over in a person's region, metres: a limb's
#: width and the error of where they are expected.
OTHERS_WIDTH_M = 0.3
#: A region's keypoint farther than this fraction of the body's projected size from the
#: person's predicted body is not trusted (another person's limb).
OFF_BODY = 0.15
#: A person whose predicted body nearer people cover beyond this share is not looked for
#: (the landmark model would guess the hidden body).
HIDDEN_SHARE = 0.5
#: The box of a person found by the search, painted over before the next search, is its
#: keypoints' box grown by this fraction of its size each side.
FOUND_MARGIN = 0.1
#: A missing head is placed this fraction of the pelvis-thorax length beyond the thorax.
HEAD_ABOVE = 0.6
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


def _with_head(joints: np.ndarray) -> np.ndarray:
    """Joints (15, 3) with a missing head placed above the thorax (BlazePose has no head top).

    The head is put :data:`HEAD_ABOVE` of the pelvis-thorax length beyond the thorax, on the
    trunk's line: enough to paint a person's head over, which BlazePose's detector looks for.
    """
    head, thorax, pelvis = J["head"], J["thorax"], J["pelvis"]
    if np.isfinite(joints[head]).all() or not np.isfinite(joints[[thorax, pelvis]]).all():
        return joints
    out = joints.copy()
    out[head] = joints[thorax] + HEAD_ABOVE * (joints[thorax] - joints[pelvis])
    return out


def _others_painted(image: np.ndarray, box, bodies: list, k: int
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The box of the image with every predicted body but the ``k``-th painted mid grey.

    ``bodies`` holds per person its mask (H, W) and depth (:func:`eetrack.geometry.body_mask.
    body_mask`). A body farther from the camera than person ``k`` is painted only outside
    ``k``'s own body (which hides it there).

    Returns
    -------
    crop : ndarray of shape (h, w, 3) uint8
    painted : ndarray of shape (h, w) bool
    """
    u0, v0, u1, v1 = box
    crop = image[v0:v1, u0:u1].copy()
    painted = np.zeros(crop.shape[:2], dtype=bool)
    own, depth = bodies[k]
    for j, (mask, other_depth) in enumerate(bodies):
        if j == k:
            continue
        paint = mask[v0:v1, u0:u1]
        if other_depth > depth:
            paint = paint & ~own[v0:v1, u0:u1]
        painted |= paint
    crop[painted] = 127
    return crop, painted


def _trusted(xy: np.ndarray, confidence: np.ndarray, painted: np.ndarray, own: np.ndarray,
             far_px: float) -> np.ndarray:
    """The confidences (K,) of keypoints xy (K, 2) of a region, 0 for those not to be trusted.

    Not trusted: a keypoint on another person's painted body (the model guessed it: it is
    hidden, as :mod:`eetrack.synthetic.detections` leaves hidden joints out), or farther than
    ``far_px`` from the person's own predicted body ``own`` (h, w) (another person's limb).
    """
    h, w = painted.shape
    out = confidence.copy()
    pixel = np.round(np.nan_to_num(xy, nan=-1.0)).astype(int)
    inside = (pixel[:, 0] >= 0) & (pixel[:, 0] < w) & (pixel[:, 1] >= 0) & (pixel[:, 1] < h)
    distance = cv2.distanceTransform((~own).astype(np.uint8), cv2.DIST_L2, 3)
    u, v = pixel[inside, 0], pixel[inside, 1]
    out[inside] = np.where(painted[v, u] | (distance[v, u] > far_px), 0.0, out[inside])
    out[~inside] = 0.0
    return out


def _hidden_share(bodies: list, k: int) -> float:
    """The share of person ``k``'s predicted body that nearer people's bodies cover."""
    own, depth = bodies[k]
    nearer = [mask for j, (mask, d) in enumerate(bodies) if j != k and d < depth]
    if not nearer or not own.any():
        return 0.0
    return float((own & np.logical_or.reduce(nearer)).sum() / own.sum())


def _in_region(detector, image, camera, joints, bodies, k):
    """Person ``k``'s detection in its region, ``(xy (K, 2), confidence (K,))``, or None.

    None where the region is empty, the person is mostly hidden (:data:`HIDDEN_SHARE`) or
    nothing is found. The other people are painted over, and the keypoints not to be trusted
    (:func:`_trusted`) dropped.
    """
    pix, depth = camera.project(joints, return_depth=True)
    box = _box(np.where((depth > 0)[:, None], pix, np.nan), camera.size, REGION_MARGIN)
    if box is None or _hidden_share(bodies, k) > HIDDEN_SHARE:
        return None
    u0, v0, u1, v1 = box
    crop, painted = _others_painted(image, box, bodies, k)
    xy, confidence = detector.detect(crop)
    size = np.ptp(pix[depth > 0], axis=0).max()
    confidence = _trusted(xy, confidence, painted, bodies[k][0][v0:v1, u0:u1], OFF_BODY * size)
    if not confidence.any():
        return None
    return np.where(confidence[:, None] > 0, xy + np.array([u0, v0]), np.nan), confidence


def _detect_view(detector, image, camera, predicted, max_new: int):
    """Every person of one image: in the predicted regions, then in the rest. Lists of arrays.

    In a person's region the other people's predicted bodies are painted over
    (:func:`_others_painted`): a region holding two people gives the landmark model one. The
    search for people who enter sees the image with the predicted bodies painted over, and the
    box of everyone it finds.
    """
    found_xy, found_conf = [], []
    bodies = [body_mask(_with_head(joints), camera, OTHERS_WIDTH_M) for joints in predicted]
    for k, joints in enumerate(predicted):
        found = _in_region(detector, image, camera, joints, bodies, k)
        if found is not None and _is_new(found[0], found_xy):
            found_xy.append(found[0])
            found_conf.append(found[1])
    masked = image.copy()
    if bodies:
        masked[np.logical_or.reduce([mask for mask, _ in bodies])] = 127
    for _ in range(max_new):
        xy, confidence = detector.detect(masked)
        box = _box(xy, camera.size, FOUND_MARGIN)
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
