"""The tracked subject among several detected people, and its joints over a sequence.

People (:func:`select_person`): with several people detected per view, the tracked subject is the
one nearest to the projection of a reference (the previous frame's joints), within a gate of
``gate`` times the projected body size. Without a reference the subject is found by consistency
across views: every pair of views and every pair of candidates is triangulated; a pair with at
least :data:`MIN_JOINTS` joints within ``max_error_px`` (scored by their median error) and a
plausible trunk (shoulder-hip distances within :data:`TRUNK_RANGE_M`), seeds a hypothesis that is
extended by the nearest candidate of every other view (the same gate); the hypothesis seen in the
most views wins, then the one with the most triangulated joints, then the lowest error.

Sequences (:func:`triangulate_sequence`): per frame, the person selection with the previous
frame's joints as the reference (afresh when they are too few), then
:func:`eetrack.observation.keypoints.triangulation.triangulate_joints`.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np

from eetrack.geometry.body import JOINT_NAMES, J
from eetrack.geometry.cameras import Camera
from eetrack.observation.keypoints.mirror import unmirror_sequence
from eetrack.observation.keypoints.triangulation import (
    MAX_ERROR_PX,
    MIN_CONFIDENCE,
    MIN_LABELLED,
    MIN_VIEWS,
    checked_detections,
    labelled_joints,
    relabelled,
    triangulate_joints,
    triangulate_points,
)
from eetrack.shapes import check_shape

__all__ = ["PersonSelection", "SequenceTriangulation", "select_person", "triangulate_sequence"]


#: person gate: this fraction of the projected body size (the larger side of its bounding box)
GATE = 0.5


#: fewest triangulated joints of a seed pair, and of a frame that serves as the next reference
MIN_JOINTS = 6


#: plausible shoulder-hip distance of a seed's trunk, metres
TRUNK_RANGE_M = (0.3, 0.8)


@dataclass(frozen=True, eq=False)
class PersonSelection:
    """The subject's detections in every view.

    Attributes
    ----------
    person : ndarray of shape (C,), int
        Index of the chosen person in every view, -1 where none.
    xy : ndarray of shape (C, J, 2)
        The chosen person's pixels (NaN where none).
    confidence : ndarray of shape (C, J)
        Their confidences (0 where none).
    """

    person: np.ndarray
    xy: np.ndarray
    confidence: np.ndarray


@dataclass(frozen=True, eq=False)
class SequenceTriangulation:
    """The subject's triangulated joints over a sequence.

    Attributes
    ----------
    joints : ndarray of shape (T, J, 3)
        Metres, NaN where not triangulated.
    error_px : ndarray of shape (T, J)
        RMS reprojection error, pixels (NaN where not triangulated).
    n_views : ndarray of shape (T, J), int
    person : ndarray of shape (T, C), int
        The person chosen in every view and frame, -1 where none.
    xy : ndarray of shape (T, C, J, 2)
        The chosen person's detections, swaps corrected, outlier views removed
        (:attr:`JointTriangulation.xy`).
    confidence : ndarray of shape (T, C, J)
    """

    joints: np.ndarray
    error_px: np.ndarray
    n_views: np.ndarray
    person: np.ndarray
    xy: np.ndarray
    confidence: np.ndarray


def _row_median(values: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Median of every row of values (M, J) over its valid (M, J) entries, NaN where none."""
    ordered = np.sort(np.where(valid, values, np.inf), axis=1)
    k = valid.sum(axis=1)
    lo = np.take_along_axis(ordered, np.maximum(k - 1, 0)[:, None] // 2, axis=1)[:, 0]
    hi = np.take_along_axis(ordered, (k // 2)[:, None], axis=1)[:, 0]
    return np.where(k > 0, 0.5 * (lo + hi), np.nan)


def _nearest_people(xy: np.ndarray, confidence: np.ndarray, cameras: list[Camera],
                    reference: np.ndarray, min_confidence: float, gate: float) -> np.ndarray:
    """Per view, the candidate (of (C, M, J, 2) detections) nearest to the reference (J, 3).

    Returns
    -------
    ndarray of shape (C,), int
        -1 where no candidate with :data:`MIN_LABELLED` joints lies within the gate.
    """
    person = np.full(len(cameras), -1)
    known = np.all(np.isfinite(reference), axis=-1)
    for c, cam in enumerate(cameras):
        predicted, depth = cam.project(reference, return_depth=True)
        seen = known & (depth > 0)
        if seen.sum() < 2:
            continue
        size = np.ptp(predicted[seen], axis=0).max()
        labelled = np.all(np.isfinite(xy[c]), axis=-1) & (confidence[c] >= min_confidence) & seen
        distance = np.linalg.norm(xy[c] - predicted, axis=-1)
        median = np.where(labelled.sum(axis=1) >= MIN_LABELLED,
                          _row_median(distance, labelled), np.inf)
        best = int(np.argmin(median))
        if median[best] <= gate * size:
            person[c] = best
    return person


def _plausible_trunk(joints: np.ndarray) -> bool:
    """Whether the shoulder-hip distances of joints (J, 3) lie in :data:`TRUNK_RANGE_M`."""
    shoulders = [J["l_shoulder"], J["r_shoulder"]]
    hips = [J["l_hip"], J["r_hip"]]
    d = np.linalg.norm(joints[shoulders] - joints[hips], axis=-1)
    d = d[np.isfinite(d)]
    return bool(d.size) and bool(np.all((d >= TRUNK_RANGE_M[0]) & (d <= TRUNK_RANGE_M[1])))


def _seed_people(xy: np.ndarray, confidence: np.ndarray, cameras: list[Camera],
                 min_confidence: float, max_error_px: float, gate: float) -> np.ndarray:
    """Per view, the candidate of the hypothesis most consistent across views, (C,) int."""
    J = len(JOINT_NAMES)
    labelled = np.all(np.isfinite(xy), axis=-1) & (confidence >= min_confidence)  # (C, M, J)
    candidates = [np.flatnonzero(labelled[c].sum(axis=1) >= MIN_LABELLED)
                  for c in range(len(cameras))]
    best_key, best = None, np.full(len(cameras), -1)
    for a, b in combinations(range(len(cameras)), 2):
        if not (candidates[a].size and candidates[b].size):
            continue
        ia, ib = (g.ravel() for g in np.meshgrid(candidates[a], candidates[b], indexing="ij"))
        tri = triangulate_points(
            np.stack([xy[a, ia], xy[b, ib]]).reshape(2, -1, 2),
            np.stack([confidence[a, ia], confidence[b, ib]]).reshape(2, -1),
            [cameras[a], cameras[b]], min_confidence, max_error_px, 2)
        points = tri.points.reshape(-1, J, 3)
        errors = tri.error_px.reshape(-1, J)
        for k, n_joints in enumerate(np.isfinite(errors).sum(axis=1)):
            if n_joints < MIN_JOINTS or not _plausible_trunk(points[k]):
                continue
            score = float(np.median(errors[k][np.isfinite(errors[k])]))
            person = _nearest_people(xy, confidence, cameras, points[k], min_confidence, gate)
            person[a], person[b] = ia[k], ib[k]
            key = (int((person >= 0).sum()), int(n_joints), -score)
            if best_key is None or key > best_key:
                best_key, best = key, person
    return best


def select_person(xy, confidence, cameras: list[Camera], reference=None,
                  min_confidence: float = MIN_CONFIDENCE,
                  max_error_px: float = MAX_ERROR_PX,
                  gate: float = GATE) -> PersonSelection:
    """The tracked subject among several people detected in every view.

    Parameters
    ----------
    xy : array_like of shape (C, M, J, 2)
        Pixels of every detected person (NaN where absent, also for padding).
    confidence : array_like of shape (C, M, J)
    cameras : list of Camera
    reference : array_like of shape (J, 3), optional
        The subject's joints in the previous frame (NaN where unknown); without it, the people
        are matched across views (see the module docstring).
    min_confidence, max_error_px
        As in :func:`triangulate_points`.
    gate : float
        A candidate is kept only within ``gate`` times the projected body size (the larger side
        of the bounding box of the projected reference or seed joints), median pixel distance.

    Returns
    -------
    PersonSelection
    """
    xy, confidence = checked_detections(xy, confidence, cameras, 0)
    if xy.ndim != 4 or xy.shape[1] == 0 or xy.shape[2] != len(JOINT_NAMES):
        raise ValueError(f"xy must have shape (C, M, {len(JOINT_NAMES)}, 2) with M >= 1, got "
                         f"{xy.shape}")
    if reference is None:
        person = _seed_people(xy, confidence, cameras, min_confidence, max_error_px, gate)
    else:
        reference = np.asarray(reference, dtype=np.float64)
        check_shape(reference, (len(JOINT_NAMES), 3), "reference")
        person = _nearest_people(xy, confidence, cameras, reference, min_confidence, gate)
    views = np.arange(len(cameras))
    chosen = person >= 0
    picked = np.maximum(person, 0)
    return PersonSelection(
        person=person,
        xy=np.where(chosen[:, None, None], xy[views, picked], np.nan),
        confidence=np.where(chosen[:, None], confidence[views, picked], 0.0))


def triangulate_sequence(xy, confidence, cameras: list[Camera],
                         min_confidence: float = MIN_CONFIDENCE,
                         max_error_px: float = MAX_ERROR_PX,
                         min_views: int = MIN_VIEWS,
                         gate: float = GATE) -> SequenceTriangulation:
    """The subject's joints in every frame: :func:`select_person`, then :func:`triangulate_joints`.

    The previous frame's joints are the reference of the person selection while they hold at
    least :data:`MIN_JOINTS` joints; otherwise, or when the reference finds the subject in fewer
    than ``min_views`` views, the people are matched across views afresh.

    Parameters
    ----------
    xy : array_like of shape (T, C, M, J, 2)
        Pixels of every detected person, NaN where absent.
    confidence : array_like of shape (T, C, M, J)
    cameras : list of Camera
    min_confidence, max_error_px, min_views
        As in :func:`triangulate_points`.
    gate : float
        As in :func:`select_person`.

    Returns
    -------
    SequenceTriangulation
    """
    xy, confidence = checked_detections(xy, confidence, cameras, 1)
    check_shape(xy, ("T", "C", "M", "J", 2), "xy")
    T, C, _, J = confidence.shape
    joints = np.full((T, J, 3), np.nan)
    error_px = np.full((T, J), np.nan)
    n_views = np.zeros((T, J), dtype=np.int64)
    person = np.full((T, C), -1)
    chosen_xy = np.full((T, C, J, 2), np.nan)
    chosen_confidence = np.zeros((T, C, J))
    given_xy = np.full((T, C, J, 2), np.nan)
    given_confidence = np.zeros((T, C, J))
    swapped = []
    reference = None
    for t in range(T):
        selection = None
        if reference is not None:
            selection = select_person(xy[t], confidence[t], cameras, reference, min_confidence,
                                      max_error_px, gate)
        if selection is None or (selection.person >= 0).sum() < min_views:
            selection = select_person(xy[t], confidence[t], cameras, None, min_confidence,
                                      max_error_px, gate)
        tri = triangulate_joints(selection.xy, selection.confidence, cameras, min_confidence,
                                 max_error_px, min_views)
        joints[t], error_px[t], n_views[t] = tri.points, tri.error_px, tri.n_views
        person[t] = selection.person
        chosen_xy[t], chosen_confidence[t] = tri.xy, tri.confidence
        given_xy[t], given_confidence[t] = selection.xy, selection.confidence
        swapped.append(tri.swapped)
        enough = np.all(np.isfinite(tri.points), axis=-1).sum() >= MIN_JOINTS
        reference = tri.points if enough else None
    labels = unmirror_sequence(given_xy, given_confidence, cameras, swapped, min_confidence,
                               max_error_px, min_views)
    for t in np.flatnonzero([a != b for a, b in zip(labels, swapped, strict=True)]):
        tri = labelled_joints(*relabelled(given_xy[t], given_confidence[t], labels[t]), cameras,
                              labels[t], min_confidence, max_error_px, min_views)
        joints[t], error_px[t], n_views[t] = tri.points, tri.error_px, tri.n_views
        chosen_xy[t], chosen_confidence[t] = tri.xy, tri.confidence
    return SequenceTriangulation(joints=joints, error_px=error_px, n_views=n_views, person=person,
                                 xy=chosen_xy, confidence=chosen_confidence)
