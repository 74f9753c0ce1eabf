"""Views whose detector mirrored the body: left and right told by the body's own shape.

A 2D detector that takes a person's back for the front (BlazePose does, on people walking away
from the camera) labels the body left for right in that view, or only the legs or the arms.
Reprojection cannot always see it: where the other views look from the side, they fix the
joints' forward and vertical positions and the mirrored view alone their lateral ones, so the
mirrored labels fit every view about as well as the true ones
(:func:`~eetrack.observation.keypoints.triangulation.triangulate_joints` keeps them) and the
triangulated body is its own mirror image.

The body model can tell (:func:`label_checks`, positive where the labels are right):

- **legs**: a knee flexes one way only (``l_knee_flexion`` and ``r_knee_flexion`` of
  :data:`eetrack.geometry.body.DOFS` are at least 0), so the normal of a leg's flexion plane,
  ``(knee - hip) x (ankle - knee)``, points to the subject's left (docs/conventions.md: +y left,
  z up) and the left knee and ankle lie on that side of the right ones (metres, weighted by the
  sine of the knee angle: 0 for straight legs). The hips' labels hardly move the normal;
- **arms**: the shoulders' axis and the hips' axis point the same way (the waist twists by 45
  degrees at most): the cosine between them in the horizontal plane. It counts only where both
  shoulders are detected in :data:`ARMS_MIN_VIEWS` views or more. With two views a shoulder
  hidden behind the body is the detector's guess in one of them, and any guess triangulates;
  but a view mirrored for the whole walk with only one other view left turns the upper body
  round if the check is off there (``--people all``, a person seen by two cameras), and on the
  30 one-person renders of ``benchmarks/compare_pose2sim.py`` counting two views changed one
  render only (a 2-camera walk: 104.2 to 105.8 mm, frames over 100 mm 27 to 23).

One frame's check is noisy (a few centimetres of triangulation error turn a straight-legged
frame's sign), a mirrored view is not: a person walks away from a camera for a second or more.
:func:`unmirror_sequence` therefore chooses the labels of every view in every frame at once, the
legs first, then the arms (whose check uses the hips): for every set of views with that part's
labels swapped (:data:`~eetrack.observation.keypoints.triangulation.SWAPS` ``"legs"``,
``"arms"``) and every frame it triangulates the joints and costs them:

- ``swap_cost_px`` for every view whose labels then differ from the detector's (a detector is
  right in most views);
- :data:`WEIGHTS` times the amount by which a check falls short of its margin
  (:data:`MARGINS`; nothing above it, nothing where it cannot be computed);
- :data:`EXCESS_WEIGHT` times the amount by which the mean reprojection error over every labelled
  detection (each capped at twice ``max_error_px``) exceeds that of the labels as
  :func:`~eetrack.observation.keypoints.triangulation.triangulate_joints` left them by more than
  :data:`TOLERANCE_PX`: what reprojection can tell, that function has decided; here it only
  vetoes labels that fit the views clearly worse;

and a view whose labels change from one frame to the next costs ``switch_cost_px``, or
:data:`FOLLOW_COST_PX` where the reprojection test of ``triangulate_joints`` changed them there
too (a detector's swap of one frame, clearly seen). Going from one set of labels to the next
also costs :data:`JUMP_COST_PX_PER_M` times the mean 3D step of the part's joints between the
two frames' triangulations: labels that flip the body in 3D make its hips or shoulders jump by
their width, which no body does in a frame, while the checks of one frame can be misled for a
second (straight legs, a hidden shoulder, a view that sees the hips side by side); the least
costly labels over the sequence are found by dynamic programming (Viterbi). Swapping every view
only relabels the joints in 3D and reprojects as well: it is chosen where every camera sees the
subject from behind.
"""

from __future__ import annotations

import numpy as np

from eetrack.geometry.body import J
from eetrack.geometry.cameras import Camera
from eetrack.observation.keypoints.triangulation import (
    MAX_ERROR_PX,
    MIN_CONFIDENCE,
    MIN_LABELLED,
    MIN_VIEWS,
    SWAPS,
    reprojection_errors,
    triangulate_points,
)

__all__ = ["CHECKS", "label_checks", "unmirror_sequence"]

#: the checks of :func:`label_checks`, in the order of its last axis
CHECKS = ("legs", "arms")
#: a check counts as passed above this margin (metres, cosine) ...
MARGINS = np.array([0.03, 0.3])
#: ... and costs this much per unit below it (pixels per metre, pixels per unit of cosine)
WEIGHTS = np.array([40.0, 4.0])
#: the arms' check counts only where both shoulders are detected in this many views
ARMS_MIN_VIEWS = 2
#: the part whose labels each check judges (indices into CHECKS), in the order they are chosen
PARTS = {"legs": (0,), "arms": (1,)}
#: labels may reproject worse than the given ones by this much for free (mean pixels) ...
TOLERANCE_PX = 2.0
#: ... and cost this much per pixel beyond it
EXCESS_WEIGHT = 2.0
#: cost of a view whose labels differ from the detector's, per frame
SWAP_COST_PX = 1.0
#: cost of a view whose labels change between consecutive frames, pixels
SWITCH_COST_PX = 8.0
#: ... or only this much where triangulate_joints changed that view's labels there too
FOLLOW_COST_PX = 1.0
#: cost of the swapped part's joints moving between consecutive frames, pixels per metre of
#: their mean 3D step (labels that flip the body in 3D make it jump by a shoulder's or hip's width)
JUMP_COST_PX_PER_M = 300.0
#: values of the 3D steps computed at once (memory: a long trial of many views has T x M x M)
JUMP_CHUNK_VALUES = 2 ** 22
#: with more views than this only sets of at most two views and their complements are tried
MAX_ALL_SUBSETS = 6


def _unit(v: np.ndarray) -> np.ndarray:
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(norm > 1e-9, norm, np.nan)


def label_checks(joints: np.ndarray) -> np.ndarray:
    """The checks of the module docstring: positive where the left/right labels are right.

    Parameters
    ----------
    joints : ndarray of shape (..., 15, 3)
        Joints in docs/conventions.md order, metres, z up; NaN where unknown.

    Returns
    -------
    ndarray of shape (..., 2)
        :data:`CHECKS`: the legs' handedness (the lateral distance of the left knee and ankle
        from the right ones along the legs' flexion normals, metres, weighted by the sine of
        the knee angle) and the arms (the cosine between the shoulders' and the hips'
        horizontal axes); NaN where a joint is unknown.
    """
    joints = np.asarray(joints, dtype=np.float64)

    def at(name):
        return joints[..., J[name], :]

    def flexion_normal(side):  # |thigh x shank| / (|thigh| |shank|) = sin of the knee angle
        thigh = at(f"{side}_knee") - at(f"{side}_hip")
        shank = at(f"{side}_ankle") - at(f"{side}_knee")
        return np.cross(thigh, shank) / (np.linalg.norm(thigh, axis=-1, keepdims=True)
                                         * np.linalg.norm(shank, axis=-1, keepdims=True))

    across_legs = 0.5 * (at("l_knee") + at("l_ankle") - at("r_knee") - at("r_ankle"))
    handedness = np.sum(across_legs * (flexion_normal("l") + flexion_normal("r")), axis=-1)
    hips = (at("l_hip") - at("r_hip"))[..., :2]
    arms = np.sum(_unit((at("l_shoulder") - at("r_shoulder"))[..., :2]) * _unit(hips), axis=-1)
    return np.stack([handedness, arms], axis=-1)


def _mean_error(points: np.ndarray, xy: np.ndarray, labelled: np.ndarray,
                cameras: list[Camera], cap: float) -> np.ndarray:
    """Mean capped reprojection error of every hypothesis: points (H, J, 3), xy (H, C, J, 2)."""
    H, C, n_joints = xy.shape[:3]
    error, depth = reprojection_errors(points.reshape(-1, 3),
                                       xy.transpose(1, 0, 2, 3).reshape(C, H * n_joints, 2),
                                       cameras)
    error = np.where(np.isfinite(error) & (depth > 0), np.minimum(error, cap), cap)
    error = error.reshape(C, H, n_joints).transpose(1, 0, 2)
    return error[:, labelled].mean(axis=1) if labelled.any() else np.full(H, np.inf)


def _masks(n_views: int) -> np.ndarray:
    """The sets of views (bit masks) in which a part's labels may be swapped.

    All of them, or for many views the sets of at most two views and their complements.
    """
    every = np.arange(2 ** n_views)
    if n_views <= MAX_ALL_SUBSETS:
        return every
    count = np.array([bin(m).count("1") for m in every])
    return every[(count <= 2) | (count >= n_views - 2)]


def _frame_costs(xy, confidence, cameras, base, part, masks, min_confidence, max_error_px,
                 min_views, swap_cost_px):
    """Cost of every set of views (M,) with ``part`` swapped, for one frame, and its joints.

    The costs of the module docstring, and the joints (M, J, 3) each set triangulates (NaN
    where none).

    A set (a bit mask over the views) says whose ``part`` labels differ from the detector's.
    ``base`` (C, 2) bool: whether each view's legs and arms are swapped as the search starts:
    the other part keeps its labels, and this part's are the reference of the reprojection
    error.
    """
    C, n_joints = confidence.shape
    side = list(PARTS).index(part)
    other = [name for name in PARTS if name != part]
    labels = np.repeat(np.arange(n_joints)[None], C, axis=0)
    for c in range(C):
        for k, name in enumerate(PARTS):
            if name in other and base[c, k]:
                labels[c] = labels[c][SWAPS[name]]
    given = np.take_along_axis(xy, labels[..., None], axis=1)
    given_conf = np.take_along_axis(confidence, labels, axis=1)
    labelled = np.all(np.isfinite(given), axis=-1) & (given_conf >= min_confidence)
    has_labels = labelled.sum(axis=1) >= MIN_LABELLED
    if has_labels.sum() < min_views:  # nothing to triangulate: every set costs the same
        return np.zeros(masks.size), np.full((masks.size, n_joints, 3), np.nan)
    start = int(np.sum(base[:, side] << np.arange(C)))  # the labels as the search starts
    tried = np.append(masks, start)
    flip = (((tried[:, None] >> np.arange(C)[None]) & 1) == 1) & has_labels[None]  # (M + 1, C)
    trial_xy = np.where(flip[..., None, None], given[:, SWAPS[part]][None], given[None])
    trial_conf = np.where(flip[..., None], given_conf[:, SWAPS[part]][None], given_conf[None])
    M = tried.size
    points = triangulate_points(
        trial_xy.transpose(1, 0, 2, 3).reshape(C, M * n_joints, 2),
        trial_conf.transpose(1, 0, 2).reshape(C, M * n_joints), cameras, min_confidence,
        max_error_px, min_views).points.reshape(M, n_joints, 3)
    error = _mean_error(points, trial_xy, labelled, cameras, 2.0 * max_error_px)
    checks = label_checks(points[:-1])
    if labelled[:, [J["l_shoulder"], J["r_shoulder"]]].sum(axis=0).min() < ARMS_MIN_VIEWS:
        checks[:, CHECKS.index("arms")] = np.nan
    checks = checks[:, list(PARTS[part])]
    shortfall = np.nan_to_num(np.maximum(MARGINS[list(PARTS[part])] - checks, 0.0))
    net = flip[:-1].sum(axis=1)
    excess = error[:-1] - error[-1]
    if has_labels.sum() < 3:  # two views triangulate any labels: only a clear misfit counts
        excess = np.maximum(excess - TOLERANCE_PX, 0.0)
    return (swap_cost_px * net + (WEIGHTS[list(PARTS[part])] * shortfall).sum(axis=1)
            + EXCESS_WEIGHT * excess), points[:-1]


def _jumps(points: np.ndarray, joints: np.ndarray) -> np.ndarray:
    """Mean 3D step of ``joints`` from every set at frame t - 1 to every set at t, metres.

    points (T, M, J, 3); returns (T, M, M), row 0 and pairs without a common joint 0.
    """
    part = points[:, :, joints]  # (T, M, K, 3)
    T, M = part.shape[:2]
    out = np.zeros((T, M, M))
    chunk = max(1, JUMP_CHUNK_VALUES // (M * M * part.shape[2] * 3))  # frames per chunk
    for a in range(1, T, chunk):
        b = min(T, a + chunk)
        step = np.linalg.norm(part[a - 1:b - 1, :, None] - part[a:b, None, :], axis=-1)
        seen = np.isfinite(step)  # (b - a, M, M, K)
        out[a:b] = np.where(seen, step, 0.0).sum(axis=-1) / np.maximum(seen.sum(axis=-1), 1)
    return out


def _viterbi(costs: np.ndarray, switch: np.ndarray) -> np.ndarray:
    """The path (T,) of least total cost through costs (T, M) with switch costs (T, M, M).

    ``switch[t, a, b]``: the cost of set ``a`` at frame ``t - 1`` followed by ``b`` at ``t``.
    """
    T, M = costs.shape
    total = costs[0].copy()
    back = np.zeros((T, M), dtype=np.int64)
    for t in range(1, T):
        step = total[:, None] + switch[t]  # from (rows) -> to (columns)
        back[t] = np.argmin(step, axis=0)
        total = step[back[t], np.arange(M)] + costs[t]
    path = np.empty(T, dtype=np.int64)
    path[-1] = int(np.argmin(total))
    for t in range(T - 1, 0, -1):
        path[t - 1] = back[t, path[t]]
    return path


def unmirror_sequence(xy, confidence, cameras: list[Camera], swapped,
                      min_confidence: float = MIN_CONFIDENCE, max_error_px: float = MAX_ERROR_PX,
                      min_views: int = MIN_VIEWS, swap_cost_px: float = SWAP_COST_PX,
                      switch_cost_px: float = SWITCH_COST_PX) -> list[list[tuple[int, str]]]:
    """Every frame's left/right labels per view, chosen over the whole sequence (module docstring).

    Parameters
    ----------
    xy : ndarray of shape (T, C, 15, 2)
        The subject's detections in every frame, labels as the detector gave them.
    confidence : ndarray of shape (T, C, 15)
    cameras : list of Camera
    swapped : sequence of list of (int, str)
        Per frame, the swaps that
        :func:`~eetrack.observation.keypoints.triangulation.triangulate_joints` made.
    min_confidence, max_error_px, min_views
        As in :func:`~eetrack.observation.keypoints.triangulation.triangulate_points`.
    swap_cost_px, switch_cost_px : float
        The costs of the module docstring.

    Returns
    -------
    list of list of (int, str)
        Per frame, ``(camera index, "all" | "arms" | "legs")`` for every view to relabel.
    """
    xy = np.asarray(xy, dtype=np.float64)
    confidence = np.asarray(confidence, dtype=np.float64)
    T, C = confidence.shape[:2]
    base = np.zeros((T, C, len(PARTS)), dtype=bool)
    for t, swaps in enumerate(swapped):
        for c, kind in swaps:
            base[t, c] = [kind in (name, "all") for name in PARTS]
    masks = _masks(C)
    differ = ((masks[:, None, None] ^ masks[None, :, None]) >> np.arange(C)) & 1  # (M, M, C)
    for side, part in enumerate(PARTS):
        costs, points = (np.stack(a) for a in zip(*(
            _frame_costs(xy[t], confidence[t], cameras, base[t], part, masks, min_confidence,
                         max_error_px, min_views, swap_cost_px) for t in range(T)), strict=True))
        # a change of a view's labels that triangulate_joints made too (a swap it saw) is cheap
        followed = np.vstack([np.zeros((1, C), bool), base[1:, :, side] != base[:-1, :, side]])
        weights = np.where(followed, FOLLOW_COST_PX, switch_cost_px)  # (T, C)
        moved = np.flatnonzero(SWAPS[part] != np.arange(SWAPS[part].size))
        switch = (np.einsum("abc,tc->tab", differ, weights)
                  + JUMP_COST_PX_PER_M * _jumps(points, moved))
        path = masks[_viterbi(costs, switch)]
        base[..., side] = ((path[:, None] >> np.arange(C)[None]) & 1) == 1
    kinds = {(True, True): "all", (True, False): "legs", (False, True): "arms"}
    return [[(c, kinds[tuple(base[t, c])]) for c in range(C) if base[t, c].any()]
            for t in range(T)]
