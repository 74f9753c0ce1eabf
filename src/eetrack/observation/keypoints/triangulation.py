"""Multi-view triangulation of 2D keypoints: points, one frame's 15 joints, whole sequences.

Points (:func:`triangulate_points`): every point is triangulated from the views that detect it
with ``confidence >= min_confidence``, by the linear DLT on undistorted normalised image
coordinates (:meth:`~eetrack.geometry.cameras.Camera.undistort_pixels`), each view's two rows
``x P_3 - P_1``, ``y P_3 - P_2`` of the system (``P = [R | t]``) scaled by its confidence. The
reprojection error of every used view is measured in pixels with the full lens model
(:meth:`~eetrack.geometry.cameras.Camera.project`). While the largest exceeds ``max_error_px``,
views are dropped as Pose2Sim does: every combination of one dropped view is tried, then of two,
and so on while ``min_views`` views remain; the first count with a combination in which every
view fits gives the point (the combination with the lowest RMS error). Dropping the view of the
largest error one at a time is not enough: an outlier drags the solution and shares its error,
two outliers among five views mislead every single drop, and two facing cameras, whose rays nearly
coincide, let a third view's outlier slide the point along their common ray. A view in which the
point is behind the camera (depth <= 0) has an infinite error. A point with fewer than
``min_views`` views or no combination that fits is NaN.

Joints (:func:`triangulate_joints`): 2D detectors sometimes swap one view's left and right labels,
for the whole body or for one limb pair. Every view with at least :data:`MIN_LABELLED` confident
joints is tested: the joints are triangulated from all views with its labels as given and swapped
(all left/right pairs, the arms, the legs), and the view's labels are measured against each
(median pixel error over the joints the swap moves). An inconsistent view is dropped by the rule
above, so it is then measured against the other views (leaving it out from the start fails: of
three views two may face each other, and they cannot reject the third's outlier). A swap is made
when it fits clearly better: its error is below ``swap_ratio`` times, and more than
``swap_margin_px`` below, the given labels'. The arms and the legs are judged on their own (both:
``"all"``), the whole body only where neither decides; swaps that cannot be seen (both sides
project to nearly the same pixels, as in a side view) stay under the margin. The clearest swap
(the lowest error ratio) is made first, then the remaining views are tested again. The majority
of the views defines left and right: a limb swapped in half of the views is ambiguous (swapping
every view only mirrors the labels in 3D) and may be resolved either way.

People and sequences: :mod:`eetrack.observation.keypoints.people`.

Shapes use the letters of docs/conventions.md; M is the number of people detected per view.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations

import numpy as np

from eetrack.fixed_order import least_singular_vectors
from eetrack.geometry.body import JOINT_NAMES, J
from eetrack.geometry.cameras import Camera
from eetrack.shapes import check_shape

__all__ = [
    "JointTriangulation",
    "Triangulation",
    "checked_detections",
    "labelled_joints",
    "length_sigma",
    "relabelled",
    "reprojection_errors",
    "triangulate_joints",
    "triangulate_points",
    "weighted_dlt",
]

#: detections below this confidence are ignored
MIN_CONFIDENCE = 0.3
#: a view whose reprojection error exceeds this is dropped (pixels)
MAX_ERROR_PX = 15.0
#: fewest views of a triangulated point
MIN_VIEWS = 2
#: a swap is made when the swapped labels' error is below this fraction of the given labels' ...
SWAP_RATIO = 0.5
#: ... and lower by more than this (pixels)
SWAP_MARGIN_PX = 10.0
#: fewest confident joints of a view tested for swaps, or of a candidate person
MIN_LABELLED = 3



def _swap_permutation(parts: tuple[str, ...]) -> np.ndarray:
    perm = np.arange(len(JOINT_NAMES))
    for part in parts:
        perm[[J[f"l_{part}"], J[f"r_{part}"]]] = J[f"r_{part}"], J[f"l_{part}"]
    return perm


#: joint permutations that swap the left/right labels: ``labels[SWAPS[kind]]``
SWAPS: dict[str, np.ndarray] = {
    "all": _swap_permutation(("shoulder", "elbow", "wrist", "hip", "knee", "ankle")),
    "arms": _swap_permutation(("shoulder", "elbow", "wrist")),
    "legs": _swap_permutation(("hip", "knee", "ankle"))}


@dataclass(frozen=True, eq=False)
class Triangulation:
    """Triangulated points.

    Attributes
    ----------
    points : ndarray of shape (N, 3)
        World points, metres; NaN where not triangulated.
    used : ndarray of shape (C, N), bool
        The views each point was triangulated from (all False where NaN).
    error_px : ndarray of shape (N,)
        RMS reprojection error over the used views, pixels; NaN where not triangulated.
    n_views : ndarray of shape (N,), int
        Number of used views (0 where not triangulated).
    """

    points: np.ndarray
    used: np.ndarray
    error_px: np.ndarray
    n_views: np.ndarray


@dataclass(frozen=True, eq=False)
class JointTriangulation(Triangulation):
    """One frame's triangulated joints (N = J), with the left/right swaps that were corrected.

    Attributes
    ----------
    swapped : list of (int, str)
        ``(camera index, "all" | "arms" | "legs")`` for every view whose labels were swapped.
    xy : ndarray of shape (C, J, 2) or None
        The detections with the swaps corrected, and those of views the triangulation
        rejected as outliers removed (NaN): the evidence consistent across views.
    confidence : ndarray of shape (C, J) or None
        Their confidences (0 where removed or absent).
    """

    swapped: list[tuple[int, str]] = field(default_factory=list)
    xy: np.ndarray | None = None
    confidence: np.ndarray | None = None


def checked_detections(xy, confidence, cameras, lead: int) -> tuple[np.ndarray, np.ndarray]:
    """``xy`` and ``confidence`` as float arrays, checked against each other and the cameras.

    ``lead`` is the axis of the cameras in ``confidence`` (``xy`` has one more, trailing, axis).
    """
    xy = np.asarray(xy, dtype=np.float64)
    confidence = np.asarray(confidence, dtype=np.float64)
    if xy.shape[-1:] != (2,) or xy.shape[:-1] != confidence.shape:
        raise ValueError(f"xy must have the shape of confidence plus a last axis of 2, got xy "
                         f"{xy.shape} and confidence {confidence.shape}")
    if confidence.ndim <= lead or confidence.shape[lead] != len(cameras):
        raise ValueError(f"detections have {confidence.shape[lead:lead + 1]} cameras on axis "
                         f"{lead}, but {len(cameras)} cameras were given")
    return xy, confidence


def reprojection_errors(points: np.ndarray, xy: np.ndarray,
                       cameras: list[Camera]) -> tuple[np.ndarray, np.ndarray]:
    """Pixel errors (C, N) and depths (C, N) of points (N, 3) against detections (C, N, 2)."""
    error = np.empty(xy.shape[:2])
    depth = np.empty(xy.shape[:2])
    for c, cam in enumerate(cameras):
        pix, depth[c] = cam.project(points, return_depth=True)
        error[c] = np.linalg.norm(pix - xy[c], axis=-1)
    return error, depth


def length_sigma(a: np.ndarray, b: np.ndarray, cameras: list[Camera]) -> np.ndarray:
    """How well the cameras measure a distance: its spread per pixel of detection error.

    The first-order standard deviation of ``|a - b|`` when both points are triangulated from
    every camera and each detection is off by 1 px (independent, isotropic): a point's
    information matrix is ``sum_k f_k^2 / d_k^2 (I - r_k r_k^T)`` (``r_k`` the unit ray from
    camera k, ``d_k`` its length, ``f_k`` the focal length in pixels), and the distance varies
    along ``u = (a - b) / |a - b|`` with the sum of the two points' covariances. Two cameras
    that face each other across the subject (150 degrees apart) see the body's width along
    both their depths: 25-35 mm per px, against 5-11 mm for the segments along the body or with
    cameras 80-120 degrees apart.

    Parameters
    ----------
    a, b : ndarray of shape (N, 3)
        The segment's end points, metres (finite).
    cameras : list of Camera

    Returns
    -------
    ndarray of shape (N,)
        Metres per pixel.
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    covariance = np.zeros((a.shape[0], 3, 3))
    for point in (a, b):
        information = np.zeros_like(covariance)
        for cam in cameras:
            ray = point - cam.centre
            d2 = np.einsum("ni,ni->n", ray, ray)
            information += (cam.focal_px ** 2 / d2)[:, None, None] * (
                np.eye(3) - ray[:, :, None] * ray[:, None, :] / d2[:, None, None])
        covariance += np.linalg.inv(information)
    u = (a - b) / np.maximum(np.linalg.norm(a - b, axis=-1, keepdims=True), 1e-12)
    return np.sqrt(np.einsum("ni,nij,nj->n", u, covariance, u))


def _worst(error: np.ndarray, used: np.ndarray) -> np.ndarray:
    """The largest error (C, N) -> (N,) over the used views (C, N), -inf where none."""
    return np.where(used, error, -np.inf).max(axis=0)


def _rms(error: np.ndarray, used: np.ndarray) -> np.ndarray:
    """The RMS error (C, N) -> (N,) over the used views (C, N), 0 where none."""
    n = used.sum(axis=0)
    return np.sqrt((np.where(used, error, 0.0) ** 2).sum(axis=0) / np.maximum(n, 1))


def weighted_dlt(norm: np.ndarray, weight: np.ndarray, proj: np.ndarray) -> np.ndarray:
    """Weighted linear triangulation, points (N, 3) (NaN at infinity).

    ``norm`` (C, N, 2) are undistorted normalised image coordinates (finite everywhere),
    ``weight`` (C, N) the row weights (0 for views not used), ``proj`` (C, 3, 4) ``[R | t]``.
    """
    C, N = weight.shape
    rows = norm[..., None] * proj[:, None, 2:3, :] - proj[:, None, :2, :]  # (C, N, 2, 4)
    A = (rows * weight[..., None, None]).transpose(1, 0, 2, 3).reshape(N, 2 * C, 4)
    h = least_singular_vectors(A)  # least eigenvector of A^T A, the same bits on every CPU
    w = h[:, 3:]
    finite = np.abs(w[:, 0]) > 1e-12
    return np.where(finite[:, None], h[:, :3] / np.where(finite[:, None], w, 1.0), np.nan)


def triangulate_points(xy, confidence, cameras: list[Camera],
                       min_confidence: float = MIN_CONFIDENCE,
                       max_error_px: float = MAX_ERROR_PX,
                       min_views: int = MIN_VIEWS) -> Triangulation:
    """Confidence-weighted DLT triangulation with rejection of outlying views.

    Parameters
    ----------
    xy : array_like of shape (C, N, 2)
        Pixels of every point in every view, NaN where absent.
    confidence : array_like of shape (C, N)
        Detection confidences; views below ``min_confidence`` are not used.
    cameras : list of Camera
        The C cameras.
    min_confidence : float
        Fewest confidence of a used detection.
    max_error_px : float
        Largest reprojection error of a used view, pixels.
    min_views : int
        Fewest views of a triangulated point (at least 2).

    Returns
    -------
    Triangulation
        See the module docstring for the rules.
    """
    xy, confidence = checked_detections(xy, confidence, cameras, 0)
    check_shape(xy, ("C", "N", 2), "xy")
    if min_views < 2:
        raise ValueError(f"min_views must be at least 2, got {min_views}")
    C, N = confidence.shape
    usable = np.all(np.isfinite(xy), axis=-1) & (confidence >= min_confidence)
    norm = np.zeros((C, N, 2))
    for c, cam in enumerate(cameras):
        if usable[c].any():
            norm[c, usable[c]] = cam.undistort_pixels(xy[c, usable[c]])
    proj = np.stack([np.column_stack([cam.R, cam.t]) for cam in cameras])
    weight = np.where(usable, confidence, 0.0)
    used = usable & (usable.sum(axis=0) >= min_views)

    def solve(cols, views):  # points (n, 3) and errors (C, n) of columns cols from views (C, n)
        pts = weighted_dlt(norm[:, cols], np.where(views, weight[:, cols], 0.0), proj)
        err, depth = reprojection_errors(pts, xy[:, cols], cameras)
        return pts, np.where((depth > 0) & np.isfinite(err), err, np.inf)

    def fits(err, views):  # every used view within the threshold (and in front of its camera)
        worst = _worst(err, views)
        return (worst <= max_error_px) & (worst < np.inf)

    points, error = solve(slice(None), used)
    todo = ~fits(error, used) & (used.sum(axis=0) > min_views)
    for k in range(1, C - min_views + 1):  # drop k views: every combination, fewest first
        cols = np.flatnonzero(todo)
        if cols.size == 0:
            break
        best = np.full(cols.size, np.inf)  # RMS error of the best combination that fits
        best_views = used[:, cols]
        for dropped in combinations(range(C), k):
            views = used[:, cols]
            sub = np.flatnonzero(views[list(dropped)].all(axis=0)
                                 & (views.sum(axis=0) - k >= min_views))
            if sub.size == 0:
                continue
            views = views[:, sub]
            views[list(dropped)] = False
            pts, err = solve(cols[sub], views)
            rms = np.where(fits(err, views), _rms(err, views), np.inf)
            keep = rms < best[sub]
            sub = sub[keep]
            best[sub], best_views[:, sub] = rms[keep], views[:, keep]
            points[cols[sub]], error[:, cols[sub]] = pts[keep], err[:, keep]
        found = best < np.inf
        used[:, cols[found]] = best_views[:, found]
        todo[cols[found]] = False
    ok = (used.sum(axis=0) >= min_views) & fits(error, used)
    used &= ok
    points[~ok] = np.nan
    n_views = used.sum(axis=0)
    error_px = np.where(ok, _rms(error, used), np.nan)
    return Triangulation(points=points, used=used, error_px=error_px, n_views=n_views)


def _swap_choice(ratios: dict[str, float]) -> tuple[str, float] | None:
    """The swap of one view from the error ratios of the swaps that fit clearly better."""
    if "arms" in ratios and "legs" in ratios:
        return "all", max(ratios["arms"], ratios["legs"])
    for kind in ("arms", "legs", "all"):  # a limb's own evidence before the whole body's
        if kind in ratios:
            return kind, ratios[kind]
    return None


def _find_swaps(xy: np.ndarray, confidence: np.ndarray, cameras: list[Camera],
                views: list[int], min_confidence: float, max_error_px: float, min_views: int,
                swap_ratio: float, swap_margin_px: float) -> dict[int, tuple[str, float]]:
    """The views (of the non-empty ``views``) of (C, J, 2) detections that fit better swapped.

    Every hypothesis (the labels as given, and every view with each swap of :data:`SWAPS`) is
    triangulated from all views, in one call; a view's labels are measured against the joints of
    the hypothesis they belong to (their median pixel error over the joints the swap moves).

    Returns
    -------
    dict of int to (str, float)
        Camera index -> (swap, error ratio swapped / given).
    """
    J = len(JOINT_NAMES)
    trials = [(c, kind) for c in views for kind in SWAPS]
    view = np.array([c for c, _ in trials], dtype=np.int64)
    perm = np.stack([SWAPS[kind] for _, kind in trials])
    H = len(trials) + 1  # hypothesis 0: the labels as given
    trial_xy = np.repeat(xy[None], H, axis=0)  # (H, C, J, 2)
    trial_confidence = np.repeat(confidence[None], H, axis=0)
    trial_xy[np.arange(1, H), view] = xy[view[:, None], perm]
    trial_confidence[np.arange(1, H), view] = confidence[view[:, None], perm]
    points = triangulate_points(
        trial_xy.transpose(1, 0, 2, 3).reshape(len(cameras), H * J, 2),
        trial_confidence.transpose(1, 0, 2).reshape(len(cameras), H * J),
        cameras, min_confidence, max_error_px, min_views).points.reshape(H, J, 3)
    found = {}
    for c in views:
        labelled = np.all(np.isfinite(xy[c]), axis=-1) & (confidence[c] >= min_confidence)
        if labelled.sum() < MIN_LABELLED:
            continue
        hyps = np.concatenate([[0], 1 + np.flatnonzero(view == c)])
        labels = trial_xy[hyps, c]  # (1 + len(SWAPS), J, 2)
        predicted, depth = cameras[c].project(points[hyps], return_depth=True)
        error = np.where(depth > 0, np.linalg.norm(predicted - labels, axis=-1), np.nan)
        ratios = {}
        for kind, swapped in zip(SWAPS, error[1:], strict=True):
            moved = SWAPS[kind] != np.arange(J)
            valid = (moved & labelled & labelled[SWAPS[kind]] & np.isfinite(error[0])
                     & np.isfinite(swapped))
            if valid.sum() < 2:
                continue
            before, after = np.median(error[0, valid]), np.median(swapped[valid])
            if after < swap_ratio * before and before - after > swap_margin_px:
                ratios[kind] = float(after / before)
        choice = _swap_choice(ratios)
        if choice is not None:
            found[c] = choice
    return found


def triangulate_joints(xy, confidence, cameras: list[Camera],
                       min_confidence: float = MIN_CONFIDENCE,
                       max_error_px: float = MAX_ERROR_PX,
                       min_views: int = MIN_VIEWS,
                       swap_ratio: float = SWAP_RATIO,
                       swap_margin_px: float = SWAP_MARGIN_PX) -> JointTriangulation:
    """One frame's 15 joints, with views whose left/right labels are swapped corrected first.

    Parameters
    ----------
    xy : array_like of shape (C, J, 2)
        Pixels of the subject's joints in every view (docs/conventions.md order), NaN where
        absent.
    confidence : array_like of shape (C, J)
    cameras : list of Camera
    min_confidence, max_error_px, min_views
        As in :func:`triangulate_points`.
    swap_ratio, swap_margin_px : float
        A view's labels are swapped when the swapped labels' median error is below
        ``swap_ratio`` times, and more than ``swap_margin_px`` pixels below, the given labels'.

    Returns
    -------
    JointTriangulation
        Points of shape (J, 3); ``swapped`` lists the corrected views.
    """
    xy, confidence = checked_detections(xy, confidence, cameras, 0)
    if xy.shape[1:] != (len(JOINT_NAMES), 2):
        raise ValueError(f"xy must have shape (C, {len(JOINT_NAMES)}, 2), got {xy.shape}")
    xy, confidence = xy.copy(), confidence.copy()
    swapped: dict[int, str] = {}
    # the clearest swap first, then the other views again: a swapped view misleads their tests
    while len(cameras) > min_views and (views := [c for c in range(len(cameras))
                                                  if c not in swapped]):
        found = _find_swaps(xy, confidence, cameras, views, min_confidence, max_error_px,
                            min_views, swap_ratio, swap_margin_px)
        if not found:
            break
        c = min(found, key=lambda v: found[v][1])
        perm = SWAPS[found[c][0]]
        xy[c], confidence[c] = xy[c, perm], confidence[c, perm]
        swapped[c] = found[c][0]
    return labelled_joints(xy, confidence, cameras, sorted(swapped.items()), min_confidence,
                           max_error_px, min_views)


def relabelled(xy: np.ndarray, confidence: np.ndarray,
               swapped: list[tuple[int, str]]) -> tuple[np.ndarray, np.ndarray]:
    """Detections (C, J, 2) and confidences (C, J) with the views' labels swapped as listed."""
    xy, confidence = xy.copy(), confidence.copy()
    for c, kind in swapped:
        xy[c], confidence[c] = xy[c, SWAPS[kind]], confidence[c, SWAPS[kind]]
    return xy, confidence


def labelled_joints(xy: np.ndarray, confidence: np.ndarray, cameras: list[Camera],
                    swapped: list[tuple[int, str]], min_confidence: float = MIN_CONFIDENCE,
                    max_error_px: float = MAX_ERROR_PX,
                    min_views: int = MIN_VIEWS) -> JointTriangulation:
    """The joints of detections (C, J, 2) whose labels are final (``swapped`` says how).

    The joints are triangulated by :func:`triangulate_points`; the detections of the views it
    rejects as outliers are removed from the result's ``xy`` and ``confidence``.
    """
    tri = triangulate_points(xy, confidence, cameras, min_confidence, max_error_px, min_views)
    outlier = ~tri.used & (tri.n_views > 0)[None, :]  # (C, J): rejected views of solved joints
    return JointTriangulation(points=tri.points, used=tri.used, error_px=tri.error_px,
                              n_views=tri.n_views, swapped=swapped,
                              xy=np.where(outlier[..., None], np.nan, xy),
                              confidence=np.where(outlier, 0.0, confidence))


