"""Several people per image with the single-person BlazePose: one region per tracked person.

BlazePose's solutions API finds the most prominent person of an image. :func:`detect_people`
runs it where each person should be, frame by frame, in step with the association
(:class:`eetrack.observation.keypoints.association.PeopleAssociation`):

1. **Tracked people.** Every person the association tracks is projected into every view (where
   it is expected: ``PersonTrack.predicted``). Each person has, per camera, its own BlazePose
   in video mode (:class:`_Followers`: it follows its person from frame to frame, with
   MediaPipe's landmark smoothing, as the one-person detector does), which sees the frame with
   all but that person painted over (mid grey): outside the projected body's box enlarged by
   :data:`REGION_MARGIN`, and inside it the other people's predicted bodies (the 10 segments
   drawn :data:`OTHERS_WIDTH_M` wide, :func:`eetrack.geometry.body_mask.body_mask`, and a head
   above the thorax, which BlazePose's detector looks for); a body behind the person is painted
   only outside the person's own body. Of what the model returns, the keypoints on painted
   pixels (hidden: the model guessed them) and those farther than :data:`OFF_BODY` of the
   body's size from the person's own predicted body (another's limb) are dropped; a detection
   whose joints lie farther than :data:`AGREE` of the body's size from the predicted ones is
   not the person's and is dropped, and that person's BlazePose is started afresh; a person
   whose body nearer people cover beyond :data:`HIDDEN_SHARE` is not looked for in that view.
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
from eetrack.observation.keypoints.people import person_distances
from eetrack.observation.keypoints.triangulation import MIN_CONFIDENCE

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
#: A region's detection is the person's when its joints' median distance to the person's
#: predicted joints is within this fraction of the projected body's size.
AGREE = 0.2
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
    """The image with all but person ``k`` painted mid grey.

    Painted: what lies outside the person's box, and every other predicted body. ``bodies``
    holds per person its mask (H, W) and depth (:func:`eetrack.geometry.body_mask.body_mask`).
    A body farther from the camera than person ``k`` is painted only outside ``k``'s own body
    (which hides it there).

    Returns
    -------
    shown : ndarray of shape (H, W, 3) uint8
    painted : ndarray of shape (H, W) bool
    """
    u0, v0, u1, v1 = box
    painted = np.ones(image.shape[:2], dtype=bool)
    painted[v0:v1, u0:u1] = False
    own, depth = bodies[k]
    for j, (mask, other_depth) in enumerate(bodies):
        if j != k:
            painted |= mask & ~own if other_depth > depth else mask
    shown = image.copy()
    shown[painted] = 127
    return shown, painted


def _trusted(xy: np.ndarray, confidence: np.ndarray, painted: np.ndarray, own: np.ndarray,
             far_px: float) -> np.ndarray:
    """The confidences (K,) of keypoints xy (K, 2) of a region, 0 for those not to be trusted.

    Not trusted: a keypoint on ``painted`` pixels (H, W) (another person's body, which hides it,
    or outside the person's box: the model guessed it, and :mod:`eetrack.synthetic.detections`
    leaves hidden joints out likewise), or farther than ``far_px`` from the person's own
    predicted body ``own`` (H, W) (another person's limb).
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
    nothing is found where the person is expected (:func:`_agrees`). The other people are
    painted over, and the keypoints not to be trusted (:func:`_trusted`) dropped.
    """
    pix, depth = camera.project(joints, return_depth=True)
    box = _box(np.where((depth > 0)[:, None], pix, np.nan), camera.size, REGION_MARGIN)
    if box is None or _hidden_share(bodies, k) > HIDDEN_SHARE:
        return None
    shown, painted = _others_painted(image, box, bodies, k)
    xy, confidence = detector.detect(shown)
    size = np.ptp(pix[depth > 0], axis=0).max()
    confidence = _trusted(xy, confidence, painted, bodies[k][0], OFF_BODY * size)
    xy = np.where(confidence[:, None] > 0, xy, np.nan)
    if not confidence.any() or not _agrees(xy, confidence, camera, joints):
        return None
    return xy, confidence


def _agrees(xy: np.ndarray, confidence: np.ndarray, camera, joints: np.ndarray) -> bool:
    """Whether a detection (K keypoints) lies where the person's joints (15, 3) project.

    Its joints' median distance within :data:`AGREE` of the projected body's size: a region's
    detection that is not is someone else's (the video-mode model followed another person), or
    the model's guess.
    """
    frame = Keypoints2D(xy[None, None, None], confidence[None, None, None], LAYOUT,
                        LAYOUTS[LAYOUT], [camera.name], "mediapipe-regions")
    j_xy, j_conf = to_joints15(frame)
    median, size = person_distances(j_xy[0], j_conf[0], [camera], joints, MIN_CONFIDENCE)
    return bool(median[0, 0] <= AGREE * size[0])


class _Followers:
    """One video-mode BlazePose per person and camera, which follows its person over frames."""

    def __init__(self):
        self._held: list = []  # (person, camera index, detector)

    def get(self, person, c: int) -> BlazePoseDetector:
        for other, view, detector in self._held:
            if other is person and view == c:
                return detector
        detector = BlazePoseDetector(static=False)
        self._held.append((person, c, detector))
        return detector

    def _close(self, which) -> None:
        """Close and forget the detectors of the entries for which ``which`` is true."""
        for entry in self._held:
            if which(entry):
                entry[2].close()
        self._held = [entry for entry in self._held if not which(entry)]

    def drop(self, person, c: int) -> None:
        """Close the detector of ``person`` in camera ``c``: it follows someone else."""
        self._close(lambda e: e[0] is person and e[1] == c)

    def keep(self, people: list) -> None:
        """Close the detectors of the people not in ``people`` (ended, or pending and lost)."""
        self._close(lambda e: not any(e[0] is p for p in people))

    def close(self) -> None:
        self.keep([])


def _detect_view(detector, image, camera, predicted, max_new: int, followers, lost=None):
    """Every person of one image: in the predicted regions, then in the rest. Lists of arrays.

    ``followers`` holds each predicted person's detector in this camera (step 1 of the module
    docstring); the indices of the people not found go into ``lost``. ``detector`` (static)
    searches for people who enter in the image with the predicted bodies painted over, and the
    box of everyone it finds.
    """
    found_xy, found_conf = [], []
    lost = [] if lost is None else lost
    bodies = [body_mask(_with_head(joints), camera, OTHERS_WIDTH_M) for joints in predicted]
    for k, joints in enumerate(predicted):
        found = _in_region(followers[k], image, camera, joints, bodies, k)
        if found is None:
            lost.append(k)
        elif _is_new(found[0], found_xy):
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
                  max_new: int = 4, progress: bool = False,
                  frames: range | None = None) -> Keypoints2D:
    """BlazePose keypoints of every person of every frame and camera (see the module docstring).

    Parameters
    ----------
    sequence : SequenceFolder
    config : AssociationConfig, optional
        Of the association that places the regions (the one the run uses afterwards).
    max_new : int
        Searches for people outside the tracked regions per image and frame.
    progress : bool
    frames : range, optional
        The frames to detect, in order (default all); none is detected in the others.

    Returns
    -------
    Keypoints2D
        Layout ``blazepose_33``, detector ``"mediapipe-regions"``, recorded-resolution pixels,
        ``xy`` of shape (T, C, M, 33, 2) with M the most people found in one image (absent
        outside ``frames``).

    Raises
    ------
    DetectorUnavailable
        If MediaPipe cannot be imported.
    """
    cameras = sequence.cameras
    T, C, K = sequence.n_frames, len(cameras), len(LAYOUTS[LAYOUT])
    association = PeopleAssociation(cameras, config)
    found_frames = {}  # t -> (xy (C, M, K, 2), confidence (C, M, K))
    follow = _Followers()
    with BlazePoseDetector(static=True) as detector:
        for t in tqdm(range(T) if frames is None else frames, disable=not progress,
                      desc="detecting people", unit="frame"):
            people = association.looked_for
            follow.keep(people)
            predicted = [p.predicted(t) for p in people]
            views = []
            for c in range(C):
                lost = []
                views.append(_detect_view(detector, sequence.image(t, c), cameras[c], predicted,
                                          max_new, [follow.get(p, c) for p in people],
                                          lost))
                for k in lost:
                    follow.drop(people[k], c)
            M = max([len(v[0]) for v in views] + [0])
            xy, conf = np.full((1, C, M, K, 2), np.nan), np.zeros((1, C, M, K))
            for c, (found_xy, found_conf) in enumerate(views):
                for m, (a, b) in enumerate(zip(found_xy, found_conf, strict=True)):
                    xy[0, c, m], conf[0, c, m] = a, b
            frame = Keypoints2D(xy, conf, LAYOUT, LAYOUTS[LAYOUT], sequence.camera_names,
                                "mediapipe-regions")
            j_xy, j_conf = to_joints15(frame)
            association.step(t, j_xy[0], j_conf[0])
            found_frames[t] = xy[0], conf[0]
    follow.close()
    M = max([f[0].shape[1] for f in found_frames.values()] + [0])
    xy, conf = np.full((T, C, M, K, 2), np.nan), np.zeros((T, C, M, K))
    for t, (a, b) in found_frames.items():
        xy[t, :, :a.shape[1]], conf[t, :, :b.shape[1]] = a, b
    found = Keypoints2D(xy, conf, LAYOUT, LAYOUTS[LAYOUT], sequence.camera_names,
                        "mediapipe-regions")
    factor = sequence.image_scale
    return found.scaled(1 / factor) if factor != 1.0 else found
