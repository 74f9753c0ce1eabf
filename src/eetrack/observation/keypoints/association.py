"""Several people: which detection in which view belongs to which person, frame after frame.

:class:`PeopleAssociation` takes one frame at a time (the 15 joints of every detected person in
every view, :func:`eetrack.io.keypoints.to_joints15`) and keeps a set of tracked people, each
with an identity that never changes:

1. **Tracked people, over time.** Each tracked person's joints of its last triangulated frame are
   projected into every view; the cost of a detection is its median pixel distance to them over
   the body's projected size (:func:`eetrack.observation.keypoints.people.person_distances`).
   In each view one assignment of detections to people minimises the summed cost (SciPy's
   ``linear_sum_assignment``), within ``gate``. Each person's assigned detections are then
   triangulated together (:func:`eetrack.observation.keypoints.triangulation.triangulate_joints`,
   which drops views that disagree with the others): a view whose detection is someone else's
   is rejected by the other views and loses its assignment, so a person's identity is carried
   by the views that do see them. Where a nearer person's predicted box covers
   :data:`HIDDEN_OVERLAP` of a person's box, the person takes no detection in that view: the
   one there is the nearer person's, and lying on the same rays, the triangulation could not
   reject it.
2. **New people, across views.** The detections no tracked person took are matched across
   views by the consistency of their rays (every pair of views and candidates triangulated, a
   plausible trunk required: :func:`eetrack.observation.keypoints.people.select_person`), one
   person after another. Such a person is *pending* until it has been found in at least
   ``start_views`` views (two views can agree on a point between two people standing on one
   line with both cameras) in ``confirm_frames`` consecutive frames (within ``link_m`` of itself
   from frame to frame, and not within ``separation_m`` of a tracked person); it then becomes a
   tracked person from its first pending frame on.
   A tracked person the per-view assignment missed in this frame (hidden in some views, off its
   predicted place) and found this way within ``separation_m`` of its predicted place takes
   these detections: it is re-acquired, with its identity.
3. **Leaving.** A person not triangulated from ``min_views`` views for more than
   ``lost_frames`` frames ends at its last triangulated frame. Where a person is expected is
   its last joints moved at the speed of its trunk over the last :data:`VELOCITY_FRAMES`
   triangulated frames (on the floor).

Detections that no tracked or new person explains (someone seen by one camera only, noise) are
counted per frame in :attr:`PeopleAssociation.unexplained`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from eetrack.config.configfile import check_fields
from eetrack.geometry.body import J
from eetrack.geometry.cameras import Camera
from eetrack.io.keypoints import Keypoints2D, to_joints15
from eetrack.observation.keypoints.people import MIN_JOINTS, person_distances, select_person
from eetrack.observation.keypoints.triangulation import (
    MAX_ERROR_PX,
    MIN_CONFIDENCE,
    MIN_LABELLED,
    relabelled,
    reprojection_errors,
    triangulate_joints,
)

__all__ = ["AssociationConfig", "PeopleAssociation", "PersonTrack", "associate", "person_keypoints"]

#: a person is hidden in a view where a nearer person's box covers this share of its box
HIDDEN_OVERLAP = 0.6
#: frames over which a person's speed is measured, for the prediction of where it is
VELOCITY_FRAMES = 5
#: a view whose detection lies farther from a person's triangulated joints (median over its
#: joints, pixels) is someone else's (:func:`_triangulated`)
VIEW_ERROR_PX = MAX_ERROR_PX
#: the joints whose mean places a person (pelvis, hips, shoulders, thorax)
PLACE = [J["pelvis"], J["l_hip"], J["r_hip"], J["l_shoulder"], J["r_shoulder"], J["thorax"]]


@dataclass(frozen=True)
class AssociationConfig:
    """Parameters of the association (``[people]`` of a configuration file).

    Attributes
    ----------
    gate : float
        A detection is assigned to a tracked person only within this fraction of the person's
        projected body size (median joint distance).
    min_views : int
        Views a person must be triangulated from to stay tracked.
    start_views : int
        Views a new person must be triangulated from (at most the number of cameras): two
        views can agree on a point between two people who stand on one line with both
        cameras, a third tells them apart.
    confirm_frames : int
        Consecutive frames a new person must be found in before it is tracked.
    lost_frames : int
        Frames a tracked person may go untriangulated before it ends.
    link_m : float
        Largest move of a pending person from one frame to the next, metres.
    separation_m : float
        A new person nearer than this to a tracked one is that person, metres.
    """

    gate: float = 0.35
    min_views: int = 2
    start_views: int = 3
    confirm_frames: int = 3
    lost_frames: int = 30
    link_m: float = 0.3
    separation_m: float = 0.35

    def __post_init__(self):
        check_fields(self, positive=("gate", "link_m", "separation_m"),
                     counts=("confirm_frames", "min_views", "start_views"),
                     nonnegative=("lost_frames",))
        if min(self.min_views, self.start_views) < 2:
            raise ValueError(f"[people] min_views and start_views must be at least 2, got "
                             f"{self.min_views} and {self.start_views}")


@dataclass
class PersonTrack:
    """One person's identity and detections.

    Attributes
    ----------
    id : int
        Identity, from 1 in the order people were confirmed.
    first_frame, last_frame : int
        The first and last frame where the person was triangulated.
    detections : dict of int to ndarray of shape (C,) int
        Per frame, the detection index taken in every view (-1: none).
    joints : ndarray of shape (15, 3)
        The last triangulated joints (NaN where never triangulated).
    places : dict of int to ndarray of shape (3,)
        Per triangulated frame, the mean of the known trunk joints (metres).
    misses : int
        Frames since the last triangulated one.
    """

    id: int
    first_frame: int
    last_frame: int
    detections: dict = field(default_factory=dict)
    joints: np.ndarray | None = None
    places: dict = field(default_factory=dict)
    misses: int = 0

    def update(self, t: int, joints: np.ndarray, views: np.ndarray) -> None:
        """Frame ``t`` triangulated ``joints`` (15, 3) from the detections ``views`` (C,)."""
        self.joints = joints if self.joints is None else np.where(np.isfinite(joints), joints,
                                                                  self.joints)
        self.detections[t], self.places[t] = views, _place(joints)
        self.last_frame, self.misses = t, 0

    def predicted(self, t: int) -> np.ndarray:
        """The joints (15, 3) expected at frame ``t``: the last ones moved at the trunk's speed.

        The speed is that of the last :data:`VELOCITY_FRAMES` triangulated frames.
        """
        seen = sorted(self.places)[-VELOCITY_FRAMES:]
        if len(seen) < 2 or not np.isfinite(self.places[seen[0]]).all():
            return self.joints
        velocity = (self.places[seen[-1]] - self.places[seen[0]]) / (seen[-1] - seen[0])
        velocity[2] = 0.0  # people walk on the floor
        return self.joints + velocity * (t - self.last_frame)


def _place(joints: np.ndarray) -> np.ndarray:
    """The mean of the trunk joints of joints (15, 3) that are known (NaN when none is)."""
    trunk = joints[PLACE]
    known = np.all(np.isfinite(trunk), axis=-1)
    return trunk[known].mean(axis=0) if known.any() else np.full(3, np.nan)


def _box(joints: np.ndarray, camera: Camera) -> tuple[np.ndarray, float] | None:
    """The projected bounding box ``(u0, v0, u1, v1)`` of joints (15, 3) and their median depth."""
    known = np.all(np.isfinite(joints), axis=1)
    if known.sum() < 2:
        return None
    pixels, depth = camera.project(joints[known], return_depth=True)
    if np.median(depth) <= 0:
        return None
    return np.concatenate([pixels.min(axis=0), pixels.max(axis=0)]), float(np.median(depth))


def _behind(cameras: list[Camera], predicted: list[np.ndarray]) -> np.ndarray:
    """(P, C) bool: the views where a nearer person hides this one.

    There another person's predicted body, nearer to the camera, covers at least
    :data:`HIDDEN_OVERLAP` of this person's projected box: the detection there is the other's,
    which the triangulation cannot tell (both lie on the same rays).
    """
    hidden = np.zeros((len(predicted), len(cameras)), dtype=bool)
    for c, camera in enumerate(cameras):
        boxes = [_box(joints, camera) for joints in predicted]
        for k, own in enumerate(boxes):
            for other in boxes:
                if own is None or other is None or other is own or other[1] >= own[1]:
                    continue
                lo, hi = np.maximum(own[0][:2], other[0][:2]), np.minimum(own[0][2:], other[0][2:])
                area = np.prod(np.maximum(own[0][2:] - own[0][:2], 1e-9))
                if np.prod(np.maximum(hi - lo, 0.0)) >= HIDDEN_OVERLAP * area:
                    hidden[k, c] = True
    return hidden


def _view_errors(tri, xy, confidence, cameras) -> np.ndarray:
    """Per view (C,), the median pixel error of its detections against the joints of ``tri``.

    The detections (C, J, 2) with the labels ``tri`` corrected; NaN for a view with none.
    """
    xy, confidence = relabelled(xy, confidence, tri.swapped)
    error, _ = reprojection_errors(tri.points, xy, cameras)
    labelled = (confidence >= MIN_CONFIDENCE) & np.isfinite(error)
    return np.array([np.median(e[k]) if k.any() else np.nan
                     for e, k in zip(error, labelled, strict=True)])


def _triangulated(xy, confidence, cameras, views, min_views):
    """Joints (15, 3) of one person from its detection per view (C,), and the views kept.

    A view whose detection lies farther than :data:`VIEW_ERROR_PX` from the joints (median
    over its joints) is someone else's: the worst such view is dropped and the joints are
    triangulated again, until none is. (Each joint's triangulation drops the views that
    disagree on it, so two views of one person and two of another, standing close, would
    otherwise make one body of both, every view kept.)

    Returns ``(None, views)`` with no view kept when fewer than :data:`MIN_JOINTS` joints
    triangulate from ``min_views`` views.
    """
    C = len(cameras)
    views = np.array(views)
    while True:
        pick = np.maximum(views, 0)
        taken = views >= 0
        sel_xy = np.where(taken[:, None, None], xy[np.arange(C), pick], np.nan)
        sel_conf = np.where(taken[:, None], confidence[np.arange(C), pick], 0.0)
        tri = triangulate_joints(sel_xy, sel_conf, cameras, MIN_CONFIDENCE, min_views=min_views)
        known = np.all(np.isfinite(tri.points), axis=-1)
        kept = np.where(tri.used.sum(axis=1) >= MIN_LABELLED, views, -1)
        if known.sum() < MIN_JOINTS or (kept >= 0).sum() < min_views:
            return None, np.full(C, -1)
        error = np.where(kept >= 0, _view_errors(tri, sel_xy, sel_conf, cameras), 0.0)
        worst = int(np.nanargmax(error))
        if not error[worst] > VIEW_ERROR_PX:
            return tri.points, kept
        views = kept.copy()
        views[worst] = -1


class PeopleAssociation:
    """The association of :mod:`this module <eetrack.observation.keypoints.association>`.

    Parameters
    ----------
    cameras : list of Camera
    config : AssociationConfig, optional

    Attributes
    ----------
    people : list of PersonTrack
        Every person confirmed so far, ended or not, in the order of their ids.
    unexplained : dict of int to int
        Per frame, the views with a detection (of at least :data:`MIN_LABELLED` confident
        joints) that no person took.
    """

    def __init__(self, cameras: list[Camera], config: AssociationConfig | None = None):
        self.cameras = list(cameras)
        self.config = config or AssociationConfig()
        self.people: list[PersonTrack] = []
        self.unexplained: dict[int, int] = {}
        self._pending: list[PersonTrack] = []

    @property
    def pending(self) -> list[PersonTrack]:
        """The people found in the last frames but not yet in ``confirm_frames`` of them."""
        return list(self._pending)

    @property
    def active(self) -> list[PersonTrack]:
        """The people still tracked (not ended)."""
        return [p for p in self.people if p.misses <= self.config.lost_frames]

    def step(self, t: int, xy: np.ndarray, confidence: np.ndarray) -> None:
        """Associate frame ``t``'s detections.

        Parameters
        ----------
        t : int
            Frame index; frames come in increasing order.
        xy : ndarray of shape (C, M, 15, 2)
            Every detected person's joints in every view, NaN where absent.
        confidence : ndarray of shape (C, M, 15)
        """
        xy = np.asarray(xy, dtype=np.float64)
        confidence = np.where(np.all(np.isfinite(xy), axis=-1), confidence, 0.0)
        free = (confidence >= MIN_CONFIDENCE).sum(axis=-1) >= MIN_LABELLED  # (C, M)
        active = self.active
        for person, views in zip(active, self._assign(t, xy, confidence, free), strict=True):
            joints, kept = _triangulated(xy, confidence, self.cameras, views,
                                         self.config.min_views)
            if joints is not None:
                free[np.flatnonzero(kept >= 0), kept[kept >= 0]] = False
                person.update(t, joints, kept)
        self._new_people(t, xy, confidence, free)
        for person in active:
            person.misses = t - person.last_frame
        if free.any():
            self.unexplained[t] = int(free.any(axis=1).sum())

    def _assign(self, t: int, xy, confidence, free) -> list[np.ndarray]:
        """Per active person, the detection of every view, (C,) int, one assignment per view."""
        people = self.active
        C, M = confidence.shape[:2]
        views = [np.full(C, -1) for _ in people]
        if not people or M == 0:
            return views
        cost = np.full((len(people), C, M), np.inf)
        for k, person in enumerate(people):
            median, size = person_distances(xy, confidence, self.cameras, person.predicted(t),
                                            MIN_CONFIDENCE)
            cost[k] = np.where(free & (median <= self.config.gate * size[:, None]),
                               median / np.maximum(size[:, None], 1e-9), np.inf)
        cost[_behind(self.cameras, [p.predicted(t) for p in people])] = np.inf
        for c in range(C):
            finite = np.isfinite(cost[:, c])
            if not finite.any():
                continue
            rows, cols = linear_sum_assignment(np.where(finite, cost[:, c], 1e6))
            for k, m in zip(rows, cols, strict=True):
                if finite[k, m]:
                    views[k][c] = m
        return views

    def _new_people(self, t: int, xy, confidence, free) -> None:
        """Find the untaken people seen consistently in several views; confirm the pending."""
        found = []
        start_views = max(min(self.config.start_views, len(self.cameras)), self.config.min_views)
        while (free.sum(axis=1) > 0).sum() >= self.config.min_views:
            masked = np.where(free[..., None], confidence, 0.0)
            views = select_person(xy, masked, self.cameras).person
            joints, kept = _triangulated(xy, masked, self.cameras, views, self.config.min_views)
            if joints is None:
                break
            if (kept >= 0).sum() < start_views:  # too few views to tell it from a mix of two
                free[np.flatnonzero(kept >= 0), kept[kept >= 0]] = False
                continue
            free[np.flatnonzero(kept >= 0), kept[kept >= 0]] = False
            place = _place(joints)
            near = [np.linalg.norm(_place(p.predicted(t)) - place) for p in self.active]
            k = int(np.argmin(near)) if near else -1
            if k < 0 or near[k] >= self.config.separation_m:
                found.append((joints, kept, place))
            elif self.active[k].last_frame < t:  # a tracked person the assignment missed
                self.active[k].update(t, joints, kept)
        pending = []
        for joints, kept, place in found:
            link = [np.linalg.norm(_place(p.joints) - place) for p in self._pending]
            k = int(np.argmin(link)) if link else -1
            if k >= 0 and link[k] <= self.config.link_m:
                person = self._pending.pop(k)
            else:
                person = PersonTrack(id=0, first_frame=t, last_frame=t)
            person.update(t, joints, kept)
            pending.append(person)
        self._pending = []
        for person in pending:
            if len(person.detections) >= self.config.confirm_frames:
                person.id = len(self.people) + 1
                self.people.append(person)
            else:
                self._pending.append(person)

    @property
    def looked_for(self) -> list[PersonTrack]:
        """Every active and pending person: those a detector should look for next.

        Where they are expected: :meth:`PersonTrack.predicted`.
        """
        return self.active + self._pending


def associate(keypoints: Keypoints2D, cameras: list[Camera],
              config: AssociationConfig | None = None) -> PeopleAssociation:
    """The association of every frame of a sequence's detections (M people per view).

    Parameters
    ----------
    keypoints : Keypoints2D
        Of the cameras ``cameras``, in their order, at their image scale.
    cameras : list of Camera
    config : AssociationConfig, optional

    Returns
    -------
    PeopleAssociation
        After the last frame.
    """
    xy, confidence = to_joints15(keypoints)
    association = PeopleAssociation(cameras, config)
    for t in range(keypoints.n_frames):
        association.step(t, xy[t], confidence[t])
    return association


def person_keypoints(keypoints: Keypoints2D, person: PersonTrack) -> Keypoints2D:
    """One person's detections: ``xy`` (T, C, 1, K, 2), absent where the person took none."""
    T, C = keypoints.confidence.shape[:2]
    K = keypoints.confidence.shape[-1]
    xy = np.full((T, C, 1, K, 2), np.nan)
    confidence = np.zeros((T, C, 1, K))
    for t, views in person.detections.items():
        for c in np.flatnonzero(views >= 0):
            xy[t, c, 0], confidence[t, c, 0] = (keypoints.xy[t, c, views[c]],
                                                keypoints.confidence[t, c, views[c]])
    return Keypoints2D(xy, confidence, keypoints.layout, keypoints.names,
                       keypoints.camera_names, keypoints.detector)
